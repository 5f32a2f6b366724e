"""The shipped pipeline's one call: what a request fixes, and the route it takes."""

import numpy as np
import pytest
import scipy.sparse as sp

from diva.method.pipeline import ALL_GIVEN, ONE_RUN, TrainedPipeline, TrainingRequest, train_pipeline
from diva.method.selection import SCALE_SEARCH, SelectionGrid, Settings
from diva.method.settings import holds_stop


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    from diva.cli import main

    out = tmp_path_factory.mktemp("pipeline") / "logs"
    assert (
        main(["-q", "record", "--out", str(out), "--trajectories", "3", "--steps", "12", "--seed", "5"]) == 0
    )
    return out


def test_every_setting_given_is_the_settings_and_anything_open_is_none():
    given = TrainingRequest("speed", 60, 1e-6, False)
    assert given.given() == Settings("speed", 60, 1e-6, False, (1.0,))
    # the paper's set may search, so the search must be given too
    assert TrainingRequest("paper", 60, 1e-6, True).given() is None
    assert TrainingRequest("paper", 60, 1e-6, True, True).given() == Settings(
        "paper", 60, 1e-6, True, SCALE_SEARCH
    )
    assert TrainingRequest("paper", 60, 1e-6, True, False).given().scales == (1.0,)
    for open_one in ({"actions": "auto"}, {"threshold": None}, {"C": None}, {"wrap": None}):
        fields = {"actions": "speed", "threshold": 60, "C": 1e-6, "wrap": False, **open_one}
        assert TrainingRequest(**fields).given() is None


def test_a_given_setting_is_the_grids_only_value_and_the_rest_is_the_default_grid():
    default = SelectionGrid()
    grid = TrainingRequest(threshold=80, wrap=True, block=16).grid()
    assert grid.thresholds == (80,) and grid.wraps == (True,) and grid.block == 16
    assert grid.Cs == default.Cs and grid.searches == default.searches
    assert TrainingRequest(scale_search=False).grid().searches == ((1.0,),)
    assert TrainingRequest(C=1e-5).steps(2) == len(default.thresholds)  # one per threshold
    assert TrainingRequest(threshold=80).steps(5) == 1
    assert TrainingRequest().steps(1) == 0 and TrainingRequest("speed", 60, 1e-6, False).steps(9) == 0


def test_a_request_the_controller_could_not_honour_is_refused_naming_it():
    with pytest.raises(ValueError, match="scale_search"):
        TrainingRequest("speed", scale_search=True)
    with pytest.raises(ValueError, match="turbo"):
        TrainingRequest("turbo")
    with pytest.raises(ValueError, match="block"):
        TrainingRequest(block=3)
    TrainingRequest(scale_search=True)  # auto: the search applies to the paper's set


def test_holds_stop_reads_the_action_sets():
    assert holds_stop("speed") is True and holds_stop("paper") is False
    with pytest.raises(ValueError, match="'walk'"):
        holds_stop("walk")


def test_one_run_takes_the_single_run_defaults_for_what_is_open(logs):
    from diva.sources.read import read_trajectories

    runs = read_trajectories([logs])
    trained = train_pipeline(runs[:1], TrainingRequest(C=1e-5))
    assert trained.selection is None and trained.not_selected == ONE_RUN and trained.runs == 1
    assert trained.settings == Settings("spin", 120, 1e-5, False, (1.0,))  # SINGLE_RUN, C as given
    notes = trained.notes()
    assert notes["pipeline"] == "given" and notes["not_selected"] == ONE_RUN and notes["selection"] is None
    assert trained.summary().startswith("trained DiVA on 1 trajectory with no selection (one run")


def test_all_given_fits_on_every_run_without_selecting(logs):
    from diva.method.features import KeypointGrid
    from diva.method.ranking import RankSVM
    from diva.method.training_data import training_set
    from diva.sources.read import read_trajectories

    runs = read_trajectories([logs])
    trained = train_pipeline(runs, TrainingRequest("speed", 60, 1e-6, False))
    assert trained.not_selected == ALL_GIVEN and trained.runs == len(runs)
    X, y, groups = training_set(runs, KeypointGrid("fast", 4, 60))
    X = sp.csr_matrix(X, dtype=np.float64)
    by_hand = RankSVM(C=1e-6).fit(X, y, groups)
    np.testing.assert_allclose(trained.model.weights, by_hand.coef_.ravel(), rtol=1e-9, atol=1e-15)
    blind = np.mean([X[i].nnz == 0 for i in range(X.shape[0])])  # row by row
    assert trained.blind_share == pytest.approx(blind)


def test_the_knee_is_the_runs_recorded_curves_and_fewer_runs_are_told_how_many_more(logs):
    import json
    from pathlib import Path

    from diva.method.pipeline import KNEE_RUNS
    from diva.sources.read import read_trajectories

    curve = json.loads((Path(__file__).parents[1] / "benchmarks/results/runs_recorded.json").read_text())
    shares = {r["runs"]: r["share"] for r in curve["rows"]}
    knee = min(n for n, share in shares.items() if share >= max(shares.values()) - 0.05)  # by the rule
    assert KNEE_RUNS == knee == 2 * curve["knee_runs_per_protocol"]
    runs = read_trajectories([logs])[: KNEE_RUNS - 1]
    trained = train_pipeline(runs, TrainingRequest("speed", 120, 1e-6, False))
    assert trained.runs == KNEE_RUNS - 1 and "recording 1 more" in trained.more_runs()
    enough = TrainedPipeline(trained.model, trained.settings, None, ALL_GIVEN, KNEE_RUNS, 0.0)
    assert enough.more_runs() is None


def test_value_peaks_are_each_runs_argmax_by_hand():
    from types import SimpleNamespace

    from diva.method.selection import value_peaks

    X = np.array([[1, 0], [3, 1], [2, 0], [0, 0], [5, 5], [1, 1], [4, 0]], dtype=np.float64)
    model = SimpleNamespace(weights=np.array([1.0, -1.0]))  # values 1, 2, 2, 0, 0, 0, 4
    assert value_peaks(model, X, [3, 3, 1]) == (1, 0, 0)  # the first of ties, in each run
    assert value_peaks(model, sp.csr_matrix(X), [3, 3, 1]) == (1, 0, 0)


def test_a_value_peaking_past_the_runs_start_warns_only_a_model_that_can_stop():
    def trained(actions, peaks):
        settings = Settings(actions, 120, 1e-6, False, (1.0,))
        return TrainedPipeline(None, settings, None, ALL_GIVEN, len(peaks), 0.0, peaks)

    warning = trained("speed", (3, 18, 0, 40, 27)).stops_short()
    assert warning.startswith("the value peaks at frame 18 of the logged runs (the median over 5)")
    assert "speed actions" in warning
    # by hand: 9 and 12 are past the 3 start frames (2 of 3, most), and sorted (0, 9, 12)'s middle is 9
    warning = trained("spin", (12, 0, 9)).stops_short()
    assert warning.startswith("the value peaks at frame 9 of the logged runs (the median over 3)")
    assert "(spin actions)" in warning
    assert trained("paper", (3, 18, 0, 40, 27)).stops_short() is None  # it cannot stop
    assert trained("speed", (0, 1, 2, 30, 40)).stops_short() is None  # most runs peak at the start
    assert trained("speed", (0, 30, 3, 2)).stops_short() is None  # half is not most


def test_runs_shorter_than_any_measured_are_said_to_be(logs):
    """An audit's four clips of 2 steps each trained without a word: the lab measured runs
    of 128 steps only; the advice names the median length and the measured one."""
    import json
    from pathlib import Path

    from diva.method.pipeline import MEASURED_RUN_STEPS, SHORT_RUN_STEPS
    from diva.sources.read import read_trajectories

    curve = json.loads((Path(__file__).parents[1] / "benchmarks/results/runs_recorded.json").read_text())
    assert curve["frames_per_run"] == MEASURED_RUN_STEPS == 4 * SHORT_RUN_STEPS  # what the lab measured
    long_enough = TrainedPipeline(None, None, None, ALL_GIVEN, 4, 0.0, (), (200, 31, 40, 33))
    assert long_enough.short_runs() is None  # median 36.5 steps
    short = TrainedPipeline(None, None, None, ALL_GIVEN, 4, 0.0, (), (2, 2, 3, 40))
    assert short.short_runs().startswith("the runs are 2 control steps long (the median)")
    assert f"runs of {MEASURED_RUN_STEPS} steps" in short.short_runs()
    runs = read_trajectories([logs])[:2]  # 12 steps each
    trained = train_pipeline(runs, TrainingRequest("speed", 120, 1e-6, False))
    assert trained.run_steps == (12, 12) and "the runs are 12 control steps long" in trained.short_runs()
