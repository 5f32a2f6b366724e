"""diva.method.controller: decisions from shifted views, with no hardware."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from arena.actions import Action
from diva.method.controller import DivaController
from diva.method.features import KeypointGrid
from diva.method.model import ValueModel
from diva.method.ranking import RankSVM
from diva.method.settings import ControllerSettings
from diva.method.transition import TransitionModel, shift, zoom
from tests.test_features import textured_blob


def centre_loving_model(block: int = 4) -> ValueModel:
    """A value that rewards keypoints near the image centre (a Gaussian bump of weights)."""
    features = KeypointGrid(block=block)
    rows, cols = features.grid_shape
    r, c = np.mgrid[0:rows, 0:cols]
    bump = np.exp(-(((c - cols / 2) / (cols / 10)) ** 2) - ((r - rows / 2) / (rows / 4)) ** 2)
    est = RankSVM()
    est.coef_ = bump.ravel()
    est.n_features_in_ = features.n_features
    return ValueModel(features, est)


@pytest.mark.parametrize("mode", ["forward", "delayed"])
def test_blob_right_of_centre_answers_right(mode):
    controller = DivaController(centre_loving_model(), mode=mode)
    assert controller.act(textured_blob(160 + 64)) == Action.RIGHT
    controller.reset()
    assert controller.act(textured_blob(160 - 64)) == Action.LEFT
    controller.reset()
    assert controller.act(textured_blob(160)) == Action.AHEAD
    v = controller.last_values
    assert v.shape == (3,) and v[Action.AHEAD] > v[Action.RIGHT] and v[Action.AHEAD] > v[Action.LEFT]


def test_delayed_mode_remembers_the_previous_action():
    controller = DivaController(centre_loving_model(), mode="delayed")
    assert controller.act(textured_blob(224)) == Action.RIGHT
    assert controller.previous_action == Action.RIGHT
    # now the blob is centred: the candidate for RIGHT is the unshifted view (l(R, R) = 0),
    # so the paper's delayed controller keeps turning right
    assert controller.candidate_shifts() == {Action.AHEAD: -64, Action.RIGHT: 0, Action.LEFT: -128}
    assert controller.act(textured_blob(160)) == Action.RIGHT
    controller.reset()
    assert controller.previous_action == Action.AHEAD
    assert controller.act(textured_blob(160)) == Action.AHEAD


def test_forward_mode_predicts_from_the_current_view():
    controller = DivaController(centre_loving_model(), mode="forward")
    assert controller.act(textured_blob(224)) == Action.RIGHT
    assert controller.candidate_shifts() == {Action.AHEAD: 0, Action.RIGHT: 64, Action.LEFT: -64}
    assert controller.act(textured_blob(160)) == Action.AHEAD


def test_modes_agree_after_ahead():
    """After AHEAD both modes value each action's view shifted by l(AHEAD, a): the paper's
    Eq. (4), computed here from shifted frames, without the controller's pulled-back weights."""
    from diva.method.transition import shift, shift_pixels

    model = centre_loving_model()
    w = model.weight_grid
    for col in (160, 200, 120, 230):
        frame = textured_blob(col)
        expected = [
            float((w * model.features(shift(frame, shift_pixels(Action.AHEAD, a)))).sum())
            for a in (Action.AHEAD, Action.RIGHT, Action.LEFT)
        ]
        for mode in ("delayed", "forward"):
            controller = DivaController(model, mode=mode, margin=0.0)
            action = controller.act(frame)
            np.testing.assert_allclose(controller.last_values, expected, rtol=1e-9, atol=1e-9)
            assert action == Action(int(np.argmax(expected)))


def test_margin_holds_ahead_unless_the_turn_is_clearly_better():
    model = centre_loving_model()
    frame = textured_blob(160 + 40)  # right of centre: RIGHT is better, but not by much
    plain = DivaController(model, mode="forward")
    assert plain.act(frame) == Action.RIGHT
    v = plain.last_values
    gain = (v[Action.RIGHT] - v[Action.AHEAD]) / abs(v[Action.AHEAD])
    assert gain > 0
    assert DivaController(model, mode="forward", margin=gain * 1.01).act(frame) == Action.AHEAD
    assert DivaController(model, mode="forward", margin=gain * 0.99).act(frame) == Action.RIGHT


def test_candidates_equal_values_of_shifted_frames():
    """Shifting the grid is the same as shifting the image, away from the seam."""
    from diva.method.transition import shift

    model = centre_loving_model()
    frame = textured_blob(200)
    controller = DivaController(model, mode="forward")
    controller.act(frame)
    direct = [model.values(shift(frame, s))[0] for s in (0, 64, -64)]
    np.testing.assert_allclose(controller.last_values, direct, rtol=0.05)


def test_bad_arguments():
    model = centre_loving_model()
    with pytest.raises(ValueError, match="mode"):
        DivaController(model, mode="sideways")
    with pytest.raises(ValueError, match="margin"):
        DivaController(model, margin=-0.1)
    with pytest.raises(ValueError, match="whole number"):
        DivaController(centre_loving_model(block=16), delta_px=60)
    with pytest.raises(ValueError, match="shape"):
        DivaController(model).act(np.zeros((100, 100), dtype=np.uint8))


def test_margin_ignores_the_intercept():
    """An additive constant in V changes no ranking, so it must not change a decision."""
    base = centre_loving_model()
    shifted_est = RankSVM()
    shifted_est.coef_ = base.weights
    shifted_est.n_features_in_ = base.features.n_features
    shifted_est.intercept_ = -500.0
    shifted = ValueModel(base.features, shifted_est)
    for col in (160, 184, 200, 224, 100):
        frame = textured_blob(col)
        a = DivaController(base, mode="forward", margin=0.05).act(frame)
        b = DivaController(shifted, mode="forward", margin=0.05).act(frame)
        assert a == b, col


def size_loving_model(settings: ControllerSettings) -> ValueModel:
    """A value that wants the leader at one size: weights grow with the distance r from the
    image centre up to 20 px, then fall and turn negative beyond 30 px, so that looming is
    better for a small blob and worse for a big one."""
    features = KeypointGrid(block=4)
    rows, cols = features.grid_shape
    r, c = np.mgrid[0:rows, 0:cols]
    radius = 4 * np.hypot(r + 0.5 - rows / 2, c + 0.5 - cols / 2)  # px
    weights = np.where(radius < 20, radius / 20, 1 - (radius - 20) / 10)
    est = RankSVM()
    est.coef_ = weights.ravel()
    est.n_features_in_ = features.n_features
    return ValueModel(features, est, settings)


SPEED = ControllerSettings(actions="speed", margin=0.0, transition=TransitionModel(64, wrap=False, scale=1.1))
SPIN = replace(SPEED, actions="spin")


def test_speed_controller_waits_for_a_leader_that_is_too_near():
    controller = DivaController(size_loving_model(SPEED))
    assert controller.actions == (Action.AHEAD, Action.RIGHT, Action.LEFT, Action.STOP)
    assert controller.act(textured_blob(160, size=20)) == Action.AHEAD  # far: coming nearer is better
    assert controller.last_values.shape == (4,)
    assert controller.act(textured_blob(160, size=96)) == Action.STOP  # near: looming is worse
    v = controller.last_values
    assert v[Action.STOP] > v[Action.AHEAD]


def test_candidate_values_are_the_values_of_the_predicted_views():
    model = size_loving_model(SPEED)
    controller = DivaController(model)
    grid = model.features(textured_blob(190, size=60))
    predicted = [model.value_of_grid(SPEED.transition.predict(grid, a, 4)) for a in controller.actions]
    np.testing.assert_allclose(controller.values_of(grid), predicted, rtol=1e-12)


def test_settings_come_from_the_model_and_can_be_overridden():
    model = size_loving_model(SPEED)
    controller = DivaController(model)
    assert controller.settings == SPEED and controller.margin == 0.0
    paper = DivaController(model, actions="paper", transition=TransitionModel(), margin=0.05)
    assert paper.actions == (Action.AHEAD, Action.RIGHT, Action.LEFT) and paper.margin == 0.05
    assert DivaController(model, delta_px=32).settings.transition.delta_px == 32
    assert DivaController(centre_loving_model()).settings == ControllerSettings()  # the paper's


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"actions": "fly"}, "actions"),
        ({"mode": "sideways"}, "mode"),
        ({"margin": float("inf")}, "margin"),
        ({"transition": {"delta_px": 64}}, "transition"),
        ({"mode": "delayed", "transition": TransitionModel(scale=1.1)}, "delayed"),
    ],
)
def test_controller_settings_validate_their_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ControllerSettings(**kwargs)


def test_controller_settings_round_trip_and_refuse_unknown_fields():
    assert ControllerSettings.from_params(SPEED.params()) == SPEED
    with pytest.raises(ValueError, match="unknown controller field"):
        ControllerSettings.from_params({**SPEED.params(), "speed": 2})
    with pytest.raises(ValueError, match="transition"):
        ControllerSettings.from_params({**SPEED.params(), "transition": [1, 2]})


def test_scale_search_values_a_view_at_its_best_zoom():
    from diva.method.transition import zoom

    model = centre_loving_model()
    plain = DivaController(model, actions="paper", transition=TransitionModel(), margin=0.0)
    searching = DivaController(model, actions="paper", transition=TransitionModel(), margin=0.0, scales=None)
    assert searching.settings.scales == (1.0,)
    searched = ControllerSettings(margin=0.0, scales=(1.0, 0.7, 0.5))
    controller = DivaController(ValueModel(model.features, model.estimator, searched))
    grid = model.features(textured_blob(200, size=100))  # a near leader, right of centre
    expected = [
        max(model.value_of_grid(zoom(TransitionModel().predict(grid, a, 4), k)) for k in (1.0, 0.7, 0.5))
        for a in controller.actions
    ]
    np.testing.assert_allclose(controller.values_of(grid), expected, rtol=1e-12)
    assert (controller.values_of(grid) >= plain.values_of(grid) - 1e-12).all()
    with pytest.raises(ValueError, match="scales"):
        ControllerSettings(actions="speed", scales=(1.0, 0.7))
    with pytest.raises(ValueError, match="scales"):
        ControllerSettings(scales=(0.0,))


@pytest.mark.parametrize("intercept", [0.0, -1e6, 3.0])
@pytest.mark.parametrize(
    "settings", [ControllerSettings(), SPEED, ControllerSettings(margin=0.0, scales=(1.0, 0.7))]
)
def test_decide_views_decides_each_grid_as_act_would(settings, intercept):
    model = size_loving_model(settings)
    model.estimator.intercept_ = intercept  # an additive constant: the margin ignores it
    model = ValueModel(model.features, model.estimator, settings)
    controller = DivaController(model)
    grids = np.stack(
        [model.features(textured_blob(c, size=s)) for c in (100, 160, 230) for s in (20, 60, 100)]
    )
    expected = []
    for grid in grids:
        controller.reset()
        expected.append(int(controller.decide(controller.values_of(grid))))
    np.testing.assert_array_equal(controller.decide_views(grids), expected)
    assert len(set(expected)) > 1  # the grids call for different actions
    for dtype in (np.float64, np.float32):  # the selection's stacked views (float64), and converted
        flat = sp.csr_matrix(grids.reshape(len(grids), -1), dtype=dtype)
        np.testing.assert_array_equal(controller.decide_views(flat), expected)


def test_a_tie_is_ahead():
    """Values equal for every action (a blind view, or a perfect tie): AHEAD, whatever the set."""
    for settings in (ControllerSettings(margin=0.0), SPEED):
        controller = DivaController(size_loving_model(settings))
        n = len(controller.actions)
        assert controller.decide(np.full(n, 0.25)) == Action.AHEAD
        assert controller.decide(np.array([1.0, 1.0, 0.5, *([0.5] * (n - 3))])) == Action.AHEAD
        empty = np.zeros((3, *controller.model.features.grid_shape))  # no keypoint: every value is b
        assert list(controller.decide_views(empty)) == [Action.AHEAD] * 3


def test_the_margin_counts_from_the_intercept_by_hand():
    """V(AHEAD) = 10, V(RIGHT) = 10.1 and b = 9: RIGHT beats AHEAD by 0.1, more than the 5 %
    margin of |10 - 9| = 0.05, so RIGHT; measured from zero, 5 % of 10 = 0.5 would keep AHEAD."""
    controller = DivaController(size_loving_model(ControllerSettings(margin=0.05)))
    controller.model.intercept = 9.0
    assert controller.decide(np.array([10.0, 10.1, 9.5])) == Action.RIGHT
    assert controller.decide(np.array([10.0, 10.04, 9.5])) == Action.AHEAD


@pytest.mark.parametrize("settings", [SPEED, SPIN, ControllerSettings(margin=0.0, scales=(1.0, 0.7))])
@pytest.mark.parametrize("depth", [2, 3])
def test_lookahead_values_an_action_by_the_best_view_after_more_steps(settings, depth):
    """Brute force: every sequence of further actions predicted view by view, valued at its
    best zoom; an action's value is the best over the sequences that start with it."""
    import itertools

    from diva.method.transition import zoom

    looking = replace(settings, lookahead=depth)
    model = size_loving_model(looking)
    controller = DivaController(model)
    grid = model.features(textured_blob(200, size=60))  # right of centre, mid-sized
    transition, actions = looking.transition, controller.actions

    def after(view, sequence):
        for a in sequence:
            view = transition.predict(view, a, 4)
        return view

    expected = [
        max(
            model.value_of_grid(zoom(after(grid, (first, *more)), k))
            for more in itertools.product(actions, repeat=depth - 1)
            for k in looking.scales
        )
        for first in actions
    ]
    np.testing.assert_allclose(controller.values_of(grid), expected, rtol=1e-10, atol=1e-12)
    greedy = DivaController(model, lookahead=1).values_of(grid)
    assert not np.allclose(greedy, expected)  # looking further changes the values here
    assert ControllerSettings.from_params(looking.params()) == looking  # saved with the model
    assert "lookahead" not in settings.params()  # a greedy model's fields are as before


def test_lookahead_is_bounded_and_forward_only():
    with pytest.raises(ValueError, match="lookahead"):
        ControllerSettings(lookahead=4)
    with pytest.raises(ValueError, match="lookahead"):
        ControllerSettings(lookahead=0)
    with pytest.raises(ValueError, match="delayed"):
        ControllerSettings(mode="delayed", lookahead=2)


def test_spin_candidates_are_the_values_of_their_views_by_brute_force():
    model = size_loving_model(SPIN)
    controller = DivaController(model)
    assert controller.actions == tuple(Action)
    grid = model.features(textured_blob(230, size=60)).astype(float)
    # each candidate's view built by hand: a spin is the arc's shift without the zoom
    views = {
        Action.AHEAD: zoom(grid, 1.1),
        Action.RIGHT: zoom(shift(grid, 16, wrap=False), 1.1),
        Action.LEFT: zoom(shift(grid, -16, wrap=False), 1.1),
        Action.STOP: grid,
        Action.SPIN_RIGHT: shift(grid, 16, wrap=False),
        Action.SPIN_LEFT: shift(grid, -16, wrap=False),
    }
    expected = [float(np.vdot(model.weight_grid, views[a])) for a in controller.actions]
    np.testing.assert_allclose(controller.values_of(grid), expected, rtol=1e-12)


def test_a_near_leader_off_to_the_side_is_turned_to_in_place():
    # a big blob right of centre: closing in would make it bigger still, so the size-loving
    # value turns toward it in place; the speed set can only arc toward it or wait
    frame = textured_blob(160 + 64, size=80)
    spin = DivaController(size_loving_model(SPIN))
    assert spin.act(frame) == Action.SPIN_RIGHT
    v = spin.last_values
    assert v[Action.SPIN_RIGHT] > max(v[Action.RIGHT], v[Action.STOP], v[Action.AHEAD])
    assert DivaController(size_loving_model(SPEED)).act(frame) in (Action.RIGHT, Action.STOP)


def test_a_moving_target_values_ahead_as_the_view_and_stop_as_it_recedes():
    """With the leader driving on, V(AHEAD) is V of the view itself and V(STOP) that of the
    view shrunk by 1 / scale; with the static world, V(AHEAD) is the view zoomed by scale and
    V(STOP) the view (each computed here from the grid and the weights)."""
    model = centre_loving_model()
    grid = model.features(textured_blob(160)).astype(np.float64)
    w, b = model.weight_grid, model.intercept
    for target, ahead, stop in (
        ("moving", grid, zoom(grid, 1 / 1.1)),
        ("static", zoom(grid, 1.1), grid),
    ):
        transition = TransitionModel(64, wrap=False, scale=1.1, target=target)
        controller = DivaController(model, mode="forward", actions="speed", transition=transition, margin=0.0)
        controller.act(textured_blob(160))
        values = controller.last_values  # AHEAD, RIGHT, LEFT, STOP
        assert values[0] == pytest.approx(float((w * ahead).sum()) + b, rel=1e-12)
        assert values[3] == pytest.approx(float((w * stop).sum()) + b, rel=1e-12)
