"""Images: a plain folder of images (png, pgm, jpg), read in the order of the numbers in
their names as a naive run (every action AHEAD, no ground truth), and the one way every
source decodes an image, its size checked from its header before any pixel is decoded."""

from __future__ import annotations

import csv
import os
import re
import struct
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from diva.sources.trajectory import (
    CONTROL_RATE_HZ,
    MAX_FRAME_PIXELS,
    LogError,
    Trajectory,
    check_rate,
    control_times,
    csv_number,
    fit_frame,
    source_rate,
    stack_frames,
)

IMAGE_SUFFIXES = (".png", ".pgm", ".jpg", ".jpeg")
MAX_IMAGE_BYTES = 256 * 2**20  # an image file larger than this is refused unread
TIMES_FILE = "steps.csv"  # beside an image folder's images: a time_s column, one row an image


def read_image_folder(
    path: Path,
    strict: bool = False,
    fit: str = "crop",
    fps: float | None = None,
    rate: float = CONTROL_RATE_HZ,
) -> Trajectory:
    """The images of ``path`` as one go-ahead trajectory at ``rate`` Hz, in :func:`natural_order`.

    Their times come from a ``steps.csv`` beside them (a ``time_s`` column, seconds, one row
    an image in that order), else from ``fps``; with neither, each image is one control
    step at ``rate`` Hz. Each control time gets the latest image at or before it
    (:func:`~diva.sources.trajectory.control_picks`), and only those images are decoded: a
    folder of many more images than control steps is never held whole."""
    images = natural_order([p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES], path)
    if not images:
        raise LogError(
            f"{path}: holds neither steps.csv and meta.json nor images ({', '.join(IMAGE_SUFFIXES)})"
        )
    if fps is None and not (path / TIMES_FILE).is_file():
        warnings.warn(
            f"{path}: no {TIMES_FILE} and no --fps: each image is taken as one control step "
            f"({rate:g} Hz); give --fps for images taken faster",
            stacklevel=3,
        )
    times = _image_times(path, len(images), fps if fps is not None else rate)
    picks, at, _ = control_times(times, check_rate(rate), str(path))
    kept = sorted(set(picks.tolist()))
    decoded = dict(zip(kept, read_images([images[i] for i in kept], strict, fit), strict=True))
    frames = stack_frames([decoded[i] for i in picks.tolist()], path)
    meta = {"source": "real", "origin": str(path), **source_rate(times), "rate_hz": float(rate)}
    return Trajectory(frames, np.zeros(len(frames), dtype=int), at, meta=meta)


def _image_times(folder: Path, count: int, fps: float) -> np.ndarray:
    table = folder / TIMES_FILE
    if not table.is_file():
        return np.arange(count) / float(fps)
    try:
        with open(table, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            if "time_s" not in header:
                raise LogError(f"{table}: no column 'time_s' (the images' times in seconds)")
            twice = sorted({c for c in header if header.count(c) > 1})
            if twice:  # DictReader keeps the last of two columns of one name
                raise LogError(f"{table}: the header names {twice[0]!r} twice")
            rows = [
                row["time_s"] for _, row in zip(range(count + 1), reader, strict=False)
            ]  # count + 1 at most
    except (UnicodeDecodeError, csv.Error) as exc:
        raise LogError(f"{table}: not a UTF-8 CSV file ({exc})") from None
    if len(rows) != count:
        raise LogError(f"{table}: {len(rows)}{'+' if len(rows) > count else ''} rows for {count} images")
    try:
        times = np.array([csv_number(t) for t in rows])
    except ValueError:
        bad_row = next(i for i, t in enumerate(rows) if not _is_number(t))
        raise LogError(
            f"{table}: column 'time_s' at row {bad_row}: {rows[bad_row]!r} is not a number"
        ) from None
    bad = np.flatnonzero(~np.isfinite(times) | np.r_[False, np.diff(times) < 0])
    if len(bad):
        raise LogError(
            f"{table}: column 'time_s' at row {bad[0]}: {rows[bad[0]]!r} (finite, never going back)"
        )
    return times


def _is_number(text: str) -> bool:
    try:
        csv_number(text)
    except ValueError:
        return False
    return True


def read_images(paths: list[Path], strict: bool, fit: str = "crop") -> list[tuple[np.ndarray, str | None]]:
    """:func:`read_image` of every path, in order; decoded in threads (OpenCV's decoders
    release Python's lock) when there are many. The first bad file in that order raises."""
    workers = min(os.cpu_count() or 1, 8, len(paths) // 32)
    if workers < 2:
        return [read_image(p, strict, fit) for p in paths]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda p: read_image(p, strict, fit), paths))


def read_image(path: Path, strict: bool, fit: str = "crop") -> tuple[np.ndarray, str | None]:
    """One image file as a grey 320 x 240 frame, and what was done to fit it."""
    if not path.is_file():
        raise LogError(f"{path}: not a regular file (an image must be one)")
    size = path.stat().st_size
    if size > MAX_IMAGE_BYTES:
        raise LogError(f"{path}: {size:,} bytes; an image of at most {MAX_IMAGE_BYTES:,} is read")
    frame = decode_image(path.read_bytes(), str(path))
    return fit_frame(frame, str(path), strict, fit)


def decode_image(data: bytes | np.ndarray, where: str) -> np.ndarray:
    """An encoded image (PNG, JPEG, PGM/PPM or BMP) decoded as it is stored (grey or BGR,
    8-bit), its width and height read from the header and bounded first; another format is
    refused, since its size could only be known by decoding it."""
    data = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray)) else np.asarray(data)
    if data.size == 0:
        raise LogError(f"{where}: an empty image (no bytes)")
    jpeg = data[:2].tobytes() == b"\xff\xd8"  # its size may follow 64 KiB of other segments
    size = _jpeg_size(memoryview(np.ascontiguousarray(data))) if jpeg else header_size(data[:65536].tobytes())
    if jpeg and size is None:
        raise LogError(f"{where}: a JPEG without a frame header (no size before its data): corrupt")
    _check_complete(data, jpeg, where)  # a PNG cut before its size is said to be cut short
    if size is None:  # a TIFF, a WebP, ...: OpenCV's own bound is a billion pixels
        raise LogError(
            f"{where}: not a PNG, JPEG, PGM/PPM or BMP image (the formats whose size is read, and "
            "bounded, before they are decoded)"
        )
    if size is not None and size[0] * size[1] > MAX_FRAME_PIXELS:
        raise LogError(
            f"{where}: the image's header gives {size[0]}x{size[1]} pixels; "
            f"at most {MAX_FRAME_PIXELS:,} are read"
        )
    try:
        frame = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise LogError(
            f"{where}: the image cannot be decoded ({str(exc).strip().splitlines()[-1]})"
        ) from None
    if frame is None:
        raise LogError(f"{where}: unreadable or corrupt image")
    if frame.ndim == 3 and frame.shape[2] == 4:
        frame = frame[:, :, :3]
    if frame.ndim == 3 and frame.shape[2] not in (1, 3):
        raise LogError(f"{where}: an image of {frame.shape[2]} channels (grey or colour only)")
    return frame[:, :, 0] if frame.ndim == 3 and frame.shape[2] == 1 else frame


def _check_complete(data: np.ndarray, jpeg: bool, where: str) -> None:
    """Refuse a JPEG or PNG that was cut short (a write interrupted, a copy not finished):
    one without its end marker near its end (JPEG's EOI, PNG's IEND chunk). Their decoders
    would refuse it too, but with a line of their own on standard error first, or, for a
    JPEG, half a frame of grey."""
    tail = data[-65536:].tobytes().rstrip(b"\x00")[-1024:]  # some cameras pad their JPEGs with zeros
    if jpeg and b"\xff\xd9" not in tail:  # in the coded data a 0xFF byte is never followed by D9
        raise LogError(f"{where}: a JPEG cut short (no end-of-image marker at its end)")
    if data[:8].tobytes() == b"\x89PNG\r\n\x1a\n" and b"IEND" not in tail[-64:]:
        raise LogError(f"{where}: a PNG cut short (no IEND chunk at its end)")


def header_size(head: bytes) -> tuple[int, int] | None:
    """(width, height) from the first bytes of a PNG, JPEG, PGM/PPM or BMP file; None for
    another format or a header cut short."""
    if head[:8] == b"\x89PNG\r\n\x1a\n" and len(head) >= 24:
        return struct.unpack(">II", head[16:24])
    if head[:2] == b"BM" and len(head) >= 26:
        width, height = struct.unpack("<ii", head[18:26])
        return abs(width), abs(height)
    if head[:2] in (b"P2", b"P5", b"P3", b"P6"):
        tokens = re.sub(rb"#[^\n]*", b" ", head[2:256]).split()
        if len(tokens) >= 2 and tokens[0].isdigit() and tokens[1].isdigit():
            return int(tokens[0]), int(tokens[1])
        return None
    if head[:2] == b"\xff\xd8":
        return _jpeg_size(head)
    return None


def _jpeg_size(head: bytes | memoryview) -> tuple[int, int] | None:
    """The size in a JPEG's start-of-frame marker, walking the markers before it."""
    i = 2
    while i + 9 <= len(head):
        if head[i] != 0xFF:
            return None
        marker = head[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height, width = struct.unpack(">HH", head[i + 5 : i + 9])
            return width, height
        i += 2 + struct.unpack(">H", head[i + 2 : i + 4])[0]
    return None


def natural_order(images: list[Path], folder: Path) -> list[Path]:
    """Images in time order: sorted by the numbers in their names, as numbers (frame_2
    before frame_10), not as text. Time order is DiVA's only label, so names that this
    cannot order (frame_1.png and frame_01.png) are refused."""

    def key(p: Path) -> tuple:
        parts = re.split(r"([0-9]+)", p.stem)  # ASCII digits only: int() refuses other "digits"
        return tuple(
            (0, int(part), "") if part.isascii() and part.isdigit() else (1, 0, part)
            for part in parts
            if part
        )

    keyed: dict[tuple, Path] = {}
    for image in images:
        other = keyed.setdefault(key(image), image)
        if other is not image:
            raise LogError(f"{folder}: {other.name} and {image.name} give the same time order; rename one")
    return [keyed[k] for k in sorted(keyed)]
