"""Results across training seeds, the way the RL field reports them: ``rliable``.

An RL configuration (an algorithm, its observations, its budget) trained with several
seeds is a set of runs; each run is scored on the same tasks (here, the seeded
evaluation episodes, or one task: a run's mean). ``rliable`` (Agarwal et al. 2021, the
``rliable`` extra, the reference this module is tested against) gives the interquartile
mean (IQM) or the mean across runs and tasks, with stratified bootstrap confidence
intervals that resample runs within each task. This module computes the same figures,
to the last bit, with the resamples vectorised.
Single controllers (DiVA, the Oracle) keep their per-episode bootstrap intervals
(:func:`diva.experiments.evaluation.bootstrap_ci`).
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping

import numpy as np

METRICS = ("iqm", "mean")


def interquartile_mean(scores: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """The 25 % trimmed mean of the scores (all of them, or along ``axis``): rliable's
    ``aggregate_iqm``, SciPy's ``trim_mean(scores, 0.25)``, operation for operation."""
    scores = np.asarray(scores, dtype=np.float64)
    if axis is None:
        scores, axis = np.ravel(scores), 0
    low = int(0.25 * scores.shape[axis])
    high = scores.shape[axis] - low
    middle = np.take(np.partition(scores, (low, high - 1), axis=axis), np.arange(low, high), axis=axis)
    return np.mean(middle, axis=axis) if middle.ndim > 1 else float(np.mean(middle))


def stratified_interval(
    array: np.ndarray, metric: str, reps: int, generator: np.random.Generator, level: float
) -> tuple[float, float]:
    """rliable's stratified bootstrap interval (percentile method) of ``metric`` over a
    (runs, tasks) array, vectorised: every resample redraws the runs within each task from
    ``generator``, in the order rliable draws them, and the resamples are aggregated in
    blocks at once (rliable's loop calls the metric once a resample: 4 s an interval)."""
    runs, tasks = array.shape
    strata = np.arange(tasks)[None, None, :]
    values = np.empty(reps)
    block = max(1, 2_000_000 // array.size)
    for start in range(0, reps, block):
        n = min(block, reps - start)
        indices = generator.choice(runs, (n, runs, tasks), replace=True)
        resampled = array[indices, strata].reshape(n, -1)
        values[start : start + n] = (
            interquartile_mean(resampled, axis=1) if metric == "iqm" else resampled.mean(axis=1)
        )
    alpha = (1.0 - level) / 2.0
    low, high = np.percentile(values, [100 * alpha, 100 * (1.0 - alpha)])
    return float(low), float(high)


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
    out = {}
    for k, (name, array) in enumerate(arrays.items()):
        point = interquartile_mean(array) if metric == "iqm" else float(np.mean(array))
        low, high = stratified_interval(array, metric, reps, np.random.default_rng([seed, k]), level)
        out[name] = {
            "point": point,
            "low": low,
            "high": high,
            "runs": array.shape[0],
            "tasks": array.shape[1],
        }
    return out
