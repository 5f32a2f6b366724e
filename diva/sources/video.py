"""Videos: any video OpenCV can decode, read as a naive run, and trajectories written as
lossless (FFV1) videos that read back to the same frames."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import cv2
import numpy as np

from diva.method.features import FRAME_SHAPE
from diva.sources.trajectory import CONTROL_RATE_HZ, LogError, Trajectory, fit_frame, stack_frames

VIDEO_SUFFIXES = (".mkv", ".avi")  # containers of the lossless FFV1 codec


def read_video(path: Path, strict: bool = False) -> Trajectory:
    """A video file as one go-ahead trajectory (every action AHEAD, no ground truth)."""
    frames = read_video_frames(path, strict)
    return Trajectory(frames, np.zeros(len(frames), dtype=int), meta={"source": "real", "origin": str(path)})


def read_video_frames(path: Path, strict: bool) -> np.ndarray:
    """Every frame of a video, grey 320 x 240: uint8 (T, 240, 320)."""
    capture = cv2.VideoCapture(str(path))
    frames = []
    try:
        declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        while True:
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(fit_frame(frame, f"{path} frame {len(frames)}", strict))
    finally:
        capture.release()
    if not frames:
        raise LogError(
            f"{path}: not a log folder nor a video OpenCV can decode (an unreadable, empty or unknown file)"
        )
    if declared > len(frames):
        message = f"{path}: the video ends early: {len(frames)} of its {declared} frames could be decoded"
        if strict:
            raise LogError(message + " (strict)")
        warnings.warn(message, stacklevel=3)
    return stack_frames(frames, path)


def write_video(trajectory: Trajectory, path: str | os.PathLike, fps: float = CONTROL_RATE_HZ) -> Path:
    """Write a trajectory's frames as a lossless (FFV1) grey video at ``fps`` (default the
    control rate, 2 Hz), atomically: read back, it gives the same frames."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise LogError(f"{path}: a lossless video is .mkv or .avi (FFV1), not {path.suffix or 'no suffix'!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"FFV1"), fps, FRAME_SHAPE[::-1], isColor=False)
    try:
        if not writer.isOpened():
            raise LogError(f"{path}: OpenCV cannot write an FFV1 video here")
        for frame in trajectory.frames:
            writer.write(frame)
        writer.release()
        os.replace(tmp, path)
    finally:
        writer.release()
        tmp.unlink(missing_ok=True)
    return path
