"""DiVAFollow-v0 steps per second beside CarRacing-v3, measured in the same run.

As a single env and as ``gymnasium.make_vec(..., num_envs=2, vectorization_mode="async")``
beside CarRacing-v3 the same way; and the native vector env (``make_vec(...,
num_envs=8)``, :mod:`diva_gym.vector_env`), in one process and with its arenas shared with
one worker process per spare core (``workers=cores - 1``), beside ``SyncVectorEnv`` of the
same 8 envs; and the faster of the two beside CarRacing-v3's single env; and, as the most
those workers can add on this host, as many single envs as the vector env has processes,
stepping in processes of their own at once, beside one (their ratio times the native
env's one-process ratio to Sync estimates the most the workers' ratio to Sync can be: the
two pairs are timed at different moments of the host's phases). Random actions
(seeded). The two envs are timed in turns, repeat after repeat (which goes first
alternates), so that both see the same state of this shared, noisy machine; each repeat
gives one ratio, and the figures printed are medians over the repeats.

    python benchmarks/env_speed.py
"""

from __future__ import annotations

import argparse
import atexit
import multiprocessing
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from _provenance import Provenance, add_out_argument, speed_row, write_report

import diva_gym  # noqa: F401  (registers DiVAFollow-v0)
from diva.cli.common import usable_cores

TARGET = 25.0  # x CarRacing-v3's single-env rate (issue 30's floor)
VECTOR_TARGET = 2.0  # the native vector env x8 against SyncVectorEnv x8 (issue 30's floor)
VECTOR_CAR_TARGET = 50.0  # the native vector env x8 against CarRacing-v3's single env
WORKERS = max(usable_cores() - 1, 1)  # one worker process per spare core


def single_env(env_id: str, seed: int = 0) -> Callable[[int], float]:
    """A timer: ``run(n)`` takes n random steps of one env (resetting as episodes end) and
    returns steps per second."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)

    def run(n: int) -> float:
        start, end = _step_through(env, [env.action_space.sample() for _ in range(n)])
        return n / (end - start)

    return run


def _step_through(env, actions: list) -> tuple[float, float]:
    """Step ``env`` through ``actions``, resetting it as episodes end; the ``perf_counter``
    readings (s) at the first step and after the last."""
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return start, time.perf_counter()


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


def vector_envs(env_id: str, mode: str, num_envs: int = 8, seed: int = 0, **kwargs) -> Callable[[int], float]:
    """A timer for ``make_vec(env_id, num_envs, vectorization_mode=mode, **kwargs)``: ``run(n)``
    takes about n env steps (n // num_envs vector steps) and returns env steps per second."""
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode, **kwargs)
    envs.reset(seed=seed)
    envs.action_space.seed(seed)

    def run(n: int) -> float:
        actions = [envs.action_space.sample() for _ in range(max(n // num_envs, 1))]
        start = time.perf_counter()
        for action in actions:
            envs.step(action)
        return num_envs * len(actions) / (time.perf_counter() - start)

    return run


def _single_env_process(connection, env_id: str, seed: int) -> None:
    """A process that steps its own single env: told n, it draws n random actions, steps
    through them and answers with the ``perf_counter`` readings of :func:`_step_through`
    (one clock for every process on Linux, macOS and Windows); told 0, it stops."""
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    while (n := connection.recv()) > 0:
        connection.send(_step_through(env, [env.action_space.sample() for _ in range(n)]))


def steps_together(spans: list[tuple[float, float]], steps: int) -> float:
    """Steps per second of processes that each took ``steps`` steps within its (start, end)
    span (s): all their steps over the time from the first start to the last end."""
    return len(spans) * steps / (max(end for _, end in spans) - min(start for start, _ in spans))


def parallel_single_envs(env_id: str, processes: int, seed: int = 0) -> Callable[[int], float]:
    """A timer for ``processes`` single envs, each in a process of its own, stepping at the
    same time: ``run(n)`` has each take n random steps and returns their env steps per
    second together (:func:`steps_together`; as the single env's timer, each draws its
    actions before its clock starts). Beside one single env, it estimates what this host
    gives a second process that does the same work, which is about the most a vector env's
    worker processes can add. The processes stop at exit."""
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else None)
    ends = []
    for k in range(processes):
        here, there = ctx.Pipe()
        ctx.Process(target=_single_env_process, args=(there, env_id, seed + k), daemon=True).start()
        ends.append(here)
    atexit.register(lambda: [end.send(0) for end in ends])

    def run(n: int) -> float:
        for end in ends:
            end.send(n)
        return steps_together([end.recv() for end in ends], n)

    return run


def ppo_learning(workers: int, num_envs: int = 8, seed: int = 0) -> Callable[[int], float] | None:
    """A timer for SB3's PPO (``CnnPolicy`` on 84 x 84 views, CPU) learning on the native
    vector env with ``workers``: ``run(n)`` learns about n env steps (whole rollouts of 64
    steps per env) and returns env steps per second, the policy's time included; ``None``
    without stable-baselines3."""
    try:
        from stable_baselines3 import PPO

        from diva_gym.sb3 import make_sb3_vec_env
    except ImportError:
        return None
    env = make_sb3_vec_env("DiVAFollow-v0", n_envs=num_envs, seed=seed, resize=(84, 84), workers=workers)
    model = PPO("CnnPolicy", env, n_steps=64, batch_size=256, n_epochs=1, seed=seed, device="cpu")
    rollout = 64 * num_envs

    def run(n: int) -> float:
        steps = max(n // rollout, 1) * rollout
        start = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        return steps / (time.perf_counter() - start)

    return run


def paired_rates(
    ours: Callable[[int], float],
    baseline: Callable[[int], float],
    steps: int,
    baseline_steps: int,
    repeats: int,
) -> tuple[float, float, float, list[float]]:
    """Median rates of both, the median of the per-repeat ratios ours / baseline, and those
    ratios in the order measured (the results file keeps them: the spread of one run)."""
    ours(max(steps // 10, 10))  # warm up (compiled kernels, first frames)
    baseline(max(baseline_steps // 10, 5))
    pairs = []
    for repeat in range(repeats):
        if repeat % 2 == 0:
            pairs.append((ours(steps), baseline(baseline_steps)))
        else:
            rate = baseline(baseline_steps)
            pairs.append((ours(steps), rate))
    ratios = [a / b for a, b in pairs]
    return (
        statistics.median(a for a, _ in pairs),
        statistics.median(b for _, b in pairs),
        statistics.median(ratios),
        ratios,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="DiVAFollow-v0 steps per repeat")
    parser.add_argument("--repeats", type=int, default=15)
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
        native = paired_rates(
            vector_envs("DiVAFollow-v0", "vector_entry_point"),
            vector_envs("DiVAFollow-v0", "sync"),
            args.steps,
            args.steps,
            args.repeats,
        )
        shared = paired_rates(
            vector_envs("DiVAFollow-v0", "vector_entry_point", workers=WORKERS),
            vector_envs("DiVAFollow-v0", "sync"),
            args.steps,
            args.steps,
            args.repeats,
        )
        host = paired_rates(
            parallel_single_envs("DiVAFollow-v0", WORKERS + 1),
            single_env("DiVAFollow-v0"),
            args.steps,
            args.steps,
            args.repeats,
        )
        fastest = {"workers": WORKERS} if shared[0] >= native[0] else {}
        learners = ppo_learning(WORKERS), ppo_learning(0)
        ppo_steps = 2 * args.steps  # whole rollouts of 512 env steps: 3 by default, 1 in a smoke run
        ppo = (
            None
            if None in learners
            else paired_rates(*learners, ppo_steps, ppo_steps, max(args.repeats // 2, 1))
        )
        against_car = paired_rates(
            vector_envs("DiVAFollow-v0", "vector_entry_point", **fastest),
            single_env("CarRacing-v3"),
            args.steps,
            car_steps,
            args.repeats,
        )
    rates = (single, vector, native, shared, against_car, ppo, host)
    report_rates(args, rates, fastest.get("workers", 0), run)


def report_rates(args, rates, fastest_workers: int, run) -> None:
    """Print the table and write the results file."""
    single, vector, native, shared, against_car, ppo, host = rates
    print(f"env steps per second, random actions, medians over {args.repeats} paired repeats")
    print(f"{'env':>16} {'single':>9} {'async x2':>9}")
    print(f"{'DiVAFollow-v0':>16} {single[0]:9.0f} {vector[0]:9.0f}")
    print(f"{'CarRacing-v3':>16} {single[1]:9.0f} {vector[1]:9.0f}")
    print(f"{'ratio':>16} {single[2]:8.1f}x {vector[2]:8.1f}x")
    print(f"target >= {TARGET:.0f}x CarRacing-v3 single-env rate: {single[2] >= TARGET}")
    print(
        f"native vector env x8, one process: {native[0]:.0f} env steps/s, "
        f"{native[2]:.2f}x SyncVectorEnv x8 ({native[1]:.0f})"
    )
    print(
        f"native vector env x8, workers={WORKERS}: {shared[0]:.0f} env steps/s, "
        f"{shared[2]:.2f}x SyncVectorEnv x8 ({shared[1]:.0f})"
    )
    print(
        f"native vector env x8, workers={fastest_workers}: {against_car[2]:.1f}x CarRacing-v3's "
        f"single env ({against_car[1]:.1f} steps/s); targets >= {VECTOR_TARGET:.0f}x Sync and "
        f">= {VECTOR_CAR_TARGET:.0f}x CarRacing-v3"
    )
    print(
        f"this host: {WORKERS + 1} single envs in {WORKERS + 1} processes at once step {host[2]:.2f}x one "
        f"({host[0]:.0f} against {host[1]:.0f}): about the most the native vector env with "
        f"workers={WORKERS} reaches here is {host[2] * native[2]:.2f}x Sync "
        f"({host[2]:.2f} x its {native[2]:.2f}x in one process; an estimate, the pairs timed apart)"
    )
    if ppo is not None:
        print(
            f"SB3 PPO learning on the native vector env x8, workers={WORKERS}: {ppo[0]:.0f} env steps/s, "
            f"{ppo[2]:.2f}x workers=0 ({ppo[1]:.0f})"
        )
    rows = result_rows(rates, fastest_workers)
    write_report(
        args.out, {"repeats": args.repeats, "steps": args.steps, "workers": WORKERS, "rows": rows}, run
    )
    print(f"wrote {args.out}")


def result_rows(rates, fastest_workers: int) -> list[dict]:
    """The results file's rows: what, the rates (ours, baseline), the median ratio, each
    repeat's ratio and their quartiles (numpy's linear interpolation)."""
    single, vector, native, shared, against_car, ppo, host = rates
    named = [
        ("DiVAFollow-v0, one env", single, "CarRacing-v3", "steps/s"),
        ("DiVAFollow-v0, async x2", vector, "CarRacing-v3 async x2", "steps/s"),
        ("DiVAFollow-v0, native vector x8, workers=0", native, "SyncVectorEnv x8", "steps/s"),
        (f"DiVAFollow-v0, native vector x8, workers={WORKERS}", shared, "SyncVectorEnv x8", "steps/s"),
        (
            f"DiVAFollow-v0, native vector x8, workers={fastest_workers}",
            against_car,
            "CarRacing-v3, one env",
            "steps/s",
        ),
    ]
    if ppo is not None:
        named.append(
            (
                f"SB3 PPO (CnnPolicy, 84 x 84) learning on native vector x8, workers={WORKERS}",
                ppo,
                "the same, workers=0",
                "env steps/s",
            )
        )
    named.append(
        (
            f"DiVAFollow-v0, {WORKERS + 1} single envs in {WORKERS + 1} processes",
            host,
            "one single env",
            "steps/s",
        )
    )
    return [
        {
            **speed_row(what, rate[0], rate[1], unit, baseline),
            "ratio": rate[2],
            "repeat_ratios": rate[3],
            "ratio_quartiles": [float(q) for q in np.quantile(rate[3], [0.25, 0.75])],
        }
        for what, rate, baseline, unit in named
    ]


if __name__ == "__main__":
    main()
