"""The one place that reads any source by its kind: log folders, image folders, videos,
ROS bags and Minari datasets, and folders of runs that hold several of them. Every source
comes out at the control rate.

No reader imports this module; each knows only its own kind and what every source
shares (:mod:`diva.sources.trajectory`).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

from diva.sources import minari_datasets, ros_bags
from diva.sources.images import read_image_folder
from diva.sources.log_folder import is_log_folder, read_log_folder
from diva.sources.trajectory import CONTROL_RATE_HZ, LogError, Trajectory, at_control_rate, check_rate
from diva.sources.video import read_video


@dataclass(frozen=True)
class SourceOptions:
    """How sources are read. rate: the control rate (Hz) every source is resampled to;
    fit: "crop" or "pad", how frames of another aspect ratio become 4:3; fps: the frame
    rate of image folders that have no times of their own (None: one image a control
    step); topic and gap: a ROS bag's image topic (None: its only one) and the seconds
    without a frame that split it; strict: refuse frames of another size."""

    rate: float = CONTROL_RATE_HZ
    fit: str = "crop"
    fps: float | None = None
    topic: str | None = None
    gap: float = ros_bags.DEFAULT_GAP_S
    strict: bool = False

    def __post_init__(self) -> None:
        check_rate(self.rate)
        if self.fps is not None:
            check_rate(self.fps, "fps")
        if self.fit not in ("crop", "pad"):
            raise ValueError(f"fit must be 'crop' or 'pad', got {self.fit!r}")


def read_trajectory(
    path: str | os.PathLike, strict: bool = False, options: SourceOptions | None = None
) -> Trajectory:
    """Read a log folder, a plain folder of images, or a video file, at the control rate.

    Images and videos are read as go-ahead trajectories (every action AHEAD, no ground
    truth). Colour frames are converted to grey; frames of another size are fitted to
    320 x 240 with a warning, or refused when ``strict``.
    """
    options = options or SourceOptions(strict=strict)
    strict = strict or options.strict
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log folder or video file")
    if path.is_file():
        return read_video(path, strict, options.rate, options.fit)  # whatever its extension
    if not path.is_dir():
        raise LogError(f"{path}: not a regular file nor a folder (a pipe, a socket, a device?)")
    if is_log_folder(path):
        return at_control_rate(read_log_folder(path, strict, options.fit), options.rate, str(path))
    return read_image_folder(path, strict, options.fit, options.fps, options.rate)  # at the rate


def read_trajectories(
    paths: list[str | os.PathLike],
    strict: bool = False,
    topic: str | None = None,
    rate: float | None = None,
    gap: float | None = None,
    options: SourceOptions | None = None,
) -> list[Trajectory]:
    """Read several logs at the control rate; a folder of runs (log folders, ROS bags)
    stands for all of them, by name.

    A ROS bag gives one trajectory per pause in its stamps
    (:func:`diva.sources.ros_bags.read_bag`); a Minari dataset (its folder, or a local
    dataset id) one per episode (:func:`diva.sources.minari_datasets.read_dataset`).
    ``options`` says how (:class:`SourceOptions`); ``topic``, ``rate`` and ``gap``, when
    given, replace its fields.
    """
    options = options or SourceOptions()
    changes = {k: v for k, v in (("topic", topic), ("rate", rate), ("gap", gap)) if v is not None}
    if changes or strict:
        options = SourceOptions(**{**options.__dict__, **changes, "strict": strict or options.strict})
    out: list[Trajectory] = []
    for p in map(Path, paths):
        if ros_bags.is_bag(p):
            out += ros_bags.read_bag(p, options.topic, options.rate, options.gap, options.strict, options.fit)
        elif minari_datasets.is_dataset(p):
            out += [
                at_control_rate(t, options.rate, str(p)) for t in minari_datasets.read_dataset(p, options.fit)
            ]
        elif runs := runs_in(p):
            out += read_trajectories(runs, options=options)
        else:
            out.append(read_trajectory(p, options=options))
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
    is_run = {d: (d / "steps.csv").exists() or ros_bags.is_bag(d) for d in subs}
    if runs and all(is_run.values()):
        return sorted(runs)
    if any(is_run.values()):  # a folder of runs with a folder in it that is not one: name it
        odd = min(d for d, run in is_run.items() if not run)
        why = (
            "it holds meta.json but no steps.csv (a log folder, broken)"
            if (odd / "meta.json").exists()
            else "it holds no steps.csv and is not a ROS 2 bag"
        )
        raise LogError(f"{odd}: in the folder of runs {folder}, not a run: {why}")
    return []
