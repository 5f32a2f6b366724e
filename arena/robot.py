"""A drifting differential-drive robot in a pymunk space.

Driven as in pymunk's ``tank.py`` example: a kinematic control body carries the
commanded velocity, and a pivot joint and a gear joint with bounded forces drag
the dynamic body along, so that walls and obstacles stop it.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from arena.chipmunk import body_angle, body_pose, place_body, put_back, set_body_velocity
from arena.config import DriftConfig, RobotConfig

ROBOT_CATEGORY = 0b01
OBSTACLE_CATEGORY = 0b10


class DiffDriveRobot:
    """A square differential-drive robot.

    Wheel speeds are in m/s. Drift: a per-episode right/left calibration
    mismatch and a per-step slip noise on each wheel, both drawn from the
    Generator handed to :meth:`reset_drift` and :meth:`set_wheel_speeds`.
    """

    def __init__(self, space: pymunk.Space, config: RobotConfig, name: str, *, group: int) -> None:
        if not (isinstance(group, int) and group >= 1):
            raise ValueError(f"group must be an integer >= 1, one per robot, got {group!r}")
        self.config = config
        self.name = name
        self.control_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        moment = pymunk.moment_for_box(config.mass, (config.size, config.size))
        self.body = pymunk.Body(config.mass, moment)
        corner = 0.02  # rounded corners: a sharp corner digs into boxes under torque
        inner = config.size - 2 * corner
        self.shape = pymunk.Poly.create_box(self.body, (inner, inner), corner)
        self.shape.friction = 0.6
        self.shape.elasticity = 0.0
        # A collision group of its own changes nothing of what it collides with;
        # it lets the robot's own sensors look past its body.
        self.shape.filter = pymunk.ShapeFilter(group=group, categories=ROBOT_CATEGORY)
        self.sensor_filter = pymunk.ShapeFilter(group=group)
        self.parts = (self.control_body, self.body, self.shape, *self._new_joints())
        space.add(*self.parts)
        self.calibration = 0.0
        self._speed = 0.0  # m/s, forward, and rad/s, turning: from the commanded wheels
        self._turn_rate = 0.0

    def _new_joints(self) -> tuple[pymunk.PivotJoint, pymunk.GearJoint]:
        """The pivot and gear joints by which the control body drags the robot along."""
        pivot = pymunk.PivotJoint(self.control_body, self.body, (0, 0), (0, 0))
        pivot.max_bias = 0.0
        pivot.max_force = 5.0 * self.config.mass  # about 10 N of wheel traction
        gear = pymunk.GearJoint(self.control_body, self.body, 0.0, 1.0)
        gear.max_bias = 0.0  # a pure angular-velocity constraint: no angle correction
        gear.max_force = 100.0 * self.body.moment
        return pivot, gear

    def rejoin(self, space: pymunk.Space) -> None:
        """Add the robot, taken out of ``space`` with ``take_out(space, robot.parts)``, back in
        as a new robot would be added: at the origin at rest, with no drift, and with new
        joints, since Chipmunk's joints keep the impulses they accumulated. Keeping the
        bodies and the shape spares a reset about a third of its physics (pymunk's objects
        are slow to make)."""
        for body in (self.control_body, self.body):
            # A step of no time moves nothing and clears the bias velocity that the contact
            # solver left on the body for the next step's position (a new body has none).
            pymunk.Body.update_position(body, 0.0)
            place_body(body, 0.0, 0.0, 0.0)
        self.parts = (self.control_body, self.body, self.shape, *self._new_joints())
        put_back(space, self.parts)
        self.calibration = 0.0
        self._speed = 0.0
        self._turn_rate = 0.0

    def place(self, x: float, y: float, heading: float) -> None:
        """Put the robot at rest at (x, y) m with the given heading (rad)."""
        for body in (self.body, self.control_body):
            place_body(body, x, y, heading)

    def reset_drift(self, drift: DriftConfig, rng: np.random.Generator) -> None:
        """Draw this episode's right/left wheel calibration mismatch."""
        self.calibration = float(rng.normal(0.0, drift.calibration_std))

    def set_wheel_speeds(
        self, left: float, right: float, drift: DriftConfig, rng: np.random.Generator
    ) -> None:
        """Command the wheels (m/s) for the next control step, drift and slip included."""
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"wheel speeds must be finite, got left={left!r}, right={right!r}")
        slip = rng.normal(0.0, drift.slip_std, size=2)
        # float64 arithmetic whatever the commands' type (a float32 command is promoted by the
        # slip), kept as floats for the substeps' arithmetic
        left = float(left * (1.0 - self.calibration / 2) * (1.0 + slip[0]))
        right = float(right * (1.0 + self.calibration / 2) * (1.0 + slip[1]))
        self._speed = (left + right) / 2.0
        self._turn_rate = (right - left) / self.config.wheel_base

    def drive(self) -> None:
        """Apply the commanded wheel speeds to the control body; call before a control step's
        first substep, and :meth:`steering` through :func:`arena.chipmunk.steer` before the
        others.

        Only velocities matter: both joints anchor at the bodies' centres and have no
        position correction (``max_bias = 0``), so the control body's own pose never
        enters the solver.
        """
        v, angle = self._speed, body_angle(self.body)
        set_body_velocity(self.control_body, v * math.cos(angle), v * math.sin(angle), self._turn_rate)

    def steering(self) -> tuple[pymunk.Body, pymunk.Body, float]:
        """What :func:`arena.chipmunk.steer` takes to keep the control body's velocity along
        the robot's heading between substeps: the turn rate, set by :meth:`drive`, stays, as
        the solver changes no kinematic body's velocity."""
        return self.body, self.control_body, self._speed

    @property
    def pose(self) -> np.ndarray:
        """(x, y, heading) in metres and radians."""
        return np.array(body_pose(self.body))

    def pose_tuple(self) -> tuple[float, float, float]:
        """(x, y, heading) in metres and radians, as floats: :attr:`pose` without the array."""
        return body_pose(self.body)
