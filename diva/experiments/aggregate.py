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

import warnings
from collections.abc import Mapping

import numpy as np

METRICS = ("iqm", "mean")


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError:
        raise ImportError("aggregating across seeds needs rliable: pip install 'diva-rl[rliable]'") from None
    return library, metrics


def aggregate_runs(
    scores: Mapping[str, np.ndarray],
    metric: str = "iqm",
    reps: int = 20_000,
    seed: int = 0,
    level: float = 0.95,
) -> dict[str, dict[str, float]]:
    """The ``metric`` ("iqm" or "mean") of each configuration's scores, float (runs,
    tasks), with its stratified bootstrap interval (``reps`` resamples, a seeded
    generator): {name: {"point", "low", "high", "runs", "tasks"}}."""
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
    library, metrics = _rliable()
    aggregate = metrics.aggregate_iqm if metric == "iqm" else metrics.aggregate_mean
    with warnings.catch_warnings():
        # rliable hands arch a legacy RandomState (seeded: the same scores give the same
        # interval), which arch 7 deprecates in favour of a Generator it cannot take yet
        warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
        points, intervals = library.get_interval_estimates(
            arrays,
            lambda x: np.array([aggregate(x)]),
            reps=reps,
            confidence_interval_size=level,
            random_state=np.random.RandomState(seed),
        )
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
