"""Shared benchmark data: real keypoint features from simulated go-ahead logs."""

from __future__ import annotations

import numpy as np

from arena.actions import Action
from arena.sim import Arena
from diva.method.features import KeypointGrid


def go_ahead_frames(trajectories: int, steps: int, seed: int = 0) -> list[np.ndarray]:
    """``trajectories`` go-ahead recordings of ``steps`` frames each (uint8 (T, 240, 320))."""
    arena = Arena(leader="go_ahead")
    out = []
    for k in range(trajectories):
        frame, _ = arena.reset(seed=seed + k)
        frames = [frame]
        for _ in range(steps - 1):
            frame, _ = arena.step(Action.AHEAD)
            frames.append(frame)
        out.append(np.stack(frames))
    return out


def go_ahead_features(trajectories: int, steps: int, seed: int = 0, features: KeypointGrid | None = None):
    """X (K*T, n_features) float32, y = -t, groups: DiVA's training data."""
    features = features or KeypointGrid()
    recs = go_ahead_frames(trajectories, steps, seed)
    X = np.concatenate([features.transform(r) for r in recs])
    y = np.tile(-np.arange(steps, dtype=np.float64), trajectories)
    groups = np.repeat(np.arange(trajectories), steps)
    return X, y, groups
