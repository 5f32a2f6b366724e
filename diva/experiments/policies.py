"""Controllers for evaluation, as picklable specs that build in any process.

Every policy has ``reset()`` and ``act(obs, info) -> Action``; ``info`` is the
env's info of the previous step (the Oracle reads its ground truth; the others
ignore it). :class:`SB3Adapter` gives any of them stable-baselines3's ``predict``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arena.actions import Action
from diva.controller import DEFAULT_MARGIN, DEFAULT_MODE, DivaController
from diva.features import KeypointGrid
from diva.model import ValueModel
from diva.ranking import RankSVM, RegressionValue

KINDS = ("diva", "go_ahead", "random", "oracle")


class GoAheadPolicy:
    """The naive pi_0: always AHEAD."""

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return Action.AHEAD


class RandomPolicy:
    """Uniform random actions from a seeded Generator."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return Action(int(self.rng.integers(3)))


class OraclePolicy:
    """Turns toward the leader from the simulator's ground-truth bearing (``gt_action``).

    An upper bound for this task and action set, not a learner.
    """

    def reset(self) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return Action(int(info["gt_action"]))


class DivaPolicy:
    """A :class:`DivaController` on the env's camera observation."""

    def __init__(self, controller: DivaController) -> None:
        self.controller = controller

    def reset(self) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return self.controller.act(obs[:, :, 0] if obs.ndim == 3 else obs)


@dataclass(frozen=True)
class PolicySpec:
    """What to build: ``kind`` in KINDS; for "diva" the model's arrays and settings."""

    name: str
    kind: str
    weights: np.ndarray | None = None
    intercept: float = 0.0
    features: dict[str, Any] = field(default_factory=dict)
    estimator: str = "RankSVM"
    mode: str = DEFAULT_MODE
    margin: float = DEFAULT_MARGIN
    delta_px: int = 64
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"policy kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "diva" and self.weights is None:
            raise ValueError("a 'diva' policy needs the model's weights")

    @classmethod
    def from_model(
        cls,
        name: str,
        model: ValueModel,
        mode: str = DEFAULT_MODE,
        margin: float = DEFAULT_MARGIN,
        delta_px: int = 64,
    ) -> PolicySpec:
        return cls(
            name,
            "diva",
            np.asarray(model.weights),
            model.intercept,
            model.features.params(),
            type(model.estimator).__name__,
            mode,
            margin,
            delta_px,
        )

    def model(self) -> ValueModel:
        estimator = RankSVM() if self.estimator == "RankSVM" else RegressionValue()
        estimator.coef_ = np.asarray(self.weights, dtype=np.float64)
        estimator.n_features_in_ = len(estimator.coef_)
        estimator.intercept_ = self.intercept
        return ValueModel(KeypointGrid(**self.features), estimator)

    def build(self):
        if self.kind == "go_ahead":
            return GoAheadPolicy()
        if self.kind == "random":
            return RandomPolicy(self.seed)
        if self.kind == "oracle":
            return OraclePolicy()
        return DivaPolicy(DivaController(self.model(), self.delta_px, self.mode, self.margin))


class SB3Adapter:
    """stable-baselines3's ``predict`` for a DiVA-side policy, so that every agent is
    evaluated by one code path. The Oracle needs the env's info: call
    :meth:`observe_info` with it after each step (the evaluator does)."""

    def __init__(self, policy) -> None:
        self.policy = policy
        self.info: dict = {}

    def observe_info(self, info: dict) -> None:
        self.info = info

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        obs = np.asarray(observation)
        batched = obs.ndim == 4
        if episode_start is not None and np.any(episode_start):
            self.policy.reset()
        frames = obs if batched else obs[None]
        infos = self.info if isinstance(self.info, list) else [self.info] * len(frames)
        actions = np.array([int(self.policy.act(f, i)) for f, i in zip(frames, infos, strict=True)])
        return (actions if batched else actions[0]), state
