"""What the simulator knows and a camera log does not: the leader seen from the follower."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from arena.actions import Action


@dataclass(frozen=True)
class GroundTruth:
    """The leader in the follower's camera frame.

    bearing: rad, counter-clockwise from the optical axis (left is positive).
    distance: m, from the camera to the leader's centre.
    visible: inside the field of view, within range, and not hidden.
    gt_action: AHEAD when |bearing| is within half a turn step, else the turn toward it.
    """

    bearing: float
    distance: float
    visible: bool
    gt_action: Action


def ground_truth_action(bearing: float, turn_angle: float) -> Action:
    """AHEAD within half a turn step of the axis, else RIGHT (bearing < 0) or LEFT."""
    if abs(bearing) <= turn_angle / 2:
        return Action.AHEAD
    return Action.RIGHT if bearing < 0 else Action.LEFT


def relative_bearing_distance(camera_pose, target) -> tuple[float, float]:
    """Bearing (rad, left positive) and distance (m) of ``target`` (x, y) from ``camera_pose``
    (x, y, heading): arrays or sequences of floats."""
    dx, dy = float(target[0] - camera_pose[0]), float(target[1] - camera_pose[1])
    heading = float(camera_pose[2])
    bearing = math.atan2(dy, dx) - heading
    bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
    return bearing, math.hypot(dx, dy)


class FollowTracker:
    """The follow score (the paper's following time, as episodes count it here) and the "track
    lost" rule, shared by the arena and the env.

    ``update(visible)`` once per step. ``follow_steps`` counts steps with the
    leader visible; the track is ``lost`` once it has not been visible for
    ``lost_after`` consecutive steps.
    """

    def __init__(self, lost_after: int) -> None:
        integer = isinstance(lost_after, (int, np.integer)) and not isinstance(lost_after, (bool, np.bool_))
        if not (integer and lost_after >= 1):
            raise ValueError(f"lost_after must be an integer >= 1, got {lost_after!r}")
        self.lost_after = int(lost_after)
        self.reset()

    def reset(self) -> None:
        self.follow_steps = 0
        self.unseen_streak = 0
        self.lost = False

    def update(self, visible: bool) -> bool:
        """Record one step; returns whether the track is now lost."""
        if visible:
            self.follow_steps += 1
            self.unseen_streak = 0
        else:
            self.unseen_streak += 1
            if self.unseen_streak >= self.lost_after:
                self.lost = True
        return self.lost
