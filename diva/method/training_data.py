"""The learning data of value learning: each run's frames, in time order, as ranked states."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from diva.errors import LogError


class Run(Protocol):
    """What the method needs of a trajectory (a :class:`diva.sources.trajectory.Trajectory`):
    its frames in time order, uint8 (T, 240, 320)."""

    frames: np.ndarray

    def __len__(self) -> int: ...


def training_set(trajectories: list[Run], features) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X (N, n_features) float32, y = -t (N,) and groups (N,) for value learning.

    ``trajectories``: a list of runs, each with ``frames`` uint8 (T, 240, 320) in time
    order (a :class:`diva.sources.trajectory.Trajectory`); ``features``: a
    :class:`~diva.method.features.KeypointGrid`.
    """
    if not trajectories:
        raise LogError("no trajectories to learn from")
    for i, traj in enumerate(trajectories):
        if len(traj) < 2:
            raise LogError(f"trajectory {i} has {len(traj)} state(s): it gives no pair to rank")
    X = np.concatenate([features.transform(traj.frames) for traj in trajectories])
    return (X, *ranked_states([len(traj) for traj in trajectories]))


def ranked_states(lengths: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """y = -t (N,) float64 and groups (N,) int of runs of these lengths, stacked in order:
    every state is preferred to the later ones of its run (Murphy's law)."""
    y = [-np.arange(n, dtype=np.float64) for n in lengths]
    groups = [np.full(n, i) for i, n in enumerate(lengths)]
    return np.concatenate([np.zeros(0), *y]), np.concatenate([np.zeros(0, int), *groups])
