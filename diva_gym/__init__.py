"""diva_gym: Gymnasium environments built on the arena.

``import diva_gym`` registers ``DiVAFollow-v0`` and ``DiVADock-v0``;
``gymnasium.make("diva_gym:DiVAFollow-v0")`` works in a fresh interpreter too.
Registering again (a second import, a spawned subprocess) is a no-op.
``gymnasium.make_vec(ENV_ID, num_envs=N)`` builds the native vector env of
:mod:`diva_gym.vector_env`; ``vectorization_mode="sync"`` or ``"async"`` Gymnasium's.
"""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "DiVAFollow-v0"
DOCK_ENV_ID = "DiVADock-v0"
__version__ = "0.2.0"  # the diva-rl distribution's version (tests/test_packaging.py)

# id: (entry point, vector entry point, max_episode_steps)
_ENVS = {
    ENV_ID: ("diva_gym.follow_env:DiVAFollowEnv", "diva_gym.vector_env:DiVAFollowVectorEnv", 1000),
    DOCK_ENV_ID: ("diva_gym.dock_env:DiVADockEnv", "diva_gym.vector_env:DiVADockVectorEnv", 200),
}


def register_envs() -> None:
    """Register DiVAFollow-v0 and DiVADock-v0 once; safe to call any number of times."""
    for env_id, (entry_point, vector_entry_point, max_steps) in _ENVS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                vector_entry_point=vector_entry_point,
                max_episode_steps=max_steps,
            )


register_envs()

__all__ = ["DOCK_ENV_ID", "ENV_ID", "register_envs"]
