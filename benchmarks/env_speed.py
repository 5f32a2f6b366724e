"""DiVAFollow-v0 steps per second beside CarRacing-v3, measured in the same run.

Both as a single env and as ``gymnasium.make_vec(..., num_envs=2,
vectorization_mode="async")``; random actions; medians over repeats.

    python benchmarks/env_speed.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import diva_gym  # noqa: F401  (registers DiVAFollow-v0)


def _actions(space, n, seed):
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def single_rate(env_id: str, steps: int, repeats: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    actions = _actions(env.action_space, steps, 0)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - start))
    env.close()
    return statistics.median(rates)


def vector_rate(env_id: str, steps: int, repeats: int) -> float:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async")
    envs.reset(seed=0)
    actions = _actions(envs.action_space, steps, 0)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for a in actions:
            envs.step(a)
        rates.append(2 * steps / (time.perf_counter() - start))  # env steps, both envs
    envs.close()
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows = []
    for env_id, steps in (("DiVAFollow-v0", args.steps), ("CarRacing-v3", max(args.steps // 6, 50))):
        rows.append(
            (env_id, single_rate(env_id, steps, args.repeats), vector_rate(env_id, steps, args.repeats))
        )
    (_, ours_1, ours_2), (_, car_1, car_2) = rows
    print(f"env steps per second, medians over {args.repeats} repeats, random actions")
    print(f"{'env':>16} {'single':>9} {'async x2':>9}")
    for env_id, one, two in rows:
        print(f"{env_id:>16} {one:9.0f} {two:9.0f}")
    print(f"{'ratio':>16} {ours_1 / car_1:8.1f}x {ours_2 / car_2:8.1f}x")
    print(f"target >= 20x CarRacing-v3 single-env rate: {ours_1 >= 20 * car_1}")
    np.random.default_rng(0)


if __name__ == "__main__":
    main()
