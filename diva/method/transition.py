"""Transition models: the next view predicted from the current one (paper §4.2, §5).

The paper maps each movement action onto an image transformation. A turn is a
horizontal shift: ``shift(s, l)`` moves content by ``l`` columns,
``shifted[..., i] = s[..., (i + l) mod width]``, so a positive ``l`` moves the
content to the left, which is what turning right looks like (Table 3 gives
``l(a, a')``). The paper wraps the columns round (``wrap=True``); with
``wrap=False`` the columns that enter the view are empty (zero) instead.

Driving forward makes the view loom: ``zoom(grid, scale)`` moves every cell of a
feature grid away from the image centre by ``scale`` (> 1), keeping the counts
(a keypoint seen nearer is still one keypoint) and dropping what leaves the view.
Standing still predicts the unchanged view, and a turn in place (a spin) the turn's shift
without the looming. That is a static world (this project's model; the paper's AHEAD keeps
the view). Following a leader that drives on at the robot's own speed (as in the naive
go-ahead runs, whose views keep the leader's size), the same relative motion is anchored
the other way (``target="moving"``): driving on keeps the view, and standing still (or turning
in place) sees it recede by the inverse zoom.

:class:`TransitionModel` puts these together per action. Each prediction is a
linear map ``T_a`` of the flat grid, so ``V(T_a s) = <T_a^T w, s>``: the
controller pulls the weights back through each ``T_a`` once (:meth:`pull_back`)
and then needs one dot product per action and decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from arena.actions import Action
from diva.method.validation import finite_number

# Each action's heading change in units of one turn step: l(a, a') = u(a') - u(a) (Table 3).
_TURN_UNITS = {
    Action.AHEAD: 0,
    Action.RIGHT: 1,
    Action.LEFT: -1,
    Action.STOP: 0,
    Action.SPIN_RIGHT: 1,
    Action.SPIN_LEFT: -1,
}
FORWARD_ACTIONS = (Action.AHEAD, Action.RIGHT, Action.LEFT)  # the ones that drive forward
TARGETS = ("static", "moving")  # what the followed object does while the robot acts


def shift_units(previous: Action | int, candidate: Action | int) -> int:
    """l(a, a') / Delta: how many Delta the view moves had ``candidate`` replaced ``previous``."""
    return _TURN_UNITS[Action(candidate)] - _TURN_UNITS[Action(previous)]


def shift_pixels(previous: Action | int, candidate: Action | int, delta_px: int = 64) -> int:
    """l(a, a') in pixels."""
    return shift_units(previous, candidate) * int(delta_px)


def shift(view: np.ndarray, columns: int, wrap: bool = True) -> np.ndarray:
    """Shift a frame (H, W[, C]) or a feature grid (h, w) by ``columns`` along axis 1.

    A positive value moves content to the left. ``wrap=True`` is the paper's circular
    shift; ``wrap=False`` fills the columns that enter the view with zeros.
    """
    view = np.asarray(view)
    if view.ndim < 2:
        raise ValueError(f"view must have at least 2 dimensions (rows, columns), got {view.shape}")
    columns = int(columns)
    if wrap:
        return np.roll(view, -columns, axis=1)
    out = np.zeros_like(view)
    width = view.shape[1]
    if abs(columns) >= width:  # everything has left the view
        return out
    if columns >= 0:
        out[:, : width - columns] = view[:, columns:]
    else:
        out[:, -columns:] = view[:, : width + columns]
    return out


def grid_columns(pixels: int, block: int) -> int:
    """A pixel shift expressed in feature-grid blocks; it must be a whole number of blocks."""
    if pixels % block:
        raise ValueError(f"a shift of {pixels} px is not a whole number of {block}-px blocks")
    return pixels // block


@lru_cache(maxsize=64)
def _zoom_map(shape: tuple[int, int], scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The zoom of a (rows, cols) grid by ``scale`` about its centre as a sparse linear map:
    (source, target, weight) triples, each source cell's count split bilinearly over the
    (up to four) cells around its centre's new position; what falls outside is dropped."""
    rows, cols = shape
    r, c = np.mgrid[0:rows, 0:cols]
    source = (r * cols + c).ravel()
    # the new position of each cell's centre, in cell units, minus a half: the integer part
    # is then the cell whose centre lies just above and left of it
    y = (rows / 2 + scale * (r + 0.5 - rows / 2) - 0.5).ravel()
    x = (cols / 2 + scale * (c + 0.5 - cols / 2) - 0.5).ravel()
    y0, x0 = np.floor(y), np.floor(x)
    fy, fx = y - y0, x - x0
    sources, targets, weights = [], [], []
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            ty, tx = (y0 + dy).astype(np.intp), (x0 + dx).astype(np.intp)
            keep = (ty >= 0) & (ty < rows) & (tx >= 0) & (tx < cols) & (wy * wx > 0)
            sources.append(source[keep])
            targets.append((ty * cols + tx)[keep])
            weights.append((wy * wx)[keep])
    out = tuple(np.concatenate(a) for a in (sources, targets, weights))
    for a in out:
        a.flags.writeable = False
    return out


def zoom(grid: np.ndarray, scale: float) -> np.ndarray:
    """The feature grid (h, w) seen ``scale`` times larger about its centre, as float64.

    Each cell's count moves with its centre, split bilinearly over the cells around the
    new position (counts are kept: a keypoint seen nearer is still one keypoint); with
    ``scale`` > 1 what moves out of the grid is dropped, and with ``scale`` < 1 the border
    is left empty. ``scale = 1`` returns the grid unchanged (as float64).
    """
    grid = np.asarray(grid)
    if grid.ndim != 2:
        raise ValueError(f"zoom works on a 2-D feature grid, got shape {grid.shape}")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive finite number, got {scale!r}")
    source, target, weight = _zoom_map(grid.shape, float(scale))
    flat = np.bincount(target, weights=grid.ravel()[source] * weight, minlength=grid.size)
    return flat.reshape(grid.shape)


def zoom_transpose(weight_grid: np.ndarray, scale: float) -> np.ndarray:
    """The transpose of :func:`zoom`: weights u with <u, s> = <w, zoom(s, scale)> for every grid s."""
    weight_grid = np.asarray(weight_grid, dtype=np.float64)
    if scale == 1.0:
        return weight_grid
    source, target, weight = _zoom_map(weight_grid.shape, float(scale))
    gathered = np.bincount(source, weights=weight_grid.ravel()[target] * weight, minlength=weight_grid.size)
    return gathered.reshape(weight_grid.shape)


@dataclass(frozen=True)
class TransitionModel:
    """The predicted next view of each action, on a feature grid.

    Parameters
    ----------
    delta_px : int
        The image shift (px) of one turn step (Table 3's Delta).
    wrap : bool
        The paper's circular shift (True) or zero-filled columns (False).
    scale : float
        How much the view looms over one step of forward motion (1.0: not at all, the
        paper's model); applied to AHEAD and, when ``turn_scale``, to the turns.
    turn_scale : bool
        Whether the turns loom too: they are arcs at the forward speed. STOP predicts the
        unchanged view, and a spin (a turn in place) the turn's shift alone.
    target : str
        What the followed object does meanwhile: ``"static"`` (the paper's model, above) or
        ``"moving"``, on at the robot's forward speed: every zoom is divided by ``scale``, so
        that AHEAD (and, with ``turn_scale``, the turns) keep the view's size and STOP and
        the spins shrink it by ``1 / scale``. With ``scale = 1`` the two are the same.
    """

    delta_px: int = 64
    wrap: bool = True
    scale: float = 1.0
    turn_scale: bool = True
    target: str = "static"

    def __post_init__(self) -> None:
        if not (isinstance(self.delta_px, (int, np.integer)) and 0 < self.delta_px < 160):
            raise ValueError(
                f"TransitionModel.delta_px must be an integer in (0, 160), got {self.delta_px!r}"
            )
        if not isinstance(self.wrap, (bool, np.bool_)):
            raise ValueError(f"TransitionModel.wrap must be a bool, got {self.wrap!r}")
        if not (finite_number(self.scale) and 1.0 <= self.scale < 2.0):
            raise ValueError(f"TransitionModel.scale must be a number in [1, 2), got {self.scale!r}")
        if not isinstance(self.turn_scale, (bool, np.bool_)):
            raise ValueError(f"TransitionModel.turn_scale must be a bool, got {self.turn_scale!r}")
        if self.target not in TARGETS:
            raise ValueError(f"TransitionModel.target must be one of {TARGETS}, got {self.target!r}")

    def params(self) -> dict:
        """The fields as JSON values; ``target`` only when it is not the paper's "static", so
        that the files of static models read as before."""
        out = {
            "delta_px": int(self.delta_px),
            "wrap": bool(self.wrap),
            "scale": float(self.scale),
            "turn_scale": bool(self.turn_scale),
        }
        return out if self.target == "static" else {**out, "target": self.target}

    def scale_of(self, action: Action | int) -> float:
        """The zoom of ``action``'s predicted view: ``scale`` for the forward motions and 1
        for the others (static); each divided by ``scale`` for a moving target."""
        action = Action(action)
        looms = action == Action.AHEAD or (self.turn_scale and action in FORWARD_ACTIONS)
        own = float(self.scale) if looms else 1.0
        return own / float(self.scale) if self.target == "moving" else own

    def predict(
        self, grid: np.ndarray, action: Action | int, block: int, previous: Action | int = Action.AHEAD
    ):
        """The grid after ``action``, predicted from ``grid`` (shift by l(previous, action), then zoom)."""
        columns = grid_columns(shift_pixels(previous, action, self.delta_px), block)
        moved = shift(grid, columns, self.wrap)
        scale = self.scale_of(action)
        return zoom(moved, scale) if scale != 1.0 else moved

    def pull_back(
        self, weight_grid: np.ndarray, action: Action | int, block: int, previous: Action | int = Action.AHEAD
    ) -> np.ndarray:
        """Weights u (h, w) with <u, s> = <w, predict(s, action)> for every grid s."""
        # predict() zooms after it shifts: the transposes come in the other order; the shift's
        # transpose is the shift the other way (zero-filled or wrapped alike)
        weight_grid = zoom_transpose(weight_grid, self.scale_of(action))
        columns = grid_columns(shift_pixels(previous, action, self.delta_px), block)
        return shift(weight_grid, -columns, self.wrap)
