"""How a value model is turned into decisions: the controller's settings, saved with the
model (:mod:`diva.method.model`) and read by the controller (:mod:`diva.method.controller`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arena.actions import ACTION_SETS, DEFAULT_ACTION_SET, Action
from diva.method.transition import TransitionModel
from diva.method.validation import finite_number

MODES = ("delayed", "forward")
MAX_SCALES = 16  # the scale search's zooms: each is a pulled-back weight grid per action
MAX_LOOKAHEAD = 3  # the candidates grow as (actions)^lookahead
# The paper pipeline's controller: the best configuration the paper experiment measured
# (diva evaluate; docs/results.md). The forward mode follows the Braitenberg leader far
# longer than the paper's delayed mode; a 5 % hysteresis margin measured best among 0, 0.05
# and 0.1. Models trained by the log-selected pipeline record their own settings (margin 0).
DEFAULT_MODE = "forward"
DEFAULT_MARGIN = 0.05
ACTIONS = ACTION_SETS[DEFAULT_ACTION_SET]


def holds_stop(actions: str) -> bool:
    """Whether the action set called ``actions`` holds STOP; an unknown name is a
    ValueError naming it."""
    if not (isinstance(actions, str) and actions in ACTION_SETS):
        raise ValueError(f"actions must be one of {sorted(ACTION_SETS)}, got {actions!r}")
    return Action.STOP in ACTION_SETS[actions]


@dataclass(frozen=True)
class ControllerSettings:
    """How a value model is turned into decisions; saved with the model.

    Parameters
    ----------
    actions : str
        The action set ("paper": AHEAD, RIGHT, LEFT; "speed": and STOP; "spin": and the
        turns in place, SPIN_RIGHT and SPIN_LEFT).
    mode : str
        "forward" predicts each action's view from the current one; "delayed" is the
        paper's Eq. (4), shifting by l(a_{t-1}, a) under the continuity assumption.
    margin : float
        Hysteresis: another action is chosen over AHEAD only when its value beats AHEAD's
        by more than ``margin * abs(V(AHEAD) - b)`` (b: the model's intercept, which carries
        no ranking information).
    transition : TransitionModel
        The transition model that predicts the candidate views.
    scales : tuple of float
        The scale search: each candidate view is valued at the best of these zooms of it
        (``(1.0,)``: no search). Only with actions without STOP.
    lookahead : int
        Steps the controller looks ahead (1-3): an action's value is the best value of the
        view predicted after it and ``lookahead - 1`` more actions of the set (the
        transition model applied again; forward mode only). 1: the paper's greedy choice.
    stop_from : float or None
        With a parked target (docking): STOP is a candidate only where its value reaches
        this, the value the logs' first frames (the goal) score; below it the controller
        chooses among the other actions. Only with an action set holding STOP, the static
        transition model, the forward mode and lookahead 1, where STOP's value is the
        current view's. None (the default): STOP everywhere.
    """

    actions: str = DEFAULT_ACTION_SET
    mode: str = DEFAULT_MODE
    margin: float = DEFAULT_MARGIN
    transition: TransitionModel = field(default_factory=TransitionModel)
    scales: tuple[float, ...] = (1.0,)
    lookahead: int = 1
    stop_from: float | None = None

    def __post_init__(self) -> None:
        stop = holds_stop(self.actions)  # refuses an unknown set, naming it
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not (finite_number(self.margin) and self.margin >= 0):
            raise ValueError(f"margin must be a non-negative number, got {self.margin!r}")
        if not isinstance(self.transition, TransitionModel):
            raise ValueError(f"transition must be a TransitionModel, got {self.transition!r}")
        if self.mode == "delayed" and self.transition.scale != 1.0:
            raise ValueError("the delayed mode predicts shifts only: it needs transition.scale = 1")
        if not (
            isinstance(self.scales, tuple)
            and 0 < len(self.scales) <= MAX_SCALES
            and all(finite_number(k) and 0.2 <= k <= 2.0 for k in self.scales)
        ):
            raise ValueError(
                f"scales must be a tuple of 1 to {MAX_SCALES} numbers in [0.2, 2], got {self.scales!r}"
            )
        if not (isinstance(self.lookahead, (int, np.integer)) and not isinstance(self.lookahead, bool)
                and 1 <= self.lookahead <= MAX_LOOKAHEAD):  # fmt: skip
            raise ValueError(f"lookahead must be an integer in [1, {MAX_LOOKAHEAD}], got {self.lookahead!r}")
        if self.lookahead > 1 and self.mode != "forward":
            raise ValueError(
                "lookahead: the delayed mode predicts one step only; look ahead in the forward mode"
            )
        if self.stop_from is not None:
            self._check_stop_from(stop)
        if self.scales != (1.0,) and stop:
            raise ValueError(
                "scales: a scale search would give AHEAD and STOP the same value; no search with STOP"
            )

    def _check_stop_from(self, stop: bool) -> None:
        """``stop_from`` is a finite number compared with STOP's one-step value in a still
        scene, the current view's: a set with STOP, the static transition model, no lookahead."""
        if not finite_number(self.stop_from):
            raise ValueError(f"stop_from must be None or a finite number, got {self.stop_from!r}")
        if not stop:
            raise ValueError(f"stop_from: the {self.actions} actions hold no STOP to hold back")
        if self.transition.target != "static" or self.lookahead != 1 or self.mode != "forward":
            raise ValueError(
                "stop_from compares STOP's value with the current view's: it needs the static transition "
                f"model, the forward mode and lookahead 1, got target={self.transition.target!r}, "
                f"mode={self.mode!r}, lookahead={self.lookahead!r}"
            )

    def params(self) -> dict[str, Any]:
        return {
            "actions": self.actions,
            "mode": self.mode,
            "margin": float(self.margin),
            "transition": self.transition.params(),
            "scales": [float(k) for k in self.scales],
            # a greedy controller's fields stay those of the files written before lookahead
            **({"lookahead": int(self.lookahead)} if self.lookahead != 1 else {}),
            # the same for stop_from: only models of a parked target record it
            **({"stop_from": float(self.stop_from)} if self.stop_from is not None else {}),
        }

    @classmethod
    def from_params(cls, params: dict[str, Any]) -> ControllerSettings:
        """The settings from :meth:`params`; a bad or unknown field raises a ``ValueError``."""
        params = dict(params)
        transition = params.pop("transition", {})
        if not isinstance(transition, dict):
            raise ValueError(f"field 'transition' must be an object, got {transition!r}")
        if isinstance(params.get("scales"), list):
            params["scales"] = tuple(params["scales"])
        try:
            return cls(**params, transition=TransitionModel(**transition))
        except TypeError as exc:
            raise ValueError(f"unknown controller field ({exc})") from None
