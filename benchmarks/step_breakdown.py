"""Where a DiVAFollow-v0 step's time goes: each part's share of one env step, with resets.

The env runs seeded random actions, resetting as episodes end, as in ``env_speed.py``. In
each repeat it is timed whole, then by parts on the same arena, in turns:

* the compiled frame kernel (``render_columns``) at the arena's current pose;
* the rest of the frame: the scene's moving surfaces, OpenCV's transpose, the noise;
* the arena's step without its frame (the physics, the leader, the ground truth);
* an episode reset, counted as often as the episodes of the whole run end.

What is left is the env's own work, Gymnasium's wrappers, and what the parts cost more
within a step than alone (their data are then out of the caches). Each repeat gives
shares of its own whole step; the figures are medians over the repeats.

    python benchmarks/step_breakdown.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from _provenance import Provenance, add_out_argument, write_report

import diva_gym  # noqa: F401  (registers DiVAFollow-v0)
from arena.raycast import render_columns

PARTS = (
    "frame kernel",
    "rest of the frame",
    "physics, leader, ground truth",
    "episode resets",
    "the env, its wrappers and the rest",
)


def kernel_call(arena):
    """A call of the frame kernel with the arena's current scene, as ``Camera.render`` makes it."""
    pose, leader = arena.camera_pose(), arena.world.leader.pose
    arguments = arena.camera.kernel_arguments(pose, leader, arena.walker_legs())
    return lambda: render_columns(*arguments)


def per_call(call, n: int) -> float:
    """Seconds per call of ``call``, over n calls."""
    start = time.perf_counter()
    for _ in range(n):
        call()
    return (time.perf_counter() - start) / n


def one_repeat(env, actions: list[int], n: int) -> dict[str, float]:
    """Shares of one env step (seconds per step in "step_s") from one round of timings."""
    arena = env.unwrapped.arena
    resets = 0
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
            resets += 1
    step = (time.perf_counter() - start) / len(actions)
    kernel = per_call(kernel_call(arena), n)
    frame = per_call(arena.render_frame, n)
    physics = per_call(lambda: arena.step(int(arena.rng.integers(3)), render=False), n)
    reset = per_call(env.unwrapped.reset, max(n // 10, 1))
    parts = (kernel, frame - kernel, physics, reset * resets / len(actions))
    shares = dict(zip(PARTS, [p / step for p in parts], strict=False))
    shares[PARTS[-1]] = 1.0 - sum(shares.values())
    return {**shares, "step_s": step, "resets_per_step": resets / len(actions)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="env steps timed whole per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    add_out_argument(parser, "step_breakdown")
    args = parser.parse_args()
    with Provenance() as run:
        env = gym.make("DiVAFollow-v0")
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        env.step(0)  # the kernels compiled or loaded before any timing
        repeats = []
        for _ in range(args.repeats):
            actions = rng.integers(0, 3, size=args.steps).tolist()
            repeats.append(one_repeat(env, actions, max(args.steps // 5, 10)))
            env.reset()
    medians = {key: statistics.median(r[key] for r in repeats) for key in repeats[0]}
    step_us = 1e6 * medians["step_s"]
    print(f"DiVAFollow-v0, random actions: {step_us:.0f} µs a step (median of {args.repeats})")
    for part in PARTS:
        print(f"  {part:<36} {100 * medians[part]:5.1f} %")
    rows = [{"part": part, "share": medians[part]} for part in PARTS]
    report = {"steps": args.steps, "repeats": args.repeats, "step_us": step_us, "rows": rows}
    report["resets_per_step"] = medians["resets_per_step"]
    print(f"wrote {write_report(args.out, report, run)}")


if __name__ == "__main__":
    main()
