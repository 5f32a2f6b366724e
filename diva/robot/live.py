"""The live loop: a trained controller deciding on a camera's frames at the control rate.

:func:`run_live` reads frames from a ``cv2.VideoCapture`` source (a camera index, a video
file or a stream URL), decides on one frame per control period and hands each decision
to ``emit`` (``diva live`` prints it as one JSON line for a robot driver). The source's
clock decides when: a video's own time (frame index / fps) for files, so a 30 s video
gives 60 decisions at 2 Hz however fast it is read; the wall clock for cameras and
streams. With ``record``, the decided frames and actions are written as a DiVA log
folder, so live runs become training data.
"""

from __future__ import annotations

import os
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from arena.actions import Action
from diva.method.controller import DivaController, is_blind
from diva.sources.log_folder import TrajectoryWriter
from diva.sources.trajectory import LogError, fit_frame, warn_fitted
from diva.sources.video import check_video_name, check_video_size


class StreamError(RuntimeError):
    """The source stopped giving frames before its end (a camera unplugged, a cut file)."""


@dataclass(frozen=True)
class Decision:
    """One control step: its index ``t``, the source time ``time_s`` (s) of the frame it
    decided on, the chosen ``action`` and the candidate ``values`` (action name: V).
    ``blind``: every candidate had the same value, so the model saw nothing to choose by
    (a frame without texture, or features the model gives no weight) and the action is
    AHEAD by default."""

    t: int
    time_s: float
    action: Action
    values: dict[str, float]

    @property
    def blind(self) -> bool:
        return is_blind(list(self.values.values()))

    @classmethod
    def of(cls, controller: DivaController, t: int, time_s: float, action: Action) -> Decision:
        """Decision ``t`` at ``time_s`` (s): ``action``, which ``controller`` has just
        chosen, with the values it gave each of its actions."""
        values = {a.name: float(v) for a, v in zip(controller.actions, controller.last_values, strict=True)}
        return cls(t, time_s, action, values)

    def as_json(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "time_s": self.time_s,
            "action": self.action.name,
            "values": self.values,
            "blind": self.blind,
        }


def open_source(source: str, timeout: float = 10.0) -> tuple[Any, bool]:
    """A ``cv2.VideoCapture`` for a camera index ("0") or device ("/dev/video0"), a video
    file or a URL, and whether it is a file (whose frames carry their own time). A path that
    does not exist is refused at once; a LogError names what cannot open,
    within ``timeout`` seconds for a stream (FFmpeg's open and read timeouts). The open
    runs in a thread of its own and this one waits in short steps, so that Ctrl-C stops
    the wait at once (OpenCV holds the thread that opens a silent stream)."""
    device = os.path.exists(source) and stat.S_ISCHR(os.stat(source).st_mode)  # /dev/video0
    is_file = os.path.exists(source) and not device
    if is_file and not os.path.isfile(source):
        raise LogError(f"{source}: not a regular file nor a camera device (a pipe, a socket?)")
    if not (is_file or device or source.isdigit() or "://" in source):
        raise LogError(f"{source}: no such file (nor a camera index such as 0, nor a URL)")
    if is_file:
        check_video_name(source)
    done: dict[str, Any] = {}

    def open_it() -> None:
        if source.isdigit() and not is_file:  # a file named 0 is a file
            done["capture"] = cv2.VideoCapture(int(source))
            return
        ms = int(timeout * 1000)
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
        done["capture"] = cv2.VideoCapture(source, cv2.CAP_ANY, params)

    opener = threading.Thread(target=open_it, daemon=True)
    opener.start()
    deadline = time.monotonic() + timeout + 5.0
    while opener.is_alive() and time.monotonic() < deadline:
        opener.join(0.1)  # KeyboardInterrupt is raised here, between the short waits
    capture = done.get("capture")
    if capture is None or not capture.isOpened():
        what = "video file" if is_file else "camera" if source.isdigit() or device else "stream"
        if capture is None:  # still opening at the deadline
            raise LogError(f"{source}: the {what} did not open within {timeout:g} s (--timeout)")
        raise LogError(f"{source}: the {what} cannot be opened (not a video OpenCV can decode?)")
    try:
        check_video_size(capture, source)
    except LogError:
        capture.release()
        raise
    return capture, is_file


class _Clock:
    """The time of each frame read: video time for files, wall time from the start otherwise."""

    def __init__(self, capture: Any, is_file: bool, realtime: bool) -> None:
        self.fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0) if is_file else 0.0
        self.capture, self.is_file, self.realtime = capture, is_file, realtime
        self.start = time.monotonic()

    def time_of(self, index: int) -> float:
        if not self.is_file:
            return time.monotonic() - self.start
        video_time = index / self.fps if self.fps > 0 else self.capture.get(cv2.CAP_PROP_POS_MSEC) / 1e3
        if self.realtime:  # replay a file as a camera would give it
            time.sleep(max(0.0, video_time - (time.monotonic() - self.start)))
        return video_time


def run_live(
    controller: DivaController,
    capture: Any,
    is_file: bool,
    emit: Callable[[Decision], None],
    rate: float = 2.0,
    record: str | os.PathLike | None = None,
    max_steps: int | None = None,
    realtime: bool = False,
    meta: dict[str, Any] | None = None,
    fit: str = "crop",
) -> int:
    """Decide at ``rate`` Hz until the stream ends (or ``max_steps`` decisions); returns
    the number of decisions. Frames of another shape are fitted as ``fit`` says
    (:func:`~diva.sources.trajectory.fit_frame`). A file that ends before its declared
    frame count, or a camera or stream that stops giving frames, raises StreamError after
    the decisions made so far are emitted and recorded; Ctrl-C (KeyboardInterrupt)
    likewise stops after recording."""
    if not (rate > 0 and np.isfinite(rate)):
        raise ValueError(f"rate must be a positive number of Hz, got {rate!r}")
    writer = TrajectoryWriter(record) if record is not None else None
    clock = _Clock(capture, is_file, realtime)
    declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if is_file else 0
    controller.reset()
    frames_read = decided = 0
    fitted = False
    try:
        while max_steps is None or decided < max_steps:
            ok, frame = capture.read()
            if not ok:
                break
            now = clock.time_of(frames_read)
            frames_read += 1
            if now + 1e-9 < decided / rate:  # not yet the next control time
                continue
            grey, note = fit_frame(frame, f"frame {frames_read - 1}", strict=False, fit=fit)
            if note and not fitted:  # a camera's size does not change: said once
                fitted = True
                warn_fitted(f"frame {frames_read - 1}", note)
            action = controller.act(grey)
            if writer is not None:  # recorded before it is said: a decision said is one kept
                writer.append(grey, int(action), now)
            emit(Decision.of(controller, decided, now, action))
            decided += 1
    finally:
        capture.release()
        if writer is not None:
            _close(writer, meta or {}, rate)
    ended_early = is_file and declared > frames_read and (max_steps is None or decided < max_steps)
    if ended_early or (not is_file and (max_steps is None or decided < max_steps)):
        raise StreamError(
            f"the stream failed after {frames_read} frame(s)"
            + (f" of its {declared}" if ended_early else "")
            + f"; {decided} decision(s) made"
            + (f", recorded in {record}" if writer is not None and decided else "")
        )
    return decided


def _close(writer: TrajectoryWriter, meta: dict[str, Any], rate: float) -> None:
    if writer.count == 0:
        writer.abort()
        return
    writer.close({"source": "real", "recorded_by": "diva live", "rate_hz": rate, **meta})
