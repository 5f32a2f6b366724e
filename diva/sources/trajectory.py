"""What every source of trajectories shares: the :class:`Trajectory`, its errors, the
control rate, and the one way a frame of any size and colour becomes a DiVA frame."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from arena.actions import Action
from diva.errors import LogError
from diva.method.features import FRAME_SHAPE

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


FITS = ("crop", "pad")  # how a frame of another aspect ratio becomes 4:3
MAX_RATE_HZ = 1000.0  # a control rate above any camera's frame rate only repeats frames
MIN_RATE_HZ = 0.001  # one control step in 1000 s; a longer period overflows nothing but means nothing
# frames whose median interval is at least this share of a control period are each a step
# of their own, at their own stamps (control_picks); describe_source and diva train read it
EVERY_FRAME_SHARE = 0.9
MAX_CONTROL_STEPS = 100_000  # control steps of one trajectory: 7.7 GB of 320 x 240 frames at most
# frames of one source read for their times only (a video, a bag's segment, an image folder's
# steps.csv): 80 MB of int64 stamps, 93 hours at 30 fps; only the frames kept are decoded
MAX_SOURCE_FRAMES = 100 * MAX_CONTROL_STEPS
MAX_SPAN_S = 1e8  # seconds a trajectory's frame times may span (three years)
MAX_FRAME_PIXELS = 40_000_000  # a frame larger than this (about 7300 x 5500) is refused unread


def fit_frame(
    frame: np.ndarray, where: str, strict: bool, fit: str = "crop"
) -> tuple[np.ndarray, str | None]:
    """The frame as grey 320 x 240, and what was done to it when it was not that already.

    A frame of another aspect ratio than 4:3 is centre-cropped to 4:3 (``fit="crop"``) or
    padded to it by repeating its edge rows or columns (``fit="pad"``, no new corners), then
    resized; it is never squashed. With ``strict``, any other size is a LogError.
    """
    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    if frame.dtype != np.uint8:
        raise LogError(f"{where}: frames must be 8-bit, got {frame.dtype}")
    if frame.shape == FRAME_SHAPE:
        return frame, None
    height, width = frame.shape
    size = f"{width}x{height}"
    if strict:
        raise LogError(f"{where}: frame is {size}, expected 320x240 (strict)")
    if fit not in FITS:
        raise ValueError(f"fit must be one of {FITS}, got {fit!r}")
    if min(height, width) == 0:
        raise LogError(f"{where}: frame is {size}: it holds no pixel")
    done = f"{size} resized to 320x240"
    if width * 3 != height * 4:
        padded = max(width, round(height * 4 / 3)) * max(height, round(width * 3 / 4))
        if fit == "pad" and padded > MAX_FRAME_PIXELS:  # the padding's size, bounded before it is made
            raise LogError(
                f"{where}: frame is {size}: padded to 4:3 it would hold {padded:,} pixels, more than "
                f"the {MAX_FRAME_PIXELS:,} read; crop it instead (--fit crop)"
            )
        frame, done = _to_four_thirds(frame, fit)
    return cv2.resize(frame, (FRAME_SHAPE[1], FRAME_SHAPE[0]), interpolation=cv2.INTER_AREA), done


def _to_four_thirds(frame: np.ndarray, fit: str) -> tuple[np.ndarray, str]:
    """The frame cropped about its centre, or padded on both sides, to a 4:3 aspect ratio."""
    height, width = frame.shape
    if fit == "crop":
        if width * 3 > height * 4:  # wider than 4:3: keep the centre columns
            keep = max(1, round(height * 4 / 3))
            left = (width - keep) // 2
            out = frame[:, left : left + keep]
        else:
            keep = max(1, round(width * 3 / 4))
            top = (height - keep) // 2
            out = frame[top : top + keep]
        what = "centre-cropped"
    else:
        target_w, target_h = max(width, round(height * 4 / 3)), max(height, round(width * 3 / 4))
        dx, dy = target_w - width, target_h - height
        out = cv2.copyMakeBorder(frame, dy // 2, dy - dy // 2, dx // 2, dx - dx // 2, cv2.BORDER_REPLICATE)
        what = "padded"
    return out, f"{width}x{height} {what} to {out.shape[1]}x{out.shape[0]} (4:3) and resized to 320x240"


def warn_resized(where: Path | str, resized: list[str], stacklevel: int = 4) -> None:
    """One warning per source for the frames fitted to 320 x 240 (``resized``: what was done)."""
    if resized:
        done = "; ".join(sorted(set(resized)))
        warnings.warn(f"{where}: {len(resized)} frame(s): {done}", stacklevel=stacklevel)


def warn_fitted(where: str, done: str) -> None:
    """One warning for a live stream whose frames are not 320 x 240: what was done to the
    first (``done``, from :func:`fit_frame`); the later ones are fitted alike, unsaid."""
    warnings.warn(f"{where}: {done}; the frames that follow are fitted alike", stacklevel=3)


def stack_frames(read: list[tuple[np.ndarray, str | None]], where: Path) -> np.ndarray:
    """The frames of :func:`fit_frame`'s results as one (T, 240, 320) stack, with one
    warning for those that were fitted."""
    warn_resized(where, [size for _, size in read if size])
    return np.stack([frame for frame, _ in read])


def check_columns(
    where: Path | str, times: np.ndarray, truth: dict[str, np.ndarray], actions: np.ndarray | None = None
) -> None:
    """Every column of a log (its ``actions`` too, when given) numbers in their range,
    whatever the source (a steps.csv, a Minari dataset's infos), or a LogError naming the
    column and the first bad row and value."""
    # times may be negative (the NOISY lesion's frames come before the run starts); an
    # unknown bearing or distance is NaN (the irrelevant frames show no leader)
    codes = [a.value for a in Action]
    in_range = {
        "action": lambda v: np.isin(v, codes),
        "time_s": np.isfinite,
        "visible": lambda v: np.isin(v, [0, 1]),
        "bearing": lambda v: np.isnan(v) | (np.abs(v) <= np.pi),
        "distance": lambda v: np.isnan(v) | (v >= 0) & np.isfinite(v),
        "gt_action": lambda v: np.isin(v, codes),
    }
    columns = {"time_s": times, **truth} if actions is None else {"action": actions, "time_s": times, **truth}
    for column, values in columns.items():
        values = np.asarray(values)
        if values.dtype.kind not in "biuf":
            raise LogError(f"{where}: column {column!r} must hold numbers, not {values.dtype}")
        ok = in_range[column](values) if column in in_range else np.ones(len(values), dtype=bool)
        if not ok.all():
            row = int(np.flatnonzero(~ok)[0])
            value = values[row].item()
            allowed = f" (actions are {action_codes()})" if "action" in column else ""
            raise LogError(f"{where}: column {column!r} out of range at row {row}: {value!r}{allowed}")
    if (np.diff(times) < 0).any():
        row = int(np.flatnonzero(np.diff(times) < 0)[0]) + 1
        raise LogError(f"{where}: column 'time_s' goes back in time at row {row}")


def action_codes() -> str:
    """Every action's code and name, as errors list them: "0 AHEAD, 1 RIGHT, ..."."""
    return ", ".join(f"{a.value} {a.name}" for a in Action)


def csv_number(text: str) -> float:
    """A float as a CSV writes one: not '1_0', which Python's float() reads as 10.0, nor one
    with spaces about it."""
    if "_" in text or text != text.strip():
        raise ValueError(f"{text!r} is not a number")
    return float(text)


def check_rate(rate: float, name: str = "rate") -> float:
    """A control rate in Hz: a finite number in [MIN_RATE_HZ, MAX_RATE_HZ]."""
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and MIN_RATE_HZ <= rate <= MAX_RATE_HZ):
        raise ValueError(f"{name} must be a number of Hz in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], got {rate!r}")
    return float(rate)


def control_picks(stamps_ns: np.ndarray, period_ns: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The control times (ns) every ``period_ns`` from the first stamp to the last, and for
    each the index of the latest frame stamped at or before it; ``stamps_ns``: sorted int64.

    A source whose frames come no faster than the control rate (a median interval of at
    least 0.9 periods) keeps every frame at its own stamp instead: a log already at the
    control rate, with a clock's jitter, is not thinned or padded by the rule."""
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    if len(stamps_ns) > MAX_SOURCE_FRAMES:
        raise LogError(f"{where}: {len(stamps_ns):,} frames; a source holds at most {MAX_SOURCE_FRAMES:,}")
    if len(stamps_ns) < 2 or np.median(np.diff(stamps_ns)) >= EVERY_FRAME_SHARE * period_ns:
        if len(stamps_ns) > MAX_CONTROL_STEPS:  # every frame is a control step of its own
            raise LogError(
                f"{where}: {len(stamps_ns):,} frames, each a control step (they come no faster than "
                f"{1e9 / period_ns:g} Hz); a trajectory holds at most {MAX_CONTROL_STEPS:,}"
            )
        return stamps_ns.copy(), np.arange(len(stamps_ns))
    span = int(stamps_ns[-1] - stamps_ns[0])
    steps = span // period_ns + 1
    if steps > MAX_CONTROL_STEPS:
        raise LogError(
            f"{where}: {span / 1e9:.1f} s at {1e9 / period_ns:g} Hz would be {steps:,} control steps "
            f"(at most {MAX_CONTROL_STEPS:,}): lower --rate"
        )
    times = stamps_ns[0] + period_ns * np.arange(steps, dtype=np.int64)
    return times, np.searchsorted(stamps_ns, times, side="right") - 1


def control_times(times: np.ndarray, rate: float, where: str) -> tuple[np.ndarray, np.ndarray, bool]:
    """For frame times (s, rising): the index of the frame each control time at ``rate`` Hz
    gets (:func:`control_picks`), the control times (s), and whether every frame is kept at
    its own time (the times are then ``times`` exactly). Times that go back or span more
    than MAX_SPAN_S are a LogError naming ``where``."""
    span = float(times[-1] - times[0]) if np.isfinite(times).all() else float("nan")
    if not 0 <= span <= MAX_SPAN_S or (np.diff(times) < 0).any():
        raise LogError(
            f"{where}: the frame times must rise over at most {MAX_SPAN_S:g} s (they span {span:g} s)"
        )
    stamps = np.round((times - times[0]) * 1e9).astype(np.int64)
    control, picks = control_picks(stamps, round(1e9 / rate), where)
    whole = len(picks) == len(times) and bool((control == stamps).all())
    return picks, times if whole else times[0] + control * 1e-9, whole


def source_rate(times: np.ndarray) -> dict:
    """What ``meta`` records of a source's frames: their count and median rate (Hz, None
    for one frame or equal times)."""
    interval = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    return {"source_frames": len(times), "source_fps": 1.0 / interval if interval > 0 else None}


def at_control_rate(trajectory: Trajectory, rate: float, where: str) -> Trajectory:
    """The trajectory resampled to ``rate`` Hz by its frame times (:func:`control_picks`):
    its frames, actions and ground truth at each control time. ``meta`` records the
    source's frames and median frame rate, and the rate."""
    rate = check_rate(rate)
    times = trajectory.times
    picks, at, whole = control_times(times, rate, where)
    meta = {**trajectory.meta, **source_rate(times), "rate_hz": rate}
    if whole:
        return Trajectory(trajectory.frames, trajectory.actions, at, trajectory.truth, meta)
    truth = (
        None if trajectory.truth is None else {k: np.asarray(v)[picks] for k, v in trajectory.truth.items()}
    )
    return Trajectory(trajectory.frames[picks], trajectory.actions[picks], at, truth, meta)


def json_default(value: Any) -> Any:
    """``json.dumps``'s ``default`` for metadata: NumPy scalars and arrays as Python values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"meta value of type {type(value).__name__} is not JSON-serialisable")
