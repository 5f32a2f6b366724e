"""Frozen, validated configuration of the simulated lab. SI units throughout."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

MAX_SPEED = 0.5  # m/s: the fastest wheel speed the physics substeps hold (tests/test_arena.py)
MIN_START_DISTANCE = 0.3  # m: the nearest start a reset places (the bodies must not overlap)


def real_number(value: object) -> bool:
    """A finite real number: an int or float (NumPy's too), not a bool, not a string."""
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def _check_range(obj: object, name: str, low: float, high: float, low_open: bool = False) -> None:
    """``obj.name`` must be a real number (not a bool) in [low, high] ((low, high] if
    ``low_open``); every physical field has such a documented range, so that no value the
    solver or the memory cannot hold is accepted."""
    value = getattr(obj, name)
    if not (real_number(value) and (value > low if low_open else value >= low) and value <= high):
        bounds = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{type(obj).__name__}.{name} must be a number in {bounds}, got {value!r}")


def _check_int(obj: object, name: str, low: int, high: int) -> None:
    value = getattr(obj, name)
    integer = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not (integer and low <= value <= high):
        raise ValueError(f"{type(obj).__name__}.{name} must be an integer in [{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class CameraConfig:
    """The follower's forward pinhole camera.

    width, height: frame size in pixels (columns, rows).
    hfov: horizontal field of view in radians.
    mount_height: height of the optical centre above the floor, metres.
    max_range: farthest distance (m) at which the leader counts as visible.
    noise_std: standard deviation of the additive sensor noise, grey levels.
    blur_sigma: the lens's Gaussian blur, pixels (0 disables it).

    Valid ranges: width [16, 1280], height [16, 960], hfov (0, 3] rad, mount_height
    (0, 2] m, max_range (0, 20] m, noise_std [0, 100], blur_sigma [0, 10].
    """

    width: int = 320
    height: int = 240
    hfov: float = math.radians(60.0)
    mount_height: float = 0.18
    max_range: float = 3.0
    noise_std: float = 3.0
    blur_sigma: float = 0.8

    def __post_init__(self) -> None:
        _check_int(self, "width", 16, 1280)
        _check_int(self, "height", 16, 960)
        _check_range(self, "hfov", 0.0, 3.0, low_open=True)
        _check_range(self, "mount_height", 0.0, 2.0, low_open=True)
        _check_range(self, "max_range", 0.0, 20.0, low_open=True)
        _check_range(self, "noise_std", 0.0, 100.0)
        _check_range(self, "blur_sigma", 0.0, 10.0)

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, from the width and the horizontal field of view."""
        return (self.width / 2.0) / math.tan(self.hfov / 2.0)


@dataclass(frozen=True)
class RobotConfig:
    """A small differential-drive lab robot (both robots share it).

    size: side of the square body, metres. wheel_base: distance between the
    wheels, metres. body_height: visible height of the body, metres.
    speed: nominal forward wheel speed, m/s. mass: kg.

    Valid ranges: size [0.05, 1] m, wheel_base [0.02, 1] m, body_height [0.02, 2] m,
    speed (0, 0.5] m/s (faster, a body moves farther in one physics substep than the
    solver keeps out of a wall), mass [0.1, 100] kg.
    """

    size: float = 0.2
    wheel_base: float = 0.16
    body_height: float = 0.30
    speed: float = 0.12
    mass: float = 2.0

    def __post_init__(self) -> None:
        _check_range(self, "size", 0.05, 1.0)
        _check_range(self, "wheel_base", 0.02, 1.0)
        _check_range(self, "body_height", 0.02, 2.0)
        _check_range(self, "speed", 0.0, MAX_SPEED, low_open=True)
        _check_range(self, "mass", 0.1, 100.0)


@dataclass(frozen=True)
class DriftConfig:
    """Mechanical drift of a differential-drive robot.

    calibration_std: std of the relative mismatch between the right and the left
    wheel, drawn once per robot and episode (0.02 means 2 %).
    slip_std: std of the relative per-step slip noise on each wheel.

    Valid ranges: calibration_std [0, 0.2], slip_std [0, 0.5].
    """

    calibration_std: float = 0.014
    slip_std: float = 0.02

    def __post_init__(self) -> None:
        _check_range(self, "calibration_std", 0.0, 0.2)
        _check_range(self, "slip_std", 0.0, 0.5)


@dataclass(frozen=True)
class ArenaConfig:
    """Everything the arena needs. ``layout`` is a name from
    :data:`arena.layout.LAYOUT_NAMES` or ``None`` for a layout drawn from the seed.

    step_seconds: simulated time of one control step (the paper's 2 frames/s).
    substeps: physics substeps inside one control step.
    delta_px: image shift (px at the centre) of one RIGHT/LEFT step (DESIGN.md).
    start_distance: initial leader-follower distance, metres.

    Valid ranges: step_seconds (0, 5] s, substeps [1, 100], delta_px (0, width / 2) px,
    start_distance [0.3, camera.max_range] m (what a reset can place).
    """

    layout: str | None = "lab"
    step_seconds: float = 0.5
    substeps: int = 5
    delta_px: float = 64.0
    start_distance: float = 0.8
    camera: CameraConfig = field(default_factory=CameraConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    drift: DriftConfig = field(default_factory=DriftConfig)

    def __post_init__(self) -> None:
        from arena.layout import LAYOUT_NAMES

        if self.layout is not None and not (isinstance(self.layout, str) and self.layout in LAYOUT_NAMES):
            raise ValueError(
                f"ArenaConfig.layout must be one of {sorted(LAYOUT_NAMES)} or None, got {self.layout!r}"
            )
        for name, kind in (
            ("camera", CameraConfig),
            ("robot", RobotConfig),
            ("drift", DriftConfig),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"ArenaConfig.{name} must be a {kind.__name__}")
        _check_range(self, "step_seconds", 0.0, 5.0, low_open=True)
        _check_int(self, "substeps", 1, 100)
        _check_range(self, "delta_px", 0.0, 1280.0, low_open=True)
        _check_range(self, "start_distance", MIN_START_DISTANCE, self.camera.max_range)
        if self.delta_px >= self.camera.width / 2:
            raise ValueError(
                f"ArenaConfig.delta_px must be below half the frame width, got {self.delta_px!r}"
            )

    @property
    def turn_angle(self) -> float:
        """Heading change (rad) of one RIGHT or LEFT step: atan(delta_px / f)."""
        return math.atan(self.delta_px / self.camera.focal_px)

    @property
    def turn_rate(self) -> float:
        """The turn rate (rad/s) of a RIGHT or LEFT step: its turn angle over the step."""
        return self.turn_angle / self.step_seconds

    def with_overrides(self, overrides: dict[str, Any] | None) -> ArenaConfig:
        """A copy with fields replaced; nested ``camera``/``robot``/``drift`` take dicts.

        Unknown names raise a ``ValueError`` that names them.
        """
        if not overrides:
            return self
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown arena configuration field(s): {', '.join(unknown)}")
        changes: dict[str, Any] = {}
        for name, value in overrides.items():
            current = getattr(self, name)
            if isinstance(value, dict) and hasattr(current, "__dataclass_fields__"):
                sub_known = {f.name for f in fields(current)}
                sub_unknown = sorted(set(value) - sub_known)
                if sub_unknown:
                    raise ValueError(f"unknown {name} configuration field(s): {', '.join(sub_unknown)}")
                changes[name] = replace(current, **value)
            else:
                changes[name] = value
        return replace(self, **changes)
