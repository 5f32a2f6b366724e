"""What every source of trajectories shares: the :class:`Trajectory`, its errors, the
control rate, and the one way a frame of any size and colour becomes a DiVA frame."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from arena.actions import Action
from diva.errors import LogError
from diva.method.features import FRAME_SHAPE

__all__ = [
    "CONTROL_RATE_HZ",
    "STEP_SECONDS",
    "TRUTH_COLUMNS",
    "LogError",
    "Trajectory",
    "fit_frame",
    "json_default",
    "stack_frames",
    "warn_resized",
]

TRUTH_COLUMNS = ("visible", "bearing", "distance", "gt_action")
STEP_SECONDS = 0.5  # one control step: every log is recorded at this period
CONTROL_RATE_HZ = 1 / STEP_SECONDS


@dataclass
class Trajectory:
    """frames: uint8 (T, 240, 320); actions: int (T,), the action taken at each step;
    times: float (T,) seconds; truth: optional dict of (T,) arrays named as
    TRUTH_COLUMNS; meta: free-form JSON-able metadata."""

    frames: np.ndarray
    actions: np.ndarray
    times: np.ndarray | None = None
    truth: dict[str, np.ndarray] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames)
        if self.frames.ndim != 3 or len(self.frames) == 0:
            raise LogError(f"frames must be a non-empty (T, 240, 320) stack, got shape {self.frames.shape}")
        if self.frames.shape[1:] != FRAME_SHAPE or self.frames.dtype != np.uint8:
            raise LogError(
                f"frames must be uint8 of shape (T, 240, 320), got {self.frames.dtype} {self.frames.shape}"
            )
        n = len(self.frames)
        try:
            self.actions = np.asarray(self.actions, dtype=np.int64)
        except (OverflowError, TypeError, ValueError) as exc:
            raise LogError(f"actions must be integers of the action set ({exc})") from None
        if self.actions.shape != (n,):
            raise LogError(f"actions must have shape ({n},), got {self.actions.shape}")
        if not np.isin(self.actions, [a.value for a in Action]).all():
            known = ", ".join(f"{a.value} ({a.name})" for a in Action)
            raise LogError(f"actions must be among {known}")
        self.times = (
            np.arange(n) * STEP_SECONDS if self.times is None else np.asarray(self.times, dtype=np.float64)
        )
        if self.times.shape != (n,):
            raise LogError(f"times must have shape ({n},), got {self.times.shape}")
        if self.truth is not None:
            for key, values in self.truth.items():
                if key not in TRUTH_COLUMNS:
                    raise LogError(f"unknown ground-truth column {key!r}; known: {TRUTH_COLUMNS}")
                if np.asarray(values).shape != (n,):
                    raise LogError(f"ground-truth column {key!r} must have shape ({n},)")

    def __len__(self) -> int:
        return len(self.frames)


def fit_frame(frame: np.ndarray, where: str, strict: bool) -> tuple[np.ndarray, str | None]:
    """The frame as grey 320 x 240, and its original size when it had to be resized."""
    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if frame.dtype != np.uint8:
        raise LogError(f"{where}: frames must be 8-bit, got {frame.dtype}")
    if frame.shape != FRAME_SHAPE:
        if strict:
            raise LogError(f"{where}: frame is {frame.shape[1]}x{frame.shape[0]}, expected 320x240 (strict)")
        size = f"{frame.shape[1]}x{frame.shape[0]}"
        return cv2.resize(frame, (FRAME_SHAPE[1], FRAME_SHAPE[0]), interpolation=cv2.INTER_AREA), size
    return frame, None


def warn_resized(where: Path | str, resized: list[str], stacklevel: int = 4) -> None:
    """One warning per source for the frames resized to 320 x 240 (``resized``: their sizes)."""
    if resized:
        sizes = ", ".join(sorted(set(resized)))
        warnings.warn(
            f"{where}: {len(resized)} frame(s) of size {sizes} resized to 320x240", stacklevel=stacklevel
        )


def stack_frames(read: list[tuple[np.ndarray, str | None]], where: Path) -> np.ndarray:
    """The frames of :func:`fit_frame`'s results as one (T, 240, 320) stack, with one
    warning for those that were resized."""
    warn_resized(where, [size for _, size in read if size])
    return np.stack([frame for frame, _ in read])


def json_default(value: Any) -> Any:
    """``json.dumps``'s ``default`` for metadata: NumPy scalars and arrays as Python values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"meta value of type {type(value).__name__} is not JSON-serialisable")
