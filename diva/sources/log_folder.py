"""One log folder: a trajectory as a real robot can record it, written safely.

A log folder holds::

    frames/000000.png ...   8-bit monochrome frames
    steps.csv               t, action, time_s [, visible, bearing, distance, gt_action]
    meta.json               format, version, source (sim or real), camera, seed, leader, notes

:class:`TrajectoryWriter` writes a temporary folder and renames it when complete, so an
interrupted recording never leaves a half trajectory that looks whole.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from arena.actions import Action
from diva.fileio import made_public, read_format_json, replace_folder
from diva.method.features import FRAME_SHAPE
from diva.sources.images import read_images
from diva.sources.trajectory import (
    MAX_CONTROL_STEPS,
    TRUTH_COLUMNS,
    LogError,
    Trajectory,
    action_codes,
    check_columns,
    csv_number,
    json_default,
    stack_frames,
)

FORMAT = "diva-trajectory"
VERSION = 1
STEP_COLUMNS = ("t", "action", "time_s")


def is_log_folder(path: Path) -> bool:
    """A folder that holds a ``meta.json``, or a ``steps.csv`` and a ``frames/`` folder: a
    log folder (or a broken one). A folder of images with a ``steps.csv`` of their times
    beside them is an image folder."""
    if not path.is_dir():
        return False
    return (path / "meta.json").is_file() or ((path / "steps.csv").is_file() and (path / "frames").is_dir())


class TrajectoryWriter:
    """Write a log folder step by step, so that a long recording never holds its frames.

    Everything goes to a temporary folder beside ``path`` (``.NAME.*.partial``) that
    :meth:`close` renames into place once ``meta.json`` is written; leaving the ``with``
    block by an exception deletes it. ``truth_columns``: the ground-truth columns each
    :meth:`append` gives (a subset of ``TRUTH_COLUMNS``, in that order).
    """

    def __init__(
        self, path: str | os.PathLike, truth_columns: tuple[str, ...] = (), overwrite: bool = False
    ) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        if self.path.exists() and not overwrite:
            raise LogError(f"{self.path}: already exists (pass overwrite=True to replace it)")
        unknown = [c for c in truth_columns if c not in TRUTH_COLUMNS]
        if unknown:
            raise LogError(f"unknown ground-truth column {unknown[0]!r}; known: {TRUTH_COLUMNS}")
        self.columns = list(STEP_COLUMNS) + [c for c in TRUTH_COLUMNS if c in truth_columns]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = made_public(
            tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial", dir=self.path.parent),
            folder=True,
        )
        (self.tmp / "frames").mkdir()
        self._steps = open(self.tmp / "steps.csv", "w", newline="")  # noqa: SIM115 (closed by close/abort)
        self._csv = csv.writer(self._steps)
        self._csv.writerow(self.columns)
        self.count = 0

    def __enter__(self) -> TrajectoryWriter:
        return self

    def __exit__(self, kind, exc, traceback) -> None:
        if kind is not None or self.tmp.exists():
            self.abort()

    def append(self, frame: np.ndarray, action: int, time_s: float, truth: dict | None = None) -> None:
        """One step: its uint8 (240, 320) frame, the action taken, its time, its ground truth."""
        frame = np.asarray(frame)
        if frame.shape != FRAME_SHAPE or frame.dtype != np.uint8:
            raise LogError(f"frames must be uint8 of shape (240, 320), got {frame.dtype} {frame.shape}")
        if int(action) not in [a.value for a in Action]:
            raise LogError(f"actions must be among {[a.value for a in Action]}, got {action!r}")
        ok, png = cv2.imencode(".png", frame)
        if not ok:
            raise LogError(f"{self.path}: frame {self.count} could not be encoded as PNG")
        try:
            with open(self.tmp / "frames" / f"{self.count:06d}.png", "wb") as f:
                f.write(png.data)
        except OSError as exc:  # a full disk, a quota: named by the log's own path, not the temporary one
            reason = exc.strerror or exc
            raise LogError(f"{self.path}: frame {self.count} could not be written ({reason})") from None
        row = [self.count, int(action), f"{float(time_s):.17g}"]  # exact: real clocks are epoch times
        for c in self.columns[3:]:
            v = (truth or {})[c]
            row.append(int(bool(v)) if c == "visible" else int(v) if c == "gt_action" else f"{float(v):.9g}")
        self._csv.writerow(row)
        self.count += 1

    def close(self, meta: dict[str, Any]) -> Path:
        """Write meta.json and rename the complete folder into place; returns its path."""
        if self.count == 0:
            raise LogError(f"{self.path}: no steps were written (an empty trajectory)")
        full = {
            "format": FORMAT,
            "version": VERSION,
            "source": "real",
            "camera": {"width": FRAME_SHAPE[1], "height": FRAME_SHAPE[0]},
            **meta,
        }
        try:
            self._steps.close()  # its buffered rows are written now: a full disk shows here
            (self.tmp / "meta.json").write_text(json.dumps(full, indent=2, default=json_default))
        except OSError as exc:
            reason = exc.strerror or exc
            raise LogError(f"{self.path}: steps.csv and meta.json could not be written ({reason})") from None
        if self.path.exists() and not self.overwrite:
            self.abort()
            raise LogError(f"{self.path}: appeared while it was written (pass overwrite=True to replace it)")
        replace_folder(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Delete the temporary folder. Its steps.csv is closed first, and what it still
        buffered is dropped: on a full disk that close fails, and the error that brought
        us here is the one to report."""
        with contextlib.suppress(OSError):
            self._steps.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


def write_trajectory(trajectory: Trajectory, path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Write ``trajectory`` as a log folder at ``path``, atomically (:class:`TrajectoryWriter`)."""
    truth = trajectory.truth or {}
    with TrajectoryWriter(path, tuple(truth), overwrite) as writer:
        for i in range(len(trajectory)):
            step_truth = {c: truth[c][i] for c in truth}
            writer.append(trajectory.frames[i], trajectory.actions[i], trajectory.times[i], step_truth)
        return writer.close(trajectory.meta)


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------
def _visible(text: str) -> bool:
    if text not in ("0", "1"):
        raise ValueError(f"column 'visible' must be 0 or 1, got {text!r}")
    return text == "1"


_INTEGER = re.compile(r"[+-]?[0-9]+")


def _integer(text: str) -> int:
    """An integer written as digits only: Python's int() also takes '1_0' as 10."""
    if not _INTEGER.fullmatch(text):
        raise ValueError(f"{text!r} is not an integer")
    return int(text)


def read_steps(steps_path: Path, max_rows: int) -> tuple[list[str], list[list[str]]]:
    """The header and the rows of a steps.csv, each row as long as the header; a column
    named twice, a ragged row, or more rows than ``max_rows`` is a LogError (the rows are
    read one by one, so a file of millions of rows is refused after ``max_rows + 1``)."""
    try:
        with open(steps_path, newline="", encoding="utf-8-sig") as f:  # a BOM is allowed
            reader = csv.reader(f)
            header = next(reader, [])
            twice = sorted({c for c in header if header.count(c) > 1})
            if twice:
                raise LogError(f"{steps_path}: the header names {twice[0]!r} twice")
            missing = [c for c in STEP_COLUMNS if c not in header]
            if missing:
                raise LogError(f"{steps_path}: missing column(s) {', '.join(missing)}")
            rows = []
            blank = None  # the row of a blank line: allowed at the end only (an editor's newline)
            for row in reader:
                if not row:
                    blank = len(rows) if blank is None else blank
                    continue
                if blank is not None:
                    raise LogError(f"{steps_path}: row {blank} is a blank line, and rows follow it")
                if len(row) != len(header):
                    raise LogError(
                        f"{steps_path}: row {len(rows)} has {len(row)} fields, the header {len(header)}"
                    )
                if len(rows) == max_rows:
                    raise LogError(f"{steps_path}: more rows than frames/ holds frames ({max_rows})")
                rows.append(row)
    except UnicodeDecodeError as exc:
        raise LogError(f"{steps_path}: not a UTF-8 CSV file ({exc})") from None
    except csv.Error as exc:  # a field over the csv module's limit, a stray quote, a NUL
        raise LogError(f"{steps_path}: not a readable CSV file ({exc})") from None
    if not rows:
        raise LogError(f"{steps_path}: no steps (an empty trajectory)")
    return header, rows


def _columns(steps_path: Path, header: list[str], rows: list[list[str]]):
    """t, actions, times and the ground-truth columns of a steps.csv's rows, as arrays."""
    index = {name: header.index(name) for name in header}
    casts = {
        "t": _integer,
        "action": _integer,
        "time_s": csv_number,
        "visible": _visible,
        "gt_action": _integer,
    }
    out = {}
    for name in (*STEP_COLUMNS, *(c for c in TRUTH_COLUMNS if c in header)):
        cast, k = casts.get(name, csv_number), index[name]
        try:
            out[name] = np.array([cast(r[k]) for r in rows])
        except (TypeError, ValueError, OverflowError) as exc:
            row = next(i for i, r in enumerate(rows) if not _parses(cast, r[k]))
            codes = f" (actions are {action_codes()})" if "action" in name else ""
            raise LogError(f"{steps_path}: column {name!r} at row {row}: {exc}{codes}") from None
    if not np.array_equal(out["t"], np.arange(len(rows))):
        raise LogError(f"{steps_path}: column 't' must count 0, 1, 2, ...")
    truth = {c: out[c] for c in TRUTH_COLUMNS if c in out}
    return out["action"], out["time_s"], truth


def _parses(cast, text: str) -> bool:
    try:
        cast(text)
    except (TypeError, ValueError, OverflowError):
        return False
    return True


TEXT_FIELDS = ("source", "protocol", "task", "leader_policy", "follower_policy", "layout", "notes")


def check_meta(meta_path: Path, meta: dict) -> None:
    """The fields of a log's meta.json that the readers and writers use, of their types:
    ``seed`` a whole number in [0, 2**63) (a dataset stores it as int64), the text fields
    text (or null), and no number anywhere NaN or infinite; other fields are the user's."""
    seed = meta.get("seed")
    if seed is not None and not (type(seed) is int and 0 <= seed < 2**63):
        raise LogError(f"{meta_path}: field 'seed' must be a whole number in [0, 2**63), got {seed!r}")
    for name in TEXT_FIELDS:
        if meta.get(name) is not None and not isinstance(meta[name], str):
            raise LogError(f"{meta_path}: field {name!r} must be text, got {meta[name]!r}")
    stack = list(meta.items())
    while stack:
        name, value = stack.pop()
        if isinstance(value, float) and not np.isfinite(value):
            raise LogError(f"{meta_path}: field {name!r} is {value!r}, not a finite number")
        if isinstance(value, dict):
            stack.extend((f"{name}.{k}", v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((f"{name}[{i}]", v) for i, v in enumerate(value))


def _check_numbered(frames_dir: Path, pngs: list[Path]) -> None:
    """Refuse the PNGs of a frames/ folder whose numbered frames (000000.png, 000001.png,
    ...) have a gap, naming the first frame missing (a deleted frame shifts every later
    one's step)."""
    numbers = sorted(int(p.stem) for p in pngs if re.fullmatch(r"[0-9]{6}", p.stem))
    if numbers and numbers[-1] != len(numbers) - 1:
        first = next(i for i, n in enumerate(numbers) if n != i)
        raise LogError(
            f"{frames_dir / f'{first:06d}.png'}: missing, where frames up to {numbers[-1]:06d}.png are"
        )


def read_log_folder(path: Path, strict: bool = False, fit: str = "crop") -> Trajectory:
    """Read a log folder; a file or a field out of its range raises a LogError naming it."""
    meta_path, steps_path = path / "meta.json", path / "steps.csv"
    for p in (meta_path, steps_path):
        if not p.is_file():
            raise LogError(f"{p}: missing from the log folder (or not a regular file)")
    meta = read_format_json(meta_path, FORMAT, VERSION, LogError)
    check_meta(meta_path, meta)
    frames_dir = path / "frames"
    pngs = list(frames_dir.glob("*.png")) if frames_dir.is_dir() else []
    held = len(pngs)
    if held > MAX_CONTROL_STEPS:  # bounded before any frame is read
        raise LogError(f"{frames_dir}: {held:,} frames; a trajectory holds at most {MAX_CONTROL_STEPS:,}")
    _check_numbered(frames_dir, pngs)
    header, rows = read_steps(steps_path, max(held, 1))
    actions, times, truth = _columns(steps_path, header, rows)
    check_columns(steps_path, times, truth, actions)
    extra = held - len(rows)
    if extra > 0:
        message = f"{path}: frames/ holds {extra} frame(s) beyond the last step of steps.csv; not read"
        if strict:
            raise LogError(message + " (strict)")
        warnings.warn(message, stacklevel=3)
    frames = stack_frames(
        read_images([frames_dir / f"{i:06d}.png" for i in range(len(rows))], strict, fit), path
    )
    try:
        return Trajectory(frames, actions, times, truth or None, meta)
    except LogError as exc:
        raise LogError(f"{path}: {exc}") from None
