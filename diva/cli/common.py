"""What every ``diva`` subcommand shares: the parser (one-line usage errors, defaults in
``--help``), argument types, the source options, and the checks of outputs made before
any work.

This module and the command modules import nothing heavy at their top: ``diva --help``
builds every parser without loading NumPy's stack, scikit-learn or the simulator.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path

MAX_EPISODES = 100_000  # per command: the seeded tasks are listed before the first one runs
MAX_GAP_S = 86_400.0  # --gap: a day without a frame
MAX_WORKERS = 256  # --workers: processes started at once
MAX_TRAJECTORIES = 10_000  # runs of each protocol: each is recorded, trained on and kept in memory
MAX_EPISODE_STEPS = 100_000  # --max-steps: an episode's time limit
MAX_VIDEO_STEPS = 10_000  # --max-steps with --video: the episode's frames are held for the MP4

LOGS_HELP = (
    "log folders, a folder of log folders, image folders, videos, ROS bags (.bag, ROS 2 bag folders) "
    "or Minari datasets (a folder or a local id)"
)


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """``--help`` shows each option's default (but not None or False, and not twice), and
    the description and epilog as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default is None
            or default is False
            or default == argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit status 2), not the usage block."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        action = super().add_argument(*args, **kwargs)
        if not action.help and not (
            action.default is None or action.default is False or action.default == argparse.SUPPRESS
        ):
            action.help = "default: %(default)s"  # argparse prints no help line for an empty help
        return action

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class SubcommandAdder:
    """``add_subparsers()``'s adder, giving every subcommand the shared options (``-q``)."""

    def __init__(self, subparsers, *parents: argparse.ArgumentParser) -> None:
        self.subparsers, self.parents = subparsers, list(parents)

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        parents = [*self.parents, *kwargs.pop("parents", [])]
        return self.subparsers.add_parser(name, parents=parents, **kwargs)


# --------------------------------------------------------------------------------------------
# argument types
# --------------------------------------------------------------------------------------------
def write_line(text: str, stream=None) -> None:
    """``text`` and its newline to ``stream`` (standard output by default) in one write,
    flushed. A ``print`` writes the text and the newline apart when Python's output is
    unbuffered (``PYTHONUNBUFFERED=1``, as in this project's CI machines' environment), so
    the lines of two nodes sharing roslaunch's screen could join mid-line; one write of a
    line shorter than the pipe's atomic size (4 KiB) never splits."""
    stream = sys.stdout if stream is None else stream
    stream.write(text + "\n")
    stream.flush()


def number(kind, positive: bool):
    """An argparse type: a finite number of ``kind`` that is positive, or else non-negative."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if value != value or value in (float("inf"), float("-inf")):  # a speed, a margin, a time
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        if not (value > 0 if positive else value >= 0):
            raise argparse.ArgumentTypeError(f"must be {'positive' if positive else '>= 0'}, got {text}")
        return value

    return parse


def positive(kind):
    return number(kind, positive=True)


def non_negative(kind):
    return number(kind, positive=False)


def _in_range(cast, kind: str, low, high, shown):
    """An argparse type: ``cast(text)`` within [low, high]; ``kind`` names what it must be."""

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {kind}: {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in [{shown(low)}, {shown(high)}], got {text}")
        return value

    return parse


def bounded(low: int, high: int):
    """An argparse type: an integer in [low, high]."""
    return _in_range(int, "an integer", low, high, str)


def between(low: float, high: float):
    """An argparse type: a number in [low, high]."""
    return _in_range(float, "a number", low, high, lambda v: f"{v:g}")


def rate(text: str) -> float:
    """An argparse type: a control rate in Hz, in [0.001, 1000] (the sources' bounds)."""
    from diva.sources.trajectory import MAX_RATE_HZ, MIN_RATE_HZ

    value = positive(float)(text)
    if not MIN_RATE_HZ <= value <= MAX_RATE_HZ:
        raise argparse.ArgumentTypeError(f"must be in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}] Hz, got {text}")
    return value


def layout(text: str) -> str | None:
    """A layout name, or None for "random"."""
    from arena.layout import LAYOUT_NAMES

    if text == "random":
        return None
    if text not in LAYOUT_NAMES:
        raise argparse.ArgumentTypeError(f"unknown layout {text!r}; known: {sorted(LAYOUT_NAMES)} or random")
    return text


def path(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path")
    return text


def add_layout(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--layout", type=layout, default="lab", help="lab, empty, or random (drawn from the seed)"
    )


# --------------------------------------------------------------------------------------------
# sources and outputs
# --------------------------------------------------------------------------------------------
def source_options() -> argparse.ArgumentParser:
    """The options of commands that read logs (a parent parser)."""
    from diva.sources.ros_bags import DEFAULT_GAP_S
    from diva.sources.trajectory import CONTROL_RATE_HZ

    parent = Parser(add_help=False)
    group = parent.add_argument_group("sources (log folders, image folders, videos, ROS bags, Minari)")
    group.add_argument(
        "--rate",
        type=rate,
        default=CONTROL_RATE_HZ,
        help="control rate in Hz: every source is resampled to it by its frame times (each control "
        "time gets the latest frame at or before it)",
    )
    group.add_argument(
        "--fps", type=positive(float), help="the frame rate of image folders without a steps.csv of times"
    )
    group.add_argument(
        "--fit",
        choices=("crop", "pad"),
        default="crop",
        help="frames whose aspect ratio is not 4:3 are centre-cropped or padded to 4:3, then resized",
    )
    group.add_argument("--topic", help="a ROS bag's image topic (default: the bag's only one)")
    group.add_argument(
        "--gap",
        type=between(1e-3, MAX_GAP_S),
        default=DEFAULT_GAP_S,
        help="seconds without a frame that start a new trajectory in a ROS bag",
    )
    return parent


def source_settings(args):
    """The :class:`~diva.sources.read.SourceOptions` of the source options in ``args``."""
    from diva.sources.read import SourceOptions

    try:
        return SourceOptions(rate=args.rate, fit=args.fit, fps=args.fps, topic=args.topic, gap=args.gap)
    except ValueError as exc:
        raise CommandError(f"--rate/--fps: {exc}") from None


def load_logs(args, paths: list[str], min_steps: int = 1):
    """The trajectories of ``paths`` read with the source options of ``args``; one line on
    standard error for each path says what it held and what was kept. A run of fewer than
    ``min_steps`` control steps is refused, naming its path."""
    import sys

    from diva.sources.minari_datasets import is_dataset
    from diva.sources.read import read_trajectories

    for p in paths:
        if not Path(p).exists() and not is_dataset(p):
            raise CommandError(f"{p}: no such log folder, video, ROS bag or local Minari dataset")
    check_distinct_sources(paths)
    options = source_settings(args)
    out = []
    for p in paths:
        trajs = read_trajectories([p], options=options)
        if not args.quiet:
            print(describe_source(p, trajs, options.rate), file=sys.stderr)
        short = next((k for k, t in enumerate(trajs) if len(t) < min_steps), None)
        if short is not None:
            which = f"run {short} of {p}" if len(trajs) > 1 else p
            raise CommandError(
                f"{which}: {len(trajs[short])} step(s) at {options.rate:g} Hz; each run needs "
                f"{min_steps} or more (training ranks pairs of steps)"
            )
        out += trajs
    return out


def check_distinct_sources(paths: list[str]) -> None:
    """Refuse a source given twice, or given beside a folder that holds it: its runs would
    be ranked twice, and land in two folds of the selection."""
    seen: list[tuple[Path, str]] = []
    for given in paths:
        where = _input_path(given).resolve()
        for earlier, earlier_given in seen:
            if where == earlier or earlier in where.parents or where in earlier.parents:
                raise CommandError(
                    f"{given}: given with {earlier_given}, which is or holds the same runs: "
                    "each run would be counted twice"
                )
        seen.append((where, given))


def counted(n: int, word: str) -> str:
    """``1 run``, ``2 runs``."""
    return f"{n:,} {word}{'' if n == 1 else 's'}"


def describe_source(path: str, trajs: list, rate: float) -> str:
    """``PATH: N runs, F frames at X fps -> S steps at R Hz``; frames that come no faster
    than the rate are each a step of their own, and it says so."""
    from diva.sources.trajectory import EVERY_FRAME_SHARE

    frames = sum(t.meta.get("source_frames", len(t)) for t in trajs)
    rates = sorted(t.meta["source_fps"] for t in trajs if t.meta.get("source_fps"))
    fps = f"at {rates[len(rates) // 2]:.3g} fps" if rates else "with no times (one a control step)"
    kept = sum(len(t) for t in trajs)
    slower = rates and kept == frames and rates[len(rates) // 2] < EVERY_FRAME_SHARE * rate
    at = f", one a frame (they come slower than {rate:g} Hz)" if slower else f" at {rate:g} Hz"
    runs, seen = counted(len(trajs), "run"), counted(frames, "frame")
    return f"{path}: {runs}, {seen} {fps} -> {counted(kept, 'step')}{at}"


def check_output(
    target_path: str | None,
    option: str,
    inputs: tuple[str, ...] = (),
    replaces: tuple[str, Callable[[Path], bool]] | None = None,
) -> None:
    """Refuse, before any work, an output that cannot be written, that would land on or
    inside one of the inputs, or that would replace what is not a regular file (a device
    such as /dev/null, a pipe: the output is renamed over its path). ``replaces``: (what
    the output is, whether an existing file is one): an existing file that is not one is
    refused too, so that no footage, model or notes are lost to a mistyped path."""
    if target_path is None:
        return
    target = Path(target_path)
    if target.is_dir() or str(target_path).endswith(("/", os.sep)):
        raise CommandError(f"{option} {target_path}: is a folder, not a file")
    if target.exists() and not target.is_file():
        raise CommandError(
            f"{option} {target_path}: is not a regular file (a device or a pipe), which the output "
            "would replace: give a file's path"
        )
    for given in inputs:
        source = _input_path(given).resolve()
        if target.resolve() == source or source in target.resolve().parents:
            raise CommandError(f"{option} {target_path}: would write over the input {given}")
    if replaces is not None and target.is_file() and not _is_one(target, replaces[1]):
        raise CommandError(
            f"{option} {target_path}: exists and is not {replaces[0]}, which the output would "
            f"replace: give another {option} or remove the file"
        )
    folder = target.resolve().parent
    while not folder.exists():
        folder = folder.parent
    if not (folder.is_dir() and _can_create_in(folder)):
        raise CommandError(f"{option} {target_path}: {folder} is not a writable folder")


def _is_one(path: Path, recognise: Callable[[Path], bool]) -> bool:
    """``recognise(path)``, False where the file cannot be read; an empty file (what a failed
    ``> out.csv`` leaves) holds nothing to lose."""
    try:
        return path.stat().st_size == 0 or bool(recognise(path))
    except (OSError, ValueError, UnicodeDecodeError):
        return False


def first_line_starts(prefix: str) -> Callable[[Path], bool]:
    """Whether a file's first line starts with ``prefix`` (read at most 4 KiB)."""

    def recognise(path: Path) -> bool:
        with open(path, "rb") as f:
            return f.read(4096).split(b"\n", 1)[0].decode().startswith(prefix)

    return recognise


def json_object_with(*keys: str) -> Callable[[Path], bool]:
    """Whether a file is a JSON object (at most ``MAX_JSON_BYTES``) that has all of ``keys``."""

    def recognise(path: Path) -> bool:
        import json

        from diva.fileio import MAX_JSON_BYTES

        if path.stat().st_size > MAX_JSON_BYTES:
            return False
        data = json.loads(path.read_bytes())
        return isinstance(data, dict) and all(k in data for k in keys)

    return recognise


def video_coded_as(*fourccs: str) -> Callable[[Path], bool]:
    """Whether a file is a video that OpenCV reads as coded with one of ``fourccs`` (what diva
    writes: FFV1 for ``diva export``, mp4v, read back as FMP4, for ``diva run``; a camera's
    footage is H.264 or H.265)."""

    def recognise(path: Path) -> bool:
        import cv2

        capture = cv2.VideoCapture(str(path))
        try:
            code = int(capture.get(cv2.CAP_PROP_FOURCC)) if capture.isOpened() else 0
        finally:
            capture.release()
        return code.to_bytes(4, "little").decode("latin-1").lower() in {f.lower() for f in fourccs}

    return recognise


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be made in ``folder``, by making (and removing) one: the write
    permission bits (``os.access``) say yes to root on a read-only mount, a sysfs or a
    root-squashed NFS share, where the write itself then fails after the work."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(prefix=".diva-write-probe.", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def _input_path(given: str) -> Path:
    """Where an input is on disk: a local Minari dataset's id is its folder."""
    path = Path(given)
    if not path.exists():
        from diva.sources.minari_datasets import datasets_root, is_dataset

        if is_dataset(given):
            return datasets_root() / given
    return path


def check_model_output(out: str, inputs: tuple[str, ...]) -> None:
    """``--out`` of a model: its ``.npz`` and the readable ``.json`` copy beside it, neither
    on an input, and neither replacing a file that is not a model's."""
    import json

    from diva.method.model_file import FORMAT, model_path

    check_output(out, "--out")  # a folder, as given, before it becomes FOLDER.npz
    npz = model_path(out)
    for file in (npz, npz.with_suffix(".json")):
        check_output(str(file), "--out", inputs)
    if npz.exists():
        from diva.method.model_file import ModelFileError, read_model_file

        try:
            read_model_file(npz)
        except ModelFileError as exc:
            raise CommandError(
                f"--out {out}: {npz} exists and is not a readable model ({exc}), which the model "
                "would replace: give another --out"
            ) from None
    copy = npz.with_suffix(".json")
    if copy.exists():
        from diva.fileio import MAX_JSON_BYTES

        try:
            ours = (
                copy.stat().st_size <= MAX_JSON_BYTES and json.loads(copy.read_text()).get("format") == FORMAT
            )
        except (OSError, ValueError, AttributeError):
            ours = False
        if not ours:
            raise CommandError(
                f"--out {out}: {copy} exists and is not a model's metadata copy, which the model "
                "would replace: give another --out"
            )


def model_files(model: str | None) -> tuple[str, ...]:
    """The files a ``--model`` path stands for (``m`` is ``m.npz`` and its ``.json`` copy)."""
    if model is None:
        return ()
    from diva.method.model_file import model_path

    npz = model_path(model)
    return (model, str(npz), str(npz.with_suffix(".json")))


MP4 = ".mp4"


def write_mp4(path: Path, frames: list, fps: float | None = None) -> None:
    """An MP4 of RGB ``frames`` at ``fps`` frames per second (default: the env's
    ``render_fps``, real time), through a temporary file read back before it replaces
    ``path``."""
    import numpy as np

    from diva.sources.video import write_frames
    from diva_gym.follow_env import DiVAFollowEnv

    fps = DiVAFollowEnv.metadata["render_fps"] if fps is None else fps
    write_frames(path, [np.ascontiguousarray(f[:, :, ::-1]) for f in frames], "mp4v", fps)


def check_mp4(target_path: str | None, option: str, inputs: tuple[str, ...] = ()) -> None:
    """``check_output`` for an MP4, which must end in .mp4 and replaces only an MP4 that diva
    wrote (mp4v; FFmpeg's mpeg4 writers code them alike), never a camera's H.264 or H.265."""
    ours = ("an MP4 that diva wrote (mp4v)", video_coded_as("mp4v", "FMP4"))
    check_output(target_path, option, inputs, ours)
    if target_path is not None and Path(target_path).suffix.lower() != MP4:
        raise CommandError(f"{option} {target_path}: an MP4 video ends in .mp4")


def decision_rate(given: float | None, model: str) -> float:
    """The control rate (Hz) a robot loop decides at: ``--rate`` when given, else the rate
    the model was trained at (``diva train --rate``, kept in its notes), else the default
    2 Hz. A given rate other than the model's gets a warning: each action then moves the
    robot by another amount than the steps the value was learned from. A model that cannot
    be read is left for the loop to refuse."""
    import warnings

    from diva.method.model_file import ModelFileError, model_path, read_model_file
    from diva.sources.trajectory import CONTROL_RATE_HZ, check_rate

    try:
        notes = read_model_file(model_path(model))[0].get("notes")
    except ModelFileError:  # the loop's own load says so (diva ros: with a zero Twist sent first)
        notes = None
    trained = notes.get("control_rate_hz") if isinstance(notes, dict) else None
    try:  # None: a model from before the notes kept it, or notes edited by hand
        trained = None if isinstance(trained, bool) else check_rate(trained)
    except ValueError:
        trained = None
    if given is None:
        return float(trained) if trained is not None else CONTROL_RATE_HZ
    if trained is not None and abs(given - trained) > 1e-9 * trained:
        warnings.warn(
            f"--rate {given:g} Hz: the model was trained on steps at {trained:g} Hz, so each action "
            "moves the robot by another amount than the steps its value was learned from",
            stacklevel=2,
        )
    return given


def warn_blind(blind: int, decisions: int) -> None:
    """One warning when some decisions were blind (every candidate valued the same)."""
    import warnings

    if blind:
        warnings.warn(
            f"{blind} of {decisions} decisions were blind: every action had the same value, so the "
            "model saw nothing to choose by and drove AHEAD (no texture it knows: check the camera, "
            "or train with a lower --threshold)",
            stacklevel=2,
        )


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, as ``taskset`` or a container's
    cpuset sets it), or all the machine's where the platform does not say."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1
