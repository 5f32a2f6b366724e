"""The DiVA controller: pick the action whose predicted view has the best value.

Each action's next view is predicted from the current one by a
:class:`~diva.method.transition.TransitionModel` (shifts for turns; for forward motion a
looming zoom and for STOP the unchanged view, or, with a target that drives on, the
unchanged view and a receding zoom). The predictions are linear maps of
the feature grid, so the controller pulls the value's weights back through each
of them once, at construction: a decision then costs one feature extraction and
one small matrix-vector product, ``V(T_a s) = <T_a^T w, s> + b`` for every action a.

With a scale search (``scales``), a candidate view is valued at the zoom where V
is best: ``max_k V(zoom(T_a s, k))``. A linear V learned from runs that start at
one distance is a template of the leader at that distance; a turn shifts the
image by the same pixels whatever the distance, so comparing the turns' views at
the distance V knows makes the heading choice hold when the leader is nearer.
It is for the paper's actions: with STOP, the views of AHEAD and STOP differ by a
zoom, and a scale search would make them equal.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from arena.actions import ACTION_SETS, Action
from diva.method.model import ValueModel
from diva.method.settings import ControllerSettings
from diva.method.transition import TransitionModel, grid_columns, shift_pixels, zoom_transpose

__all__ = ["DivaController", "is_blind"]


def is_blind(values) -> bool:
    """Whether the candidate values of one decision are all equal, so that the model saw
    nothing to choose by (a frame without texture, or features it gives no weight) and the
    decision is AHEAD by default."""
    values = np.asarray(values, dtype=np.float64)
    return bool(len(values) and (values == values[0]).all())


def _distinct_futures(futures: list[list[np.ndarray]]) -> np.ndarray:
    """Each action's pulled-back weights (a list per action of (n_features,) arrays) without
    the exact duplicates, stacked (actions, candidates, n_features); an action with fewer
    distinct ones repeats its first, which leaves its best value as it is."""
    distinct = []
    for rows in futures:
        kept: dict[bytes, np.ndarray] = {}
        for row in rows:
            kept.setdefault(row.tobytes(), row)
        distinct.append(list(kept.values()))
    most = max(len(rows) for rows in distinct)
    return np.stack([np.stack(rows + [rows[0]] * (most - len(rows))) for rows in distinct])


class DivaController:
    """``act(frame) -> Action`` from a :class:`ValueModel`.

    The settings come from ``model.controller`` (the paper pipeline's for models that
    record none); ``delta_px``, ``mode``, ``margin``, ``actions``, ``transition`` and
    ``scales`` override them. mode="delayed" (the paper's Eq. 4 under the continuity assumption): the
    candidate for action a is s_t shifted by l(a_{t-1}, a). mode="forward": the candidate
    is the transition model's prediction of a from s_t. The two agree whenever
    a_{t-1} = AHEAD. After each decision ``last_values`` holds the candidate values in
    the action set's order (AHEAD, RIGHT, LEFT[, STOP]).
    """

    def __init__(
        self,
        model: ValueModel,
        delta_px: int | None = None,
        mode: str | None = None,
        margin: float | None = None,
        *,
        actions: str | None = None,
        transition: TransitionModel | None = None,
        scales: tuple[float, ...] | None = None,
        lookahead: int | None = None,
    ) -> None:
        settings = getattr(model, "controller", None) or ControllerSettings()
        if transition is not None:
            settings = replace(settings, transition=transition)
        if delta_px is not None:
            if not (isinstance(delta_px, (int, np.integer)) and 0 < delta_px < 160):
                raise ValueError(f"delta_px must be an integer in (0, 160), got {delta_px!r}")
            settings = replace(settings, transition=replace(settings.transition, delta_px=int(delta_px)))
        given = (
            ("mode", mode),
            ("margin", margin),
            ("actions", actions),
            ("scales", scales),
            ("lookahead", lookahead),
        )
        changes = {k: v for k, v in given if v is not None}
        self.settings = replace(settings, **changes) if changes else settings
        block = model.features.block
        grid_columns(self.settings.transition.delta_px, block)  # refuses a shift that is not whole blocks
        self.model = model
        self.actions = ACTION_SETS[self.settings.actions]
        self.delta_px = self.settings.transition.delta_px
        self.mode = self.settings.mode
        self.margin = float(self.settings.margin)
        self.stop_from = self.settings.stop_from
        # where STOP sits in the candidate values, when stop_from can rule it out
        self._stop_index = self.actions.index(Action.STOP) if self.stop_from is not None else None
        previous = self.actions if self.mode == "delayed" else (Action.AHEAD,)
        transition = self.settings.transition
        searched = [zoom_transpose(model.weight_grid, k) for k in self.settings.scales]
        for _ in range(self.settings.lookahead - 1):  # V after each further action, pulled back to its view
            searched = [transition.pull_back(w, a, block) for w in searched for a in self.actions]
        # per previous action, an (actions, candidates, n_features) array of pulled-back
        # weights; candidates: the distinct ones of the scales x (actions ^ (lookahead - 1))
        # futures of each action (with a static target STOP then b pulls back as b then STOP
        # does; only exact duplicates are dropped)
        self._weights = {
            p: _distinct_futures(
                [[transition.pull_back(w, a, block, p).ravel() for w in searched] for a in self.actions]
            )
            for p in previous
        }
        self.reset()

    def reset(self) -> None:
        """Forget the previous action (AHEAD before the first step)."""
        self.previous_action = Action.AHEAD
        self.last_values = np.full(len(self.actions), np.nan)

    def candidate_shifts(self) -> dict[Action, int]:
        """The pixel shift of each action's candidate view at this step."""
        base = self.previous_action if self.mode == "delayed" else Action.AHEAD
        return {a: shift_pixels(base, a, self.delta_px) for a in self.actions}

    def values_of(self, grid: np.ndarray) -> np.ndarray:
        """The candidate values, in the action set's order, for a feature grid."""
        base = self.previous_action if self.mode == "delayed" else Action.AHEAD
        flat = np.asarray(grid, dtype=np.float64).ravel()
        return (self._weights[base] @ flat).max(axis=1) + self.model.intercept

    def decide_views(self, grids: np.ndarray) -> np.ndarray:
        """The actions chosen for a stack of feature grids (n, h, w) (or a sparse matrix of
        them flattened, (n, h * w)), each decided on its own as after a reset (the previous
        action AHEAD): int (n,), Action values."""
        if sp.issparse(grids):
            flat = (
                grids
                if grids.format == "csr" and grids.dtype == np.float64
                else sp.csr_matrix(grids, dtype=np.float64)
            )
        else:
            flat = np.asarray(grids, dtype=np.float64).reshape(len(grids), -1)
        weights = self._weights[Action.AHEAD]  # (actions, candidates, n_features)
        products = np.asarray(
            flat @ weights.reshape(-1, weights.shape[2]).T
        )  # (n_grids, actions * candidates)
        values = products.reshape(flat.shape[0], *weights.shape[:2]).max(axis=2) + self.model.intercept
        values = self._without_early_stop(values)
        ahead = values[:, 0]
        best = 1 + np.argmax(values[:, 1:], axis=1)
        gain = values[np.arange(len(values)), best] - ahead
        better = gain > self.margin * np.abs(ahead - self.model.intercept)
        return np.where(better, np.asarray(self.actions)[best], int(Action.AHEAD))

    def _without_early_stop(self, values: np.ndarray) -> np.ndarray:
        """The candidate values (..., actions) with STOP's set to -inf wherever it is below
        ``stop_from`` (a parked target, not yet reached); unchanged without ``stop_from``."""
        if self._stop_index is None:
            return values
        values = np.array(values, dtype=np.float64)
        stop = values[..., self._stop_index]
        values[..., self._stop_index] = np.where(stop < self.stop_from, -np.inf, stop)
        return values

    def decide(self, values: np.ndarray) -> Action:
        """The action for the candidate values, with the hysteresis margin (ties: AHEAD,
        then the earlier action in the set); with ``stop_from``, STOP only where its value
        reaches it."""
        values = self._without_early_stop(values)
        ahead = values[0]
        best = 1 + int(np.argmax(values[1:]))
        if values[best] - ahead > self.margin * abs(ahead - self.model.intercept):
            return self.actions[best]
        return Action.AHEAD

    def act(self, frame: np.ndarray) -> Action:
        """Choose the action for this frame (uint8 (240, 320), or (240, 320, 1))."""
        grid = self.model.features(frame)  # validates the frame (shape, dtype)
        self.last_values = self.values_of(grid)
        action = self.decide(self.last_values)
        self.previous_action = action
        return action
