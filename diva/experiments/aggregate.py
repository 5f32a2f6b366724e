"""Results across training seeds, the way the RL field reports them: ``rliable``.

An RL configuration (an algorithm, its observations, its budget) trained with several
seeds is a set of runs; each run is scored on the same tasks (here, the seeded
evaluation episodes, or one task: a run's mean). ``rliable`` (Agarwal et al. 2021, the
``rliable`` extra) gives the interquartile mean (IQM) or the mean across runs and tasks,
with stratified bootstrap confidence intervals that resample runs within each task.
Single controllers (DiVA, the Oracle) keep their per-episode bootstrap intervals
(:func:`diva.experiments.evaluation.bootstrap_ci`).
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping

import numpy as np

METRICS = ("iqm", "mean")


def _seeded(library):
    """rliable's StratifiedBootstrap drawing from its own seeded Generator: rliable 1.2 draws
    the resampled runs from NumPy's global state (``np.random.choice``), whatever
    ``random_state`` it is given, so its intervals would change from call to call."""

    class SeededStratifiedBootstrap(library.StratifiedBootstrap):
        def update_indices(self):
            indices = self.generator.choice(self._num_items, self._args_shape, replace=True)
            return (indices, *self._strata_indices)

    return SeededStratifiedBootstrap


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError:
        raise ImportError("aggregating across seeds needs rliable: pip install 'diva-rl[rliable]'") from None
    return library, metrics


def interquartile_mean(scores: np.ndarray) -> float:
    """The 25 % trimmed mean of all scores: rliable's ``aggregate_iqm`` (SciPy's
    ``trim_mean(scores, 0.25, axis=None)``) operation for operation, without the overhead
    of SciPy's array-API dispatch, which made a 20,000-resample bootstrap take 20 s."""
    flat = np.ravel(np.asarray(scores, dtype=np.float64))
    low = int(0.25 * flat.size)
    high = flat.size - low
    return float(np.mean(np.partition(flat, (low, high - 1))[low:high]))


def aggregate_runs(
    scores: Mapping[Hashable, np.ndarray],
    metric: str = "iqm",
    reps: int = 20_000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[Hashable, dict[str, float]]:
    """The ``metric`` ("iqm" or "mean") of each configuration's scores, float (runs,
    tasks), with its stratified bootstrap interval (``reps`` resamples of the runs within
    each task, percentile method, from a Generator seeded by ``seed`` and the
    configuration's position): {name: {"point", "low", "high", "runs", "tasks"}}."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    arrays = {}
    for name, value in scores.items():
        array = np.asarray(value, dtype=np.float64)
        if array.ndim == 1:
            array = array[:, None]  # runs scored on one task
        if array.ndim != 2 or array.size == 0 or not np.isfinite(array).all():
            raise ValueError(
                f"scores of {name!r} must be a finite (runs, tasks) array, got shape {array.shape}"
            )
        arrays[name] = array
    library, _ = _rliable()
    aggregate = interquartile_mean if metric == "iqm" else np.mean

    def func(x):
        return np.array([aggregate(x)])

    points, intervals = {}, {}
    for k, (name, array) in enumerate(arrays.items()):
        bootstrap = _seeded(library)(array, seed=np.random.default_rng([seed, k]))
        points[name] = func(array)
        intervals[name] = bootstrap.conf_int(func, reps=reps, size=level, method="percentile")
    return {
        name: {
            "point": float(points[name][0]),
            "low": float(intervals[name][0][0]),
            "high": float(intervals[name][1][0]),
            "runs": int(arrays[name].shape[0]),
            "tasks": int(arrays[name].shape[1]),
        }
        for name in arrays
    }
