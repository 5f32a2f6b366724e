"""What the speed-mismatch runs teach: the shipped pipeline on three sets of naive logs.

* 11 go-ahead runs (the paper's protocol, 1,408 frames);
* 22 go-ahead runs (2,816 frames: as many frames as the next, no distance drift);
* 11 go-ahead + 11 speed-mismatch runs (2,816 frames: what ``diva record`` records).

Each set goes through the shipped pipeline (the selection from the logs alone, every
action set with its own best setting); each chosen model then follows the Braitenberg
leader for the same seeded episodes, beside the Oracle of its action set. The difference
between the last two rows is what the distance drift teaches beyond the number of frames.

    python benchmarks/naive_protocols.py [--episodes 100]
    python benchmarks/naive_protocols.py --quick     # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from _provenance import Provenance

from arena.actions import ACTION_SETS
from diva.experiments.evaluation import evaluate_policies, summarise
from diva.experiments.policies import PolicySpec
from diva.experiments.protocol import EVAL_SEED
from diva.experiments.recording import record_logs
from diva.experiments.shipped import select_models
from diva.fileio import write_json
from diva.method.selection import SelectionGrid
from diva.sources.read import read_trajectories

RESULTS = Path(__file__).resolve().parent / "results"


def _log_sets(tmp: Path, trajectories: int, steps: int) -> dict[str, list]:
    record_logs(tmp / "both", trajectories, steps, seed=0, protocol="both")
    record_logs(tmp / "double", 2 * trajectories, steps, seed=0, protocol="go_ahead")
    both = read_trajectories([tmp / "both"])
    double = read_trajectories([tmp / "double"])
    return {
        f"{trajectories} go-ahead": double[:trajectories],
        f"{2 * trajectories} go-ahead": double,
        f"{trajectories} go-ahead + {trajectories} speed-mismatch": both,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--out",
        help="report path (default: results/naive_protocols.json; --quick: runs/naive_protocols_quick.json)",
    )
    parser.add_argument(
        "--quick", action="store_true", help="2 + 2 runs of 16 steps, a 1-threshold grid, 2 episodes"
    )
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = str(
            Path("runs") / "naive_protocols_quick.json" if args.quick else RESULTS / "naive_protocols.json"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    trajectories, steps = (2, 16) if args.quick else (11, 128)
    grid = SelectionGrid(thresholds=(120,), Cs=(1e-6,), folds=2) if args.quick else SelectionGrid()
    episodes = 2 if args.quick else args.episodes
    started = time.perf_counter()
    run = Provenance.start()
    chosen, specs = _chosen_models(trajectories, steps, grid)
    specs += [PolicySpec(f"Oracle | {a}", "oracle", actions=a) for a in ACTION_SETS]
    results = evaluate_policies(specs, episodes, EVAL_SEED, workers=args.workers)
    summary = {name: summarise(res) for name, res in results.items()}
    _print_table(chosen, summary)
    write_json(
        Path(args.out),
        {
            "episodes": episodes,
            "eval_seed": EVAL_SEED,
            "chosen": chosen,
            "evaluation": summary,
            "seconds": time.perf_counter() - started,
            "provenance": run.record(),
        },
    )
    print(f"wrote {args.out} ({time.perf_counter() - started:.0f} s)")
    return 0


def _chosen_models(trajectories: int, steps: int, grid: SelectionGrid) -> tuple[dict, list]:
    """For each set of naive logs, what the selection chose, and a policy of each action set."""
    specs, chosen = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, trajs in _log_sets(Path(tmp), trajectories, steps).items():
            shipped = select_models(trajs, grid)
            best = shipped.selection.best
            chosen[name] = {
                "runs": len(trajs),
                "frames": int(sum(len(t) for t in trajs)),
                "shipped_actions": shipped.shipped,
                "threshold": best.threshold,
                "C": best.C,
                "by_action_set": {a: shipped.selection.best_of(a).as_dict() for a in shipped.models},
            }
            specs += [PolicySpec.from_model(f"{name} | {a}", m) for a, m in shipped.models.items()]
    return chosen, specs


def _print_table(chosen: dict, summary: dict) -> None:
    oracle = {a: summary[f"Oracle | {a}"]["mean"] for a in ACTION_SETS}
    print(
        f"{'naive logs':<40} {'frames':>6} {'threshold':>9} {'actions':>8} "
        f"{'mean [95% CI]':>22} {'of Oracle':>9}"
    )
    for name, row in chosen.items():
        for actions in ACTION_SETS:
            s = summary[f"{name} | {actions}"]
            lo, hi = s["mean_ci"]
            print(
                f"{name:<40} {row['frames']:>6} {row['threshold']:>9} {actions:>8} "
                f"{s['mean']:>8.1f} [{lo:5.1f}, {hi:5.1f}] {100 * s['mean'] / oracle[actions]:>8.0f}%"
            )
    for actions in ACTION_SETS:
        s = summary[f"Oracle | {actions}"]
        print(
            f"{'Oracle':<40} {'':>6} {'':>9} {actions:>8} {s['mean']:>8.1f} [{s['mean_ci'][0]:5.1f}, "
            f"{s['mean_ci'][1]:5.1f}]"
        )


if __name__ == "__main__":
    sys.exit(main())
