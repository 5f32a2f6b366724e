"""diva.experiments.aggregate: rliable's IQM and stratified bootstrap across seeds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import trim_mean

from diva.experiments.aggregate import aggregate_runs

rliable = pytest.importorskip("rliable")


def test_iqm_and_mean_are_rliables_points_over_runs_and_tasks():
    scores = np.random.default_rng(0).normal(50, 20, size=(3, 100))
    out = aggregate_runs({"ppo": scores}, reps=2000)["ppo"]
    assert out["point"] == pytest.approx(trim_mean(scores.ravel(), 0.25))
    assert out["low"] < out["point"] < out["high"] and (out["runs"], out["tasks"]) == (3, 100)
    mean = aggregate_runs({"ppo": scores}, "mean", reps=2000)["ppo"]
    assert mean["point"] == pytest.approx(scores.mean())


def test_the_bootstrap_resamples_runs_within_each_task():
    # every run scores the same on each task: resampling runs changes nothing, so the
    # interval is the point (a bootstrap over episodes would not be)
    same = np.tile(np.arange(100.0), (3, 1))
    out = aggregate_runs({"same": same}, "mean", reps=2000)["same"]
    assert out["low"] == pytest.approx(out["point"]) == pytest.approx(out["high"])
    spread = same + np.array([[-10.0], [0.0], [10.0]])
    wide = aggregate_runs({"spread": spread}, "mean", reps=2000)["spread"]
    assert wide["high"] - wide["low"] > 1  # about 2 sd of the mean of 100 draws of -10, 0, 10


def test_seeded_whatever_numpys_global_state():
    # rliable 1.2 resamples from np.random's global state; ours from its own seeded Generator
    scores = {"x": np.random.default_rng(1).normal(size=(5, 50))}
    np.random.seed(1)  # noqa: NPY002 (the global state rliable would draw from)
    a = aggregate_runs(scores, reps=2000, seed=3)
    np.random.seed(2)  # noqa: NPY002
    assert a == aggregate_runs(scores, reps=2000, seed=3)
    assert a != aggregate_runs(scores, reps=2000, seed=4)


def test_one_task_per_run_is_accepted():
    per_seed_means = np.array([93.7, 28.2, 79.2])
    a = aggregate_runs({"x": per_seed_means}, reps=2000)
    assert a["x"]["tasks"] == 1
    # by hand: the IQM of three runs trims nothing, so it is their mean; a resample of three
    # that is one run thrice has probability 1/27 = 3.7 %, over each 2.5 % tail: the interval
    # is the range
    assert a["x"]["point"] == pytest.approx(per_seed_means.mean())
    assert (a["x"]["low"], a["x"]["high"]) == pytest.approx((28.2, 93.7))


@pytest.mark.parametrize(
    ("scores", "metric", "message"),
    [
        ({"x": np.zeros((0, 3))}, "iqm", "finite"),
        ({"x": [[1.0, np.nan]]}, "iqm", "finite"),
        ({"x": np.zeros((2, 2, 2))}, "iqm", "runs, tasks"),
        ({"x": [[1.0]]}, "median", "metric"),
    ],
)
def test_bad_scores_name_the_configuration(scores, metric, message):
    with pytest.raises(ValueError, match=message):
        aggregate_runs(scores, metric)


def test_the_fast_iqm_is_rliables_to_the_last_bit():
    from rliable import library, metrics

    from diva.experiments.aggregate import interquartile_mean

    class SeededStratifiedBootstrap(library.StratifiedBootstrap):  # rliable, from a Generator
        def update_indices(self):
            indices = self.generator.choice(self._num_items, self._args_shape, replace=True)
            return (indices, *self._strata_indices)

    rng = np.random.default_rng(5)
    for shape in ((1, 1), (2, 3), (5, 7), (3, 100), (10, 1)):
        scores = rng.normal(50, 20, size=shape).round(1)
        assert interquartile_mean(scores) == metrics.aggregate_iqm(scores)
    # and the interval: rliable's own IQM through the same seeded bootstrap gives the same bounds
    scores = rng.normal(50, 20, size=(5, 40))
    ours = aggregate_runs({"x": scores}, reps=500, seed=2)["x"]
    bootstrap = SeededStratifiedBootstrap(scores, seed=np.random.default_rng([2, 0]))
    low, high = bootstrap.conf_int(
        lambda x: np.array([metrics.aggregate_iqm(x)]), reps=500, size=0.95, method="percentile"
    )
    assert (ours["low"], ours["high"]) == (float(low[0]), float(high[0]))
    for shape in ((3, 1), (5, 100)):  # and the mean, over one task and many
        scores = rng.normal(50, 20, size=shape)
        ours = aggregate_runs({"x": scores, "y": scores + 1}, "mean", reps=300, seed=7)
        for k, name in enumerate(("x", "y")):
            data = scores + k
            bootstrap = SeededStratifiedBootstrap(data, seed=np.random.default_rng([7, k]))
            low, high = bootstrap.conf_int(
                lambda x: np.array([np.mean(x)]), reps=300, size=0.95, method="percentile"
            )
            assert (ours[name]["low"], ours[name]["high"]) == (float(low[0]), float(high[0]))
