"""The protocol of the simulated experiments: which seeds, how long, which naive runs.

Constants only, importing nothing, so that the ``diva`` command can show them in its
``--help`` without loading the simulator.
"""

EVAL_SEED = 10_000  # evaluation episodes use seeds EVAL_SEED, EVAL_SEED + 1, ...
HELD_OUT_SEED = 20_000  # the headline numbers again, on seeds no choice was made on
EVAL_MAX_STEPS = 300
FOLLOW_ENV, DOCK_ENV = "DiVAFollow-v0", "DiVADock-v0"

FOLLOW_PROTOCOLS = ("go_ahead", "speed_mismatch")  # "both" records these two
PROTOCOLS = (*FOLLOW_PROTOCOLS, "undock")
RECORD_PROTOCOLS = ("both", *PROTOCOLS)  # what `diva record --protocol` takes; "both" is the default
MAX_STEPS = 1_000_000  # a run's frames are streamed to disk (about 10 GB of PNG at most)
