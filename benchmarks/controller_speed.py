"""DivaController decisions per second beside feature extraction alone (one core).

Frames come from the simulated lab; the model is a RankSVM trained on go-ahead
logs. A decision is FAST counts at d = 4 plus the candidate views' values: for each
action set, greedy (lookahead 1) and looking 2 and 3 steps ahead (every sequence of
further actions). Medians over repeats.

    python benchmarks/controller_speed.py
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import go_ahead_frames  # noqa: E402
from _provenance import Provenance, add_out_argument, speed_row, write_report  # noqa: E402

from diva.method.controller import DivaController  # noqa: E402
from diva.method.features import KeypointGrid  # noqa: E402
from diva.method.model import ValueModel  # noqa: E402
from diva.method.ranking import RankSVM  # noqa: E402
from diva.method.selection import SCALE_SEARCH  # noqa: E402
from diva.method.training_data import training_set  # noqa: E402
from diva.method.transition import TransitionModel  # noqa: E402
from diva.sources.trajectory import Trajectory  # noqa: E402


def rate(fn, frames, repeats):
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in frames:
            fn(frame)
        rates.append(len(frames) / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    add_out_argument(parser, "controller_speed")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    with Provenance() as run:
        frames, feat_rate, rates = measure(args.repeats)
    print(f"{len(frames)} simulated frames, medians over {args.repeats} repeats, one thread")
    print(f"{'features alone (FAST, d=4)':>42}: {feat_rate:8.0f} frames/s")
    for name, r in rates.items():
        print(f"{name:>42}: {r:8.0f} decisions/s  ({r / feat_rate:.2f} x features)")
    slowest = min(rates.values())
    print(f"target >= 1000 decisions/s: {slowest >= 1000}  (the paper's robot: 2 frames/s)")
    rows = [speed_row(name.strip(), r, feat_rate, "/s", "features alone") for name, r in rates.items()]
    write_report(args.out, {"repeats": args.repeats, "frames": len(frames), "rows": rows}, run)
    print(f"wrote {args.out}")


def measure(repeats: int) -> tuple[np.ndarray, float, dict[str, float]]:
    """The frames, the features' rate alone, and each controller's decisions per second."""
    recs = go_ahead_frames(11, 128)
    features = KeypointGrid()
    X, y, groups = training_set([Trajectory(r, np.zeros(len(r), int)) for r in recs], features)
    model = ValueModel(features, RankSVM(C=1e-5).fit(X, y, groups))
    frames = np.concatenate(recs)[::3]
    speed = {"actions": "speed", "transition": TransitionModel(64, wrap=False, scale=1.1), "margin": 0.0}
    controllers = {"DivaController.act (paper's)": DivaController(model, mode="forward")}
    for depth in (1, 2, 3):
        ahead = f", lookahead {depth}" if depth > 1 else ""
        controllers[f"  speed actions, looming{ahead}"] = DivaController(model, **speed, lookahead=depth)
        controllers[f"  spin actions, looming{ahead}"] = DivaController(
            model, **{**speed, "actions": "spin"}, lookahead=depth
        )
        controllers[f"  paper actions, scale search{ahead}"] = DivaController(
            model, margin=0.0, scales=SCALE_SEARCH, lookahead=depth
        )
    feat_rate = rate(features, frames, repeats)
    return frames, feat_rate, {name: rate(c.act, frames, repeats) for name, c in controllers.items()}


if __name__ == "__main__":
    main()
