"""The drift statistic of the paper (§3.1): how long GoAhead keeps following GoAhead."""

from __future__ import annotations

import numpy as np

from arena.actions import Action
from arena.config import ArenaConfig
from arena.ground_truth import FollowTracker
from arena.sim import Arena

DEFAULT_LOST_AFTER = 3
PAPER_MEAN = 52.7
PAPER_STD = 20.6


def go_ahead_follow_steps(
    episodes: int,
    seed: int = 0,
    config: ArenaConfig | None = None,
    lost_after: int = DEFAULT_LOST_AFTER,
    max_steps: int = 128,
) -> np.ndarray:
    """Follow steps until the track is lost, both robots on GoAhead, one per episode.

    Episode ``i`` is reset with seed ``seed + i``. Frames are not rendered: the
    statistic needs only ground truth. Returns an int array of shape (episodes,).
    """
    arena = Arena(config, leader="go_ahead")
    tracker = FollowTracker(lost_after)
    out = np.empty(episodes, dtype=int)
    for i in range(episodes):
        arena.reset(seed=seed + i)
        tracker.reset()
        while not tracker.lost and arena.steps < max_steps:
            _, gt = arena.step(Action.AHEAD, render=False)
            tracker.update(gt.visible)
        out[i] = tracker.follow_steps
    return out
