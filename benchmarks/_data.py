"""Shared benchmark data: real keypoint features from simulated go-ahead logs."""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arena.actions import Action
from arena.sim import Arena
from diva.method.features import KeypointGrid


def go_ahead_frames(trajectories: int, steps: int, seed: int = 0) -> list[np.ndarray]:
    """``trajectories`` go-ahead recordings of ``steps`` frames each (uint8 (T, 240, 320))."""
    arena = Arena(leader="go_ahead")
    out = []
    for k in range(trajectories):
        frame, _ = arena.reset(seed=seed + k)
        frames = [frame]
        for _ in range(steps - 1):
            frame, _ = arena.step(Action.AHEAD)
            frames.append(frame)
        out.append(np.stack(frames))
    return out


def go_ahead_features(trajectories: int, steps: int, seed: int = 0, features: KeypointGrid | None = None):
    """X (K*T, n_features) float32, y = -t, groups: DiVA's training data."""
    features = features or KeypointGrid()
    recs = go_ahead_frames(trajectories, steps, seed)
    X = np.concatenate([features.transform(r) for r in recs])
    y = np.tile(-np.arange(steps, dtype=np.float64), trajectories)
    groups = np.repeat(np.arange(trajectories), steps)
    return X, y, groups


def default_recording(folder, runs_per_protocol: int = 11, steps: int = 128, seed: int = 0) -> list:
    """``diva record``'s naive runs (go-ahead and speed-mismatch, ``runs_per_protocol``
    each), written to ``folder`` and read back as trajectories, go-ahead runs first."""
    from diva.experiments.recording import record_logs
    from diva.sources.read import read_trajectories

    record_logs(folder, runs_per_protocol, steps, seed=seed, protocol="both")
    return read_trajectories([folder])


def share_of_oracle(steps: list[int], oracle: list[int], seed: int = 0, resamples: int = 2000) -> dict:
    """mean(steps) / mean(oracle) over the same seeded episodes, with a 95 % paired
    bootstrap interval (episodes resampled together)."""
    steps, oracle = np.asarray(steps, dtype=np.float64), np.asarray(oracle, dtype=np.float64)
    if steps.shape != oracle.shape or not len(steps):
        raise ValueError("the policy and the Oracle need the same, non-empty episodes")
    if not oracle.mean() > 0:
        raise ValueError("the Oracle followed for no step: no share of it to give")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(steps), size=(resamples, len(steps)))
    ratios = steps[picks].mean(axis=1) / np.maximum(oracle[picks].mean(axis=1), 1e-12)
    lo, hi = np.percentile(ratios, [2.5, 97.5])
    return {"share": float(steps.mean() / oracle.mean()), "share_ci": [float(lo), float(hi)]}


@dataclass(frozen=True)
class EvaluationPlan:
    """What a benchmark of the shipped model was asked for: the report's path, the training
    request (a quick run fixes the threshold and C), episodes, workers, and whether quick."""

    out: Path
    request: object
    episodes: int
    workers: int
    quick: bool


def evaluation_plan(doc: str, name: str, quick_help: str) -> EvaluationPlan:
    """The command line of a benchmark that evaluates the shipped model: --episodes,
    --workers, --quick (``quick_help``), --out (default results/NAME.json; quick:
    runs/NAME_quick.json)."""
    from _provenance import RESULTS

    from diva.method.pipeline import TrainingRequest

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument("--out", help=f"report (default: results/{name}.json; --quick: runs/...)")
    args = parser.parse_args()
    default = Path("runs") / f"{name}_quick.json" if args.quick else RESULTS / f"{name}.json"
    request = TrainingRequest(threshold=120, C=1e-5) if args.quick else TrainingRequest()
    episodes = 2 if args.quick else args.episodes
    return EvaluationPlan(Path(args.out or default), request, episodes, args.workers, args.quick)


@dataclass(frozen=True)
class DiagnosisPlan:
    """What a diagnosis of the selected models was asked for: the report's path, the
    recording (runs of each protocol, frames of each), episodes and their time limit, the
    selection grid (a quick run fixes the threshold and C), and whether quick."""

    out: Path
    runs: int
    frames: int
    episodes: int
    max_steps: int
    grid: object
    quick: bool


def diagnosis_plan(doc: str, name: str) -> DiagnosisPlan:
    """The command line of a diagnosis of the selected models: --episodes, --quick (2 + 2
    runs of 16 frames, 2 episodes of 40 steps), --out (default results/NAME.json; quick:
    runs/NAME_quick.json)."""
    from _provenance import RESULTS

    from diva.experiments.protocol import EVAL_MAX_STEPS
    from diva.method.selection import SelectionGrid

    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--quick", action="store_true", help="2 + 2 runs of 16 frames, 2 short episodes")
    parser.add_argument("--out", type=Path, help=f"report (default: results/{name}.json)")
    args = parser.parse_args()
    if args.quick:
        out = args.out or Path("runs") / f"{name}_quick.json"
        return DiagnosisPlan(out, 2, 16, 2, 40, SelectionGrid(thresholds=(120,), Cs=(1e-5,)), True)
    out = args.out or RESULTS / f"{name}.json"
    return DiagnosisPlan(out, 11, 128, args.episodes, EVAL_MAX_STEPS, SelectionGrid(), False)


def shipped_model(plan: EvaluationPlan):
    """The shipped pipeline trained on the default recording (quick: 2 + 2 runs of 16 frames),
    as :func:`diva.method.pipeline.train_pipeline` returns it."""
    from diva.method.pipeline import train_pipeline

    runs, steps = (2, 16) if plan.quick else (11, 128)
    with tempfile.TemporaryDirectory() as tmp:
        return train_pipeline(default_recording(Path(tmp) / "logs", runs, steps), plan.request)
