"""diva.transition: Table 3 and the circular shift."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from arena.actions import Action
from diva.transition import grid_columns, shift, shift_pixels, shift_units

A, R, L = Action.AHEAD, Action.RIGHT, Action.LEFT


def test_table3():
    assert shift_pixels(A, R) == 64 and shift_pixels(A, L) == -64
    assert shift_pixels(L, A) == 64 and shift_pixels(R, A) == -64
    assert shift_pixels(L, R) == 128 and shift_pixels(R, L) == -128
    for a in Action:
        assert shift_pixels(a, a) == 0


def test_table3_is_consistent():
    # l(a, a') = u(a') - u(a) with u(AHEAD) = 0, u(RIGHT) = 1, u(LEFT) = -1
    u = {A: 0, R: 1, L: -1}
    for a, b in itertools.product(Action, Action):
        assert shift_units(a, b) == u[b] - u[a]
        assert shift_units(a, b) == -shift_units(b, a)
    for a, b, c in itertools.product(Action, Action, Action):
        assert shift_units(a, b) + shift_units(b, c) == shift_units(a, c)


def test_positive_shift_moves_content_left():
    frame = np.zeros((240, 320), dtype=np.uint8)
    frame[:, 200] = 255
    shifted = shift(frame, 64)
    assert np.flatnonzero(shifted[0]).tolist() == [136]
    np.testing.assert_array_equal(shifted[:, 10], frame[:, 74])
    np.testing.assert_array_equal(shift(frame, -64)[:, 264], frame[:, 200])


def test_shift_is_circular_and_invertible():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (240, 320)).astype(np.uint8)
    np.testing.assert_array_equal(shift(shift(frame, 64), -64), frame)
    np.testing.assert_array_equal(shift(frame, 320), frame)
    # definition: shifted[:, i] = s[:, (i + l) mod W]
    i = np.arange(320)
    np.testing.assert_array_equal(shift(frame, 100), frame[:, (i + 100) % 320])


def test_frame_and_grid_shifts_agree():
    rng = np.random.default_rng(1)
    frame = np.zeros((240, 320), dtype=np.uint8)
    frame[rng.integers(0, 240, 50), rng.integers(0, 320, 50)] = 1
    grid = frame.reshape(60, 4, 80, 4).sum(axis=(1, 3))
    shifted = shift(frame, 64).reshape(60, 4, 80, 4).sum(axis=(1, 3))
    np.testing.assert_array_equal(shift(grid, grid_columns(64, 4)), shifted)


def test_channel_axis_and_bad_input():
    frame = np.arange(240 * 320).reshape(240, 320, 1)
    assert shift(frame, 5).shape == frame.shape
    with pytest.raises(ValueError, match="whole number"):
        grid_columns(10, 4)
    with pytest.raises(ValueError, match="dimensions"):
        shift(np.zeros(5), 1)
