"""The arena: a seeded lab with a leader, a follower and the follower's camera."""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from arena.actions import VELOCITY_UNITS, Action
from arena.camera import Camera
from arena.config import MIN_START_DISTANCE, ArenaConfig, CameraConfig, RobotConfig, real_number
from arena.ground_truth import GroundTruth, ground_truth_action, relative_bearing_distance
from arena.layout import Layout, make_layout
from arena.leader import Braitenberg, GoAhead, make_leader
from arena.topdown import render_top_down
from arena.world import World

# The named layouts keep the same textures whatever the episode seed.
_NAMED_TEXTURE_SEED = 20140915


@functools.lru_cache(maxsize=8)
def _named_camera(layout: str, camera: CameraConfig, robot: RobotConfig) -> Camera:
    """The camera of a named layout, built once per process and configuration: the arenas
    of a vector env render through twins of it (:meth:`Camera.twin`), which share its
    2.3 MB texture atlas and so keep one copy of it in the CPU's caches (eight copies
    made each env step 1.2x slower, measured on 2 cores)."""
    return Camera(
        make_layout(layout, np.random.default_rng()),  # a named layout draws nothing
        camera,
        robot,
        np.random.default_rng(_NAMED_TEXTURE_SEED),
        _NAMED_TEXTURE_SEED + 1,
    )


class Arena:
    """The simulated lab. All randomness comes from the Generator seeded in :meth:`reset`.

    A control step lasts ``config.step_seconds``. The follower's actions:
    AHEAD drives both wheels at the nominal speed; RIGHT and LEFT keep that
    forward speed and add a wheel-speed difference that turns the robot by
    ``config.turn_angle`` (the angle whose image shift at the centre is
    ``delta_px``) during the step, so a turn is an arc, not a turn on the spot;
    STOP commands both wheels to zero for the step. Both robots suffer the same
    kind of drift (calibration and slip).
    """

    def __init__(
        self, config: ArenaConfig | None = None, leader: str | GoAhead | Braitenberg | Any = "go_ahead"
    ) -> None:
        self.config = config if config is not None else ArenaConfig()
        self.leader_policy = make_leader(leader)
        self.rng = np.random.default_rng()
        self._layout_cache: Layout | None = None
        self._camera_cache: Camera | None = None
        self.world: World | None = None
        self.camera: Camera | None = None
        self.steps = 0
        cfg = self.config
        # Each action's (left, right) wheel commands (m/s), from its VELOCITY_UNITS: a turn
        # adds the wheel-speed difference that turns the robot by cfg.turn_angle over the
        # step. Derived once; the config is frozen.
        speed = cfg.robot.speed
        turn = cfg.turn_rate * cfg.robot.wheel_base / 2
        self._wheel_speeds = {
            int(a): (linear * speed - angular * turn, linear * speed + angular * turn)
            for a, (linear, angular) in VELOCITY_UNITS.items()
        }
        self._half_fov, self._turn_angle = cfg.camera.hfov / 2, cfg.turn_angle

    # -- episode -----------------------------------------------------------------------------
    def reset(
        self,
        seed: int | None = None,
        start_distance: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> tuple[np.ndarray, GroundTruth]:
        """Start an episode: the follower behind the leader, aligned, at a free spot.

        ``seed`` starts a fresh Generator; ``rng`` hands one over (the env passes
        its ``np_random``). Returns the first frame and ground truth.
        """
        if rng is not None:
            self.rng = rng
        elif seed is not None:
            self.rng = np.random.default_rng(seed)
        distance = self.config.start_distance if start_distance is None else start_distance
        if not (real_number(distance) and MIN_START_DISTANCE <= distance <= self.config.camera.max_range):
            raise ValueError(
                f"start_distance must be within [{MIN_START_DISTANCE}, {self.config.camera.max_range}] m, "
                f"got {start_distance!r}"
            )
        distance = float(distance)
        if self.config.layout is None:
            layout = make_layout(None, self.rng)
            camera = Camera(
                layout,
                self.config.camera,
                self.config.robot,
                self.rng,
                int(self.rng.integers(2**31)),
            )
        else:
            if self._layout_cache is None:
                self._layout_cache = make_layout(self.config.layout, self.rng)
                self._camera_cache = _named_camera(
                    self.config.layout, self.config.camera, self.config.robot
                ).twin()
            layout, camera = self._layout_cache, self._camera_cache
        if self.world is not None and self.world.layout is layout and self.world.can_restart:
            self.world.restart(self.rng)  # a named layout: the same static scene each episode
        else:
            self.world = World(layout, self.config, self.rng)
        self.layout = layout
        self.camera = camera
        self._place_start(distance)
        for robot in self.world.robots:
            robot.reset_drift(self.config.drift, self.rng)
        self.leader_policy.reset()
        self.steps = 0
        return self.observe()

    def _place_start(self, distance: float, runway: float = 5.0, attempts: int = 300) -> None:
        """Put the robots at the first free candidate pose with ``distance + runway`` metres of
        free path ahead, or else at the candidate with the longest free path."""
        world = self.world
        radius = self.config.robot.size * 0.75
        wanted = distance + runway
        state = self.rng.bit_generator.state
        candidates = self._candidates(attempts)
        chosen, made = None, attempts
        # A pose whose ray meets the room's walls sooner cannot have the runway (the free path
        # of a disc is shorter): only the others are worth pymunk's queries, in draw order.
        for i in np.flatnonzero(self._walls_allow(candidates, wanted)).tolist():
            x, y, heading = candidates[i].tolist()
            if world.is_free(x, y, radius) and world.clearance(x, y, heading, wanted, radius) >= wanted:
                chosen, made = (x, y, heading), i + 1
                break
        if chosen is None:  # no runway anywhere: the longest free path, the first on ties
            best = None
            for x, y, heading in candidates.tolist():
                if world.is_free(x, y, radius):
                    free = world.clearance(x, y, heading, wanted, radius)
                    if best is None or free > best[0]:
                        best = (free, x, y, heading)
            if best is None or best[0] < distance + radius:
                raise RuntimeError("no free start pose found in this layout")
            chosen = best[1:]
        # Only the draws of the attempts actually made are consumed from the stream.
        self.rng.bit_generator.state = state
        self.rng.random(3 * made)
        x, y, heading = chosen
        leader = np.array([x + distance * math.cos(heading), y + distance * math.sin(heading), heading])
        self.place(np.array([x, y, heading]), leader)

    def _candidates(self, attempts: int) -> np.ndarray:
        """``attempts`` candidate start poses (x m, y m, heading rad), shape (attempts, 3), in
        one draw: the same numbers, in the same order, as one scalar ``uniform`` draw per
        coordinate (``Generator.uniform`` is ``low + (high - low) * random()``, written out
        here: half its time, and two roundings on every platform, where a compiler may fuse
        uniform's into one). The caller puts back the stream's state and consumes only the
        attempts it made."""
        low = np.array((0.4, 0.4, -math.pi))
        span = np.array((self.layout.width - 0.4, self.layout.depth - 0.4, math.pi)) - low
        return low + span * self.rng.random((attempts, 3))

    def _walls_allow(self, poses: np.ndarray, length: float) -> np.ndarray:
        """Whether the room's walls are at least ``length`` m from each pose (x, y, heading),
        shape (n, 3), along its heading, shape (n,) bool: a pose that fails cannot have the
        free path of a disc, which meets a wall a radius sooner than the ray, so rounding
        here changes no start. Products rather than quotients: no division by a zero cosine."""
        x, y, heading = poses.T
        c, s = np.cos(heading), np.sin(heading)
        gap_x = np.where(c > 0, self.layout.width - x, x)  # to the wall ahead, across x
        gap_y = np.where(s > 0, self.layout.depth - y, y)
        return (gap_x >= length * np.abs(c)) & (gap_y >= length * np.abs(s))

    def place(self, follower_pose: np.ndarray, leader_pose: np.ndarray) -> None:
        """Put both robots at rest at the given (x, y, heading) poses (metres, radians)."""
        self.world.follower.place(*map(float, follower_pose))
        self.world.leader.place(*map(float, leader_pose))

    def step(self, action: Action | int, render: bool = True) -> tuple[np.ndarray | None, GroundTruth]:
        """One control step: the follower takes ``action``, the leader its controller's.

        Returns the new frame (``None`` when ``render`` is false) and ground truth.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        wheels = (
            self._wheel_speeds.get(int(action))
            if isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_))
            else None
        )
        if wheels is None:
            raise ValueError(f"action must be one of {[a.value for a in Action]}, got {action!r}")
        cfg = self.config
        self.world.follower.set_wheel_speeds(*wheels, cfg.drift, self.rng)
        left, right = self.leader_policy.wheel_speeds(self.world, self.world.leader)
        self.world.leader.set_wheel_speeds(left, right, cfg.drift, self.rng)
        self.world.step()
        self.steps += 1
        return self._sense(render)

    # -- sensing -----------------------------------------------------------------------------
    def camera_pose(self) -> np.ndarray:
        """The camera's (x, y, heading): the follower's front edge, looking along its heading."""
        x, y, heading = self.world.follower.pose_tuple()
        ahead = self.config.robot.size / 2
        return np.array([x + ahead * math.cos(heading), y + ahead * math.sin(heading), heading])

    def walker_legs(self) -> np.ndarray:
        if not self.world.walkers:
            return np.zeros((0, 2))
        return np.array([leg for walker in self.world.walkers for leg in walker.leg_centres()])

    def render_frame(self, noise: bool = True) -> np.ndarray:
        """The follower's camera frame, uint8 (height, width)."""
        return self._render(self.camera_pose(), self.world.leader.pose, noise)

    def ground_truth(self) -> GroundTruth:
        return self._truth(self.camera_pose(), self.world.leader.pose)

    def observe(self) -> tuple[np.ndarray, GroundTruth]:
        return self._sense(True)

    def _sense(self, render: bool) -> tuple[np.ndarray | None, GroundTruth]:
        """The frame (when ``render``) and the ground truth, from one reading of the poses."""
        camera, leader = self.camera_pose(), self.world.leader.pose
        return (self._render(camera, leader, True) if render else None), self._truth(camera, leader)

    def _render(self, camera_pose: np.ndarray, leader_pose: np.ndarray, noise: bool) -> np.ndarray:
        return self.camera.render(camera_pose, leader_pose, self.walker_legs(), self.rng if noise else None)

    def _truth(self, cam: np.ndarray, leader: np.ndarray) -> GroundTruth:
        cam_x, cam_y, cam_heading = cam.tolist()  # floats: the same arithmetic, fewer NumPy scalars
        leader_x, leader_y, _ = leader.tolist()
        bearing, distance = relative_bearing_distance((cam_x, cam_y, cam_heading), (leader_x, leader_y))
        visible = (
            abs(bearing) <= self._half_fov
            and distance <= self.config.camera.max_range
            and self.world.line_of_sight((cam_x, cam_y), (leader_x, leader_y))
        )
        return GroundTruth(bearing, distance, bool(visible), ground_truth_action(bearing, self._turn_angle))

    def top_down(self) -> np.ndarray:
        """A uint8 RGB (H, W, 3) top-down picture of the arena."""
        return render_top_down(
            self.layout,
            self.world.leader.pose,
            self.world.follower.pose,
            self.walker_legs(),
            self.config.robot.size,
            self.config.camera.hfov,
            self.config.camera.max_range,
        )
