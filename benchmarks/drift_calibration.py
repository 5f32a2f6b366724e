"""Drift calibration: how long a GoAhead follower keeps a GoAhead leader in sight.

The paper (§3.1, §4.5) measured 52.7 (±20.6) steps in its 128-step training
runs. This prints the simulated statistic over seeded episodes beside it.

    python benchmarks/drift_calibration.py --episodes 1000
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _provenance import Provenance, add_out_argument, speed_row, write_report

from arena.calibration import DEFAULT_LOST_AFTER, PAPER_MEAN, PAPER_STD, go_ahead_follow_steps
from arena.config import ArenaConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lost-after", type=int, default=DEFAULT_LOST_AFTER)
    add_out_argument(parser, "drift_calibration")
    args = parser.parse_args()
    config = ArenaConfig()
    start = time.perf_counter()
    with Provenance() as run:
        steps = go_ahead_follow_steps(args.episodes, args.seed, config, args.lost_after)
    elapsed = time.perf_counter() - start
    mean, std = steps.mean(), steps.std()
    print(
        f"episodes: {args.episodes} (seeds {args.seed}..{args.seed + args.episodes - 1}), "
        f"layout {config.layout!r}, lost after {args.lost_after} unseen steps, 128-step runs"
    )
    print(f"drift: calibration_std={config.drift.calibration_std}, slip_std={config.drift.slip_std}")
    print(f"{'':>10} {'mean':>7} {'std':>7} {'median':>7}")
    print(f"{'simulated':>10} {mean:7.1f} {std:7.1f} {np.median(steps):7.1f}")
    print(f"{'paper':>10} {PAPER_MEAN:7.1f} {PAPER_STD:7.1f} {'':>7}")
    print(f"{'ratio':>10} {mean / PAPER_MEAN:7.2f} {std / PAPER_STD:7.2f}")
    ok_mean = abs(mean / PAPER_MEAN - 1) <= 0.10
    ok_std = abs(std / PAPER_STD - 1) <= 0.30
    print(f"mean within ±10%: {ok_mean}; std within ±30%: {ok_std}  ({elapsed:.1f} s)")
    rows = [
        speed_row(
            "steps until GoAhead loses the leader: mean", float(mean), PAPER_MEAN, "steps", "the paper"
        ),
        speed_row("steps until GoAhead loses the leader: std", float(std), PAPER_STD, "steps", "the paper"),
    ]
    report = {"episodes": args.episodes, "seed": args.seed, "lost_after": args.lost_after, "rows": rows}
    write_report(args.out, report, run)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
