"""The DiVA controller: pick the action whose predicted view has the best value.

Candidate views are circular shifts of the current one (:mod:`diva.transition`).
They are shifted on the feature grid (``l / block`` columns), so one decision
costs one feature extraction and three dot products; shifting the image by
``l`` pixels instead would move the same keypoints, except at the wrap seam.
"""

from __future__ import annotations

import numpy as np

from arena.actions import Action
from diva.model import ValueModel
from diva.transition import grid_columns, shift, shift_pixels

MODES = ("delayed", "forward")
# The shipped defaults: the best configuration measured by the paper experiment (diva evaluate;
# README "Results"). The forward mode follows the Braitenberg leader far longer than the paper's
# delayed mode; a 5 % hysteresis margin measured best among 0, 0.05 and 0.1.
DEFAULT_MODE = "forward"
DEFAULT_MARGIN = 0.05
ACTIONS = (Action.AHEAD, Action.RIGHT, Action.LEFT)


class DivaController:
    """``act(frame) -> Action`` from a :class:`ValueModel`.

    mode="delayed" (the paper's Eq. 4 under the continuity assumption): the
    candidate for action a is s_t shifted by l(a_{t-1}, a).
    mode="forward": the candidate is s_t shifted by l(AHEAD, a) = 0, +delta, -delta.
    The two agree whenever a_{t-1} = AHEAD.
    margin: hysteresis; a turn is chosen only when its value beats AHEAD's by
    more than ``margin * |V(AHEAD) - b|``, where b is the model's intercept: an additive
    constant carries no ranking information (RankSVM has none; ridge regression has a
    large one), so the margin is relative to the intercept-free value <w, s>.
    After each decision ``last_values`` holds the three candidate values in
    Action order (AHEAD, RIGHT, LEFT).
    """

    def __init__(
        self, model: ValueModel, delta_px: int = 64, mode: str = DEFAULT_MODE, margin: float = DEFAULT_MARGIN
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if not (np.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a non-negative number, got {margin!r}")
        if not (isinstance(delta_px, (int, np.integer)) and 0 < delta_px < 160):
            raise ValueError(f"delta_px must be an integer in (0, 160), got {delta_px!r}")
        grid_columns(int(delta_px), model.features.block)  # refuses a shift that is not whole blocks
        self.model = model
        self.delta_px = int(delta_px)
        self.mode = mode
        self.margin = float(margin)
        self.reset()

    def reset(self) -> None:
        """Forget the previous action (AHEAD before the first step)."""
        self.previous_action = Action.AHEAD
        self.last_values = np.full(3, np.nan)

    def candidate_shifts(self) -> dict[Action, int]:
        """The pixel shift of each action's candidate view at this step."""
        base = self.previous_action if self.mode == "delayed" else Action.AHEAD
        return {a: shift_pixels(base, a, self.delta_px) for a in ACTIONS}

    def values_of(self, grid: np.ndarray) -> np.ndarray:
        """The three candidate values (AHEAD, RIGHT, LEFT) for a feature grid."""
        block = self.model.features.block
        shifts = self.candidate_shifts()
        return np.array(
            [self.model.value_of_grid(shift(grid, grid_columns(shifts[a], block))) for a in ACTIONS]
        )

    def decide(self, values: np.ndarray) -> Action:
        """The action for three candidate values, with the hysteresis margin."""
        ahead = values[Action.AHEAD]
        turn = Action.RIGHT if values[Action.RIGHT] >= values[Action.LEFT] else Action.LEFT
        if values[turn] - ahead > self.margin * abs(ahead - self.model.intercept):
            return turn
        return Action.AHEAD

    def act(self, frame: np.ndarray) -> Action:
        """Choose the action for this frame (uint8 (240, 320), or (240, 320, 1))."""
        grid = self.model.features(frame)  # validates the frame (shape, dtype)
        self.last_values = self.values_of(grid)
        action = self.decide(self.last_values)
        self.previous_action = action
        return action
