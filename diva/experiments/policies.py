"""Controllers for evaluation, as picklable specs that build in any process.

Every policy has ``reset()`` and ``act(obs, info) -> Action``; ``info`` is the
env's info of the previous step (the Oracle reads its ground truth; the others
ignore it). :class:`SB3Adapter` gives any of them stable-baselines3's ``predict``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from arena.actions import DEFAULT_ACTION_SET, Action, action_set
from diva.method.controller import DivaController
from diva.method.features import KeypointGrid
from diva.method.model import ValueModel
from diva.method.ranking import RankSVM, RegressionValue
from diva.method.settings import ControllerSettings

KINDS = ("diva", "go_ahead", "random", "oracle")
# The STOP-Oracle waits when the leader is closer than this (m, from the camera) and straight ahead.
ORACLE_STOP_DISTANCE = 0.45


class GoAheadPolicy:
    """The naive pi_0: always AHEAD."""

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return Action.AHEAD


class RandomPolicy:
    """Uniform random actions of an action set, from a seeded Generator.

    ``reset(seed)`` draws the episode's actions from the pair (policy seed, episode seed),
    so every episode has its own sequence and the same seeds give the same one; ``reset()``
    with no seed continues the current stream.
    """

    def __init__(self, seed: int = 0, actions: str = DEFAULT_ACTION_SET) -> None:
        self.seed = seed
        self.actions = action_set(actions)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng([self.seed, seed])

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return self.actions[int(self.rng.integers(len(self.actions)))]


class OraclePolicy:
    """Turns toward the leader from the simulator's ground-truth bearing (``gt_action``).

    With ``actions="speed"`` (the STOP-Oracle) it also waits (STOP) when the leader is
    visible, straight ahead and closer than ``stop_distance`` metres, so that it never
    runs into a leader that slows down. With ``actions="spin"`` it also turns in place
    (SPIN_RIGHT, SPIN_LEFT) toward a leader that is that close but off to one side. An
    upper bound for this task and action set, not a learner.
    """

    def __init__(
        self, actions: str = DEFAULT_ACTION_SET, stop_distance: float = ORACLE_STOP_DISTANCE
    ) -> None:
        self.actions = action_set(actions)
        self.stop_distance = float(stop_distance)

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: np.ndarray, info: dict) -> Action:
        action = Action(int(info["gt_action"]))
        waits = Action.STOP in self.actions and action == Action.AHEAD
        spins = Action.SPIN_LEFT in self.actions and action != Action.AHEAD
        if not (waits or spins) or not self._close(info):
            return action
        if waits:
            return Action.STOP
        return Action.SPIN_LEFT if action == Action.LEFT else Action.SPIN_RIGHT

    def _close(self, info: dict) -> bool:
        """The leader visible and closer than ``stop_distance`` (docking gives no distance:
        never close)."""
        return bool(info["visible"]) and info.get("leader_distance", np.inf) < self.stop_distance


class DivaPolicy:
    """A :class:`DivaController` on the env's camera observation."""

    def __init__(self, controller: DivaController) -> None:
        self.controller = controller

    def reset(self, seed: int | None = None) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray, info: dict) -> Action:
        return self.controller.act(obs[:, :, 0] if obs.ndim == 3 else obs)


@dataclass(frozen=True)
class PolicySpec:
    """What to build: ``kind`` in KINDS and the env's action set ``actions``; for "diva"
    the model's arrays, feature settings and controller settings (``controller``:
    :meth:`ControllerSettings.params`; its action set is the spec's)."""

    name: str
    kind: str
    weights: np.ndarray | None = None
    intercept: float = 0.0
    features: dict[str, Any] = field(default_factory=dict)
    estimator: str = "RankSVM"
    controller: dict[str, Any] = field(default_factory=lambda: ControllerSettings().params())
    seed: int = 0
    actions: str = DEFAULT_ACTION_SET

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"policy kind must be one of {KINDS}, got {self.kind!r}")
        action_set(self.actions)
        if self.kind == "diva":
            if self.weights is None:
                raise ValueError("a 'diva' policy needs the model's weights")
            if ControllerSettings.from_params(self.controller).actions != self.actions:
                raise ValueError("a 'diva' policy's actions must be its controller's")

    @classmethod
    def from_model(
        cls,
        name: str,
        model: ValueModel,
        mode: str | None = None,
        margin: float | None = None,
        lookahead: int | None = None,
    ) -> PolicySpec:
        """A spec of ``model`` with its own controller settings (``mode``, ``margin`` and
        ``lookahead`` override)."""
        given = (("mode", mode), ("margin", margin), ("lookahead", lookahead))
        changes = {k: v for k, v in given if v is not None}
        settings = replace(model.controller, **changes)
        return cls(
            name,
            "diva",
            np.asarray(model.weights),
            model.intercept,
            model.features.params(),
            type(model.estimator).__name__,
            settings.params(),
            actions=settings.actions,
        )

    def model(self) -> ValueModel:
        estimator = RankSVM() if self.estimator == "RankSVM" else RegressionValue()
        estimator.coef_ = np.asarray(self.weights, dtype=np.float64)
        estimator.n_features_in_ = len(estimator.coef_)
        estimator.intercept_ = self.intercept
        return ValueModel(
            KeypointGrid(**self.features), estimator, ControllerSettings.from_params(self.controller)
        )

    def build(self):
        if self.kind == "go_ahead":
            return GoAheadPolicy()
        if self.kind == "random":
            return RandomPolicy(self.seed, self.actions)
        if self.kind == "oracle":
            return OraclePolicy(self.actions)
        return DivaPolicy(DivaController(self.model()))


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
