"""A parked target (docking): the controller waits only at the goal the logs began at.

In the naive runs of docking (``diva record --task dock``) the robot starts docked and
holds still while the dock drives away, so each run's first frame shows the goal. Once
reached, a parked dock stays where it is: waiting changes nothing, and is right only at
the goal. The follow task's models do not know this: their transition model lets the
leader drive on (STOP's view recedes), their C is the criterion's, at which the value over
keypoint counts peaks at frames 18 to 43 of those runs, not at the docked first one, and a
controller that may STOP anywhere stops short of the dock (``benchmarks/docking_stall.py``).
For a parked target an action set with STOP therefore gets, from the logs' time order
alone:

* the static transition model (``target="static"``): STOP keeps the view, AHEAD looms;
* C: the smallest of :data:`PARKED_CS`, from the selected one on, at which the value
  ranks every run's first frame above all its others (peaks at frame 0);
* ``stop_from``: the lowest value of a run's first frame; the controller chooses STOP only
  where STOP's value, the current view's, reaches it
  (:class:`~diva.method.settings.ControllerSettings`).

The criterion's action set, FAST threshold and wrap stand.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from diva.method.features import KeypointGrid
from diva.method.model import ValueModel
from diva.method.selection import SelectionGrid, Settings, fit_settings, value_peaks
from diva.method.settings import holds_stop
from diva.method.training_data import Run, training_set

# RankSVM's C for a parked target: decades from the selection grid's smallest to 1. In the
# simulated docking logs (11 undocking runs of 128 frames, FAST threshold 120) the value
# peaked at frames 5-9 at 1e-4, at frames 0 and 1 at 1e-2 and 1e-1, and at frame 0 of
# every run at 1.
PARKED_CS = (1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)
DOCK_TASK = "dock"  # the task a recorded run's meta names for docking (diva record --task dock)


def parked_target(runs: list[Run]) -> bool:
    """Whether every run says it was recorded for docking (its ``meta["task"]`` is
    ``"dock"``, as ``diva record --task dock`` writes): the target is parked."""
    return bool(runs) and all(getattr(run, "meta", {}).get("task") == DOCK_TASK for run in runs)


def fit_parked(
    runs: list[Run],
    settings: Settings,
    grid: SelectionGrid,
    data: tuple | None = None,
    Cs: tuple[float, ...] = PARKED_CS,
) -> tuple[ValueModel, Settings, np.ndarray]:
    """The model of ``settings`` for a parked target, fitted on all ``runs`` with the static
    transition model: C raised to the first of ``Cs`` (from ``settings.C`` on) at which the
    value peaks at every run's first frame (the largest when none does), and ``stop_from``
    the lowest value of a first frame. Returns the model, its settings (with that C) and its
    training features X (N, n_features). ``data``: the runs' ``training_set`` for these
    features, when at hand. An action set without STOP is refused (nothing to hold back)."""
    if not holds_stop(settings.actions):
        raise ValueError(
            f"a parked target changes nothing for the {settings.actions} actions: they never STOP"
        )
    lengths = [len(run) for run in runs]
    grid = replace(grid, target="static")  # a parked dock does not drive on: STOP keeps the view
    if data is None:  # the features do not depend on C: extracted once
        data = training_set(runs, KeypointGrid(grid.detector, grid.block, settings.threshold))
    tried = [C for C in sorted(Cs) if C >= settings.C] or [settings.C]
    for C in tried:
        chosen = replace(settings, C=C)
        model, X = fit_settings(runs, chosen, grid, data)
        if all(peak == 0 for peak in value_peaks(model, X, lengths)):
            break
    starts = np.cumsum([0, *lengths[:-1]])
    first_values = np.asarray(X[starts] @ model.weights, dtype=np.float64).ravel() + model.intercept
    controller = replace(model.controller, stop_from=float(first_values.min()))
    return ValueModel(model.features, model.estimator, controller), chosen, X
