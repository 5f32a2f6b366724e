"""DiVA in reinforcement learning: Gymnasium wrappers that give an agent DiVA's features
as observations or DiVA's value as a reward (:mod:`~diva.rl.wrappers`)."""
