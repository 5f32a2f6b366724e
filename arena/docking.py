"""The docking task (paper §5): drive up to a parked robot and dock to its back.

In a swarm, robots dock to each other. Here the second robot of the arena (the
"leader" of the follow task) is the dock: parked, it never moves, and the follower
must reach its back, straight on. Its ground truth is the follow task's (the dock's
bearing and distance from the camera), so the cameras, the drift and the logs are the
same; this module adds what differs:

* :class:`Parked`, the dock's controller (both wheels at zero);
* where an episode starts (:func:`place_for_docking`: the dock ahead, 1 to 2 m away, the
  robot turned up to 20 degrees off it about its centre);
* when the follower is docked (:func:`is_docked`);
* the naive runs of §5 (:func:`undock_arena`, :class:`Undocking`): both robots start
  docked, the dock undocks, driving away along an arc (drawn per run) with drift, while
  the follower holds still, so that every view is worse than the one before.
"""

from __future__ import annotations

import math

import numpy as np

from arena.config import MIN_START_DISTANCE, ArenaConfig
from arena.ground_truth import GroundTruth
from arena.robot import DiffDriveRobot
from arena.sim import Arena
from arena.world import World

DOCK_DISTANCE = 0.25  # m, from the camera to the dock's centre: a gap of 0.15 m to its back
DOCK_BEARING = math.radians(15.0)  # the dock this close to the camera axis, or not docked
START_DISTANCES = (1.0, 2.0)  # m, centre to centre: where episodes start
START_BEARING = math.radians(20.0)  # the dock's bearing at the start: up to this either side
UNDOCK_SPEED_FACTOR = 0.5  # the undocking robot's speed: 3.8 m in 128 steps, past the camera's 3 m
UNDOCK_CURVATURE = (0.05, 0.3)  # 1/m: the range of |curvature| of its path


class Parked:
    """The dock's controller: both wheels at zero (multiplicative slip keeps them there)."""

    name = "parked"

    def reset(self) -> None:
        pass

    def wheel_speeds(self, world: World, robot: DiffDriveRobot) -> tuple[float, float]:
        return 0.0, 0.0


def is_docked(truth: GroundTruth) -> bool:
    """The camera within DOCK_DISTANCE of the dock's centre, the dock in view within
    DOCK_BEARING of the axis."""
    return bool(truth.visible and truth.distance <= DOCK_DISTANCE and abs(truth.bearing) <= DOCK_BEARING)


def place_for_docking(
    arena: Arena,
    rng: np.random.Generator,
    distances: tuple[float, float] = START_DISTANCES,
    max_bearing: float = START_BEARING,
) -> tuple[np.ndarray, GroundTruth]:
    """Reset ``arena`` for a docking episode: the dock ``U(distances)`` metres ahead (centre
    to centre) at a free spot, then the follower turned in place about its centre by
    ``U(-max_bearing, max_bearing)`` rad (the camera, ahead of that centre, then sees the
    dock a little further off its axis). Returns the first frame and ground truth."""
    distance = float(rng.uniform(*distances))
    arena.reset(start_distance=distance, rng=rng)
    follower = arena.world.follower.pose.copy()
    follower[2] += float(rng.uniform(-max_bearing, max_bearing))
    arena.place(follower, arena.world.leader.pose.copy())
    return arena.observe()


class Undocking:
    """The dock's controller in a naive run: it drives away at ``speed_factor`` times the
    nominal speed along an arc of ``curvature`` (1/m, left positive), drift on top: it
    wanders off sideways as it shrinks into the distance."""

    name = "undocking"

    def __init__(self, speed_factor: float = UNDOCK_SPEED_FACTOR, curvature: float = 0.0) -> None:
        if not (isinstance(speed_factor, (int, float)) and 0 < speed_factor <= 2):
            raise ValueError(f"speed_factor must be a number in (0, 2], got {speed_factor!r}")
        if not (isinstance(curvature, (int, float)) and abs(curvature) <= UNDOCK_CURVATURE[1]):
            raise ValueError(
                f"curvature must be a number within ±{UNDOCK_CURVATURE[1]} 1/m, got {curvature!r}"
            )
        self.speed_factor, self.curvature = float(speed_factor), float(curvature)

    def reset(self) -> None:
        pass

    def wheel_speeds(self, world: World, robot: DiffDriveRobot) -> tuple[float, float]:
        speed = robot.config.speed * self.speed_factor
        turn = speed * self.curvature * robot.config.wheel_base / 2  # omega = v * curvature
        return speed - turn, speed + turn


def undock_curvature(seed: int, index: int) -> float:
    """The arc of undocking run ``index`` of a recording seeded ``seed``: |curvature| drawn
    uniformly in UNDOCK_CURVATURE, to the left in the even runs, to the right in the odd."""
    magnitude = float(np.random.default_rng([seed, index]).uniform(*UNDOCK_CURVATURE))
    return magnitude if index % 2 == 0 else -magnitude


def undock_arena(layout: str | None = "lab", curvature: float = 0.0) -> Arena:
    """The arena of a naive undocking run (:class:`Undocking`); reset it with
    ``start_distance`` = :data:`MIN_START_DISTANCE` (docked) and step the follower with STOP."""
    return Arena(ArenaConfig(layout=layout), leader=Undocking(UNDOCK_SPEED_FACTOR, curvature))


__all__ = [
    "DOCK_BEARING",
    "DOCK_DISTANCE",
    "MIN_START_DISTANCE",
    "Parked",
    "Undocking",
    "is_docked",
    "place_for_docking",
    "undock_arena",
    "undock_curvature",
]
