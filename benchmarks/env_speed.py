"""DiVAFollow-v0 steps per second beside CarRacing-v3, measured in the same run.

Both as a single env and as ``gymnasium.make_vec(..., num_envs=2,
vectorization_mode="async")``, with random actions (seeded). The two envs are
timed in turns, repeat after repeat, so that both see the same state of this
shared, noisy machine; each repeat gives one ratio, and the figures printed are
medians over the repeats.

    python benchmarks/env_speed.py
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
from _provenance import Provenance, add_out_argument, speed_row, write_report

import diva_gym  # noqa: F401  (registers DiVAFollow-v0)

TARGET = 20.0  # x CarRacing-v3's single-env rate


def single_env(env_id: str, seed: int = 0) -> Callable[[int], float]:
    """A timer: ``run(n)`` takes n random steps of one env (resetting as episodes end) and
    returns steps per second."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)

    def run(n: int) -> float:
        actions = [env.action_space.sample() for _ in range(n)]
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return n / (time.perf_counter() - start)

    return run


def async_envs(env_id: str, seed: int = 0) -> Callable[[int], float]:
    """A timer for ``make_vec(env_id, num_envs=2, vectorization_mode="async")``: env steps
    (both envs) per second; the vector env resets finished episodes itself."""
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async")
    envs.reset(seed=seed)
    envs.action_space.seed(seed)

    def run(n: int) -> float:
        actions = [envs.action_space.sample() for _ in range(n)]
        start = time.perf_counter()
        for action in actions:
            envs.step(action)
        return 2 * n / (time.perf_counter() - start)

    return run


def paired_rates(
    ours: Callable[[int], float],
    baseline: Callable[[int], float],
    steps: int,
    baseline_steps: int,
    repeats: int,
) -> tuple[float, float, float]:
    """Median rates of both, and the median of the per-repeat ratios ours / baseline."""
    ours(max(steps // 10, 10))  # warm up (compiled kernels, first frames)
    baseline(max(baseline_steps // 10, 5))
    pairs = [(ours(steps), baseline(baseline_steps)) for _ in range(repeats)]
    return (
        statistics.median(a for a, _ in pairs),
        statistics.median(b for _, b in pairs),
        statistics.median(a / b for a, b in pairs),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="DiVAFollow-v0 steps per repeat")
    parser.add_argument("--repeats", type=int, default=7)
    add_out_argument(parser, "env_speed")
    args = parser.parse_args()
    car_steps = max(args.steps // 6, 30)
    with Provenance() as run:
        single = paired_rates(
            single_env("DiVAFollow-v0"), single_env("CarRacing-v3"), args.steps, car_steps, args.repeats
        )
        vector = paired_rates(
            async_envs("DiVAFollow-v0"), async_envs("CarRacing-v3"), args.steps, car_steps, args.repeats
        )
    print(f"env steps per second, random actions, medians over {args.repeats} paired repeats")
    print(f"{'env':>16} {'single':>9} {'async x2':>9}")
    print(f"{'DiVAFollow-v0':>16} {single[0]:9.0f} {vector[0]:9.0f}")
    print(f"{'CarRacing-v3':>16} {single[1]:9.0f} {vector[1]:9.0f}")
    print(f"{'ratio':>16} {single[2]:8.1f}x {vector[2]:8.1f}x")
    print(f"target >= {TARGET:.0f}x CarRacing-v3 single-env rate: {single[2] >= TARGET}")
    rows = [
        {
            **speed_row("DiVAFollow-v0, one env", single[0], single[1], "steps/s", "CarRacing-v3"),
            "ratio": single[2],
        },
        {
            **speed_row("DiVAFollow-v0, async x2", vector[0], vector[1], "steps/s", "CarRacing-v3 async x2"),
            "ratio": vector[2],
        },
    ]
    write_report(args.out, {"repeats": args.repeats, "steps": args.steps, "rows": rows}, run)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
