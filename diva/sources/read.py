"""The one place that reads any source by its kind: log folders, image folders, videos,
ROS bags and Minari datasets, and folders of runs that hold several of them.

No reader imports this module; each knows only its own kind and what every source
shares (:mod:`diva.sources.trajectory`).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from diva.sources import minari_datasets, ros_bags
from diva.sources.images import read_image_folder
from diva.sources.log_folder import is_log_folder, read_log_folder
from diva.sources.trajectory import CONTROL_RATE_HZ, LogError, Trajectory
from diva.sources.video import read_video


def read_trajectory(path: str | os.PathLike, strict: bool = False) -> Trajectory:
    """Read a log folder, a plain folder of images, or a video file.

    Images and videos are read as go-ahead trajectories (every action AHEAD, no
    ground truth). Colour frames are converted to grey. Frames of another size
    are resized to 320 x 240 with a warning, or refused when ``strict``.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log folder or video file")
    if path.is_file():
        return read_video(path, strict)  # any video OpenCV can open, whatever its extension
    if is_log_folder(path):
        return read_log_folder(path, strict)
    return read_image_folder(path, strict)


def read_trajectories(
    paths: list[str | os.PathLike],
    strict: bool = False,
    topic: str | None = None,
    rate: float | None = None,
    gap: float | None = None,
) -> list[Trajectory]:
    """Read several logs; a folder of runs (log folders, ROS bags) stands for all of them, by name.

    A ROS bag gives one trajectory per pause in its stamps (:func:`diva.sources.ros_bags.read_bag`
    with ``topic``, ``rate`` in Hz and ``gap`` in s, its defaults when None); a Minari
    dataset (its folder, or a local dataset id) one per episode
    (:func:`diva.sources.minari_datasets.read_dataset`).
    """
    out: list[Trajectory] = []
    for p in map(Path, paths):
        if ros_bags.is_bag(p):
            rate_hz = CONTROL_RATE_HZ if rate is None else rate
            gap_s = ros_bags.DEFAULT_GAP_S if gap is None else gap
            out += ros_bags.read_bag(p, topic, rate_hz, gap_s, strict)
            continue
        if minari_datasets.is_dataset(p):
            out += minari_datasets.read_dataset(p)
            continue
        runs = runs_in(p)
        if runs:
            out += read_trajectories(runs, strict, topic, rate, gap)
            continue
        out.append(read_trajectory(p, strict))
    return out


def runs_in(folder: Path) -> list[Path]:
    """The runs a folder of runs holds, sorted by name: its log folders, ROS 1 bag files and
    ROS 2 bag folders, when every folder in it is one of these; else [] (it is one run)."""
    if not folder.is_dir() or (folder / "steps.csv").exists() or (folder / "meta.json").exists():
        return []
    for left in sorted(folder.glob(".*.partial")):
        warnings.warn(f"{left}: left by an interrupted write; skipped", stacklevel=3)
    visible = [c for c in folder.iterdir() if not c.name.startswith(".")]
    subs = [d for d in visible if d.is_dir()]
    runs = subs + [f for f in visible if f.is_file() and f.suffix == ".bag"]
    if runs and all((d / "steps.csv").exists() or ros_bags.is_bag(d) for d in subs):
        return sorted(runs)
    return []
