"""Training DiVA, NOISY-DiVA and REG-DiVA from logs, and the leave-one-out analysis (§4.5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from arena.actions import Action
from diva.method.controller import DivaController
from diva.method.features import FRAME_SHAPE, KeypointGrid
from diva.method.model import ValueModel
from diva.method.pair_sums import kendall_tau
from diva.method.ranking import RankSVM, RegressionValue, Selection, select_regularization
from diva.method.training_data import training_set
from diva.sources.trajectory import STEP_SECONDS, LogError, Trajectory

METHODS = ("diva", "reg")
C_GRID = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3)
ALPHA_GRID = (1e2, 1e3, 1e4, 1e5, 1e6, 1e7)


def make_estimator(method: str, value: float | None = None):
    if method == "diva":
        return RankSVM() if value is None else RankSVM(C=value)
    if method == "reg":
        return RegressionValue() if value is None else RegressionValue(alpha=value)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def prepend_irrelevant(trajectory: Trajectory, irrelevant: np.ndarray) -> Trajectory:
    """NOISY-DiVA (§4.4): put irrelevant frames (walls, the experimenter's feet) first.

    ``irrelevant``: uint8 (K, 240, 320), recorded before the follower really
    starts to follow. They take the earliest, best ranks, so they are noise for
    the learner. Actions are AHEAD; ground truth, where known, says not visible.
    """
    irrelevant = np.asarray(irrelevant)
    if irrelevant.ndim != 3 or irrelevant.shape[1:] != FRAME_SHAPE or irrelevant.dtype != np.uint8:
        raise LogError(
            f"irrelevant frames must be uint8 (K, 240, 320), got {irrelevant.dtype} {irrelevant.shape}"
        )
    k = len(irrelevant)
    truth = None
    if trajectory.truth is not None:
        pad = {
            "visible": False,
            "bearing": np.nan,
            "distance": np.nan,
            "gt_action": int(Action.AHEAD),
        }
        truth = {c: np.concatenate([np.full(k, pad[c]), v]) for c, v in trajectory.truth.items()}
    times = np.concatenate([trajectory.times[0] + (np.arange(k) - k) * STEP_SECONDS, trajectory.times])
    meta = {**trajectory.meta, "noisy_prefix": k}
    return Trajectory(
        np.concatenate([irrelevant, trajectory.frames]),
        np.concatenate([np.zeros(k, dtype=int), trajectory.actions]),
        times,
        truth,
        meta,
    )


def add_noise(trajectories: list[Trajectory], irrelevant: np.ndarray) -> list[Trajectory]:
    """NOISY-DiVA: split the irrelevant frames evenly and put them first in each trajectory."""
    parts = np.array_split(irrelevant, len(trajectories))
    return [prepend_irrelevant(t, p) for t, p in zip(trajectories, parts, strict=True)]


@dataclass
class Trained:
    model: ValueModel
    selection: Selection | None
    param: str
    value: float


def train(
    trajectories: list[Trajectory],
    method: str = "diva",
    features: KeypointGrid | None = None,
    value: float | None = None,
    grid: tuple[float, ...] | None = None,
) -> Trained:
    """Fit a value model; C (or alpha) is chosen by leave-one-trajectory-out Kendall tau
    unless ``value`` is given."""
    features = features or KeypointGrid()
    X, y, groups = training_set(trajectories, features)
    X = sp.csr_matrix(X, dtype=np.float64)  # keypoint counts are ~99 % zeros
    if X.nnz == 0:
        raise LogError(
            f"the runs' {len(X.indptr) - 1} frames hold no {features.detector} keypoint at threshold "
            f"{features.threshold}: there is nothing to learn (lower --threshold, or check the frames)"
        )
    param = "C" if method == "diva" else "alpha"
    selection = None
    if value is None:
        grid = grid or (C_GRID if method == "diva" else ALPHA_GRID)
        selection = select_regularization(make_estimator(method), X, y, groups, grid, param)
        value = selection.best
    estimator = make_estimator(method, value).fit(X, y, groups)
    return Trained(ValueModel(features, estimator), selection, param, float(value))


def replay(
    model: ValueModel, trajectory: Trajectory, mode: str | None = None, margin: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Run the model's controller offline over a trajectory's frames (``mode`` and
    ``margin`` override its settings): actions (T,) and values (T, n_actions)."""
    controller = DivaController(model, mode=mode, margin=margin)
    actions, values = [], []
    for frame in trajectory.frames:
        actions.append(int(controller.act(frame)))
        values.append(controller.last_values.copy())
    return np.array(actions), np.array(values)


def leave_one_out(
    trajectories: list[Trajectory],
    method: str,
    value: float,
    features: KeypointGrid,
    modes: tuple[str, ...] = ("forward", "delayed"),
    eval_trajectories=None,
) -> dict:
    """Fig. 4 and 5: for each trajectory i, a model trained on the others, evaluated on i.

    ``eval_trajectories`` (same length) are what the held-out model is run on; by
    default the training ones (NOISY-DiVA evaluates on the clean ones). Returns the
    value curves, Kendall tau per trajectory, and per mode the actions and the accuracy
    against the ground truth on frames where the leader is visible.
    """
    eval_trajectories = eval_trajectories or trajectories
    X, y, groups = training_set(trajectories, features)
    X = sp.csr_matrix(X, dtype=np.float64)
    out: dict = {
        "values": [],
        "tau": [],
        "policy": {m: [] for m in modes},
        "accuracy": {m: [] for m in modes},
        "gt_action": [],
        "visible": [],
        "ahead_accuracy": [],
    }
    for i, held in enumerate(eval_trajectories):
        train_rows = groups != i
        est = make_estimator(method, value).fit(X[train_rows], y[train_rows], groups[train_rows])
        model = ValueModel(features, est)
        v = model.values(held.frames)
        out["values"].append(v.tolist())
        out["tau"].append(kendall_tau(v, -np.arange(len(v))))
        truth = held.truth or {}
        visible = np.asarray(truth.get("visible", np.zeros(len(held), bool)), dtype=bool)
        gt = np.asarray(truth.get("gt_action", np.full(len(held), -1)), dtype=int)
        out["gt_action"].append(gt.tolist())
        out["visible"].append(visible.tolist())
        out["ahead_accuracy"].append(float((gt[visible] == Action.AHEAD).mean()) if visible.any() else None)
        for mode in modes:
            actions, _ = replay(model, held, mode, margin=0.0)
            out["policy"][mode].append(actions.tolist())
            acc = float((actions[visible] == gt[visible]).mean()) if visible.any() else None
            out["accuracy"][mode].append(acc)
    return out


def weight_regions(weights: np.ndarray) -> dict:
    """Where |w| lies: shares of the total in a 3 x 3 grid of image regions (rows: upper,
    middle, lower thirds; columns: left, centre, right thirds), and for the paper's
    reading (§4.5, Fig. 6) the upper two thirds' centre column against the periphery."""
    a = np.abs(np.asarray(weights, dtype=np.float64))
    total = a.sum() or 1.0
    rows = np.array_split(np.arange(a.shape[0]), 3)
    cols = np.array_split(np.arange(a.shape[1]), 3)
    grid = [[float(a[np.ix_(r, c)].sum() / total) for c in cols] for r in rows]
    upper_central = a[: 2 * a.shape[0] // 3, cols[1][0] : cols[1][-1] + 1].sum() / total
    area = (2 * a.shape[0] // 3) * len(cols[1]) / a.size
    return {
        "grid_shares": grid,
        "upper_central_share": float(upper_central),
        "upper_central_area": float(area),
        "upper_central_density_ratio": (
            float((upper_central / area) / ((1 - upper_central) / (1 - area)))
            if upper_central < 1
            else np.inf
        ),
        "lower_third_share": float(sum(grid[2])),
    }
