"""ROS bags as DiVA logs: a robot's camera topic, resampled to the control rate.

ROS 1 ``.bag`` files and ROS 2 bags (a folder with ``metadata.yaml`` and ``.db3`` or
``.mcap`` storage, or one of those files) are read with the ``rosbags`` library (the
``ros`` extra: ``pip install 'diva-rl[ros]'``). The frames of a ``sensor_msgs/Image`` or
``sensor_msgs/CompressedImage`` topic are ordered by their header stamps (the bag's
receive time where a stamp is zero) and resampled to the control rate: the frame for
control time t is the latest one stamped at or before t, what a controller running at
that rate would have seen. A pause in the stamps longer than ``gap`` seconds ends one
trajectory and starts the next, and so does a stamp earlier by more than ``gap`` than the
one received before it (a clock that started again, as a simulator's does each episode);
each trajectory is a naive run (every action AHEAD).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from diva.sources.images import decode_image
from diva.sources.trajectory import (
    CONTROL_RATE_HZ,
    MAX_FRAME_PIXELS,
    LogError,
    Trajectory,
    check_rate,
    control_picks,
    fit_frame,
    warn_resized,
)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ROS2_STORAGE = (".db3", ".mcap")
DEFAULT_GAP_S = 1.0
# raw encodings of 8-bit images: bytes a pixel, and the OpenCV conversion to BGR. A raw camera's
# Bayer mosaic is named by its first two rows in ROS and by the second row's middle pair in
# OpenCV, so ROS's RGGB is OpenCV's BG (as cv_bridge converts it); ROS's yuv422 is UYVY.
_ENCODINGS = {
    "mono8": (1, None),
    "8UC1": (1, None),
    "bgr8": (3, None),
    "8UC3": (3, None),
    "rgb8": (3, cv2.COLOR_RGB2BGR),
    "bgra8": (4, cv2.COLOR_BGRA2BGR),
    "8UC4": (4, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, cv2.COLOR_RGBA2BGR),
    "bayer_rggb8": (1, cv2.COLOR_BayerBG2BGR),
    "bayer_bggr8": (1, cv2.COLOR_BayerRG2BGR),
    "bayer_gbrg8": (1, cv2.COLOR_BayerGR2BGR),
    "bayer_grbg8": (1, cv2.COLOR_BayerGB2BGR),
    "yuv422": (2, cv2.COLOR_YUV2BGR_UYVY),
    "uyvy": (2, cv2.COLOR_YUV2BGR_UYVY),
    "yuv422_yuy2": (2, cv2.COLOR_YUV2BGR_YUY2),
    "yuyv": (2, cv2.COLOR_YUV2BGR_YUY2),
    "mono16": (2, None),  # 16-bit grey, kept to its high byte
}
_PIXEL_PAIRS = ("yuv422", "uyvy", "yuv422_yuy2", "yuyv")  # YUV 4:2:2: two pixels share U and V


def is_bag(path: str | os.PathLike) -> bool:
    """A ROS 1 bag file, a ROS 2 bag folder, or a ROS 2 storage file."""
    path = Path(path)
    if path.is_file():
        return path.suffix in (".bag", *ROS2_STORAGE)
    return path.is_dir() and (path / "metadata.yaml").is_file()


def read_bag(
    path: str | os.PathLike,
    topic: str | None = None,
    rate: float = CONTROL_RATE_HZ,
    gap: float = DEFAULT_GAP_S,
    strict: bool = False,
    fit: str = "crop",
) -> list[Trajectory]:
    """The trajectories of one bag: uint8 (T, 240, 320) frames at ``rate`` Hz.

    ``topic``: the image topic; it may be omitted when the bag has one. ``gap``: seconds
    without a frame that split the recording into trajectories. Frames of another size are
    fitted to 320 x 240 (``fit``, :func:`~diva.sources.trajectory.fit_frame`) with a
    warning, or refused when ``strict``.
    """
    path = Path(path)
    rate = check_rate(rate)
    if not (gap > 0 and np.isfinite(gap)):
        raise ValueError(f"gap must be a positive number of seconds, got {gap!r}")
    with _open(path) as reader:
        connection = _image_connection(reader, path, topic)
        where = f"{path} topic {connection.topic}"
        stamps = np.array(
            [
                _stamp(reader, c, t, raw, f"{where} message {i}")
                for i, c, t, raw in _messages(reader, connection, where)
            ]
        )
        if len(stamps) == 0:
            raise LogError(f"{where}: holds no messages")
        order, restarts = _receive_pieces(stamps, round(gap * 1e9), where)
        segments = _segments(stamps[order], round(1e9 / rate), round(gap * 1e9), where, restarts)
        wanted = {int(order[i]) for _, picks, _ in segments for i in picks}
        frames = dict(_decode(reader, connection, wanted, where, strict, fit))
    warn_resized(where, [size for _, size in frames.values() if size], stacklevel=2)
    trajectories, lone = [], []
    for k, (times_ns, picks, n_frames) in enumerate(segments):
        if len(picks) < 2:
            lone.append(k)
            continue
        stack = np.stack([frames[int(order[i])][0] for i in picks])
        meta = {"source": "real", "origin": str(path), "topic": connection.topic, "rate_hz": rate}
        meta.update(segment=k, source_frames=n_frames, source_fps=_fps(stamps[order]))
        trajectories.append(Trajectory(stack, np.zeros(len(stack), dtype=int), times_ns * 1e-9, meta=meta))
    if lone:  # one warning, however many (an audit's bag with 38 restarts gave 38 lines)
        named = ", ".join(str(k) for k in lone[:5]) + (f" and {len(lone) - 5} more" if len(lone) > 5 else "")
        which = f"segment {named} spans" if len(lone) == 1 else f"segments {named} span"
        warnings.warn(f"{where}: {which} one control step; skipped", stacklevel=2)
    if not trajectories:
        raise LogError(f"{where}: no segment spans two control steps at {rate:g} Hz")
    return trajectories


@contextmanager
def _open(path: Path) -> Iterator[Any]:
    """An open rosbags AnyReader; closed on leaving the block."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise LogError(f"{path}: reading ROS bags needs rosbags: pip install 'diva-rl[ros]'") from None
    # a ROS 2 storage file given alone is read through its bag folder when it has one
    if path.suffix in ROS2_STORAGE and (path.parent / "metadata.yaml").is_file():
        path = path.parent
    reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as exc:  # rosbags raises its own error types, and struct/sqlite errors
        raise LogError(f"{path}: not a readable ROS bag ({type(exc).__name__}: {exc})") from None
    try:
        yield reader
    finally:
        reader.close()


def _image_connection(reader: Any, path: Path, topic: str | None) -> Any:
    images = {c.topic: c for c in reader.connections if c.msgtype in IMAGE_TYPES}
    listed = ", ".join(sorted(images)) or "none"
    if not images:
        others = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
        raise LogError(f"{path}: no sensor_msgs/Image or CompressedImage topic (topics: {others})")
    if topic is None:
        if len(images) > 1:
            raise LogError(f"{path}: several image topics; choose one with --topic: {listed}")
        return next(iter(images.values()))
    if topic not in images:
        raise LogError(f"{path}: no image topic {topic!r}; image topics: {listed}")
    return images[topic]


def _messages(reader: Any, connection: Any, where: str) -> Iterator[tuple[int, Any, int, bytes]]:
    """The connection's messages in the bag's order, numbered: (index, connection, received
    ns, raw bytes). A bag that cannot be read on (a damaged chunk or header) is a LogError
    naming where it stopped, not the reader's own error."""
    index = -1
    try:
        for index, (c, received_ns, raw) in enumerate(reader.messages([connection])):
            yield index, c, received_ns, raw
    except LogError:
        raise
    except Exception as exc:  # rosbags' ReaderError, a bare AssertionError, struct errors
        raise LogError(
            f"{where}: the bag cannot be read after message {index} ({type(exc).__name__}: {exc})"
        ) from None


def _deserialized(reader: Any, raw: bytes, msgtype: str, where: str) -> Any:
    """One message, deserialized; a message that does not hold its type is a LogError."""
    try:
        return reader.deserialize(raw, msgtype)
    except Exception as exc:  # rosbags' deserialisation errors, struct errors
        raise LogError(f"{where}: not a readable {msgtype} ({type(exc).__name__}: {exc})") from None


def _stamp(reader: Any, connection: Any, received_ns: int, raw: bytes, where: str) -> int:
    """The header stamp in ns, or the bag's receive time when the stamp is zero."""
    stamp = _deserialized(reader, raw, connection.msgtype, where).header.stamp
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns if ns > 0 else int(received_ns)


def _receive_pieces(stamps_ns: np.ndarray, gap_ns: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The messages' order for :func:`_segments`, and where in it a clock restarts.

    ``stamps_ns`` are in the bag's order (receive time). Where a stamp is earlier than the
    one before it by more than ``gap_ns`` and the next stamp stays that far below the
    piece's latest (or there is no next), the camera's clock started again: a new piece
    starts there, with a warning. A single message received late, after which the stamps
    go on where they were, is no restart. Within a piece, messages are ordered by stamp
    (stable: a smaller step back is a reordering, not a restart). Returns the message
    indices in that order, shape (n,), and the positions in it where pieces start (after
    the first), shape (pieces - 1,)."""
    restarts = _clock_restarts(stamps_ns, gap_ns)
    if len(restarts):
        back = (stamps_ns[restarts - 1] - stamps_ns[restarts]) * 1e-9
        warnings.warn(
            f"{where}: the stamps go back {back[0]:.1f} s at message {restarts[0]}"
            + (f" and {len(restarts) - 1} more times" if len(restarts) > 1 else "")
            + "; each restart of the clock starts a new run",
            stacklevel=3,
        )
    bounds = np.r_[0, restarts, len(stamps_ns)]
    order = np.concatenate(
        [
            lo + np.argsort(stamps_ns[lo:hi], kind="stable")
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)
        ]
    )
    return order, restarts


def _clock_restarts(stamps_ns: np.ndarray, gap_ns: int) -> np.ndarray:
    """The positions (int64, ascending) where a restarted clock starts a new piece of the
    receive-ordered ``stamps_ns``: a stamp more than ``gap_ns`` below the previous one, and
    below the latest stamp of the piece it would leave, with the next stamp (if any) below
    that latest one too."""
    n = len(stamps_ns)
    restarts, piece_start = [], 0
    for i in (np.flatnonzero(np.diff(stamps_ns) < -gap_ns) + 1).tolist():
        latest = stamps_ns[piece_start:i].max()
        if i + 1 == n or stamps_ns[i + 1] < latest - gap_ns:
            restarts.append(i)
            piece_start = i
    return np.asarray(restarts, dtype=np.int64)


def _segments(
    stamps_ns: np.ndarray, period_ns: int, gap_ns: int, where: str, restarts: np.ndarray = ()
) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Split ordered stamps at gaps longer than ``gap_ns`` and at ``restarts`` (positions
    where a new piece starts); in each segment, the control times (ns), the index (into
    the ordered stamps) of the frame each gets
    (:func:`~diva.sources.trajectory.control_picks`), and the segment's number of frames."""
    gaps = np.flatnonzero(np.diff(stamps_ns) > gap_ns) + 1
    breaks = np.union1d(gaps, np.asarray(restarts, dtype=np.int64)).astype(np.int64)
    out = []
    for lo, hi in zip(np.r_[0, breaks], np.r_[breaks, len(stamps_ns)], strict=True):
        times, picks = control_picks(stamps_ns[lo:hi], period_ns, where)
        out.append((times, lo + picks, int(hi - lo)))
    return out


def _fps(stamps_ns: np.ndarray) -> float | None:
    """The median frame rate of a topic's stamps in :func:`_receive_pieces`' order (Hz; the
    steps back where a clock restarts are not intervals), None for a single frame."""
    intervals = np.diff(stamps_ns)
    intervals = intervals[intervals > 0]
    return float(1e9 / np.median(intervals)) if len(intervals) else None


def _decode(
    reader: Any, connection: Any, wanted: set[int], where: str, strict: bool, fit: str
) -> Iterator[tuple[int, tuple[np.ndarray, str | None]]]:
    for i, c, _, raw in _messages(reader, connection, where):
        if i in wanted:
            message = _deserialized(reader, raw, c.msgtype, f"{where} message {i}")
            image = image_of_message(message, c.msgtype, f"{where} message {i}")
            yield i, fit_frame(image, f"{where} message {i}", strict, fit)


def image_of_message(message: Any, msgtype: str, where: str) -> np.ndarray:
    """The image of a ``sensor_msgs/Image`` (the encodings of ``_ENCODINGS``) or ``CompressedImage``, as
    OpenCV holds it (grey or BGR), from a bag's message or a live ROS one: the fields and
    types of ``msgtype``, its ``data`` as bytes or a uint8 array."""
    raw = message.data
    data = (
        np.frombuffer(raw, dtype=np.uint8)
        if isinstance(raw, (bytes, bytearray))
        else np.asarray(raw, np.uint8)
    )
    if msgtype.endswith("CompressedImage"):
        return decode_image(data, f"{where} (a {message.format!r} CompressedImage)")
    if message.encoding not in _ENCODINGS:
        known = ", ".join(_ENCODINGS)
        encoding = message.encoding
        raise LogError(
            f"{where}: image encoding {encoding!r} is not read (grey, colour, Bayer or YUV 4:2:2: {known})"
        )
    channels, conversion = _ENCODINGS[message.encoding]
    height, width, step = int(message.height), int(message.width), int(message.step)
    if min(height, width) <= 0 or height * width > MAX_FRAME_PIXELS:
        raise LogError(f"{where}: an image of {width}x{height} pixels (1 to {MAX_FRAME_PIXELS:,})")
    if message.encoding in _PIXEL_PAIRS and width % 2:
        raise LogError(f"{where}: a {message.encoding} image of odd width {width} (its pixels come in pairs)")
    if step < width * channels or data.size < height * step:
        raise LogError(f"{where}: {data.size} bytes cannot hold {width}x{height} {message.encoding}")
    image = data[: height * step].reshape(height, step)[:, : width * channels].reshape(height, width, -1)
    if message.encoding == "mono16":  # two bytes a pixel, in the order is_bigendian gives
        order = ">u2" if message.is_bigendian else "<u2"
        return (np.ascontiguousarray(image).view(order)[:, :, 0] >> 8).astype(np.uint8)
    image = image[:, :, 0] if channels == 1 else image
    return np.ascontiguousarray(image if conversion is None else cv2.cvtColor(image, conversion))
