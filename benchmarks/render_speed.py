"""Full control steps per second (physics + a 320x240 frame) beside a baseline.

The baseline, measured in the same run, is Gymnasium's CarRacing-v3 step rate
where box2d is installed, else a plain NumPy copy of a 320x240 frame. Figures
are medians over repeats; the machine is shared and noisy.

    python benchmarks/render_speed.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from _provenance import Provenance, add_out_argument, speed_row, write_report

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _rate(step, n: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            step()
        rates.append(n / (time.perf_counter() - start))
    return statistics.median(rates)


def arena_rate(n: int, repeats: int) -> float:
    import cv2

    from arena.sim import Arena

    cv2.setNumThreads(1)  # one core
    arena = Arena(leader="braitenberg")
    arena.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, size=n * repeats + 1)
    counter = iter(range(len(actions)))

    def step():
        i = next(counter)
        arena.step(int(actions[i]))
        if arena.steps >= 400:
            arena.reset(seed=i)

    return _rate(step, n, repeats)


def baseline_rate(n: int, repeats: int) -> tuple[str, float]:
    try:
        import gymnasium as gym

        env = gym.make("CarRacing-v3")
        env.reset(seed=0)

        def step():
            _, _, term, trunc, _ = env.step(np.array([0.0, 0.3, 0.0], dtype=np.float32))
            if term or trunc:
                env.reset()

        return "CarRacing-v3 step", _rate(step, max(n // 10, 50), repeats)
    except Exception:  # box2d missing: the plain copy is the baseline
        frame = np.zeros((240, 320), dtype=np.uint8)
        return "numpy 320x240 copy", _rate(lambda: frame.copy(), n * 10, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    add_out_argument(parser, "render_speed")
    args = parser.parse_args()
    with Provenance() as run:
        ours = arena_rate(args.steps, args.repeats)
        name, base = baseline_rate(args.steps, args.repeats)
    print(f"medians over {args.repeats} repeats, one thread")
    print(f"{'arena full control step':>26}: {ours:9.0f} steps/s")
    print(f"{name:>26}: {base:9.0f} steps/s")
    print(f"{'ratio arena / baseline':>26}: {ours / base:9.2f}x")
    print(f"target 2000 steps/s met: {ours >= 2000}")
    rows = [
        speed_row(
            "arena full control step (physics, leader, frame, ground truth)", ours, base, "steps/s", name
        )
    ]
    write_report(args.out, {"repeats": args.repeats, "steps": args.steps, "rows": rows}, run)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
