"""Choosing the pipeline's settings from recorded logs alone.

Leave-one-out Kendall tau asks how well V orders a held-out run in time. In a room
that the follower drives through, the background orders a run well too, so tau
rewards a V that looks at the room rather than at the leader, and it falls as the
features focus on the leader while control improves (the selection study, docs/results.md).
Control needs something else: that V, through the controller, prefers the view the
robot had at the start of a run, when it was placed in the ideal pose, to that view
displaced by what the robot's actions undo.

**Displacement accuracy.** For each held-out run (grouped, interleaved folds), its
first ``start_frames`` views are taken as ideal (Murphy's law: every later state is
worse). Each is displaced as a mistake would displace it: shifted by one, one and a
half or two turn steps either way (the entering columns empty); seen nearer (the grid
zoomed by 1.5 or 2: a keypoint seen nearer is still one keypoint); seen farther (the
frame downscaled by 1.5 or 2 and its keypoints detected anew: a detector loses the
corners that become too small); seen nearer by 1.5 or 2, or farther by 1.5, and shifted
by one step.
The candidate's controller (its features, value, transition model and scale search)
then decides on each displaced view. It is right when it picks what undoes the
displacement: the opposite turn for a shift (also when nearer or farther), STOP for a
nearer view, AHEAD for a farther one, and AHEAD or STOP for the view as it was. The
criterion is the accuracy averaged over these 17 classes. The classes are the same for
every action set, so the sets compete on one scale: a set without STOP cannot undo a
view seen too near. The criterion reads frames and their time order only: no reward,
no ground truth, no evaluation episode.

:func:`select_pipeline` scores every candidate of a :class:`SelectionGrid` (FAST
threshold x C x wrap, and the scale search for the paper's actions) for every action
set, takes the value (threshold, C) of the best of all, the best controller options of
each set for it, and the action set asked for (or with "auto" the best), and fits it on
all runs.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from arena.actions import ACTION_SETS, Action
from diva.errors import LogError
from diva.method.controller import DivaController
from diva.method.features import BLOCKS, KeypointGrid, KeypointTable
from diva.method.model import ValueModel
from diva.method.pair_sums import kendall_tau
from diva.method.ranking import RankSVM
from diva.method.settings import ControllerSettings, holds_stop
from diva.method.training_data import Run, ranked_states, training_set
from diva.method.transition import TransitionModel, grid_columns, shift, zoom

# The looming of one forward step, used by the shipped transition model: an object at
# the naive runs' start distance (0.7 m from the camera in the simulated protocol) seen
# after the follower advances 0.06 m (0.12 m/s for 0.5 s): 0.7 / 0.64.
DEFAULT_SCALE = 1.1
# In the naive runs the leader drives on (at the follower's speed in the go-ahead runs):
# relative to it, driving AHEAD keeps the view and STOP lets it recede (TransitionModel's
# target="moving"). A static world (this project's model, not the paper's) puts the same
# relative zoom on AHEAD instead.
DEFAULT_TARGET = "moving"
SCALE_SEARCH = (1.0, 0.7, 0.5)  # the scale search tried for action sets without STOP
SHIFT_STEPS = (1.0, 1.5, 2.0)  # displacements by this many turn steps, either way
NEAR_FACTORS = (1.5, 2.0)  # "seen nearer": the start view's grid zoomed by these
FAR_FACTORS = (1.5, 2.0)  # "seen farther": the start frame downscaled by these
Views = list[tuple[str, np.ndarray, tuple[Action, ...]]]
MAX_C = 1e12  # beyond, the squared hinge's C overflows the solver's arithmetic


@dataclass(frozen=True)
class SelectionGrid:
    """The candidates and the criterion's settings.

    thresholds: detector thresholds to try; Cs: RankSVM C values (fitted in increasing
    order, warm-started); wraps: the transition model's wrap options; searches: the
    scale-search options, tried for action sets without STOP (``(1.0,)``: none);
    detector, block: the keypoint detector ("fast" or "orb", whose thresholds these are)
    and the block size d, both fixed; delta_px, scale: the transition model's turn shift
    and forward looming; target: what the leader does meanwhile in the fitted models'
    transition model (the criterion scores every candidate in a still scene, "static");
    folds: grouped folds over runs; start_frames: the first views
    of each run taken as ideal.
    """

    thresholds: tuple[int, ...] = (20, 40, 60, 80, 100, 120, 140, 160, 200)
    Cs: tuple[float, ...] = (1e-7, 1e-6, 1e-5, 1e-4)
    wraps: tuple[bool, ...] = (True, False)
    searches: tuple[tuple[float, ...], ...] = ((1.0,), SCALE_SEARCH)
    detector: str = "fast"
    block: int = 4
    delta_px: int = 64
    scale: float = DEFAULT_SCALE
    target: str = DEFAULT_TARGET
    folds: int = 5
    start_frames: int = 3

    def __post_init__(self) -> None:
        for name in ("thresholds", "Cs", "wraps", "searches"):
            if not (isinstance(getattr(self, name), tuple) and getattr(self, name)):
                raise ValueError(f"SelectionGrid.{name} must be a non-empty tuple")
        for t in self.thresholds:
            if not (isinstance(t, (int, np.integer)) and 1 <= t <= 255):
                raise ValueError(f"SelectionGrid.thresholds: {t!r} is not an integer in [1, 255]")
        for C in self.Cs:
            if not (isinstance(C, (int, float)) and math.isfinite(C) and C > 0):
                raise ValueError(f"SelectionGrid.Cs: {C!r} is not a positive number")
        for scales in self.searches:
            try:
                ControllerSettings(scales=scales)
            except ValueError as exc:
                raise ValueError(f"SelectionGrid.searches: {exc}") from None
        if self.detector not in ("fast", "orb"):
            raise ValueError(
                f"SelectionGrid.detector must be 'fast' or 'orb' (thresholded), got {self.detector!r}"
            )
        if self.block not in BLOCKS:
            raise ValueError(f"SelectionGrid.block must be one of {BLOCKS}, got {self.block!r}")
        TransitionModel(self.delta_px, True, self.scale, target=self.target)  # validates them
        grid_columns(self.delta_px, self.block)
        for name in ("folds", "start_frames"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"SelectionGrid.{name} must be an integer >= 1")
        if self.folds < 2:
            raise ValueError("SelectionGrid.folds must be >= 2 (a held-out fold needs others to train on)")

    def searches_for(self, actions: str) -> tuple[tuple[float, ...], ...]:
        """The scale searches an action set is tried with: none with STOP."""
        return ((1.0,),) if holds_stop(actions) else self.searches


@dataclass(frozen=True)
class Candidate:
    """One scored candidate: its settings, the criterion and the held-out tau."""

    threshold: int
    C: float
    wrap: bool
    scales: tuple[float, ...]
    accuracy: float
    class_accuracy: dict[str, float]
    tau: float

    def key(self) -> tuple:
        return (self.threshold, self.C, self.wrap, self.scales)

    def settings(self, actions: str) -> Settings:
        """This candidate's settings for the action set ``actions``."""
        return Settings(actions, self.threshold, self.C, self.wrap, self.scales)

    def as_dict(self) -> dict:
        return {
            "threshold": self.threshold,
            "C": self.C,
            "wrap": self.wrap,
            "scales": list(self.scales),
            "accuracy": self.accuracy,
            "class_accuracy": dict(self.class_accuracy),
            "tau": self.tau,
        }


@dataclass
class PipelineSelection:
    """What :func:`select_pipeline` found: the chosen action set, every scored candidate
    (by action set, in grid order), the best, the model fitted with it on all runs, and
    the share of the runs' frames in which its features find no keypoint, and the frame at
    which its value peaks in each run (:func:`value_peaks`)."""

    actions: str
    grid: SelectionGrid
    candidates: dict[str, list[Candidate]]
    best: Candidate
    model: ValueModel
    blind_share: float = 0.0
    peak_frames: tuple[int, ...] = ()

    def best_of(self, actions: str) -> Candidate:
        """The best candidate of one action set for the chosen value (its threshold and C):
        the best wrap and scale search for them (the first of equals, in grid order)."""
        value = (self.best.threshold, self.best.C)
        return max(
            (c for c in self.candidates[actions] if (c.threshold, c.C) == value), key=lambda c: c.accuracy
        )

    def as_dict(self) -> dict:
        return {
            "criterion": "held-out displacement accuracy, balanced over classes",
            "actions": self.actions,
            "folds": self.grid.folds,
            "start_frames": self.grid.start_frames,
            "scale": self.grid.scale,
            "target": self.grid.target,
            "best": self.best.as_dict(),
            "candidates": {name: [c.as_dict() for c in cands] for name, cands in self.candidates.items()},
        }


def displaced_views(frames: np.ndarray, features: KeypointGrid, delta_px: int) -> Views:
    """The criterion's displaced views of ideal ``frames`` (n, 240, 320): (class name,
    grids (n, h, w), the actions that undo the displacement), in a fixed order."""
    grids = np.stack([features(f) for f in frames]).astype(np.float64)
    nearer = {k: np.stack([zoom(g, k) for g in grids]) for k in NEAR_FACTORS}
    farther = {
        k: np.stack([features.farther(f, 1 / k) for f in frames]).astype(np.float64) for k in FAR_FACTORS
    }

    def shifted(views: np.ndarray, steps: float, sign: int) -> np.ndarray:
        columns = max(1, round(steps * delta_px / features.block))
        return np.stack([shift(g, sign * columns, wrap=False) for g in views])

    # content moved left (a positive shift): the leader is left of centre, and LEFT undoes
    # the shift, as does SPIN_LEFT (the turn in place); the classes "far x.." test closing in
    left, right = (Action.LEFT, Action.SPIN_LEFT), (Action.RIGHT, Action.SPIN_RIGHT)
    out: Views = [("centred", grids, (Action.AHEAD, Action.STOP))]
    for steps in SHIFT_STEPS:
        out += [
            (f"left {steps:g}", shifted(grids, steps, 1), left),
            (f"right {steps:g}", shifted(grids, steps, -1), right),
        ]
    out += [(f"near x{k:g}", views, (Action.STOP,)) for k, views in nearer.items()]
    out += [(f"far x{k:g}", views, (Action.AHEAD,)) for k, views in farther.items()]
    for name, views in (
        *((f"near x{k:g}", nearer[k]) for k in NEAR_FACTORS),
        (f"far x{FAR_FACTORS[0]:g}", farther[FAR_FACTORS[0]]),
    ):
        out += [
            (f"{name} left 1", shifted(views, 1.0, 1), left),
            (f"{name} right 1", shifted(views, 1.0, -1), right),
        ]
    return out


class StackedViews:
    """Displaced views (from :func:`displaced_views`) stacked once into one matrix, for the
    controller to decide on them all in one product; iterating gives back the (class name,
    grids (n, h, w), the actions that undo it) of each class, in order."""

    def __init__(self, views: Views) -> None:
        self.names = [name for name, _, _ in views]
        self.correct = [np.asarray(correct) for _, _, correct in views]
        self.shapes = [grids.shape for _, grids, _ in views]
        flat = [
            np.asarray(grids, dtype=np.float64).reshape(len(grids), int(np.prod(np.shape(grids)[1:])))
            for _, grids, _ in views
        ]
        self.sparse = sp.csr_matrix(np.concatenate(flat))  # (n views, n_features), for one product
        self.bounds = np.cumsum([0] + [len(f) for f in flat])
        # (n views, Action values) bool: the actions that undo each view's displacement
        undoes = np.zeros((self.sparse.shape[0], max(int(a) for a in Action) + 1), dtype=bool)
        for c, correct in enumerate(self.correct):
            undoes[self.bounds[c] : self.bounds[c + 1], correct.astype(int)] = True
        self.undoes = undoes

    @classmethod
    def of_runs(cls, per_run: list[Views]) -> StackedViews:
        """The displaced views of several runs (each from :func:`displaced_views`), class by
        class, stacked."""
        return cls(
            [
                (name, np.concatenate([views[c][1] for views in per_run]), correct)
                for c, (name, _, correct) in enumerate(per_run[0])
            ]
        )

    def __iter__(self):
        for c, name in enumerate(self.names):
            grids = self.sparse[self.bounds[c] : self.bounds[c + 1]].toarray().reshape(self.shapes[c])
            yield name, grids, tuple(self.correct[c].tolist())

    def __len__(self) -> int:
        return len(self.names)


def displacement_accuracy(
    controller: DivaController, views: Views | StackedViews
) -> tuple[float, dict[str, float]]:
    """The controller's balanced accuracy at undoing the displaced ``views`` (from
    :func:`displaced_views`, or those stacked), and its accuracy per class."""
    stacked = views if isinstance(views, StackedViews) else StackedViews(views)
    chosen = controller.decide_views(stacked.sparse)
    right = stacked.undoes[np.arange(len(chosen)), chosen]
    sizes = np.diff(stacked.bounds)
    hits = np.bincount(np.repeat(np.arange(len(sizes)), sizes), weights=right, minlength=len(sizes))
    with np.errstate(invalid="ignore"):  # a class without views: NaN, as a mean of nothing
        shares = hits / sizes
    per_class = {name: float(v) for name, v in zip(stacked.names, shares, strict=True)}
    return float(np.mean(list(per_class.values()))), per_class


def fold_of_runs(n_runs: int, folds: int) -> np.ndarray:
    """Run i goes to fold i mod folds (interleaved, so that each fold mixes the protocols)."""
    return np.arange(n_runs) % min(folds, n_runs)


def select_pipeline(
    trajectories: list[Run],
    actions: str = "auto",
    grid: SelectionGrid | None = None,
    progress: Callable[[int], None] | None = None,
    workers: int = 1,
) -> PipelineSelection:
    """Score every candidate of ``grid``, for every action set, by held-out displacement
    accuracy, and fit the chosen one on all ``trajectories``.

    The value (the detector threshold and C) is the one of the best candidate of all: V
    does not depend on the actions, and the speed set's classes test more of it (how it
    orders distance). For it, each action set takes its best wrap and scale search; then
    ``actions`` is that set, or with "auto" the set whose candidate scores best. Ties go
    to the earlier set, then to the earlier candidate in grid order. ``progress(1)`` is
    called after each threshold. ``workers`` > 1 scores the thresholds in that many forked
    processes (:func:`scored_in_processes`), with the same scores."""
    grid = grid or SelectionGrid()
    if actions != "auto":
        holds_stop(actions)  # refuses an unknown set, naming it
    sets = tuple(ACTION_SETS)
    if len(trajectories) < 2:
        raise LogError("selection needs at least two runs (a held-out run and one to train on)")
    short = [i for i, t in enumerate(trajectories) if len(t) < 2]
    if short:
        raise LogError(f"run {short[0]} has fewer than two frames: it gives no pair to rank")
    scored, data, y, groups = _score_grid(trajectories, grid, sets, progress, workers)
    value = max((c for cands in scored.values() for c in cands), key=lambda c: c.accuracy)  # keeps the first
    at_value = {
        name: max(
            (c for c in cands if (c.threshold, c.C) == (value.threshold, value.C)), key=lambda c: c.accuracy
        )
        for name, cands in scored.items()
    }
    chosen = max(at_value, key=lambda name: at_value[name].accuracy) if actions == "auto" else actions
    best = at_value[chosen]
    settings = best.settings(chosen)
    model, X = fit_settings(trajectories, settings, grid, (data[best.threshold], y, groups))
    peaks = value_peaks(model, X, [len(t) for t in trajectories])
    return PipelineSelection(chosen, grid, scored, best, model, keypointless_share(X), peaks)


def _score_grid(
    trajectories: list[Run], grid: SelectionGrid, sets: tuple[str, ...], progress, workers: int = 1
):
    """Every candidate of ``grid`` scored, by action set in grid order; each threshold's
    training features X (float64 CSR (N, n_features), by threshold); y and groups. FAST's
    keypoints are found once beforehand (:class:`KeypointTable`); the thresholds are then
    scored one after the other, or in ``workers`` processes, BLAS held to one thread, so
    that the scores do not depend on the machine's threads. Threads do not pay here: the
    work is thousands of short steps that take Python's lock back (measured on the default
    recording, 2 cores: 4.4-5.4 s of wall for the selection in one thread, 6.2-6.3 s in two)."""
    from threadpoolctl import threadpool_limits

    fold = fold_of_runs(len(trajectories), grid.folds)
    starts = [t.frames[: grid.start_frames] for t in trajectories]
    table = _keypoint_table(trajectories, grid)
    y, groups = ranked_states([len(t) for t in trajectories])

    def score(threshold: int):
        features = KeypointGrid(grid.detector, grid.block, threshold)
        X = table.counts(threshold) if table is not None else training_set(trajectories, features)[0]
        X = sp.csr_matrix(X, dtype=np.float64)
        views = [displaced_views(frames, features, grid.delta_px) for frames in starts]
        return X, _score_threshold(X, y, groups, fold, views, features, sets, grid)

    scored: dict[str, list[Candidate]] = {name: [] for name in sets}
    data = {}
    thresholds = [int(t) for t in grid.thresholds]
    with threadpool_limits(1, user_api="blas"):
        for threshold, (X, scores) in zip(
            thresholds, scored_in_processes(score, thresholds, workers), strict=True
        ):
            data[threshold] = X
            for (name, C, wrap, scales), values in scores:
                scored[name].append(Candidate(threshold, C, wrap, scales, *values))
            if progress:
                progress(1)
    return scored, data, y, groups


_FORKED_TASK: Callable | None = None  # what the forked processes of scored_in_processes call


def scored_in_processes(task: Callable, items: list, workers: int):
    """``task(item)`` for each of ``items``, in order, as they come: in this process, or
    with ``workers`` > 1 (and more than one item) in that many processes forked from this
    one, which inherit ``task`` and what it holds (the keypoint table, the runs' views)
    instead of receiving it pickled. Only the results travel back. Off Linux (macOS's
    system libraries are not safe to fork, Windows cannot), or with ``workers`` 1, in this
    process. Not re-entrant: a task must not call it again."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    forkable = sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
    if workers <= 1 or len(items) < 2 or not forkable:
        yield from map(task, items)
        return
    global _FORKED_TASK
    _FORKED_TASK = task
    try:
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(min(workers, len(items)), mp_context=context) as pool:
            yield from pool.map(_forked_task, items)
    finally:
        _FORKED_TASK = None


def _forked_task(item):
    return _FORKED_TASK(item)


def _keypoint_table(trajectories: list[Run], grid: SelectionGrid) -> KeypointTable | None:
    """FAST's keypoints of every run, found once for all the grid's thresholds (None for
    another detector, which is run at each threshold)."""
    if grid.detector != "fast":
        return None
    return KeypointTable([t.frames for t in trajectories], grid.block, min(int(t) for t in grid.thresholds))


def fit_candidate(
    trajectories: list[Run],
    candidate: Candidate,
    actions: str,
    grid: SelectionGrid,
    data: tuple | None = None,
) -> ValueModel:
    """The model of ``candidate`` for ``actions``, fitted on all ``trajectories``; ``data``
    is their ``training_set`` for the candidate's features when already at hand."""
    settings = candidate.settings(actions)
    return fit_settings(trajectories, settings, grid, data)[0]


@dataclass(frozen=True)
class Settings:
    """Every setting the selection chooses: the action set, the FAST threshold, RankSVM's C,
    the transition model's wrap and the scale search (``(1.0,)``: none)."""

    actions: str
    threshold: int
    C: float
    wrap: bool
    scales: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        holds_stop(self.actions)  # refuses an unknown set, naming it
        KeypointGrid("fast", 4, self.threshold)  # validates the threshold
        if not (isinstance(self.C, (int, float)) and math.isfinite(self.C) and 0 < self.C <= MAX_C):
            raise ValueError(f"C must be a number in (0, {MAX_C:g}], got {self.C!r}")
        ControllerSettings(actions=self.actions, scales=self.scales)  # refuses a search with STOP

    def describe(self) -> str:
        search = "" if holds_stop(self.actions) else f", scale search={self.scales != (1.0,)}"
        return (
            f"actions={self.actions}, FAST threshold={self.threshold}, C={self.C:g}, wrap={self.wrap}{search}"
        )


# What one run trains with when settings are left open: nothing can be held out, so each
# takes the value the selection chooses most often (benchmarks/results/selection_study.json,
# naive_protocols.json, docs/results/results.json: FAST threshold 120 and C = 1e-7 in every
# shipped choice; no wrap for the speed set, wrap and the scale search for the paper's set,
# as the study chose for each). Every selection of all three sets chose the spin set (the
# study's, docs/results/results.json, with no wrap, and all six of
# benchmarks/results/runs_recorded.json), so one run trains the spin set.
SINGLE_RUN = {"actions": "spin", "threshold": 120, "C": 1e-7}
SINGLE_RUN_CONTROLLER = {"speed": (False, (1.0,)), "spin": (False, (1.0,)), "paper": (True, SCALE_SEARCH)}


def single_run_settings(
    actions: str | None, threshold: int | None, C: float | None, wrap: bool | None, search: bool | None
) -> Settings:
    """The settings of one run: those given, and :data:`SINGLE_RUN` for the others."""
    actions = actions if actions not in (None, "auto") else SINGLE_RUN["actions"]
    default_wrap, default_scales = SINGLE_RUN_CONTROLLER[actions]
    scales = default_scales if search is None else (SCALE_SEARCH if search else (1.0,))
    return Settings(
        actions,
        SINGLE_RUN["threshold"] if threshold is None else threshold,
        SINGLE_RUN["C"] if C is None else C,
        default_wrap if wrap is None else bool(wrap),
        scales,
    )


def fit_settings(
    trajectories: list[Run], settings: Settings, grid: SelectionGrid, data: tuple | None = None
) -> tuple[ValueModel, np.ndarray | sp.csr_matrix]:
    """The model of ``settings`` fitted on all ``trajectories`` (no selection, no criterion),
    and its training features X (N, n_features; dense, or the CSR of ``data``); ``data``
    is their ``training_set`` for the settings' features when already at hand. ``grid``
    gives the detector, the block and the transition model's shift and looming."""
    features = KeypointGrid(grid.detector, grid.block, settings.threshold)
    X, y, groups = data if data is not None else training_set(trajectories, features)
    estimator = RankSVM(C=settings.C).fit(sp.csr_matrix(X, dtype=np.float64), y, groups)
    controller = controller_settings(settings.actions, settings.wrap, settings.scales, grid)
    return ValueModel(features, estimator, controller), X


def value_peaks(model: ValueModel, X, lengths: list[int]) -> tuple[int, ...]:
    """The frame (0 = the first) at which ``model``'s value is highest in each run, the
    first of ties: X (N, n_features), dense or CSR, the runs' features stacked in order,
    ``lengths`` their numbers of frames. By Murphy's law it is the first frame."""
    values = np.asarray(X @ model.weights, dtype=np.float64).ravel()
    ends = np.cumsum(lengths)
    return tuple(int(np.argmax(values[end - n : end])) for n, end in zip(lengths, ends, strict=True))


def keypointless_share(X) -> float:
    """The share of rows of a feature matrix (N, n_features) with no keypoint at all."""
    X = sp.csr_matrix(X)
    return float(np.mean(np.diff(X.indptr) == 0)) if X.shape[0] else 0.0


# What the criterion meant in the simulated lab: benchmarks/selection_study.py scored every
# candidate of the grid on 22 naive runs and ran it for 100 Braitenberg episodes (seeds
# 10000..); tests/test_selection.py checks these figures against
# benchmarks/results/selection_study.json and docs/results/results.json.
ACCURACY_BANDS = ((0.0, 0.5, 34.3), (0.5, 0.7, 82.4), (0.7, 0.85, 104.6), (0.85, 1.0, 117.6))
LAB_GO_AHEAD_STEPS = 35.6  # driving straight ahead, on the same seeds
LAB_CHOSEN = {"spin": (0.943, 235.5), "speed": (0.931, 199.9), "paper": (0.882, 121.9)}  # (accuracy, steps)


def explain_accuracy(accuracy: float, actions: str) -> str:
    """What a held-out displacement accuracy meant in the simulated lab, in two lines."""
    bands = "; ".join(f"{lo:g}-{hi:g}: {steps:.0f}" for lo, hi, steps in ACCURACY_BANDS)
    band = next((b for b in ACCURACY_BANDS if b[0] <= accuracy < b[1]), ACCURACY_BANDS[-1])
    studied = actions if actions in LAB_CHOSEN else "spin"
    chosen_accuracy, chosen_steps = LAB_CHOSEN[studied]
    return (
        f"held-out displacement accuracy {accuracy:.3f}: the share of displaced start views (shifted, "
        "nearer, farther) that the controller undoes.\n"
        f"In the simulated lab, settings scoring {band[0]:g}-{band[1]:g} followed a leader for a median of "
        f"{band[2]:.0f} steps (by score, {bands}; driving straight ahead: {LAB_GO_AHEAD_STEPS:.0f}); the "
        f"selection's {studied} choice scored {chosen_accuracy:.2f} and followed {chosen_steps:.0f}."
    )


def controller_settings(
    actions: str, wrap: bool, scales: tuple[float, ...], grid: SelectionGrid, target: str | None = None
) -> ControllerSettings:
    """The controller of a candidate: forward mode, no margin, and a transition model that
    looms only where it decides something (with STOP: AHEAD's view against STOP's, one
    step's looming apart). ``target`` (default ``grid.target``, the fitted model's) says
    which of them keeps the view; the criterion passes "static": its displaced views are
    still frames, in which nothing drives on."""
    if holds_stop(actions):
        target = grid.target if target is None else target
        transition = TransitionModel(grid.delta_px, bool(wrap), grid.scale, target=target)
    else:  # no zoom at all: a moving and a static target are the same
        transition = TransitionModel(grid.delta_px, bool(wrap), 1.0)
    return ControllerSettings(
        actions=actions, mode="forward", margin=0.0, transition=transition, scales=scales
    )


def _score_threshold(X, y, groups, fold_of_run, views, features, sets, grid) -> list[tuple[tuple, tuple]]:
    """[((action set, C, wrap, scales), (accuracy, class accuracies, mean held-out tau))] in
    grid order, for one feature setting; ``views`` holds each run's displaced views. The
    fits are shared by the action sets and the controller options."""
    options = [
        (name, wrap, scales) for name in sets for wrap in grid.wraps for scales in grid.searches_for(name)
    ]
    per_fold: dict[tuple, list[dict[str, float]]] = {}
    taus: dict[float, list[float]] = {}
    counts: list[int] = []
    folds = fold_of_run[groups]
    for k in np.unique(fold_of_run):
        train, held = folds != k, folds == k
        held_runs = np.flatnonzero(fold_of_run == k)
        held_views = StackedViews.of_runs([views[i] for i in held_runs])
        counts.append(held_views.shapes[0][0])
        estimator = RankSVM(warm_start=True)
        for C in sorted(grid.Cs):
            estimator.set_params(C=C).fit(X[train], y[train], groups[train])
            taus.setdefault(C, []).extend(_taus(X[held] @ estimator.coef_, y[held], groups[held]))
            for name, wrap, scales in options:
                controller = controller_settings(name, wrap, scales, grid, target="static")
                model = ValueModel(features, estimator, controller)
                classes = displacement_accuracy(DivaController(model), held_views)[1]
                per_fold.setdefault((name, C, wrap, scales), []).append(classes)
    weights = np.asarray(counts, dtype=np.float64) / sum(counts)
    out = []
    for name, wrap, scales in options:
        for C in grid.Cs:
            folds_classes = per_fold[(name, C, wrap, scales)]
            classes = {
                cls: float(sum(w * f[cls] for w, f in zip(weights, folds_classes, strict=True)))
                for cls in folds_classes[0]
            }
            out.append(
                (
                    (name, C, wrap, scales),
                    (float(np.mean(list(classes.values()))), classes, _mean_tau(taus[C])),
                )
            )
    return out


def _mean_tau(taus: list[float]) -> float:
    """The mean of the defined taus (a run whose V is constant has none), NaN if none is."""
    defined = [t for t in taus if np.isfinite(t)]
    return float(np.mean(defined)) if defined else float("nan")


def _taus(values: np.ndarray, y: np.ndarray, groups: np.ndarray) -> list[float]:
    return [float(kendall_tau(values[groups == g], y[groups == g])) for g in np.unique(groups)]
