"""Seeded evaluation episodes in DiVAFollow-v0 (or DiVADock-v0) and their statistics."""

from __future__ import annotations

import atexit
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from diva.experiments.policies import PolicySpec
from diva.experiments.protocol import DOCK_ENV, EVAL_MAX_STEPS, EVAL_SEED, FOLLOW_ENV

# each task's env arguments for evaluation, under those a caller gives
TASK_ENV_KWARGS = {FOLLOW_ENV: {"leader": "braitenberg"}, DOCK_ENV: {}}


@dataclass(frozen=True)
class EpisodeResult:
    """One episode: its seed, steps with the leader visible (follow), its length, whether
    the time limit ended it, and whether it docked (dock)."""

    seed: int
    follow_steps: int
    steps: int
    truncated: bool
    docked: bool = False


def run_episode(
    spec: PolicySpec,
    seed: int,
    env_kwargs: dict | None = None,
    max_steps: int = EVAL_MAX_STEPS,
    frames_out: list | None = None,
    env_id: str = FOLLOW_ENV,
) -> EpisodeResult:
    """One episode of ``spec``'s policy in ``env_id`` (for following, with the Braitenberg
    leader), reset with ``seed``, in the env of the spec's action set."""
    kwargs = {**TASK_ENV_KWARGS[env_id], **(env_kwargs or {}), "actions": spec.actions}
    if frames_out is not None:
        kwargs["render_mode"] = "rgb_array"
    env = _make_env(max_steps, kwargs, env_id)
    policy = spec.build()
    policy.reset(seed=seed)  # a random policy draws this episode's own actions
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
    return EpisodeResult(
        seed,
        int(info.get("follow_steps", 0)),
        steps,
        bool(truncated and not terminated),
        bool(info.get("docked", False)),
    )


_ENVS: dict = {}


@atexit.register
def _close_envs() -> None:
    """Close the cached envs before the interpreter tears pymunk down (else each space's
    finaliser reports an ignored exception at exit)."""
    for env in _ENVS.values():
        env.close()
    _ENVS.clear()


def _make_env(max_steps: int, kwargs: dict, env_id: str = FOLLOW_ENV):
    """``env_id`` with these arguments, made once per process and reused: a reset with a
    seed starts the same episode in a reused env as in a new one (tested), and making one
    (the layout, its textures, the pymunk space) costs about 0.1 s."""
    import gymnasium as gym

    import diva_gym  # noqa: F401

    key = (env_id, max_steps, tuple(sorted(kwargs.items(), key=lambda kv: kv[0])))
    try:
        hash(key)
    except TypeError:  # an override given as a dict: not cached
        return gym.make(env_id, max_episode_steps=max_steps, **kwargs)
    if key not in _ENVS:
        _ENVS[key] = gym.make(env_id, max_episode_steps=max_steps, **kwargs)
    return _ENVS[key]


def _run(args):
    spec, seed, env_kwargs, max_steps, env_id = args
    import cv2

    cv2.setNumThreads(1)
    return run_episode(spec, seed, env_kwargs, max_steps, env_id=env_id)


@dataclass(frozen=True)
class Batch:
    """Seeded episodes handed to an :class:`EpisodeRunner`: one task per episode, and their
    futures when a pool runs them."""

    tasks: list[tuple]
    futures: list | None


class EpisodeRunner:
    """Runs seeded episodes in ``workers`` processes (in this one when ``workers`` is 1).

    ``submit`` hands a batch to the pool at once and returns; ``results`` waits for it. A
    batch submitted early runs while this process does other work (the experiment starts
    the baselines, which need no training, before it trains). Every episode is seeded, so
    the results do not depend on the order in which they run.
    """

    def __init__(self, workers: int = 2) -> None:
        if not (isinstance(workers, int) and workers >= 1):
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        self.pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) if workers > 1 else None

    def __enter__(self) -> EpisodeRunner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)
            self.pool = None

    def submit(
        self,
        specs: list[PolicySpec],
        episodes: int | list[int],
        seed: int = EVAL_SEED,
        env_kwargs: dict | None = None,
        max_steps: int = EVAL_MAX_STEPS,
        env_id: str = FOLLOW_ENV,
    ) -> Batch:
        """Every policy on the same seeded episodes of ``env_id``; ``episodes`` is one count
        for all, or one per spec (seeds always start at ``seed``)."""
        if env_id not in TASK_ENV_KWARGS:
            raise ValueError(f"env_id must be one of {sorted(TASK_ENV_KWARGS)}, got {env_id!r}")
        counts = [episodes] * len(specs) if isinstance(episodes, int) else list(episodes)
        if len(counts) != len(specs):
            raise ValueError(f"episodes: {len(counts)} counts for {len(specs)} policies")
        tasks = [
            (spec, seed + i, env_kwargs, max_steps, env_id)
            for spec, n in zip(specs, counts, strict=True)
            for i in range(n)
        ]
        futures = None if self.pool is None else [self.pool.submit(_run, task) for task in tasks]
        return Batch(tasks, futures)

    def results(self, batch: Batch, progress=None) -> dict[str, list[EpisodeResult]]:
        """The batch's results by policy name, in seed order; ``progress(1)`` after each episode."""
        out: dict[str, list[EpisodeResult]] = {}
        for k, task in enumerate(batch.tasks):
            result = _run(task) if batch.futures is None else batch.futures[k].result()
            out.setdefault(task[0].name, []).append(result)
            if progress:
                progress(1)
        return out


def evaluate_policies(
    specs: list[PolicySpec],
    episodes: int | list[int],
    seed: int = EVAL_SEED,
    env_kwargs: dict | None = None,
    max_steps: int = EVAL_MAX_STEPS,
    workers: int = 2,
    progress=None,
    env_id: str = FOLLOW_ENV,
) -> dict[str, list[EpisodeResult]]:
    """Every policy on the same seeded episodes of ``env_id``; results by policy name, in
    seed order.

    ``episodes`` is one count for all, or one per spec (seeds always start at ``seed``).
    """
    with EpisodeRunner(workers) as runner:
        batch = runner.submit(specs, episodes, seed, env_kwargs, max_steps, env_id)
        return runner.results(batch, progress)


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


def summarise_docking(results: list[EpisodeResult]) -> dict:
    """The share of episodes that docked with its 95 % bootstrap interval, and the steps
    the docked ones took (mean, median)."""
    docked = np.array([r.docked for r in results], dtype=np.float64)
    steps = np.array([r.steps for r in results if r.docked], dtype=np.float64)
    return {
        "episodes": len(docked),
        "docked_share": float(docked.mean()),
        "docked_share_ci": bootstrap_ci(docked, np.mean),
        "steps_to_dock_mean": float(steps.mean()) if len(steps) else None,
        "steps_to_dock_median": float(np.median(steps)) if len(steps) else None,
        "truncated": int(sum(r.truncated for r in results)),
        "docked": [bool(r.docked) for r in results],
        "steps": [int(r.steps) for r in results],
    }
