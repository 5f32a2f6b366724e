"""The paper's experiments in the simulated lab (§4.4-4.5). Uses diva_gym and arena."""
