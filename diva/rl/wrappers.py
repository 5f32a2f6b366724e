"""Gymnasium wrappers: camera frames to DiVA features, and DiVA's value as a reward."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from diva.method.features import KeypointGrid
from diva.method.validation import finite_number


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


REWARD_MODES = ("shaping", "replace")


@dataclass(frozen=True)
class ValueScale:
    """How a value model's V is put on the env reward's scale, computed from naive logs alone.

    ``first`` and ``last``: the mean V of the naive runs' first and last frames, so that
    ``normalised(V) = (V - last) / (first - last)`` runs from about 1 (the ideal start) to
    about 0 (lost) along a naive run: the scale of a reward of 1 per step while following."""

    first: float
    last: float

    def __post_init__(self) -> None:
        for name in ("first", "last"):
            if not finite_number(getattr(self, name)):
                raise ValueError(f"ValueScale.{name} must be a finite number, got {getattr(self, name)!r}")
        if self.first == self.last:
            raise ValueError("ValueScale: first and last must differ (V does not fall along the runs)")

    @classmethod
    def from_trajectories(cls, model, trajectories) -> ValueScale:
        """The scale of ``model``'s V over naive ``trajectories`` (no reward, no ground truth)."""
        values = [model.values(t.frames) for t in trajectories if len(t) >= 2]
        if not values:
            raise ValueError("ValueScale needs trajectories of two frames or more")
        return cls(float(np.mean([v[0] for v in values])), float(np.mean([v[-1] for v in values])))

    def normalised(self, value: float) -> float:
        return (value - self.last) / (self.first - self.last)


class DivaReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """DiVA's value as a reward for RL (the paper's "prime the pump of reinforcement learning").

    ``model``: a :class:`diva.method.model.ValueModel`; ``scale``: a :class:`ValueScale` from the
    naive logs it was trained on. The potential Φ(s) = normalised(V(s)) / (1 − γ) is on the
    scale of the env's value: a reward of 1 a step (the leader in view) is worth 1 / (1 − γ)
    to a robot that follows for ever, and nothing once it is lost, as normalised(V) is about
    1 at the naive runs' start and 0 at their end (Ng et al. recommend Φ ≈ V*):

    * ``mode="shaping"``: the env reward plus γ·Φ(s') − Φ(s) (Ng, Harada & Russell 1999:
      potential-based shaping leaves the optimal policy unchanged); Φ = 0 in a terminal
      state, as for an absorbing one.
    * ``mode="replace"``: no env reward at all; the reward is normalised(V(s')), about 1 in
      the naive runs' starting state and 0 when lost: DiVA's value as the learned reward
      of reward-free RL, as D-REX uses its learned reward. (The shaping term alone would
      not do: along an episode it telescopes to −Φ(s0), the same for every policy.)

    The observation must be the (240, 320[, 1]) camera frame (wrap it before
    :class:`KeypointFeatures`). ``info`` gains ``env_reward`` and ``diva_value`` (V(s')).
    """

    def __init__(
        self, env: gym.Env, model, scale: ValueScale, mode: str = "shaping", gamma: float = 0.99
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, model=model, scale=scale, mode=mode, gamma=gamma)
        gym.Wrapper.__init__(self, env)
        if mode not in REWARD_MODES:
            raise ValueError(f"mode must be one of {REWARD_MODES}, got {mode!r}")
        if not (finite_number(gamma) and 0 < gamma < 1):
            raise ValueError(f"gamma must be a number in (0, 1), got {gamma!r}")
        if not isinstance(scale, ValueScale):
            raise ValueError(f"scale must be a ValueScale (ValueScale.from_trajectories), got {scale!r}")
        self.model, self.scale, self.mode, self.gamma = model, scale, mode, float(gamma)
        self._potential = 0.0

    def _value(self, observation: np.ndarray) -> float:
        frame = observation[:, :, 0] if observation.ndim == 3 else observation
        return self.model.value_of_grid(self.model.features(frame))

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        value = self._value(observation)
        self._potential = self.scale.normalised(value) / (1.0 - self.gamma)
        return observation, {**info, "diva_value": value}

    def step(self, action):
        observation, env_reward, terminated, truncated, info = self.env.step(action)
        value = self._value(observation)
        if self.mode == "replace":
            reward = self.scale.normalised(value)
        else:
            potential = 0.0 if terminated else self.scale.normalised(value) / (1.0 - self.gamma)
            reward = float(env_reward) + self.gamma * potential - self._potential
            self._potential = potential
        return (
            observation,
            float(reward),
            terminated,
            truncated,
            {
                **info,
                "env_reward": float(env_reward),
                "diva_value": value,
            },
        )
