"""Seeded evaluation episodes in DiVAFollow-v0 and their statistics."""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from diva.experiments.policies import PolicySpec

EVAL_SEED = 10_000  # evaluation episodes use seeds EVAL_SEED, EVAL_SEED + 1, ...
HELD_OUT_SEED = 20_000  # the headline numbers again, on seeds no choice was made on
EVAL_MAX_STEPS = 300


@dataclass(frozen=True)
class EpisodeResult:
    seed: int
    follow_steps: int
    steps: int
    truncated: bool


def run_episode(
    spec: PolicySpec,
    seed: int,
    env_kwargs: dict | None = None,
    max_steps: int = EVAL_MAX_STEPS,
    frames_out: list | None = None,
) -> EpisodeResult:
    """One episode of ``spec``'s policy with the Braitenberg leader, reset with ``seed``, in
    the env of the spec's action set."""
    kwargs = {"leader": "braitenberg", **(env_kwargs or {}), "actions": spec.actions}
    if frames_out is not None:
        kwargs["render_mode"] = "rgb_array"
    env = _make_env(max_steps, kwargs)
    policy = spec.build()
    policy.reset()
    obs, info = env.reset(seed=seed)
    if frames_out is not None:
        frames_out.append(env.render())
    steps = 0
    while True:
        obs, _reward, terminated, truncated, info = env.step(int(policy.act(obs, info)))
        steps += 1
        if frames_out is not None:
            frames_out.append(env.render())
        if terminated or truncated:
            break
    return EpisodeResult(seed, int(info["follow_steps"]), steps, bool(truncated and not terminated))


_ENVS: dict = {}


def _make_env(max_steps: int, kwargs: dict):
    """DiVAFollow-v0 with these arguments, made once per process and reused: a reset with a
    seed starts the same episode in a reused env as in a new one (tested), and making one
    (the layout, its textures, the pymunk space) costs about 0.1 s."""
    import gymnasium as gym

    import diva_gym  # noqa: F401

    key = (max_steps, tuple(sorted(kwargs.items(), key=lambda kv: kv[0])))
    try:
        hash(key)
    except TypeError:  # an override given as a dict: not cached
        return gym.make("DiVAFollow-v0", max_episode_steps=max_steps, **kwargs)
    if key not in _ENVS:
        _ENVS[key] = gym.make("DiVAFollow-v0", max_episode_steps=max_steps, **kwargs)
    return _ENVS[key]


def _run(args):
    spec, seed, env_kwargs, max_steps = args
    import cv2

    cv2.setNumThreads(1)
    return run_episode(spec, seed, env_kwargs, max_steps)


def evaluate_policies(
    specs: list[PolicySpec],
    episodes: int | list[int],
    seed: int = EVAL_SEED,
    env_kwargs: dict | None = None,
    max_steps: int = EVAL_MAX_STEPS,
    workers: int = 2,
    progress=None,
) -> dict[str, list[EpisodeResult]]:
    """Every policy on the same seeded episodes; results by policy name, in seed order.

    ``episodes`` is one count for all, or one per spec (seeds always start at ``seed``).
    """
    counts = [episodes] * len(specs) if isinstance(episodes, int) else list(episodes)
    if len(counts) != len(specs):
        raise ValueError(f"episodes: {len(counts)} counts for {len(specs)} policies")
    tasks = [
        (spec, seed + i, env_kwargs, max_steps)
        for spec, n in zip(specs, counts, strict=True)
        for i in range(n)
    ]
    if workers <= 1:
        results = []
        for task in tasks:
            results.append(_run(task))
            if progress:
                progress(1)
    else:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            results = []
            for result in pool.map(_run, tasks, chunksize=4):
                results.append(result)
                if progress:
                    progress(1)
    out: dict[str, list[EpisodeResult]] = {}
    for (spec, *_), result in zip(tasks, results, strict=True):
        out.setdefault(spec.name, []).append(result)
    return out


def bootstrap_ci(
    values: np.ndarray, stat=np.mean, n_boot: int = 2000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``stat`` (a seeded Generator)."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), size=(n_boot, len(values)))
    stats = stat(values[idx], axis=1)
    lo, hi = np.quantile(stats, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def summarise(results: list[EpisodeResult], threshold: int = 60) -> dict:
    """Mean and median follow duration with 95 % bootstrap intervals, share over ``threshold``."""
    steps = np.array([r.follow_steps for r in results], dtype=np.float64)
    return {
        "episodes": len(steps),
        "mean": float(steps.mean()),
        "mean_ci": bootstrap_ci(steps, np.mean),
        "median": float(np.median(steps)),
        "median_ci": bootstrap_ci(steps, np.median),
        "share_over_60": float((steps > threshold).mean()),
        "truncated": int(sum(r.truncated for r in results)),
        "follow_steps": steps.astype(int).tolist(),
    }
