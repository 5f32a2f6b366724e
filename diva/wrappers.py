"""A Gymnasium observation wrapper that turns camera frames into DiVA features."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from diva.features import KeypointGrid


class KeypointFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Replace a (240, 320[, 1]) uint8 camera observation by its flat keypoint-count
    grid: ``Box(0, inf, (n_features,), float32)``, 4800 values for the default block of 4.

    It records its arguments (``RecordConstructorArgs``), so ``gym.make(env.spec)`` rebuilds
    the wrapped env, and it can be pickled and deep-copied."""

    def __init__(self, env: gym.Env, features: KeypointGrid | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, features=features)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not (
            isinstance(space, gym.spaces.Box) and space.shape[:2] == (240, 320) and space.dtype == np.uint8
        ):
            raise ValueError(f"KeypointFeatures needs a uint8 (240, 320[, 1]) Box observation, got {space}")
        self.features = features if features is not None else KeypointGrid()
        self.observation_space = gym.spaces.Box(
            low=0.0, high=np.inf, shape=(self.features.n_features,), dtype=np.float32
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.features(observation).ravel()
