"""A parked target (docking): STOP only at the goal, C raised until the value ranks each run's
first frame first (diva.method.parked), and what the pipeline and the CLI make of it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from arena.actions import Action
from diva.method.controller import DivaController
from diva.method.features import KeypointGrid
from diva.method.parked import PARKED_CS, fit_parked, parked_target
from diva.method.pipeline import TrainingRequest, train_pipeline
from diva.method.ranking import RankSVM
from diva.method.selection import SelectionGrid, Settings
from diva.method.settings import ControllerSettings
from diva.sources.trajectory import Trajectory
from tests.test_controller import SPEED, SPIN, size_loving_model
from tests.test_features import textured_blob


def test_stop_from_is_validated_and_saved_only_when_set():
    parked = replace(SPEED, stop_from=0.25)
    assert parked.params()["stop_from"] == 0.25
    assert "stop_from" not in SPEED.params()  # the files of other models read as before
    assert ControllerSettings.from_params(parked.params()) == parked
    for bad in (float("nan"), float("inf"), True, "0.1"):
        with pytest.raises(ValueError, match="stop_from"):
            replace(SPEED, stop_from=bad)
    with pytest.raises(ValueError, match="hold no STOP"):  # the paper's actions never STOP
        ControllerSettings(margin=0.0, stop_from=0.25)
    # STOP's value is the current view's only in a still scene, one step ahead, forward
    moving = replace(SPEED.transition, target="moving")
    for fields in ({"transition": moving}, {"lookahead": 2}):
        with pytest.raises(ValueError, match="static transition model"):
            replace(SPEED, stop_from=0.25, **fields)
    with pytest.raises(ValueError, match="static transition model"):
        ControllerSettings(actions="speed", mode="delayed", margin=0.0, stop_from=0.25)


@pytest.mark.parametrize("settings", [SPEED, SPIN])
def test_stop_only_where_its_value_reaches_stop_from_by_hand(settings):
    controller = DivaController(size_loving_model(replace(settings, stop_from=1.0)))
    stop = controller.actions.index(Action.STOP)
    values = np.zeros(len(controller.actions))
    values[:3] = (0.4, 0.6, 0.5)  # AHEAD, RIGHT, LEFT; STOP best of all in both cases below
    values[stop] = 0.9  # under stop_from: the best other action, RIGHT
    assert controller.decide(values) == Action.RIGHT
    values[stop] = 1.0  # reaches it: STOP
    assert controller.decide(values) == Action.STOP
    free = DivaController(size_loving_model(settings))  # no stop_from: STOP at 0.9 too
    values[stop] = 0.9
    assert free.decide(values) == Action.STOP


def test_decide_views_holds_stop_back_as_decide_does():
    settings = replace(SPEED, stop_from=None)
    near = [textured_blob(c, size=s) for c in (120, 160, 200) for s in (60, 80, 96)]
    free = DivaController(size_loving_model(settings))
    grids = np.stack([free.model.features(frame) for frame in near])
    stops = free.decide_views(grids) == Action.STOP
    assert stops.sum() >= 3  # near blobs: looming is worse, the free controller waits
    stop_values = np.array([free.values_of(g)[3] for g in grids])
    cut = float(np.median(stop_values[stops]))
    held = DivaController(size_loving_model(replace(settings, stop_from=cut)))
    decided = held.decide_views(grids)
    one_by_one = [int(held.decide(held.values_of(g))) for g in grids]
    np.testing.assert_array_equal(decided, one_by_one)
    # STOP stays exactly where its value reaches the cut, and goes elsewhere
    np.testing.assert_array_equal(decided == Action.STOP, stops & (stop_values >= cut))
    assert ((decided == Action.STOP) != stops).any()


def _runs(n: int, task: str | None) -> list[Trajectory]:
    """n short runs in which a blob shrinks from near to far (a dock driving away), with
    the meta ``task``. Its first two frames nearly agree: at C up to 1e-4 the value peaks at
    the second (frame 1), from 1e-3 at the first."""
    sizes = [100, 99, *(100 - 9 * t for t in range(2, 9))]
    runs = []
    for i in range(n):
        frames = np.stack([textured_blob(150 + 4 * i, size=size) for size in sizes])
        meta = {} if task is None else {"task": task}
        runs.append(Trajectory(frames, np.zeros(len(frames), dtype=int), meta=meta))
    return runs


def test_parked_target_reads_every_run_s_task():
    assert parked_target(_runs(2, "dock"))
    assert not parked_target(_runs(2, "follow"))
    assert not parked_target(_runs(1, "dock") + _runs(1, None))
    assert not parked_target([])


def test_fit_parked_takes_the_smallest_C_whose_value_peaks_at_every_first_frame():
    runs = _runs(4, "dock")
    grid = SelectionGrid(thresholds=(20,))
    settings = Settings("speed", 20, 1e-7, False)
    model, chosen, _ = fit_parked(runs, settings, grid)
    # brute force: fit each C of the grid here, with RankSVM and the features directly
    features = KeypointGrid("fast", 4, 20)
    X = np.concatenate([features.transform(r.frames) for r in runs]).reshape(36, -1).astype(np.float64)
    y = np.concatenate([-np.arange(9.0)] * 4)
    groups = np.repeat(np.arange(4), 9)

    def peaks_first(C):
        values = X @ RankSVM(C=C).fit(X, y, groups).coef_
        return all(np.argmax(values[9 * i : 9 * i + 9]) == 0 for i in range(4))

    expected = next(C for C in PARKED_CS if peaks_first(C))
    assert chosen.C == expected == 1e-3  # below it the value peaks at frame 1 of each run
    assert model.estimator.C == expected
    firsts = [model.values(r.frames[:1])[0] for r in runs]
    assert model.controller.stop_from == pytest.approx(min(firsts), rel=1e-9)
    assert model.controller.actions == "speed"
    assert model.controller.transition.target == "static"  # the grid's is "moving": a parked dock is not
    assert grid.target == "moving"
    # at the goal the parked controller waits: every run's first frame gives STOP
    firsts_grid = np.stack([model.features(r.frames[0]) for r in runs])
    assert list(DivaController(model).decide_views(firsts_grid)) == [Action.STOP] * len(runs)
    # C is only raised: from a larger selected C on, the first that peaks first is that one
    assert fit_parked(runs, replace(settings, C=1e-1), grid)[1].C == 1e-1
    with pytest.raises(ValueError, match="never STOP"):
        fit_parked(runs, replace(settings, actions="paper", scales=(1.0,)), grid)


def test_the_pipeline_parks_for_docking_logs_only_and_keeps_a_given_C():
    grid_fields = {"actions": "speed", "threshold": 20, "wrap": False}
    docking, following = _runs(4, "dock"), _runs(4, "follow")
    parked = train_pipeline(docking, TrainingRequest(**grid_fields, C=None))
    assert parked.model.controller.stop_from is not None
    assert "a parked target" in parked.summary()
    assert parked.peak_frames == (0, 0, 0, 0)
    plain = train_pipeline(following, TrainingRequest(**grid_fields, C=None))
    assert plain.model.controller.stop_from is None
    forced = train_pipeline(following, TrainingRequest(**grid_fields, C=1e-7, parked=True))
    assert forced.settings.C == 1e-7 and forced.model.estimator.C == 1e-7  # a given C stands
    assert forced.model.controller.stop_from is not None
    assert forced.peak_frames == (1, 1, 1, 1)  # at 1e-7 the value peaks at frame 1: said so
    assert "peaks at the first frame of 0 of 4 runs only" in forced.summary()
    refused = train_pipeline(docking, TrainingRequest(**grid_fields, C=1e-7, parked=False))
    assert refused.model.controller.stop_from is None
    with pytest.raises(ValueError, match="parked"):
        TrainingRequest(parked=1)


def test_select_models_parks_the_sets_with_stop_on_docking_logs(tmp_path):
    from diva.experiments.recording import record_logs
    from diva.experiments.shipped import select_models
    from diva.sources.read import read_trajectories

    record_logs(tmp_path, 3, 16, seed=0, protocol="undock")
    runs = read_trajectories([tmp_path])
    assert parked_target(runs)
    shipped = select_models(runs, SelectionGrid(thresholds=(120,), Cs=(1e-6,), folds=2))
    for actions, model in shipped.models.items():
        parked = actions in ("speed", "spin")
        assert (model.controller.stop_from is not None) == parked, actions
        if parked:  # the model fit_parked makes from that set's best candidate
            best = shipped.selection.best_of(actions)
            settings = Settings(actions, best.threshold, best.C, best.wrap, best.scales)
            expected = fit_parked(runs, settings, shipped.selection.grid)[0]
            np.testing.assert_array_equal(model.weights, expected.weights)
            assert model.controller == expected.controller
