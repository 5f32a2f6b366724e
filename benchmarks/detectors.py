"""The paper's detector beside FAST: SURF's fast-Hessian and FAST in the paper's pipeline.

The paper counted SURF keypoints; the shipped features count FAST corners. On the
paper's 11 x 128 go-ahead logs, each detector goes through the paper's pipeline (its
default threshold, C by leave-one-out tau, the paper's controller), and is reported:

* offline, leave one trajectory out: Kendall tau of V against -t and the forward
  controller's accuracy against the ground truth on visible frames;
* online: follow steps over the same seeded episodes as every other table;
* keypoints per frame and the feature time per frame, as a ratio to FAST's in the same run:
  the median over 5 repeats that time the detectors in turns on the same 64 frames.

    python benchmarks/detectors.py [--episodes 100] [--detectors fast hessian]
    python benchmarks/detectors.py --quick     # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _provenance import Provenance

from diva.experiments.evaluation import evaluate_policies, summarise
from diva.experiments.policies import PolicySpec
from diva.experiments.protocol import EVAL_MAX_STEPS, EVAL_SEED
from diva.experiments.recording import record_logs
from diva.experiments.training import leave_one_out, train
from diva.fileio import write_json
from diva.method.features import DETECTORS, KeypointGrid
from diva.sources.read import read_trajectories

RESULTS = Path(__file__).resolve().parent / "results"


def feature_costs(
    detectors: list[KeypointGrid], frames: np.ndarray, repeats: int = 5
) -> list[tuple[float, float, float]]:
    """Per detector: keypoints per frame, the median over ``repeats`` of the seconds per
    frame, and the median of the per-repeat ratios of its time to the first detector's.
    Each repeat times every detector once, in turns, so that a change of the machine's
    load during the run weighs on all of them alike."""
    times = np.empty((repeats, len(detectors)))
    keypoints = [float(features.transform(frames).sum(axis=1).mean()) for features in detectors]
    for r in range(repeats):
        for d, features in enumerate(detectors):
            started = time.perf_counter()
            features.transform(frames)
            times[r, d] = (time.perf_counter() - started) / len(frames)
    ratios = times / times[:, :1]
    return [
        (keypoints[d], float(np.median(times[:, d])), float(np.median(ratios[:, d])))
        for d in range(len(detectors))
    ]


def _with_ci(summary: dict) -> str:
    lo, hi = summary["mean_ci"]
    return f"{summary['mean']:>8.1f} [{lo:5.1f}, {hi:5.1f}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--detectors", nargs="+", choices=DETECTORS, default=["fast", "hessian"])
    parser.add_argument("--out", help="report (default: results/detectors.json; --quick: runs/...)")
    parser.add_argument("--quick", action="store_true", help="3 runs of 16 steps, 2 episodes of 40 steps")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = str(Path("runs") / "detectors_quick.json" if args.quick else RESULTS / "detectors.json")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    runs, steps = (3, 16) if args.quick else (11, 128)
    episodes = 2 if args.quick else args.episodes
    started = time.perf_counter()
    run = Provenance.start()
    with tempfile.TemporaryDirectory() as tmp:
        record_logs(tmp, runs, steps, seed=0, protocol="go_ahead")  # the paper's protocol
        trajs = read_trajectories([tmp])
    rows, specs = _detector_rows(trajs, args.detectors)
    specs.append(PolicySpec("Oracle", "oracle"))
    max_steps = 40 if args.quick else EVAL_MAX_STEPS  # a quick run: the fast-Hessian decides 40 steps at most
    results = evaluate_policies(specs, episodes, EVAL_SEED, max_steps=max_steps, workers=args.workers)
    summary = {name: summarise(res) for name, res in results.items()}
    print(f"{len(trajs)} go-ahead runs of {steps} steps; {episodes} episodes from seed {EVAL_SEED}")
    _print_table(rows, summary, args.detectors[0])
    elapsed = time.perf_counter() - started
    write_json(
        Path(args.out),
        {
            "runs": len(trajs),
            "steps": steps,
            "episodes": episodes,
            "eval_seed": EVAL_SEED,
            "detectors": rows,
            "oracle": summary["Oracle"],
            "seconds": elapsed,
            "provenance": run.record(),
        },
    )
    print(f"wrote {args.out} ({elapsed:.0f} s)")
    return 0


def _detector_rows(trajs, detectors: list[str]) -> tuple[dict, list]:
    """Each detector's paper-pipeline model: its settings, offline scores and cost, and its policy."""
    sample = np.concatenate([t.frames for t in trajs])[:64]
    rows, specs = {}, []
    grids = [KeypointGrid(detector) for detector in detectors]
    costs = feature_costs(grids, sample)
    for detector, features, (keypoints, seconds, ratio) in zip(detectors, grids, costs, strict=True):
        trained = train(trajs, "diva", features)
        offline = leave_one_out(trajs, "diva", trained.value, features, modes=("forward",))
        rows[detector] = {
            "threshold": features.threshold,
            "C": trained.value,
            "tau": float(np.mean(offline["tau"])),
            "accuracy": float(np.nanmean([a for a in offline["accuracy"]["forward"] if a is not None])),
            "keypoints_per_frame": keypoints,
            "seconds_per_frame": seconds,
            f"time_vs_{detectors[0]}": ratio,
        }
        specs.append(PolicySpec.from_model(detector, trained.model))
    return rows, specs


def _print_table(rows: dict, summary: dict, first: str) -> None:
    print(
        f"{'detector':<9} {'thr':>4} {'C':>7} {'tau':>5} {'acc':>5} {'kp/frame':>8} "
        f"{'time vs ' + first:>13} {'follow steps [95% CI]':>24}"
    )
    for detector, row in rows.items():
        s = summary[detector]
        row["follow"] = s
        print(
            f"{detector:<9} {row['threshold']:>4} {row['C']:>7.0e} {row['tau']:>5.2f} "
            f"{row['accuracy']:>5.2f} {row['keypoints_per_frame']:>8.1f} "
            f"{row['time_vs_' + first]:>12.0f}x {_with_ci(s)}"
        )
    print(f"{'Oracle':<9} {'':>52} {_with_ci(summary['Oracle'])}")


if __name__ == "__main__":
    sys.exit(main())
