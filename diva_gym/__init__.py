"""diva_gym: Gymnasium environments built on the arena.

``import diva_gym`` registers ``DiVAFollow-v0``; ``gymnasium.make("diva_gym:DiVAFollow-v0")``
works in a fresh interpreter too. Registering again (a second import, a spawned
subprocess) is a no-op.
"""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "DiVAFollow-v0"
__version__ = "0.1.0"  # the diva-rl distribution's version (tests/test_packaging.py)


def register_envs() -> None:
    """Register DiVAFollow-v0 once; safe to call any number of times."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="diva_gym.follow_env:DiVAFollowEnv",
            max_episode_steps=1000,
        )


register_envs()

__all__ = ["ENV_ID", "register_envs"]
