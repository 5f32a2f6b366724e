"""The pymunk world: a top-down space (no gravity) built from a :class:`Layout`."""

from __future__ import annotations

import math

import numpy as np
import pymunk

from arena.chipmunk import (
    SpaceQueries,
    body_pose,
    has_collision_handlers,
    needs_pymunk_step,
    put_back,
    set_body_velocity,
    steer,
    step_space,
    take_out,
)
from arena.config import ArenaConfig
from arena.layout import Layout
from arena.robot import OBSTACLE_CATEGORY, ROBOT_CATEGORY, DiffDriveRobot

WALL_RADIUS = 0.02
# Walkers stop when a robot comes this close (m): people step around robots,
# and a kinematic leg must never squeeze a robot through a wall.
WALKER_CAUTION = 0.45

OBSTACLES_ONLY = pymunk.ShapeFilter(mask=OBSTACLE_CATEGORY)

try:  # Chipmunk's own setters, as pymunk's pickling uses them to make exact copies of a space
    from pymunk._chipmunk import lib as _chipmunk

    _CLOCK_SETTERS = (
        _chipmunk.cpSpaceSetShapeIDCounter,
        _chipmunk.cpSpaceSetTimestamp,
        _chipmunk.cpSpaceSetCurrentTimeStep,
    )
except (ImportError, AttributeError):  # another pymunk: worlds are then built afresh each episode
    _CLOCK_SETTERS = None


class WalkerBody:
    """A person: a kinematic body with two legs walking back and forth."""

    def __init__(self, space: pymunk.Space, walker, phase: float) -> None:
        self.walker = walker
        self.start = np.array(walker.start, dtype=float)
        self.end = np.array(walker.end, dtype=float)
        self.length = float(np.linalg.norm(self.end - self.start))
        self.direction = (self.end - self.start) / max(self.length, 1e-9)
        self._start, self._direction = tuple(self.start.tolist()), tuple(self.direction.tolist())
        self.body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        offset = walker.stance / 2
        self.legs = []
        for side in (-1.0, 1.0):
            leg = pymunk.Circle(self.body, walker.leg_radius, (0.0, side * offset))
            leg.filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
            leg.friction = 0.6
            self.legs.append(leg)
        self.body.angle = math.atan2(self.direction[1], self.direction[0])
        self._cos, self._minus_sin = math.cos(self.body.angle), -math.sin(self.body.angle)
        self._leg_sides = (-offset, offset)
        self.add_to(space, phase)

    def add_to(self, space: pymunk.Space, phase: float) -> None:
        """Add the walker to ``space`` at ``phase`` (0..1) of its out-and-back loop, at rest."""
        self.rest_at(phase)
        space.add(self.body, *self.legs)

    def rest_at(self, phase: float) -> None:
        """Put the walker at ``phase`` (0..1) of its out-and-back loop, at rest."""
        self.progress = phase * 2 * max(self.length, 1e-9)  # position along the out-and-back loop
        self.body.position = self._position()
        self.body.velocity = (0.0, 0.0)

    def _position(self) -> tuple[float, float]:
        loop = 2 * max(self.length, 1e-9)
        p = self.progress % loop
        along = p if p <= self.length else loop - p
        (x0, y0), (dx, dy) = self._start, self._direction
        return x0 + dx * along, y0 + dy * along

    def advance(self, dt: float, robots: list[DiffDriveRobot]) -> None:
        """Walk for ``dt`` seconds. A person who finds a robot close ahead turns round;
        one with robots close on both sides waits."""
        if self.length < 1e-6:
            self.body.velocity = (0.0, 0.0)
            return
        hx, hy, _ = body_pose(self.body)
        ahead = behind = False
        for robot in robots:
            rx, ry, _ = body_pose(robot.body)
            if math.hypot(rx - hx, ry - hy) < WALKER_CAUTION:
                offset = np.array([rx, ry]) - np.array([hx, hy])
                if offset @ self._heading() >= 0:
                    ahead = True
                else:
                    behind = True
        if ahead and behind:
            self.body.velocity = (0.0, 0.0)
            return
        if ahead:  # mirror the position on the out-and-back loop: same place, other way
            loop = 2 * self.length
            self.progress = (loop - self.progress % loop) % loop
        old_x, old_y = self._position()
        self.progress += self.walker.speed * dt
        x, y = self._position()
        set_body_velocity(self.body, (x - old_x) / dt, (y - old_y) / dt, 0.0)

    def _heading(self) -> np.ndarray:
        p = self.progress % (2 * self.length)
        return self.direction if p < self.length else -self.direction

    def leg_centres(self) -> list[tuple[float, float]]:
        """World positions (m) of the two legs.

        Chipmunk's ``local_to_world`` for a body that never turns, written out: a walker's
        angle is set once, so its rotation is too, and the legs sit at (0, +-stance/2).
        The arithmetic is Chipmunk's, so the result is the same to the last bit (tested).
        """
        x, y, _ = body_pose(self.body)
        return [(x + self._minus_sin * side, y + self._cos * side) for side in self._leg_sides]


class World:
    """The lab's physics: walls, furniture, walkers, the leader and the follower."""

    def __init__(self, layout: Layout, config: ArenaConfig, rng: np.random.Generator) -> None:
        self.layout = layout
        self.config = config
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.iterations = 15
        if hasattr(self.space, "solver_mode"):  # pymunk 7.4's default, pinned: another changes every episode
            self.space.solver_mode = pymunk.SolverMode.BASELINE
        self.space.collision_slop = 0.001
        self.space.damping = 1.0
        static = self.space.static_body
        shapes: list[pymunk.Shape] = []
        for a, b in layout.wall_segments():
            shapes.append(pymunk.Segment(static, tuple(a), tuple(b), WALL_RADIUS))
        for box in layout.boxes:
            shapes.append(pymunk.Poly(static, [tuple(c) for c in box.corners()]))
        for post in layout.posts:
            shapes.append(pymunk.Circle(static, post.radius, (post.x, post.y)))
        for shape in shapes:
            shape.friction = 0.6
            shape.filter = pymunk.ShapeFilter(categories=OBSTACLE_CATEGORY)
        self.space.add(*shapes)
        self.queries = SpaceQueries(self.space)
        self._static_shape_count = len(shapes)
        self.walkers = [WalkerBody(self.space, w, float(rng.uniform(0.0, 1.0))) for w in layout.walkers]
        self.leader = DiffDriveRobot(self.space, config.robot, "leader", group=1)
        self.follower = DiffDriveRobot(self.space, config.robot, "follower", group=2)
        self.time = 0.0
        self._restarting = False

    @property
    def can_restart(self) -> bool:
        """Whether :meth:`restart` is available: with this pymunk, and unless a restart was
        interrupted (an exception between taking the moving parts out of Chipmunk's space and
        putting them back), after which only a new World is sound."""
        return _CLOCK_SETTERS is not None and not self._restarting

    def restart(self, rng: np.random.Generator) -> None:
        """Start again from what ``World(self.layout, self.config, rng)`` would be, in a fraction
        of its time: the static shapes, the walkers and the robots' bodies stay.

        Chipmunk's solver depends on more than the bodies' states: on the ids it gave the
        shapes, its step counter, the previous step's length, cached contacts and the joints'
        accumulated impulses, and the bias velocities the contact solver leaves on a dynamic
        body. Removing every moving part clears the contacts; the robots get new joints and
        their bodies lose their bias velocities (:meth:`DiffDriveRobot.rejoin`); the walkers,
        kinematic, are put back at rest; the counters are put back where a fresh space has
        them. Parts are added back in the order of a fresh world, so the shapes get its ids.
        The tests check that episodes are then identical, step by step, to those of fresh
        worlds.
        """
        if not self.can_restart:
            raise RuntimeError(
                "World.restart needs pymunk's Chipmunk setters and a world whose last restart "
                "finished; build a new World instead"
            )
        space = self.space
        self._restarting = True  # until the parts are back: an interrupted restart is not resumed
        for walker in self.walkers:
            take_out(space, (walker.body, *walker.legs))
        for robot in self.robots:
            take_out(space, robot.parts)
        set_shape_ids, set_timestamp, set_time_step = _CLOCK_SETTERS
        set_shape_ids(space._space, self._static_shape_count)
        set_timestamp(space._space, 0)
        set_time_step(space._space, 0.0)
        for walker in self.walkers:  # in the order, and with the draws, of a fresh world
            walker.rest_at(float(rng.uniform(0.0, 1.0)))
            put_back(space, (walker.body, *walker.legs))
        for robot in self.robots:  # in the order of a fresh world: the leader first
            robot.rejoin(space)
        self.time = 0.0
        self._restarting = False

    @property
    def robots(self) -> list[DiffDriveRobot]:
        return [self.leader, self.follower]

    def step(self) -> None:
        """Advance one control step (``config.step_seconds``) in ``config.substeps`` substeps."""
        dt = self.config.step_seconds / self.config.substeps
        for walker in self.walkers:  # people decide once a step; they are slow
            walker.advance(self.config.step_seconds, self.robots)
        robots = self.robots
        for robot in robots:
            robot.drive()
        if needs_pymunk_step(self.space):  # after a (re)start: its bookkeeping, once
            self.space.step(dt)
        else:
            step_space(self.space, dt)
        steering = [robot.steering() for robot in robots]
        locked = has_collision_handlers(self.space)  # their callbacks need pymunk's lock
        for _ in range(1, self.config.substeps):
            steer(steering)
            if locked:
                self.space.step(dt)
            else:
                step_space(self.space, dt)
        self.time += self.config.step_seconds

    def clearance(self, x: float, y: float, heading: float, length: float, radius: float) -> float:
        """Free distance (m, at most ``length``) from (x, y) along ``heading`` for a disc."""
        end = (x + length * math.cos(heading), y + length * math.sin(heading))
        alpha = self.queries.first_hit((x, y), end, radius, OBSTACLES_ONLY)
        return length if alpha is None else alpha * length

    def is_free(self, x: float, y: float, radius: float) -> bool:
        """Whether a disc of ``radius`` at (x, y) touches no obstacle or wall."""
        return not self.queries.any_within((x, y), radius, OBSTACLES_ONLY)

    def line_of_sight(self, a, b) -> bool:
        """Whether the straight line from a to b, each (x, y) m, crosses no obstacle, wall or
        walker."""
        return self.queries.first_hit(tuple(a), tuple(b), 0.0, OBSTACLES_ONLY) is None

    def proximity(self, robot: DiffDriveRobot, angles: np.ndarray, reach: float) -> np.ndarray:
        """Proximity readings in [0, 1] (1 = touching) along ``angles`` (rad, robot frame).

        Rays start at the robot's front edge and see obstacles and the other robot, not
        the robot itself (its shape has a collision group of its own).
        """
        x, y, heading = robot.pose_tuple()
        start_offset = robot.config.size / 2 + 0.01
        readings = np.zeros(len(angles))
        first_hit = self.queries.first_hit
        for i, angle in enumerate(angles.tolist()):
            direction = (math.cos(heading + angle), math.sin(heading + angle))
            a = (x + start_offset * direction[0], y + start_offset * direction[1])
            b = (a[0] + reach * direction[0], a[1] + reach * direction[1])
            alpha = first_hit(a, b, 0.0, robot.sensor_filter)
            if alpha is not None:
                readings[i] = 1.0 - alpha
        return readings


__all__ = ["World", "ROBOT_CATEGORY", "OBSTACLE_CATEGORY", "OBSTACLES_ONLY"]
