"""Frozen, validated configuration of the simulated lab. SI units throughout."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive finite number, got {value!r}")


def _check_non_negative(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(
                f"{type(obj).__name__}.{name} must be a non-negative finite number, got {value!r}"
            )


@dataclass(frozen=True)
class CameraConfig:
    """The follower's forward pinhole camera.

    width, height: frame size in pixels (columns, rows).
    hfov: horizontal field of view in radians.
    mount_height: height of the optical centre above the floor, metres.
    max_range: farthest distance (m) at which the leader counts as visible.
    noise_std: standard deviation of the additive sensor noise, grey levels.
    blur_sigma: the lens's Gaussian blur, pixels (0 disables it).
    """

    width: int = 320
    height: int = 240
    hfov: float = math.radians(60.0)
    mount_height: float = 0.18
    max_range: float = 3.0
    noise_std: float = 3.0
    blur_sigma: float = 0.8

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 16):
                raise ValueError(f"CameraConfig.{name} must be an integer >= 16, got {value!r}")
        _check_positive(self, "hfov", "mount_height", "max_range")
        _check_non_negative(self, "noise_std", "blur_sigma")
        if self.hfov >= math.pi:
            raise ValueError(f"CameraConfig.hfov must be below pi radians, got {self.hfov!r}")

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
    """

    size: float = 0.2
    wheel_base: float = 0.16
    body_height: float = 0.30
    speed: float = 0.12
    mass: float = 2.0

    def __post_init__(self) -> None:
        _check_positive(self, "size", "wheel_base", "body_height", "speed", "mass")


@dataclass(frozen=True)
class DriftConfig:
    """Mechanical drift of a differential-drive robot.

    calibration_std: std of the relative mismatch between the right and the left
    wheel, drawn once per robot and episode (0.02 means 2 %).
    slip_std: std of the relative per-step slip noise on each wheel.
    """

    calibration_std: float = 0.014
    slip_std: float = 0.02

    def __post_init__(self) -> None:
        _check_non_negative(self, "calibration_std", "slip_std")


@dataclass(frozen=True)
class ArenaConfig:
    """Everything the arena needs. ``layout`` is a name from
    :data:`arena.layout.LAYOUT_NAMES` or ``None`` for a layout drawn from the seed.

    step_seconds: simulated time of one control step (the paper's 2 frames/s).
    substeps: physics substeps inside one control step.
    delta_px: image shift (px at the centre) of one RIGHT/LEFT step (DESIGN.md).
    start_distance: initial leader-follower distance, metres.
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

        if self.layout is not None and self.layout not in LAYOUT_NAMES:
            raise ValueError(
                f"ArenaConfig.layout must be one of {sorted(LAYOUT_NAMES)} or None, got {self.layout!r}"
            )
        _check_positive(self, "step_seconds", "delta_px", "start_distance")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"ArenaConfig.substeps must be an integer >= 1, got {self.substeps!r}")
        if self.delta_px >= self.camera.width / 2:
            raise ValueError(
                f"ArenaConfig.delta_px must be below half the frame width, got {self.delta_px!r}"
            )
        for name, kind in (
            ("camera", CameraConfig),
            ("robot", RobotConfig),
            ("drift", DriftConfig),
        ):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"ArenaConfig.{name} must be a {kind.__name__}")

    @property
    def turn_angle(self) -> float:
        """Heading change (rad) of one RIGHT or LEFT step: atan(delta_px / f)."""
        return math.atan(self.delta_px / self.camera.focal_px)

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
