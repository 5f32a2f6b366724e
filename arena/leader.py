"""Controllers of the leader robot: they return wheel speeds (m/s) for the next step."""

from __future__ import annotations

import math

import numpy as np

from arena.robot import DiffDriveRobot
from arena.world import World


class GoAhead:
    """Equal wheel commands: drift alone bends the path (the paper's π0).

    speed_factor: the commanded speed as a multiple of the robot's nominal speed
    (1.0 by default); another factor gives a leader that drives slower or faster than
    a follower on AHEAD, so that the distance between them drifts too.
    """

    name = "go_ahead"

    def __init__(self, speed_factor: float = 1.0) -> None:
        if not (
            isinstance(speed_factor, (int, float)) and math.isfinite(speed_factor) and 0 < speed_factor <= 2
        ):
            raise ValueError(f"speed_factor must be a number in (0, 2], got {speed_factor!r}")
        self.speed_factor = float(speed_factor)

    def reset(self) -> None:
        pass

    def wheel_speeds(self, world: World, robot: DiffDriveRobot) -> tuple[float, float]:
        speed = robot.config.speed * self.speed_factor
        return speed, speed


class Braitenberg:
    """Braitenberg obstacle avoidance from simulated proximity sensors.

    Four rays at ±0.35 and ±0.9 rad see ``reach`` metres ahead (pymunk segment
    queries). An obstacle on the left speeds up the left wheel and slows the
    right one, so the robot turns away from it, abruptly when it is close.
    """

    name = "braitenberg"
    ANGLES = np.array([0.9, 0.35, -0.35, -0.9])  # left to right

    def __init__(self, reach: float = 0.7, gain: float = 2.5) -> None:
        self.reach = reach
        self.gain = gain

    def reset(self) -> None:
        pass

    def wheel_speeds(self, world: World, robot: DiffDriveRobot) -> tuple[float, float]:
        speed = robot.config.speed
        readings = world.proximity(robot, self.ANGLES, self.reach).tolist()  # floats: faster arithmetic
        left_near, left_far, right_far, right_near = readings
        on_left = 0.7 * left_near + 1.0 * left_far
        on_right = 0.7 * right_near + 1.0 * right_far
        turn = self.gain * (on_left - on_right)
        # a blocked front (both sides) makes it turn on the spot, leftwards by default
        if left_far > 0.6 and right_far > 0.6 and abs(turn) < 0.5:
            turn = 1.5
        forward = speed * (1.0 - 0.7 * max(left_far, right_far))
        return forward + turn * speed, forward - turn * speed


LEADERS = {"go_ahead": GoAhead, "braitenberg": Braitenberg}


def make_leader(leader):
    """The leader controller called ``leader`` ("go_ahead" or "braitenberg"), or
    ``leader`` itself when it already is a controller (an object with ``reset()`` and
    ``wheel_speeds(world, robot)``, as ``arena.docking.Parked``)."""
    if callable(getattr(leader, "wheel_speeds", None)) and callable(getattr(leader, "reset", None)):
        return leader
    try:
        return LEADERS[leader]()
    except (KeyError, TypeError):
        raise ValueError(f"unknown leader {leader!r}; known: {sorted(LEADERS)}") from None
