"""The delayed transition model (paper §4.2, Table 3): views as circular shifts.

``shift(s, l)`` moves content circularly by ``l`` columns:
``shifted[..., i] = s[..., (i + l) mod width]``, so a positive ``l`` moves the
content to the left, which is what turning right looks like.
"""

from __future__ import annotations

import numpy as np

from arena.actions import Action

# l(a, a') in units of Delta (Table 3, completed by consistency; l(a, a) = 0)
_SHIFT_UNITS = {
    (Action.AHEAD, Action.RIGHT): 1,
    (Action.AHEAD, Action.LEFT): -1,
    (Action.LEFT, Action.AHEAD): 1,
    (Action.RIGHT, Action.AHEAD): -1,
    (Action.LEFT, Action.RIGHT): 2,
    (Action.RIGHT, Action.LEFT): -2,
}


def shift_units(previous: Action | int, candidate: Action | int) -> int:
    """l(a, a') / Delta: how many Delta the view moves had ``candidate`` replaced ``previous``."""
    previous, candidate = Action(previous), Action(candidate)
    return _SHIFT_UNITS.get((previous, candidate), 0)


def shift_pixels(previous: Action | int, candidate: Action | int, delta_px: int = 64) -> int:
    """l(a, a') in pixels."""
    return shift_units(previous, candidate) * int(delta_px)


def shift(view: np.ndarray, columns: int) -> np.ndarray:
    """Circularly shift a frame (H, W[, C]) or a feature grid (h, w) by ``columns``.

    The column axis is axis 1. A positive value moves content to the left.
    """
    view = np.asarray(view)
    if view.ndim < 2:
        raise ValueError(f"view must have at least 2 dimensions (rows, columns), got {view.shape}")
    return np.roll(view, -int(columns), axis=1)


def grid_columns(pixels: int, block: int) -> int:
    """A pixel shift expressed in feature-grid blocks; it must be a whole number of blocks."""
    if pixels % block:
        raise ValueError(f"a shift of {pixels} px is not a whole number of {block}-px blocks")
    return pixels // block
