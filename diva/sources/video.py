"""Videos: any video OpenCV can decode, read as a naive run at the control rate by the
video's own frame times, and trajectories written as lossless (FFV1) videos that read
back to the same frames."""

from __future__ import annotations

import os
import re
import tempfile
import warnings
from pathlib import Path

import cv2
import numpy as np

from diva.fileio import made_public
from diva.sources.trajectory import (
    CONTROL_RATE_HZ,
    MAX_FRAME_PIXELS,
    MAX_SOURCE_FRAMES,
    LogError,
    Trajectory,
    check_rate,
    control_picks,
    fit_frame,
    stack_frames,
)

VIDEO_SUFFIXES = (".mkv", ".avi")  # containers of the lossless FFV1 codec
_SEQUENCE_PATTERN = re.compile(r"%0?\d*d")  # what OpenCV and FFmpeg expand into f0, f1, ...


def check_video_name(path: str | os.PathLike) -> None:
    """Refuse a file name that OpenCV would open as an image sequence: given ``f%d.png``
    (or ``f%03d.png``), ``cv2.VideoCapture`` reads the files f0.png, f1.png, ... beside it
    instead of the file itself. A LogError names the file and says to rename it."""
    name = Path(path).name
    match = _SEQUENCE_PATTERN.search(name)
    if match:
        raise LogError(
            f"{path}: OpenCV reads {match.group()!r} in a file name as an image-sequence pattern "
            "(other files, not this one): rename the file"
        )


def quiet_video_logs() -> None:
    """Keep FFmpeg's and OpenCV's own log lines (a broken file's "moov atom not found", a
    missing camera's V4L warnings) off standard error, where a command reports what failed
    in one line of its own; a user's OPENCV_FFMPEG_LOGLEVEL or OPENCV_LOG_LEVEL is kept."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET, read as a capture opens
    if "OPENCV_LOG_LEVEL" not in os.environ:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def check_video_size(capture, where: str) -> None:
    """Refuse an open capture whose frames are larger than MAX_FRAME_PIXELS, from the size
    the container declares, before a frame is decoded (a small file of huge frames)."""
    width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
    height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
    if width * height > MAX_FRAME_PIXELS:
        raise LogError(
            f"{where}: the video's frames are {width}x{height} pixels; at most {MAX_FRAME_PIXELS:,} are read"
        )


def read_video(
    path: Path, strict: bool = False, rate: float = CONTROL_RATE_HZ, fit: str = "crop"
) -> Trajectory:
    """A video file as one go-ahead trajectory (every action AHEAD, no ground truth) at
    ``rate`` Hz: each control time gets the latest frame at or before it, by the frames'
    own timestamps (:func:`~diva.sources.trajectory.control_picks`). Two passes: the
    first reads the times, the second decodes only the frames kept."""
    rate = check_rate(rate)
    check_video_name(path)
    stamps_ns, declared = _frame_times(path)
    if len(stamps_ns) > MAX_SOURCE_FRAMES:
        raise LogError(f"{path}: more than {MAX_SOURCE_FRAMES:,} frames; a source holds at most that")
    if len(stamps_ns) == 0:
        raise LogError(
            f"{path}: not a log folder nor a video OpenCV can decode (an unreadable, empty or unknown file)"
        )
    if declared > len(stamps_ns):
        message = f"{path}: the video ends early: {len(stamps_ns)} of its {declared} frames could be decoded"
        if strict:
            raise LogError(message + " (strict)")
        warnings.warn(message, stacklevel=3)
    control, picks = control_picks(stamps_ns - stamps_ns[0], round(1e9 / rate), str(path))
    frames = _decode(path, picks, strict, fit)
    interval = float(np.median(np.diff(stamps_ns))) * 1e-9 if len(stamps_ns) > 1 else 0.0
    meta = {
        "source": "real",
        "origin": str(path),
        "source_frames": len(stamps_ns),
        "source_fps": 1.0 / interval if interval > 0 else None,
        "rate_hz": rate,
    }
    return Trajectory(frames, np.zeros(len(frames), dtype=int), control * 1e-9, meta=meta)


def _frame_times(path: Path) -> tuple[np.ndarray, int]:
    """Each frame's time (int64 ns, from the start) and the frame count the file declares.
    The container's timestamps, or the frame index over the declared rate where they do not
    rise, or the control rate where the file declares none."""
    capture = cv2.VideoCapture(str(path))
    stamps = []
    try:
        check_video_size(capture, str(path))  # before the first frame is decoded
        declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        while capture.grab():
            stamps.append(capture.get(cv2.CAP_PROP_POS_MSEC))
            if len(stamps) > MAX_SOURCE_FRAMES:  # control_picks refuses it; stop reading here
                break
    finally:
        capture.release()
    ms = np.asarray(stamps, dtype=np.float64)
    if len(ms) > 1 and not (np.diff(ms) > 0).all():
        ms = np.arange(len(ms)) * 1e3 / (fps if 0 < fps < 1e4 else CONTROL_RATE_HZ)
    return np.round(ms * 1e6).astype(np.int64), declared


def _decode(path: Path, picks: np.ndarray, strict: bool, fit: str) -> np.ndarray:
    """The frames at ``picks`` (sorted, repeats allowed), grey 320 x 240."""
    capture = cv2.VideoCapture(str(path))
    wanted = set(int(i) for i in picks)
    frames: dict[int, tuple[np.ndarray, str | None]] = {}
    try:
        index = 0
        while index <= picks[-1] and capture.grab():
            if index in wanted:
                ok, frame = capture.retrieve()
                if not ok:
                    raise LogError(f"{path} frame {index}: cannot be decoded")
                frames[index] = fit_frame(frame, f"{path} frame {index}", strict, fit)
            index += 1
    finally:
        capture.release()
    missing = wanted - set(frames)
    if missing:
        raise LogError(f"{path}: frame {min(missing)} could be read once but not twice (a changing file?)")
    return stack_frames([frames[int(i)] for i in picks], path)


def write_video(trajectory: Trajectory, path: str | os.PathLike, fps: float = CONTROL_RATE_HZ) -> Path:
    """Write a trajectory's frames as a lossless (FFV1) grey video at ``fps`` (default the
    control rate, 2 Hz), atomically: read back, it gives the same frames."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise LogError(f"{path}: a lossless video is .mkv or .avi (FFV1), not {path.suffix or 'no suffix'!r}")
    return write_frames(path, trajectory.frames, "FFV1", fps)


def write_frames(path: Path, frames, fourcc: str, fps: float) -> Path:
    """Write ``frames`` (grey (T, H, W) or colour (T, H, W, 3) uint8) as a video with the
    codec ``fourcc``, through a temporary file of its own beside ``path`` (two writers never
    share one); the file is read back, and only a video that holds every frame replaces
    ``path``: a full disk or a writer that failed leaves the old file as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".partial{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp = made_public(name)
    colour = np.asarray(frames[0]).ndim == 3
    size = (int(np.asarray(frames[0]).shape[1]), int(np.asarray(frames[0]).shape[0]))
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*fourcc), fps, size, isColor=colour)
    try:
        if not writer.isOpened():
            raise LogError(f"{path}: OpenCV cannot write a {fourcc} video here")
        for frame in frames:
            writer.write(np.ascontiguousarray(frame))
        writer.release()
        written = _frame_count(tmp)
        if written != len(frames):
            raise LogError(
                f"{path}: the video was not written: {written} of its {len(frames)} frames read back"
            )
        os.replace(tmp, path)
    finally:
        writer.release()
        tmp.unlink(missing_ok=True)
    return path


def _frame_count(path: Path) -> int:
    capture = cv2.VideoCapture(str(path))
    count = 0
    try:
        while capture.grab():
            count += 1
    finally:
        capture.release()
    return count
