"""The shipped pipeline in one call: what a user fixed, the rest chosen from the logs.

:func:`train_pipeline` takes a :class:`TrainingRequest` (every setting either given or
``None``: chosen) and the runs, and returns a :class:`TrainedPipeline`: the fitted model,
its settings, the selection when one ran (or why none could), and the share of frames it
is blind on. ``diva train`` reads its flags into a request, makes this one call, and
prints and saves what it is handed.

Three routes, by what the request leaves open:

- every setting given (the scale search only for the paper's actions): no selection, no
  criterion; the settings are fitted on all runs;
- one run: nothing can be held out, so what is left open takes :data:`SINGLE_RUN`;
- otherwise :func:`~diva.method.selection.select_pipeline` over the grid, with what was
  given fixed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from arena.actions import ACTION_SETS
from diva.method.features import BLOCKS
from diva.method.model import ValueModel
from diva.method.parked import PARKED_CS, fit_parked, parked_target
from diva.method.selection import (
    SCALE_SEARCH,
    PipelineSelection,
    SelectionGrid,
    Settings,
    fit_settings,
    keypointless_share,
    select_pipeline,
    single_run_settings,
    value_peaks,
)
from diva.method.settings import holds_stop
from diva.method.training_data import Run

# The knee of benchmarks/runs_recorded.py's curve: the fewest naive runs (half of each
# protocol) whose model came within 5 points of the best share of its Oracle on the
# held-out episodes. In the simulated lab every count measured, 4 to 88 runs, reached
# 81-88 %; 4 is the smallest measured, so fewer are untested (tests/test_pipeline.py checks
# it against benchmarks/results/runs_recorded.json).
KNEE_RUNS = 4
# The runs of every measurement in the simulated lab were 128 control steps long; runs
# under a quarter of that (16 s at 2 Hz) were never measured, and diva train says so.
MEASURED_RUN_STEPS = 128
SHORT_RUN_STEPS = MEASURED_RUN_STEPS // 4
ALL_GIVEN = "every setting was given"
ONE_RUN = "one run: nothing could be held out"


@dataclass(frozen=True)
class TrainingRequest:
    """What a user fixed for the shipped pipeline; ``None`` (``"auto"`` for the actions):
    chosen from the logs.

    actions: "auto" or an action set's name; threshold: the FAST threshold (1-255);
    C: RankSVM's C; wrap: the transition model's wrap; scale_search: value each candidate
    view at its best zoom (the paper's actions only); block: the feature grid's block size
    d in pixels (never selected); parked: whether the target is parked, as in docking
    (:mod:`diva.method.parked`: an action set with STOP then waits only at the goal);
    ``None``: when every run's meta says it was recorded for docking.
    """

    actions: str = "auto"
    threshold: int | None = None
    C: float | None = None
    wrap: bool | None = None
    scale_search: bool | None = None
    block: int = 4
    parked: bool | None = None

    def __post_init__(self) -> None:
        if self.actions not in ("auto", *ACTION_SETS):
            raise ValueError(f"actions must be 'auto' or one of {tuple(ACTION_SETS)}, got {self.actions!r}")
        if self.block not in BLOCKS:
            raise ValueError(f"block must be one of {BLOCKS}, got {self.block!r}")
        if not (self.parked is None or isinstance(self.parked, bool)):
            raise ValueError(f"parked must be True, False or None, got {self.parked!r}")
        if self.actions != "auto" and self.scale_search and holds_stop(self.actions):
            raise ValueError(
                f"scale_search: the {self.actions} actions hold STOP, whose view a zoom would equal AHEAD's"
            )

    def grid(self) -> SelectionGrid:
        """The selection grid with every given setting fixed to its one value."""
        fixed: dict = {}
        if self.threshold is not None:
            fixed["thresholds"] = (self.threshold,)
        if self.C is not None:
            fixed["Cs"] = (self.C,)
        if self.wrap is not None:
            fixed["wraps"] = (self.wrap,)
        if self.scale_search is not None:
            fixed["searches"] = (_scales(self.scale_search),)
        return SelectionGrid(block=self.block, **fixed)

    def given(self) -> Settings | None:
        """The settings when every one was given (the scale search only for an action set
        without STOP, which alone may search), else None."""
        if self.actions == "auto" or None in (self.threshold, self.C, self.wrap):
            return None
        if not holds_stop(self.actions) and self.scale_search is None:
            return None
        return Settings(self.actions, self.threshold, self.C, self.wrap, _scales(bool(self.scale_search)))

    def steps(self, n_runs: int) -> int:
        """How many progress steps :func:`train_pipeline` reports for ``n_runs`` runs: one per
        threshold when it selects, none otherwise."""
        return len(self.grid().thresholds) if self.given() is None and n_runs >= 2 else 0


def _scales(search: bool) -> tuple[float, ...]:
    return SCALE_SEARCH if search else (1.0,)


@dataclass(frozen=True)
class TrainedPipeline:
    """What :func:`train_pipeline` made.

    model: the fitted model; settings: its settings; selection: the selection that chose
    them (None when none ran); not_selected: why none ran (None when one did); runs: the
    number of runs fitted on; blind_share: the share of their frames without a keypoint;
    peak_frames: the frame at which the value peaks in each run (0 = its first);
    run_steps: each run's control steps.
    """

    model: ValueModel
    settings: Settings
    selection: PipelineSelection | None
    not_selected: str | None
    runs: int
    blind_share: float
    peak_frames: tuple[int, ...] = ()
    run_steps: tuple[int, ...] = ()

    def notes(self) -> dict:
        """The model file's notes on how it was trained (without the logs' names)."""
        notes = {
            "method": "diva",
            "pipeline": "selected" if self.selection is not None else "given",
            "trajectories": self.runs,
            "selection": self.selection.as_dict() if self.selection is not None else None,
        }
        if self.not_selected is not None:
            notes["not_selected"] = self.not_selected
        return notes

    def more_runs(self) -> str | None:
        """Advice when fewer runs were given than the knee of the runs-recorded curve, else None."""
        if self.runs >= KNEE_RUNS:
            return None
        return (
            f"{self.runs} run{'s' if self.runs != 1 else ''}: in the simulated lab, models trained on "
            f"{KNEE_RUNS} or more naive runs of 128 frames (half go-ahead, half speed-mismatch) "
            f"followed the leader nearly as long as on the most runs measured, and fewer were not "
            f"measured (benchmarks/results/runs_recorded.json); recording {KNEE_RUNS - self.runs} "
            f"more may help"
        )

    def short_runs(self) -> str | None:
        """Advice when the runs are shorter than any measured (median under
        ``SHORT_RUN_STEPS`` control steps), else None."""
        if not self.run_steps:
            return None
        median = int(np.median(self.run_steps))
        if median >= SHORT_RUN_STEPS:
            return None
        return (
            f"the runs are {median} control step{'s' if median != 1 else ''} long (the median); in the "
            f"simulated lab every model was measured on runs of {MEASURED_RUN_STEPS} steps, and runs "
            f"under {SHORT_RUN_STEPS} were not measured: record longer runs (each as the robot drifts "
            "away from the leader) if the model follows poorly"
        )

    def stops_short(self, start_frames: int = SelectionGrid.start_frames) -> str | None:
        """A warning when the value peaks past the first ``start_frames`` frames in most runs
        and the model's actions hold STOP, else None: the runs begin at the goal (Murphy's
        law), and a controller that can wait stops where the value peaks, short of it."""
        late = [frame for frame in self.peak_frames if frame >= start_frames]
        if not holds_stop(self.settings.actions) or 2 * len(late) <= len(self.peak_frames):
            return None
        median = sorted(self.peak_frames)[len(self.peak_frames) // 2]
        return (
            f"the value peaks at frame {median} of the logged runs (the median over "
            f"{len(self.peak_frames)}), not at their start, which the time order ranks first: a "
            f"controller that can STOP ({self.settings.actions} actions) stops where the value "
            "peaks, short of where the runs began. " + self._stop_advice()
        )

    def _stop_advice(self) -> str:
        """What :meth:`stops_short` advises: for a parked model, a larger C; else what docked."""
        if self._stop_from is not None:
            return (
                f"This model of a parked target waits only where the view scores as a docked one, yet "
                f"at C={self.settings.C:g} its value ranks later views higher: a larger --C (up to 1, "
                "or leave it open), or another --threshold"
            )
        return (
            "In the simulated docking task such models stall 0.9-1.7 m from the dock, and the paper's "
            "actions, which cannot stop, dock; for a parked target such as a dock try --parked, else "
            "--actions paper or another --threshold"
        )

    def summary(self) -> str:
        """One line on what was trained and how its settings were reached."""
        runs = f"{self.runs} trajector{'y' if self.runs == 1 else 'ies'}"
        if self.selection is None:
            return (
                f"trained DiVA on {runs} with no selection ({self.not_selected}): "
                f"{self.settings.describe()}{self._parked()}"
            )
        best = self.selection.best
        return (
            f"trained DiVA on {runs}; chosen from the logs alone (held-out displacement "
            f"accuracy {best.accuracy:.3f}): actions={self.selection.actions}, FAST threshold="
            f"{best.threshold}, C={best.C:g}, wrap={best.wrap}{self._parked()}"
        )

    @property
    def _stop_from(self) -> float | None:
        """The model's ``stop_from``: set for a parked target only."""
        return getattr(getattr(self.model, "controller", None), "stop_from", None)

    def _parked(self) -> str:
        """What the summary adds for a model of a parked target: its C and where it stops."""
        stop_from = self._stop_from
        if stop_from is None:
            return ""
        first, runs = sum(frame == 0 for frame in self.peak_frames), len(self.peak_frames)
        peaks = (
            "at which the value peaks at every run's first frame"
            if first == runs
            else f"at which the value peaks at the first frame of {first} of {runs} runs only"
        )
        return (
            f"; then, for a parked target (docking): the static transition model, C={self.settings.C:g}, "
            f"{peaks}, and STOP only from V={stop_from:.4g}, the lowest value of a first frame"
        )


def train_pipeline(
    runs: list[Run],
    request: TrainingRequest,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
) -> TrainedPipeline:
    """Fit the shipped pipeline on ``runs`` with what ``request`` fixed, the rest chosen
    from the runs alone (see the module's docstring). ``progress(1)`` is called after each
    threshold the selection scores; ``workers`` processes score them (the same scores)."""
    settings = request.given()
    if settings is None and len(runs) < 2:
        scales = request.scale_search
        settings = single_run_settings(request.actions, request.threshold, request.C, request.wrap, scales)
        trained = _fitted(runs, settings, request.grid(), ONE_RUN)
    elif settings is not None:
        trained = _fitted(runs, settings, request.grid(), ALL_GIVEN)
    else:
        selection = select_pipeline(runs, request.actions, request.grid(), progress, workers)
        best = selection.best
        chosen = best.settings(selection.actions)
        lengths = tuple(len(run) for run in runs)
        blind, peaks = selection.blind_share, selection.peak_frames
        trained = TrainedPipeline(selection.model, chosen, selection, None, len(runs), blind, peaks, lengths)
    return _for_target(trained, runs, request)


def _for_target(trained: TrainedPipeline, runs: list[Run], request: TrainingRequest) -> TrainedPipeline:
    """``trained``, or for a parked target (``request.parked``, or the runs' meta when it is
    None) and an action set with STOP, its settings refitted by :func:`fit_parked` (C raised
    only when the request left it open)."""
    parked = parked_target(runs) if request.parked is None else request.parked
    if not (parked and holds_stop(trained.settings.actions)):
        return trained
    Cs = PARKED_CS if request.C is None else (trained.settings.C,)
    model, settings, X = fit_parked(runs, trained.settings, request.grid(), Cs=Cs)
    peaks = value_peaks(model, X, [len(run) for run in runs])
    return replace(trained, model=model, settings=settings, peak_frames=peaks)


def _fitted(runs: list[Run], settings: Settings, grid: SelectionGrid, why: str) -> TrainedPipeline:
    model, X = fit_settings(runs, settings, grid)
    peaks = value_peaks(model, X, [len(run) for run in runs])
    lengths = tuple(len(run) for run in runs)
    return TrainedPipeline(model, settings, None, why, len(runs), keypointless_share(X), peaks, lengths)
