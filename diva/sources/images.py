"""A plain folder of images (png, pgm, jpg), read in the order of the numbers in their
names as a naive run: every action AHEAD, no ground truth."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from diva.sources.trajectory import LogError, Trajectory, fit_frame, stack_frames

IMAGE_SUFFIXES = (".png", ".pgm", ".jpg", ".jpeg")


def read_image_folder(path: Path, strict: bool = False) -> Trajectory:
    """The images of ``path`` as one go-ahead trajectory, in :func:`natural_order`."""
    images = natural_order([p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES], path)
    if not images:
        raise LogError(
            f"{path}: holds neither steps.csv and meta.json nor images ({', '.join(IMAGE_SUFFIXES)})"
        )
    frames = stack_frames([read_image(p, strict) for p in images], path)
    return Trajectory(frames, np.zeros(len(frames), dtype=int), meta={"source": "real", "origin": str(path)})


def read_image(path: Path, strict: bool) -> tuple[np.ndarray, str | None]:
    """One image as a grey 320 x 240 frame, and its original size when it was resized."""
    frame = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if frame is None:
        raise LogError(f"{path}: unreadable or corrupt image")
    if frame.ndim == 3 and frame.shape[2] == 4:
        frame = frame[:, :, :3]
    return fit_frame(frame, str(path), strict)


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
