"""State features of the paper (§4.1): keypoint counts per d x d block.

The paper counted SURF keypoints. SURF is patented and absent from the
opencv-python-headless wheel, so :class:`KeypointGrid` offers FAST (the
default), ORB and SIFT instead:

* ``"fast"``: ``cv2.FastFeatureDetector`` with ``threshold`` (default 20) and
  non-maximum suppression; corner keypoints, by far the cheapest;
* ``"orb"``: ``cv2.ORB_create(nfeatures=1000)``: oriented FAST on an image pyramid;
* ``"sift"``: ``cv2.SIFT_create()``: blob keypoints over scales;
* ``"hessian"``: SURF's own detector, the fast-Hessian (:mod:`diva.method.hessian`, on
  scikit-image); ``threshold`` is OpenCV's ``hessianThreshold`` (default 100). About
  170 times slower than FAST (``benchmarks/detectors.py``).

Only keypoint locations are used (never descriptors), as in the paper.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Any

import cv2
import numpy as np

DETECTORS = ("fast", "orb", "sift", "hessian")
# a detector's threshold when none is given: FAST's and ORB's 20, SURF's hessianThreshold 100
DEFAULT_THRESHOLDS = {"fast": 20, "orb": 20, "sift": 20, "hessian": 100}
# FAST's and ORB's thresholds are differences of 8-bit intensities; SURF's hessianThreshold
# a determinant of filter responses (OpenCV's examples use 300 to 500); SIFT ignores it (a
# saved model records the one it was given; diva train refuses one for sift)
MAX_THRESHOLDS = {"fast": 255, "orb": 255, "sift": 255, "hessian": 100_000}
BLOCKS = (1, 2, 4, 16)
FRAME_SHAPE = (240, 320)
# KeypointGrid.transform: detector threads (at most the cores), each given 16 frames or more
TRANSFORM_THREADS = min(os.cpu_count() or 1, 8)
MIN_FRAMES_PER_THREAD = 16


class KeypointGrid:
    """Map a frame to its float32 grid of keypoint counts, one count per block.

    frame: uint8 (240, 320). Returns float32 (240 / block, 320 / block); the
    default block of 4 gives a 60 x 80 grid (4800 values flattened row-major).
    """

    def __init__(self, detector: str = "fast", block: int = 4, threshold: int | None = None) -> None:
        if detector not in DETECTORS:
            raise ValueError(f"detector must be one of {DETECTORS}, got {detector!r}")
        if block not in BLOCKS:
            raise ValueError(f"block must be one of {BLOCKS}, got {block!r}")
        threshold = DEFAULT_THRESHOLDS[detector] if threshold is None else threshold
        most = MAX_THRESHOLDS[detector]
        whole = isinstance(threshold, (int, np.integer)) and not isinstance(threshold, bool)
        if not (whole and 1 <= threshold <= most):
            raise ValueError(f"{detector} threshold must be an integer in [1, {most}], got {threshold!r}")
        self._detector = detector
        self._block = int(block)
        self._threshold = int(threshold)
        self._impl = self._make_detector()

    # read-only: the detector object and the grid are made from them once, and a saved
    # model records them (``params``), so a changed setting would describe other features
    @property
    def detector(self) -> str:
        return self._detector

    @property
    def block(self) -> int:
        """The side of a grid cell (px)."""
        return self._block

    @property
    def threshold(self) -> int:
        return self._threshold

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(rows, columns) of the grid: (240 / block, 320 / block)."""
        return (FRAME_SHAPE[0] // self._block, FRAME_SHAPE[1] // self._block)

    def __getstate__(self) -> dict[str, Any]:
        # an OpenCV detector cannot be pickled or copied: it is rebuilt from the settings
        return {k: v for k, v in self.__dict__.items() if k != "_impl"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        state.pop("grid_shape", None)  # a property now; objects pickled before kept it
        for name in ("detector", "block", "threshold"):  # their fields before they were read-only
            if name in state:
                state[f"_{name}"] = state.pop(name)
        self.__dict__.update(state)
        self._impl = self._make_detector()

    def _make_detector(self) -> Callable[[np.ndarray], np.ndarray]:
        """image (rows, columns) uint8 -> keypoint positions float64 (K, 2), (column, row)."""
        if self.detector == "hessian":
            from diva.method.hessian import fast_hessian_keypoints, hessian_determinants

            hessian_determinants(np.zeros((9, 9), np.uint8))  # scikit-image is installed, or say so now
            return partial(fast_hessian_keypoints, threshold=self.threshold)
        if self.detector == "fast":
            impl = cv2.FastFeatureDetector_create(threshold=self.threshold, nonmaxSuppression=True)
        elif self.detector == "orb":
            impl = cv2.ORB_create(nfeatures=1000, fastThreshold=self.threshold)
        else:
            impl = cv2.SIFT_create()
        return lambda image: _positions(impl.detect(image, None))

    @property
    def n_features(self) -> int:
        return self.grid_shape[0] * self.grid_shape[1]

    def params(self) -> dict[str, Any]:
        """The settings a saved model needs to rebuild these features."""
        return {"detector": self.detector, "block": self.block, "threshold": self.threshold}

    def keypoints(self, frame: np.ndarray) -> np.ndarray:
        """Keypoint positions, float (K, 2) as (column, row) in pixels."""
        return self._impl(check_frame(frame))

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        return self.grid_of(self.keypoints(frame))

    def grid_of(self, points: np.ndarray) -> np.ndarray:
        """The float32 grid of counts of ``points`` (K, 2), (column, row) in frame pixels;
        points outside the 320 x 240 frame are not counted."""
        counts = np.bincount(self._cells(points), minlength=self.n_features)
        return counts.astype(np.float32).reshape(self.grid_shape)

    def farther(self, frame: np.ndarray, factor: float) -> np.ndarray:
        """The grid of ``frame`` seen ``factor`` (< 1) times smaller about its centre, as if
        from farther away: the frame is downscaled (area interpolation) and the keypoints
        are detected on the smaller image, so that those too small to survive are lost."""
        frame = check_frame(frame)
        if not (0 < factor <= 1):
            raise ValueError(f"factor must be in (0, 1], got {factor!r}")
        height, width = FRAME_SHAPE
        size = (max(1, round(width * factor)), max(1, round(height * factor)))
        small = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
        pts = self._impl(small)
        # about the centre: the small image's centre lands on the frame's
        offset = np.array([(width - size[0]) / 2, (height - size[1]) / 2])
        return self.grid_of(pts + offset)

    def transform(self, frames: np.ndarray) -> np.ndarray:
        """Flat features of a stack of frames: (N, 240, 320) or (N, 240, 320, 1) uint8 ->
        float32 (N, n_features); one frame, (240, 320) or (240, 320, 1), is a stack of one.

        The same counts as ``self(frame).ravel()`` frame by frame (tested); the detector runs
        in threads over blocks of frames (OpenCV's detectors release Python's lock), each
        thread with a detector of its own, and the counts of all frames are made at once.
        """
        frames = np.asarray(frames)
        if frames.ndim == 2 or (frames.ndim == 3 and frames.shape[:2] == FRAME_SHAPE):
            frames = frames[None]  # one frame, with or without its channel axis
        if frames.ndim not in (3, 4) or frames.shape[1:3] != FRAME_SHAPE:
            raise ValueError(
                f"frames must be a stack (N, {FRAME_SHAPE[0]}, {FRAME_SHAPE[1]}) of camera frames, "
                f"got shape {frames.shape}"
            )
        points = self._detect_all(frames)
        n_cells = self.n_features
        flat = [self._cells(p) + i * n_cells for i, p in enumerate(points)]
        counts = np.bincount(np.concatenate([np.zeros(0, np.intp), *flat]), minlength=len(frames) * n_cells)
        return counts.astype(np.float32).reshape(len(frames), n_cells)

    def _detect_all(
        self, frames: np.ndarray, make: Callable | None = None, threads: int | None = None
    ) -> list:
        """What a detector from ``make`` (default: :meth:`_make_detector`) finds in each
        frame, in frame order: keypoint positions (K_i, 2) by default; in up to ``threads``
        threads (default TRANSFORM_THREADS)."""
        make = make or self._make_detector
        threads = TRANSFORM_THREADS if threads is None else threads
        workers = min(threads, len(frames) // MIN_FRAMES_PER_THREAD)
        if workers < 2:
            detect = make()
            return [detect(check_frame(frame)) for frame in frames]
        blocks = np.array_split(np.arange(len(frames)), workers)

        def detect_block(block: np.ndarray) -> list:
            detect = make()  # one per thread: OpenCV's objects are not shared
            return [detect(check_frame(frames[i])) for i in block.tolist()]

        with ThreadPoolExecutor(workers) as pool:
            return [found for block in pool.map(detect_block, blocks) for found in block]

    def _detect_scored(self, frames: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """FAST only: each frame's keypoint positions (K_i, 2) and scores (K_i,), in frame order."""
        if self.detector != "fast":
            raise ValueError(f"keypoint scores are FAST's: this grid detects with {self.detector!r}")

        def make():
            impl = cv2.FastFeatureDetector_create(threshold=self.threshold, nonmaxSuppression=True)
            return lambda image: _scored(impl.detect(image, None))

        # One thread: reading each keypoint's score is Python, so threads fight over its lock
        # (measured on the default recording, 2 cores: 0.30 s in one thread, 0.42 s in two)
        return self._detect_all(frames, make, threads=1)

    def _cells(self, points: np.ndarray) -> np.ndarray:
        """The flat grid cell of each point (K, 2) inside the frame, as :meth:`grid_of` counts."""
        return self._cells_inside(points)[0]

    def _cells_inside(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The flat grid cells of the points (K, 2) inside the frame, and which those are (K,) bool."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        inside = (points >= 0).all(axis=1) & (points[:, 0] < FRAME_SHAPE[1]) & (points[:, 1] < FRAME_SHAPE[0])
        pts = points[inside]
        rows, cols = self.grid_shape
        c = np.minimum((pts[:, 0] // self.block).astype(np.intp), cols - 1)
        r = np.minimum((pts[:, 1] // self.block).astype(np.intp), rows - 1)
        return r * cols + c, inside

    def __repr__(self) -> str:
        return f"KeypointGrid(detector={self.detector!r}, block={self.block}, threshold={self.threshold})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, KeypointGrid) and self.params() == other.params()

    def __hash__(self) -> int:
        return hash(tuple(sorted(self.params().items())))


class KeypointTable:
    """The FAST keypoints of stacks of frames found once at a base threshold, with their
    scores: the counts of :class:`KeypointGrid` at any threshold >= the base without
    detecting again.

    FAST's score of a corner (OpenCV's ``response``) is the largest threshold at which it
    still passes the segment test, and non-maximum suppression keeps a corner whose score
    is above every neighbouring corner's. A corner found at the base but not at t has a
    score below t, so it never suppresses one that is found at t; hence the keypoints at t
    are exactly those at the base whose score is at least t (tests/test_features.py checks
    it on every threshold of the selection's grid).

    stacks: frames uint8 (T_i, 240, 320), one stack per run; block: the grid's block d;
    base: the lowest threshold to be asked for (1-255).
    """

    def __init__(self, stacks: list[np.ndarray], block: int = 4, base: int = 20) -> None:
        grid = KeypointGrid("fast", block, base)
        self.block, self.base, self.n_features = grid.block, grid.threshold, grid.n_features
        self.lengths = np.array([len(frames) for frames in stacks], dtype=np.intp)
        frame_ids, cells, scores = [np.zeros(0, np.intp)], [np.zeros(0, np.intp)], [np.zeros(0)]
        first = 0
        for frames in stacks:
            for i, (points, score) in enumerate(grid._detect_scored(np.asarray(frames)), start=first):
                cell, inside = grid._cells_inside(points)
                frame_ids.append(np.full(len(cell), i, dtype=np.intp))
                cells.append(cell)
                scores.append(score[inside])
            first += len(frames)
        self.frame_ids = np.concatenate(frame_ids)  # (K,) each keypoint's frame, in stack order
        self.cells = np.concatenate(cells)  # (K,) its flat grid cell
        self.scores = np.concatenate(scores)  # (K,) its FAST score
        self.n_frames = int(first)

    def counts(self, threshold: int):
        """float64 CSR (n_frames, n_features): each frame's keypoint counts at ``threshold``,
        equal to ``KeypointGrid("fast", block, threshold).transform(frames)`` row for row."""
        import scipy.sparse as sp  # here: the command's help reads this module, and no scipy

        if not (isinstance(threshold, (int, np.integer)) and self.base <= threshold <= 255):
            raise ValueError(f"threshold must be an integer in [{self.base}, 255], got {threshold!r}")
        keep = self.scores >= threshold
        keys, counts = np.unique(
            self.frame_ids[keep] * self.n_features + self.cells[keep], return_counts=True
        )
        rows, columns = np.divmod(keys, self.n_features)
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=self.n_frames))])
        shape = (self.n_frames, self.n_features)
        return sp.csr_matrix((counts.astype(np.float64), columns, indptr), shape=shape)


def _scored(keypoints) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 2) and scores (K,) float64 of OpenCV keypoints."""
    scores = np.fromiter((k.response for k in keypoints), np.float64, len(keypoints))
    return _positions(keypoints), scores


def _positions(keypoints) -> np.ndarray:
    """(column, row) of OpenCV keypoints as float64 (K, 2), converted in C++."""
    if not keypoints:
        return np.zeros((0, 2))
    return cv2.KeyPoint_convert(keypoints).astype(np.float64).reshape(-1, 2)


def check_frame(frame: np.ndarray) -> np.ndarray:
    """A camera frame as uint8 (240, 320); a trailing channel axis of 1 is dropped."""
    frame = np.asarray(frame)
    if frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[:, :, 0]
    if frame.shape != FRAME_SHAPE:
        raise ValueError(f"frame must have shape {FRAME_SHAPE} (rows, columns), got {frame.shape}")
    if frame.dtype != np.uint8:
        raise ValueError(f"frame must be uint8, got {frame.dtype}")
    return np.ascontiguousarray(frame)
