"""diva.method.selection: choosing the pipeline from the logs alone."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from arena.actions import Action
from diva.experiments.recording import record_logs
from diva.method.controller import DivaController
from diva.method.features import KeypointGrid
from diva.method.selection import (
    SelectionGrid,
    displaced_views,
    displacement_accuracy,
    fold_of_runs,
    scored_in_processes,
    select_pipeline,
)
from diva.method.transition import TransitionModel, shift, zoom
from diva.sources.read import read_trajectories
from diva.sources.trajectory import LogError, Trajectory
from tests.test_controller import centre_loving_model
from tests.test_features import textured_blob

SMALL = SelectionGrid(thresholds=(20, 120), Cs=(1e-6,), folds=3)
NO_SEARCH = (1.0,)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("selection") / "logs"
    record_logs(out, trajectories=3, steps=24, seed=0, protocol="both")
    return out


@pytest.fixture(scope="module")
def selection(logs):
    return select_pipeline(read_trajectories([logs]), "auto", SMALL)


def test_the_criterion_prefers_a_value_that_looks_at_the_leader(selection):
    """At FAST threshold 20 the room's texture dominates V; at 120 only the leader's marker is left."""
    for actions, candidates in selection.candidates.items():
        by_threshold = {c.threshold: c for c in candidates if not c.wrap and c.scales == NO_SEARCH}
        assert by_threshold[120].accuracy > by_threshold[20].accuracy + 0.1, actions
        # leave-one-out tau orders them the other way: the drifting room orders a run in time
        assert by_threshold[20].tau > by_threshold[120].tau, actions
    assert selection.best.threshold == 120


def test_the_value_is_the_best_of_all_and_each_set_takes_its_options(selection):
    every = [c for cands in selection.candidates.values() for c in cands]
    assert len(selection.candidates["paper"]) == 2 * 1 * 2 * 2  # thresholds x Cs x wraps x scale searches
    assert len(selection.candidates["speed"]) == 2 * 1 * 2  # no scale search with STOP
    for actions in ("paper", "speed"):
        best = selection.best_of(actions)
        same_value = [
            c for c in selection.candidates[actions] if (c.threshold, c.C) == (best.threshold, best.C)
        ]
        assert best.accuracy == max(c.accuracy for c in same_value)
        assert (best.threshold, best.C) == (selection.best.threshold, selection.best.C)
    assert selection.best.accuracy == max(c.accuracy for c in every)  # auto: the best candidate of all
    assert selection.actions == max(("paper", "speed"), key=lambda a: selection.best_of(a).accuracy)
    settings = selection.model.controller
    assert settings.actions == selection.actions and settings.margin == 0.0 and settings.mode == "forward"
    assert settings.transition.wrap == selection.best.wrap and settings.scales == selection.best.scales
    assert settings.transition.scale == (SMALL.scale if selection.actions == "speed" else 1.0)
    assert selection.model.features.threshold == selection.best.threshold
    assert selection.model.estimator.C == selection.best.C
    row = selection.as_dict()
    assert row["best"] == selection.best.as_dict()
    json.dumps(row)  # it goes into the model's JSON


def test_the_criterion_scores_a_still_scene_and_the_model_with_stop_drives_on(logs, selection):
    """grid.target is the fitted model's alone: the candidates score the same with a static
    grid (the displaced views are still frames), the same value is chosen, and only its
    transition model differs: the leader drives on for a set with STOP; the paper's set,
    which does not loom, is the same either way."""
    from dataclasses import replace

    from diva.method.selection import fit_candidate

    assert SMALL.target == "moving"
    runs = read_trajectories([logs])
    still = select_pipeline(runs, "auto", replace(SMALL, target="static"))
    assert still.as_dict()["candidates"] == selection.as_dict()["candidates"]
    assert still.best == selection.best and still.actions == selection.actions
    np.testing.assert_array_equal(still.model.weights, selection.model.weights)
    for actions, target in (("speed", "moving"), ("spin", "moving"), ("paper", "static")):
        model = fit_candidate(runs, selection.best_of(actions), actions, SMALL)
        assert model.controller.transition.target == target, actions
        assert model.controller.transition.scale == (SMALL.scale if target == "moving" else 1.0)
    assert selection.model.controller.transition.target == (
        "static" if selection.actions == "paper" else "moving"
    )
    assert still.model.controller.transition.target == "static"


def test_an_action_set_asked_for_keeps_the_value_of_the_best_of_all(logs, selection):
    paper = select_pipeline(read_trajectories([logs]), "paper", SMALL)
    assert paper.actions == "paper" and paper.model.controller.actions == "paper"
    assert paper.best == selection.best_of("paper")
    assert paper.model.controller.transition.scale == 1.0  # no looming without STOP
    with pytest.raises(ValueError, match="actions"):
        select_pipeline(read_trajectories([logs]), "turbo", SMALL)


def _strip_truth(src, dst, rng):
    """Copy a log folder; drop steps.csv's ground-truth columns, or fill them with noise."""
    shutil.copytree(src, dst)
    for run in dst.iterdir():
        steps = run / "steps.csv"
        rows = list(csv.DictReader(steps.open()))
        keep = ["t", "action", "time_s"]
        noisy = rng.random() < 0.5
        with steps.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(keep + (["visible", "bearing", "distance", "gt_action"] if noisy else []))
            for r in rows:
                extra = [
                    int(rng.integers(2)),
                    rng.uniform(-np.pi, np.pi),
                    rng.uniform(0, 3),
                    int(rng.integers(3)),
                ]
                writer.writerow([r[k] for k in keep] + (extra if noisy else []))
        meta = json.loads((run / "meta.json").read_text())
        for key in ("seed", "leader_speed_factor", "notes"):
            meta.pop(key, None)
        (run / "meta.json").write_text(json.dumps(meta))


def test_the_selection_never_reads_reward_or_ground_truth(logs, selection, tmp_path):
    blind = tmp_path / "blind"
    _strip_truth(logs, blind, np.random.default_rng(0))
    trajs = read_trajectories([blind])
    assert all(
        t.truth is None or set(t.truth) == {"visible", "bearing", "distance", "gt_action"} for t in trajs
    )
    again = select_pipeline(trajs, "auto", SMALL)
    assert again.as_dict() == selection.as_dict()
    np.testing.assert_array_equal(again.model.weights, selection.model.weights)
    assert again.model.controller == selection.model.controller


def test_the_selection_is_deterministic(logs, selection):
    again = select_pipeline(read_trajectories([logs]), "auto", SMALL)
    assert again.as_dict() == selection.as_dict()


def test_thresholds_scored_in_processes_give_the_same_selection(logs, selection):
    again = select_pipeline(read_trajectories([logs]), "auto", SMALL, workers=2)
    assert again.as_dict() == selection.as_dict()
    np.testing.assert_array_equal(again.model.weights, selection.model.weights)


def test_scored_in_processes_keeps_the_order_and_forks():
    import multiprocessing
    import os

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform: everything runs in this process")
    held = {"offset": 1000}  # inherited by the forked processes, never pickled

    def task(item):
        return item + held["offset"], os.getpid()

    items = list(range(7))
    forked = list(scored_in_processes(task, items, workers=2))
    assert [value for value, _ in forked] == [1000 + i for i in items]
    assert os.getpid() not in {pid for _, pid in forked}
    here = list(scored_in_processes(task, items, workers=1))
    assert here == [(1000 + i, os.getpid()) for i in items]


def test_displaced_views_and_what_undoes_them():
    features = KeypointGrid(threshold=20)
    frame = textured_blob(160)
    views = {name: (grids, correct) for name, grids, correct in displaced_views(frame[None], features, 64)}
    assert len(views) == 17
    assert views["centred"][1] == (Action.AHEAD, Action.STOP)
    # a sideways displacement is undone by the turn toward it, as an arc or in place
    left, right = (Action.LEFT, Action.SPIN_LEFT), (Action.RIGHT, Action.SPIN_RIGHT)
    assert views["left 1"][1] == left and views["right 2"][1] == right
    assert views["near x1.5"][1] == (Action.STOP,) and views["far x2"][1] == (Action.AHEAD,)
    assert views["near x2 left 1"][1] == left and views["far x1.5 right 1"][1] == right
    grid = features(frame).astype(np.float64)
    np.testing.assert_array_equal(views["centred"][0][0], grid)
    np.testing.assert_array_equal(views["left 1"][0][0], shift(grid, 16, wrap=False))  # leader left of centre
    np.testing.assert_array_equal(views["near x2"][0][0], zoom(grid, 2.0))
    far = views["far x2"][0][0]
    rows, cols = np.nonzero(far)
    assert far.sum() < grid.sum() and abs(cols.mean() - 40) < 3 and abs(rows.mean() - 30) < 3  # detected anew
    np.testing.assert_array_equal(far, features.farther(frame, 0.5))


def test_displacement_accuracy_of_a_centre_loving_value():
    model = centre_loving_model()
    views = displaced_views(textured_blob(160)[None], model.features, 64)
    accuracy, classes = displacement_accuracy(DivaController(model), views)
    assert classes["centred"] == 1.0 and classes["left 1"] == 1.0 and classes["right 1"] == 1.0
    assert classes["near x2"] == 0.0  # the paper's actions cannot wait for a leader seen too near
    looming = DivaController(model, actions="speed", transition=TransitionModel(scale=1.5), margin=0.0)
    _, stopping = displacement_accuracy(looming, views)
    assert stopping["near x2"] == 1.0  # looming pushes the keypoints off the centre: worse
    assert len(classes) == 17
    # each class by hand: the share of its grids on which the controller, after a reset,
    # chooses one of the actions that undo the displacement
    controller = DivaController(model)
    for name, grids, correct in views:
        chosen = [controller.decide(controller.values_of(g)) for g in grids]
        assert classes[name] == np.mean([a in correct for a in chosen]), name
    assert accuracy == np.mean(list(classes.values()))


def test_folds_interleave_runs():
    np.testing.assert_array_equal(fold_of_runs(7, 3), [0, 1, 2, 0, 1, 2, 0])
    np.testing.assert_array_equal(fold_of_runs(2, 5), [0, 1])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"thresholds": ()}, "thresholds"),
        ({"thresholds": (0,)}, "thresholds"),
        ({"Cs": (-1.0,)}, "Cs"),
        ({"wraps": []}, "wraps"),
        ({"folds": 1}, "folds"),
        ({"start_frames": 0}, "start_frames"),
        ({"detector": "sift"}, "detector"),
        ({"block": 3}, "block"),
        ({"scale": 3.0}, "scale"),
        ({"target": "running"}, "target"),
        ({"searches": ((0.01,),)}, "searches"),
    ],
)
def test_grid_validates_its_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SelectionGrid(**kwargs)


def test_too_few_runs_are_refused():
    frames = np.zeros((5, 240, 320), dtype=np.uint8)
    with pytest.raises(LogError, match="two runs"):
        select_pipeline([Trajectory(frames, np.zeros(5, int))], "auto", SMALL)
    with pytest.raises(LogError, match="fewer than two frames"):
        select_pipeline(
            [Trajectory(frames, np.zeros(5, int)), Trajectory(frames[:1], np.zeros(1, int))], "auto", SMALL
        )


def test_what_the_criterion_meant_in_the_lab_is_the_committed_study():
    """The figures that ``diva train`` prints beside its accuracy, and the settings that one run
    trains with, are those of the committed study (benchmarks/selection_study.py)."""
    import json
    from pathlib import Path

    from diva.method import selection

    root = Path(__file__).resolve().parents[1]
    study = json.loads((root / "benchmarks" / "results" / "selection_study.json").read_text())
    results = json.loads((root / "docs" / "results" / "results.json").read_text())
    rows = [(r["accuracy"], r["online"]["mean"]) for v in study["by_action_set"].values() for r in v["rows"]]
    for low, high, median in selection.ACCURACY_BANDS:
        steps = [m for a, m in rows if low <= a < high or (high == 1.0 and a == 1.0)]
        assert round(float(np.median(steps)), 1) == median, (low, high)
    assert round(results["evaluation"]["GoAhead"]["mean"], 1) == selection.LAB_GO_AHEAD_STEPS
    for actions, (accuracy, steps) in selection.LAB_CHOSEN.items():
        chosen = study["by_action_set"][actions]["chosen_by_accuracy"]
        assert (round(chosen["accuracy"], 3), round(chosen["online_mean"], 1)) == (accuracy, steps)
    best = study["selection"]["best"]
    assert (best["threshold"], best["C"]) == (selection.SINGLE_RUN["threshold"], selection.SINGLE_RUN["C"])
    for actions in study["by_action_set"]:
        chosen = study["by_action_set"][actions]["chosen_by_accuracy"]
        wrap, scales = selection.SINGLE_RUN_CONTROLLER[actions]
        assert (chosen["wrap"], tuple(chosen["scales"])) == (wrap, scales), actions
    # every committed selection chose the spin set: the study's, the shipped one (the same
    # threshold and C as the study's, no wrap) and the runs-recorded ones
    shipped = results["selected"]
    assert shipped["shipped_actions"] == selection.SINGLE_RUN["actions"] == "spin"
    assert (shipped["selection"]["best"]["threshold"], shipped["selection"]["best"]["C"]) == (120, 1e-7)
    spin = shipped["by_action_set"]["spin"]["settings"]
    assert (spin["transition"]["wrap"], tuple(spin["scales"])) == selection.SINGLE_RUN_CONTROLLER["spin"]
    curve = json.loads((root / "benchmarks" / "results" / "runs_recorded.json").read_text())
    assert all(row["settings"].startswith("actions=spin,") for row in curve["rows"])
    assert study["selection"]["actions"] == "spin"
    text = selection.explain_accuracy(0.549, "speed")
    assert "settings scoring 0.5-0.7 followed a leader for a median of 82 steps" in text
    assert text.endswith("the selection's speed choice scored 0.93 and followed 200.")
    spin = selection.explain_accuracy(0.943, "spin")
    assert "settings scoring 0.85-1 followed a leader for a median of 118 steps" in spin
    assert spin.endswith("the selection's spin choice scored 0.94 and followed 236.")


# --------------------------------------------------------------------------------------------
# what the criterion fits and scores, watched call by call
# --------------------------------------------------------------------------------------------
TWO_C = SelectionGrid(thresholds=(60, 120), Cs=(1e-4, 1e-7), wraps=(False,), searches=((1.0,),), folds=3)


def test_each_fold_fits_every_c_on_its_training_runs_and_scores_its_held_out_runs(logs, monkeypatch):
    import diva.method.selection as selection
    from diva.method.ranking import RankSVM

    trajs = read_trajectories([logs])  # 6 runs, folds of runs 0 and 3, 1 and 4, 2 and 5
    fits, scored = [], []

    class Watched(RankSVM):
        def fit(self, X, y, groups=None):
            fits.append((self.C, frozenset(np.unique(groups).tolist()), X.shape[0]))
            return super().fit(X, y, groups)

    real = selection.displacement_accuracy

    def watched(controller, views):
        scored.append(np.concatenate([grids.reshape(len(grids), -1) for _, grids, _ in views]))
        return real(controller, views)

    monkeypatch.setattr(selection, "RankSVM", Watched)
    monkeypatch.setattr(selection, "displacement_accuracy", watched)
    select_pipeline(trajs, "speed", TWO_C)
    for threshold in TWO_C.thresholds:
        features = KeypointGrid("fast", 4, threshold)
        for k in range(3):
            train = frozenset(i for i in range(6) if i % 3 != k)  # the runs of the other folds
            rows = sum(len(trajs[i]) for i in train)
            for C in (1e-7, 1e-4):  # each C of the grid, as given: not 1/C
                assert (C, train, rows) in fits, (threshold, k, C)
            held = [displaced_views(trajs[i].frames[: TWO_C.start_frames], features, 64) for i in (k, k + 3)]
            expected = np.concatenate(
                [np.concatenate([h[c][1] for h in held]).reshape(-1, features.n_features) for c in range(17)]
            )
            assert any(s.shape == expected.shape and np.array_equal(s, expected) for s in scored), (
                threshold,
                k,
            )
    assert (TWO_C.Cs[0], frozenset(range(6)), sum(len(t) for t in trajs)) in fits  # the final fit: all runs


def test_the_chosen_value_keeps_its_c_and_each_set_its_best_options_for_it(logs):
    chosen = select_pipeline(read_trajectories([logs]), "auto", TWO_C)
    every = [c for cands in chosen.candidates.values() for c in cands]
    first_best = next(c for c in every if c.accuracy == max(x.accuracy for x in every))
    assert (chosen.best.threshold, chosen.best.C) == (first_best.threshold, first_best.C)
    assert (
        chosen.model.estimator.C == first_best.C and chosen.model.features.threshold == first_best.threshold
    )
    at_value = [
        c
        for c in chosen.candidates[chosen.actions]
        if (c.threshold, c.C) == (first_best.threshold, first_best.C)
    ]
    assert chosen.best.accuracy == max(c.accuracy for c in at_value)


def test_ties_go_to_the_first_candidate_in_grid_order_and_the_first_action_set(logs, monkeypatch):
    import diva.method.selection as selection

    def everyone_ties(controller, views):
        return 0.5, {name: 0.5 for name, _, _ in views}

    monkeypatch.setattr(selection, "displacement_accuracy", everyone_ties)
    grid = SelectionGrid(thresholds=(120, 60), Cs=(1e-5, 1e-7), wraps=(True, False), folds=3)
    chosen = select_pipeline(read_trajectories([logs]), "auto", grid)
    assert chosen.actions == "paper"  # the earlier set
    assert (chosen.best.threshold, chosen.best.C, chosen.best.wrap, chosen.best.scales) == (
        120,
        1e-5,
        True,
        (1.0,),
    )


def test_a_set_asked_for_takes_the_c_of_the_best_value_not_its_own_best_c(logs, monkeypatch):
    import diva.method.selection as selection

    # (actions, threshold, C): accuracy; the best of all is the paper set's at (120, 1e-5)
    table = {("paper", 120, 1e-5): 0.9, ("paper", 120, 1e-7): 0.5, ("speed", 120, 1e-5): 0.6}
    table.update({("speed", 120, 1e-7): 0.8})  # the speed set's own best C at 120 is another
    table.update({(a, 60, C): 0.3 for a in ("paper", "speed", "spin") for C in (1e-5, 1e-7)})
    table.update({("spin", 120, C): 0.4 for C in (1e-5, 1e-7)})

    def from_table(controller, views):
        key = (controller.settings.actions, controller.model.features.threshold, controller.model.estimator.C)
        return table[key], {name: table[key] for name, _, _ in views}

    monkeypatch.setattr(selection, "displacement_accuracy", from_table)
    grid = SelectionGrid(thresholds=(120, 60), Cs=(1e-5, 1e-7), wraps=(False,), searches=((1.0,),), folds=3)
    speed = select_pipeline(read_trajectories([logs]), "speed", grid)
    assert (speed.best.threshold, speed.best.C, speed.best.accuracy) == (120, 1e-5, 0.6)
    assert speed.model.estimator.C == 1e-5


def test_a_class_without_views_scores_nan_and_the_others_their_share():
    from diva.method.selection import StackedViews

    class Always:  # decides LEFT on every view
        def decide_views(self, flat):
            return np.full(flat.shape[0], int(Action.LEFT))

    grids = np.zeros((3, 60, 80))
    views = [
        ("left", grids, (Action.LEFT,)),
        ("none", grids[:0], (Action.RIGHT,)),
        ("right", grids[:2], (Action.RIGHT,)),
    ]
    accuracy, classes = displacement_accuracy(Always(), StackedViews(views))
    assert classes["left"] == 1.0 and classes["right"] == 0.0 and np.isnan(classes["none"])
    assert np.isnan(accuracy)  # the mean over the classes, as np.mean of a NaN
