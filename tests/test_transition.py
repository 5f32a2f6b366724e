"""diva.method.transition: Table 3, the shifts, the looming zoom and the transition model."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from arena.actions import Action
from diva.method.transition import TransitionModel, grid_columns, shift, shift_pixels, shift_units, zoom

A, R, L, S = Action.AHEAD, Action.RIGHT, Action.LEFT, Action.STOP


def test_table3():
    assert shift_pixels(A, R) == 64 and shift_pixels(A, L) == -64
    assert shift_pixels(L, A) == 64 and shift_pixels(R, A) == -64
    assert shift_pixels(L, R) == 128 and shift_pixels(R, L) == -128
    for a in Action:
        assert shift_pixels(a, a) == 0


def test_table3_is_consistent():
    # l(a, a') = u(a') - u(a) with u(AHEAD) = 0, u(RIGHT) = 1, u(LEFT) = -1; STOP does not
    # turn; a spin turns as far as the arc of its side
    u = {A: 0, R: 1, L: -1, S: 0, Action.SPIN_RIGHT: 1, Action.SPIN_LEFT: -1}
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


def test_zero_filled_shift_empties_the_entering_columns():
    grid = np.arange(1, 13, dtype=float).reshape(2, 6)
    np.testing.assert_array_equal(shift(grid, 2, wrap=False), [[3, 4, 5, 6, 0, 0], [9, 10, 11, 12, 0, 0]])
    np.testing.assert_array_equal(shift(grid, -2, wrap=False), [[0, 0, 1, 2, 3, 4], [0, 0, 7, 8, 9, 10]])
    assert not shift(grid, 6, wrap=False).any() and not shift(grid, -9, wrap=False).any()
    # wrap and zero-fill agree away from the seam
    np.testing.assert_array_equal(shift(grid, 2, wrap=False)[:, :4], shift(grid, 2)[:, :4])


def test_zoom_moves_counts_outward_and_keeps_them():
    grid = np.zeros((60, 80))
    grid[20, 30] = 3.0  # up and left of the centre (30, 40)
    loomed = zoom(grid, 1.5)
    assert loomed.sum() == pytest.approx(3.0)  # counts are kept while inside
    rows, cols = np.nonzero(loomed)
    r, c = np.average(rows, weights=loomed[rows, cols]), np.average(cols, weights=loomed[rows, cols])
    # the cell's centre (20.5, 30.5) moves to 30 + 1.5 * (20.5 - 30), 40 + 1.5 * (30.5 - 40)
    assert r + 0.5 == pytest.approx(30 + 1.5 * (20.5 - 30)) and c + 0.5 == pytest.approx(
        40 + 1.5 * (30.5 - 40)
    )
    np.testing.assert_array_equal(zoom(grid, 1.0), grid)
    edge = np.zeros((60, 80))
    edge[0, 0] = 1.0
    assert zoom(edge, 1.2).sum() == 0  # what leaves the view is dropped
    shrunk = zoom(np.ones((60, 80)), 0.5)
    assert shrunk.sum() == pytest.approx(4800) and not shrunk[:10].any()  # the border is left empty


def test_zoom_is_smooth_in_the_scale():
    rng = np.random.default_rng(3)
    grid = rng.poisson(0.2, size=(60, 80)).astype(float)
    weights = rng.normal(size=(60, 80))
    values = [float((zoom(grid, s) * weights).sum()) for s in np.linspace(1.0, 1.2, 41)]
    steps = np.abs(np.diff(values))
    assert steps.max() < 0.2 * (max(values) - min(values) + 1e-9) + 1.0  # bilinear: no jumps


@pytest.mark.parametrize("wrap", [True, False])
@pytest.mark.parametrize("scale", [1.0, 1.1, 1.37])
@pytest.mark.parametrize("block", [4, 16])
@pytest.mark.parametrize("target", ["static", "moving"])
def test_pull_back_is_the_transpose_of_predict(wrap, scale, block, target):
    rng = np.random.default_rng(int(scale * 100) + block)
    model = TransitionModel(64, wrap, scale, target=target)
    shape = (240 // block, 320 // block)
    for previous in Action:
        for action in Action:
            w = rng.normal(size=shape)
            grid = rng.poisson(0.5, size=shape).astype(float)
            predicted = model.predict(grid, action, block, previous)
            assert np.vdot(model.pull_back(w, action, block, previous), grid) == pytest.approx(
                np.vdot(w, predicted), rel=1e-12, abs=1e-9
            )


def test_transition_model_predicts_each_action():
    grid = np.zeros((60, 80))
    grid[30, 40] = 1.0
    looming = TransitionModel(64, wrap=False, scale=1.2)
    np.testing.assert_array_equal(looming.predict(grid, S, 4), grid)  # STOP: the view is unchanged
    assert looming.predict(grid, A, 4).sum() == pytest.approx(1.0)
    right = looming.predict(grid, R, 4)  # the content moves left by 16 blocks, then looms
    assert np.unravel_index(np.argmax(right), right.shape)[1] < 30
    flat = TransitionModel(64, wrap=True, scale=1.2, turn_scale=False)
    np.testing.assert_array_equal(flat.predict(grid, R, 4), shift(grid, 16))
    np.testing.assert_array_equal(TransitionModel().predict(grid, A, 4), grid)  # the paper's model


def test_a_moving_target_keeps_the_view_ahead_and_shrinks_it_standing_still():
    """The same relative looming, anchored on the leader driving on: AHEAD and the arcs keep
    the view's size, STOP and the spins see it shrink by 1 / scale (a zoom computed here
    directly); the static model zooms AHEAD by scale and keeps STOP's view."""
    rng = np.random.default_rng(3)
    grid = rng.poisson(0.7, size=(60, 80)).astype(float)
    moving = TransitionModel(64, wrap=False, scale=1.1, target="moving")
    static = TransitionModel(64, wrap=False, scale=1.1)
    np.testing.assert_array_equal(moving.predict(grid, A, 4), grid)
    np.testing.assert_array_equal(moving.predict(grid, S, 4), zoom(grid, 1 / 1.1))
    np.testing.assert_array_equal(moving.predict(grid, R, 4), shift(grid, 16, wrap=False))
    spin = moving.predict(grid, Action.SPIN_LEFT, 4)
    np.testing.assert_array_equal(spin, zoom(shift(grid, -16, wrap=False), 1 / 1.1))
    np.testing.assert_array_equal(static.predict(grid, A, 4), zoom(grid, 1.1))
    np.testing.assert_array_equal(static.predict(grid, S, 4), grid)
    assert [moving.scale_of(a) for a in (A, R, L, S)] == [1.0, 1.0, 1.0, 1 / 1.1]
    arcs_flat = TransitionModel(64, scale=1.1, turn_scale=False, target="moving")
    assert [arcs_flat.scale_of(a) for a in (A, R, S)] == [1.0, 1 / 1.1, 1 / 1.1]
    unscaled = TransitionModel(64, target="moving")  # no looming: the two targets agree
    for action in Action:
        np.testing.assert_array_equal(
            unscaled.predict(grid, action, 4), TransitionModel().predict(grid, action, 4)
        )


def test_the_target_is_saved_only_when_it_moves():
    """Static models' parameters read as before the field existed; a moving one round-trips."""
    from diva.method.settings import ControllerSettings

    static = TransitionModel(64, False, 1.1)
    assert static.params() == {"delta_px": 64, "wrap": False, "scale": 1.1, "turn_scale": True}
    moving = TransitionModel(64, False, 1.1, target="moving")
    assert moving.params() == {**static.params(), "target": "moving"}
    settings = ControllerSettings(actions="speed", transition=moving)
    assert ControllerSettings.from_params(settings.params()).transition == moving
    older = {**settings.params(), "transition": static.params()}  # a file from before the field
    assert ControllerSettings.from_params(older).transition.target == "static"


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"target": "moves"}, "target"),
        ({"target": None}, "target"),
        ({"delta_px": 0}, "delta_px"),
        ({"delta_px": 64.0}, "delta_px"),
        ({"wrap": 1}, "wrap"),
        ({"scale": 0.9}, "scale"),
        ({"scale": float("nan")}, "scale"),
        ({"turn_scale": "yes"}, "turn_scale"),
    ],
)
def test_transition_model_validates_its_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        TransitionModel(**kwargs)
    with pytest.raises(ValueError, match="scale"):
        zoom(np.zeros((4, 4)), -1.0)


def test_zoom_transpose_is_the_adjoint_of_zoom():
    from diva.method.transition import zoom_transpose

    rng = np.random.default_rng(5)
    for scale in (0.5, 0.7, 1.0, 1.3):
        w, g = rng.normal(size=(15, 20)), rng.poisson(1.0, size=(15, 20)).astype(float)
        assert np.vdot(zoom_transpose(w, scale), g) == pytest.approx(np.vdot(w, zoom(g, scale)), rel=1e-12)


@pytest.mark.parametrize("wrap", [True, False])
def test_a_keypoint_at_the_seam_wraps_round_or_leaves_by_hand(wrap):
    """A grid of 2 x 8 cells of 4 px with one count in column 0; RIGHT shifts the view by 8 px,
    2 columns to the left: with the paper's circular shift the count reappears in column 6,
    with zero-fill it leaves the view. pull_back carries a weight in column 6 back to
    column 0 the same way."""
    grid = np.zeros((2, 8))
    grid[1, 0] = 1.0
    model = TransitionModel(delta_px=8, wrap=wrap, scale=1.0)
    expected = np.zeros((2, 8))
    if wrap:
        expected[1, 6] = 1.0
    np.testing.assert_array_equal(model.predict(grid, Action.RIGHT, block=4), expected)
    weights = np.zeros((2, 8))
    weights[1, 6] = 2.0
    back = np.zeros((2, 8))
    if wrap:
        back[1, 0] = 2.0
    np.testing.assert_array_equal(model.pull_back(weights, Action.RIGHT, block=4), back)


def test_a_spin_shifts_as_its_arc_does_without_looming():
    rng = np.random.default_rng(3)
    grid = rng.poisson(0.2, (60, 80)).astype(float)
    looming = TransitionModel(64, wrap=False, scale=1.2)
    # by hand: the content moves 16 blocks left (SPIN_RIGHT) or right (SPIN_LEFT), nothing looms
    np.testing.assert_array_equal(looming.predict(grid, Action.SPIN_RIGHT, 4), shift(grid, 16, wrap=False))
    np.testing.assert_array_equal(looming.predict(grid, Action.SPIN_LEFT, 4), shift(grid, -16, wrap=False))
    np.testing.assert_array_equal(looming.predict(grid, R, 4), zoom(shift(grid, 16, wrap=False), 1.2))
    assert looming.scale_of(Action.SPIN_RIGHT) == looming.scale_of(S) == 1.0
    # after a spin the previous action's shift counts from the spin's, as from its arc's
    # (by hand: l(SPIN_LEFT, AHEAD) = u(AHEAD) - u(SPIN_LEFT) = +1 step, 16 blocks, then the looming)
    np.testing.assert_array_equal(
        looming.predict(grid, A, 4, previous=Action.SPIN_LEFT), zoom(shift(grid, 16, wrap=False), 1.2)
    )
    np.testing.assert_array_equal(
        looming.predict(grid, A, 4, previous=Action.SPIN_RIGHT), zoom(shift(grid, -16, wrap=False), 1.2)
    )
