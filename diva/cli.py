"""The ``diva`` command (also ``python -m diva``): record, train, run, replay, evaluate, demo.

An error prints one line (``diva SUBCOMMAND: error: ...``) and exits with status 2.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path

import numpy as np

DEMO_DIR = "diva-demo"


MAX_EPISODES = 100_000  # per command: the seeded tasks are listed before the first one runs


LOGS_HELP = (
    "log folders, a folder of log folders, image folders, videos, ROS bags (.bag, ROS 2 bag folders) "
    "or Minari datasets (a folder or a local id)"
)


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class _HelpFormatter(argparse.HelpFormatter):
    """``--help`` shows each option's default (but not None or False, and not twice)."""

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


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit status 2), not the usage block."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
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


# --------------------------------------------------------------------------------------------
# subcommands
# --------------------------------------------------------------------------------------------
def cmd_record(args) -> int:
    from tqdm import tqdm

    from diva.experiments.recording import record_logs

    if args.task == "dock":
        if args.protocol not in ("both", "undock"):
            raise CommandError(
                f"--protocol {args.protocol} is a follow protocol; --task dock records undock runs"
            )
        args.protocol = "undock"
    runs = args.trajectories * (2 if args.protocol == "both" else 1)
    with tqdm(total=runs, desc="recording", unit="traj", disable=args.quiet) as bar:
        mode = "append" if args.append else "overwrite" if args.overwrite else "new"
        paths = record_logs(
            args.out, args.trajectories, args.steps, args.seed, args.layout, bar.update, args.protocol, mode
        )
    what = {
        "both": f"{args.trajectories} go-ahead and {args.trajectories} speed-mismatch",
        "go_ahead": f"{args.trajectories} go-ahead",
        "speed_mismatch": f"{args.trajectories} speed-mismatch",
        "undock": f"{args.trajectories} undocking",
    }[args.protocol]
    print(f"wrote {what} trajectories of {args.steps} steps ({len(paths)} runs) to {args.out}")
    if args.minari:
        from diva.logs import read_trajectories
        from diva.minari_logs import export_dataset

        path = export_dataset(read_trajectories([args.out]), args.minari)
        print(f"wrote the folder's runs as Minari dataset {args.minari} to {path}")
    return 0


def _load_logs(args, paths: list[str]):
    from diva.logs import read_trajectories
    from diva.minari_logs import is_dataset

    for p in paths:
        if not Path(p).exists() and not is_dataset(p):
            raise CommandError(f"{p}: no such log folder, video, ROS bag or local Minari dataset")
    return read_trajectories(paths, topic=args.topic, rate=args.rate, gap=args.gap)


def cmd_train(args) -> int:
    from diva.model_file import model_path

    _check_output(args.out, "--out")  # a folder, as given, before it becomes FOLDER.npz
    _check_output(str(model_path(args.out)), "--out", tuple(args.logs))
    trajs = _load_logs(args, args.logs)
    paper = args.paper or args.method == "reg" or args.noisy or args.noisy_frames
    if paper:
        return _train_paper(args, trajs)
    if args.detector != "fast":
        raise CommandError("the selection tunes FAST thresholds: pass --paper to train with another detector")
    return _train_selected(args, trajs)


def _train_selected(args, trajs) -> int:
    """The shipped pipeline: every setting chosen by held-out displacement accuracy."""
    from tqdm import tqdm

    from diva.selection import SelectionGrid, select_pipeline

    if len(trajs) < 2:
        raise CommandError("the selection needs two runs or more (it holds runs out)")
    fixed = {}
    if args.threshold is not None:
        fixed["thresholds"] = (args.threshold,)
    if args.C is not None:
        fixed["Cs"] = (args.C,)
    grid = SelectionGrid(block=args.block, **fixed)
    with tqdm(total=len(grid.thresholds), desc="selection", unit="threshold", disable=args.quiet) as bar:
        selection = select_pipeline(trajs, args.actions, grid, bar.update)
    notes = {
        "method": "diva",
        "pipeline": "selected",
        "logs": [str(p) for p in args.logs],
        "trajectories": len(trajs),
        "selection": selection.as_dict(),
    }
    path = selection.model.save(args.out, notes=notes)
    best = selection.best
    print(
        f"trained DiVA on {len(trajs)} trajectories; chosen from the logs alone (held-out displacement "
        f"accuracy {best.accuracy:.3f}): actions={selection.actions}, FAST threshold={best.threshold}, "
        f"C={best.C:g}, wrap={best.wrap}; saved {path} and {path.with_suffix('.json')}"
    )
    return 0


def _train_paper(args, trajs) -> int:
    """The paper's pipeline: the detector's default threshold unless given (FAST 20, the
    fast-Hessian's 100), C by leave-one-out tau."""
    from diva.experiments.recording import irrelevant_views
    from diva.experiments.training import add_noise, train
    from diva.features import KeypointGrid
    from diva.logs import read_trajectory

    if args.actions not in ("auto", "paper"):
        raise CommandError("the paper's pipeline has the paper's actions: drop --actions or --paper")
    features = KeypointGrid(args.detector, args.block, args.threshold)
    if args.noisy_frames:
        irrelevant = read_trajectory(args.noisy_frames).frames
        trajs = add_noise(trajs, irrelevant)
    elif args.noisy:
        trajs = add_noise(trajs, irrelevant_views(args.noisy * len(trajs), seed=args.seed))
    value = args.C if args.method == "diva" else args.alpha
    if value is None and len(trajs) < 2:
        raise CommandError("choosing C by leave-one-trajectory-out needs two trajectories; pass --C/--alpha")
    trained = train(trajs, args.method, features, value)
    notes = {
        "method": ("noisy-" if (args.noisy or args.noisy_frames) else "") + args.method,
        "pipeline": "paper",
        "logs": [str(p) for p in args.logs],
        "trajectories": len(trajs),
    }
    if trained.selection is not None:
        notes["selection"] = {"values": trained.selection.values, "mean_tau": trained.selection.mean_tau}
    path = trained.model.save(args.out, notes=notes)
    how = "chosen by leave-one-trajectory-out Kendall tau" if trained.selection else "given"
    label = {"diva": "DiVA", "reg": "REG-DiVA"}[args.method]
    label = f"NOISY-{label}" if (args.noisy or args.noisy_frames) else label
    print(
        f"trained {label} (the paper's pipeline) on {len(trajs)} trajectories ({features!r}), "
        f"{trained.param}={trained.value:g} ({how}); saved {path} and {path.with_suffix('.json')}"
    )
    return 0


def _policy_spec(args):
    from diva.experiments.policies import PolicySpec
    from diva.model import ValueModel

    if args.controller == "diva":
        if not args.model:
            raise CommandError("--controller diva needs --model PATH")
        model = ValueModel.load(args.model)
        if args.actions is not None and args.actions != model.controller.actions:
            raise CommandError(
                f"{args.model}: the model was made for actions={model.controller.actions!r}, "
                f"not {args.actions!r}"
            )
        return PolicySpec.from_model("DiVA", model, args.mode, args.margin)
    if args.model:
        raise CommandError(f"--model is only for --controller diva, not {args.controller}")
    return PolicySpec(args.controller, args.controller, seed=args.seed, actions=args.actions or "paper")


def cmd_run(args) -> int:
    from tqdm import tqdm

    from diva.experiments.evaluation import evaluate_policies, run_episode, summarise

    model_files = _model_files(args.model)
    _check_output(args.json, "--json", model_files)
    _check_output(args.video, "--video", model_files)
    spec = _policy_spec(args)
    if args.task == "dock":
        return _run_docking(args, spec)
    env_kwargs = {"leader": args.leader, "layout": args.layout}
    with tqdm(total=args.episodes, desc=f"{spec.name} episodes", unit="ep", disable=args.quiet) as bar:
        results = evaluate_policies(
            [spec], args.episodes, args.seed, env_kwargs, args.max_steps, args.workers, bar.update
        )[spec.name]
    s = summarise(results)
    lo, hi = s["mean_ci"]
    print(
        f"{spec.name} (actions={spec.actions}): {s['episodes']} episodes (seeds {args.seed}.."
        f"{args.seed + args.episodes - 1}), follow steps mean {s['mean']:.1f} [95% CI {lo:.1f}, {hi:.1f}], "
        f"median {s['median']:.1f}, {100 * s['share_over_60']:.0f}% over 60 steps"
    )
    print("follow steps:", " ".join(str(v) for v in s["follow_steps"]))
    if args.json:
        from diva.fileio import write_json

        write_json(Path(args.json), {"controller": spec.name, "actions": spec.actions, **s})
    if args.video:
        frames: list[np.ndarray] = []
        run_episode(spec, args.seed, env_kwargs, args.max_steps, frames_out=frames)
        _write_video(Path(args.video), frames)
        print(f"wrote {args.video} ({len(frames)} frames, episode seed {args.seed})")
    return 0


def _run_docking(args, spec) -> int:
    """diva run --task dock: the share of seeded DiVADock-v0 episodes docked."""
    from tqdm import tqdm

    from diva.experiments.evaluation import DOCK_ENV, evaluate_policies, run_episode, summarise_docking

    env_kwargs = {"layout": args.layout}
    max_steps = min(args.max_steps, 200)  # DiVADock-v0's own time limit
    with tqdm(total=args.episodes, desc=f"{spec.name} episodes", unit="ep", disable=args.quiet) as bar:
        results = evaluate_policies(
            [spec], args.episodes, args.seed, env_kwargs, max_steps, args.workers, bar.update, DOCK_ENV
        )[spec.name]
    s = summarise_docking(results)
    lo, hi = s["docked_share_ci"]
    to_dock = "-" if s["steps_to_dock_mean"] is None else f"{s['steps_to_dock_mean']:.1f}"
    print(
        f"{spec.name} (actions={spec.actions}) in {DOCK_ENV}: docked in {sum(s['docked'])} of "
        f"{s['episodes']} episodes (seeds {args.seed}..{args.seed + args.episodes - 1}), "
        f"{100 * s['docked_share']:.0f}% [95% CI {100 * lo:.0f}, {100 * hi:.0f}], "
        f"{to_dock} steps to dock on average"
    )
    if args.json:
        from diva.fileio import write_json

        write_json(Path(args.json), {"controller": spec.name, "actions": spec.actions, "task": "dock", **s})
    if args.video:
        frames: list[np.ndarray] = []
        run_episode(spec, args.seed, env_kwargs, max_steps, frames_out=frames, env_id=DOCK_ENV)
        _write_video(Path(args.video), frames)
        print(f"wrote {args.video} ({len(frames)} frames, episode seed {args.seed})")
    return 0


def _write_video(path: Path, frames: list[np.ndarray], fps: float | None = None) -> None:
    """An MP4 at ``fps`` frames per second (default: the env's ``render_fps``, real time)."""
    import cv2

    from diva_gym.follow_env import DiVAFollowEnv

    fps = DiVAFollowEnv.metadata["render_fps"] if fps is None else fps

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise CommandError(f"{path}: cannot open an MP4 writer")
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[:, :, ::-1]))
    writer.release()
    tmp.replace(path)


def _check_output(path: str | None, option: str, inputs: tuple[str, ...] = ()) -> None:
    """Refuse, before any work, an output that cannot be written or that would land on or
    inside one of the inputs."""
    if path is None:
        return
    target = Path(path)
    if target.is_dir() or str(path).endswith(("/", os.sep)):
        raise CommandError(f"{option} {path}: is a folder, not a file")
    for given in inputs:
        source = Path(given).resolve()
        if target.resolve() == source or source in target.resolve().parents:
            raise CommandError(f"{option} {path}: would write over the input {given}")
    folder = target.resolve().parent
    while not folder.exists():
        folder = folder.parent
    if not (folder.is_dir() and os.access(folder, os.W_OK)):
        raise CommandError(f"{option} {path}: {folder} is not a writable folder")


def _model_files(model: str | None) -> tuple[str, ...]:
    """The files a ``--model`` path stands for (``m`` is ``m.npz`` and its ``.json`` copy)."""
    if model is None:
        return ()
    from diva.model_file import model_path

    npz = model_path(model)
    return (model, str(npz), str(npz.with_suffix(".json")))


def cmd_replay(args) -> int:
    import io

    from arena.actions import Action, action_set
    from diva.experiments.training import replay
    from diva.fileio import atomic_write
    from diva.model import ValueModel

    _check_output(args.out, "--out", (*args.logs, *_model_files(args.model)))
    model = ValueModel.load(args.model)
    trajs = _load_logs(args, args.logs)
    columns = [f"v_{a.name.lower()}" for a in action_set(model.controller.actions)]
    out = io.StringIO() if args.out else sys.stdout  # written whole, atomically, at the end
    writer = csv.writer(out)
    writer.writerow(["trajectory", "t", "action", *columns, "gt_action", "visible"])
    agree = heading = seen = 0  # heading: STOP counts as AHEAD (neither turns)
    for i, traj in enumerate(trajs):
        actions, values = replay(model, traj, args.mode, args.margin)
        truth = traj.truth or {}
        for t in range(len(traj)):
            gt = int(truth["gt_action"][t]) if "gt_action" in truth else ""
            vis = int(bool(truth["visible"][t])) if "visible" in truth else ""
            writer.writerow([i, t, int(actions[t]), *(f"{v:.6g}" for v in values[t]), gt, vis])
            if gt != "" and vis == 1:
                seen += 1
                agree += int(actions[t]) == gt
                heading += int(actions[t]) == gt or (actions[t] == Action.STOP and gt == Action.AHEAD)
    if args.out:  # only a complete replay replaces the file: an error or Ctrl-C leaves it as it was
        target = Path(args.out)
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(target, lambda f: f.write(out.getvalue().encode()))
    if seen:
        # the ground truth's action says where to turn, never when to wait
        stop = f"; counting STOP as AHEAD: {heading}/{seen} ({heading / seen:.2f})"
        print(
            f"policy agrees with the ground truth on {agree}/{seen} visible frames ({agree / seen:.2f})"
            f"{stop if model.controller.actions == 'speed' else ''}",
            file=sys.stderr,
        )
    return 0


def cmd_export(args) -> int:
    from diva.logs import write_video
    from diva.minari_logs import export_dataset

    if not (args.minari or args.video):
        raise CommandError("give --minari ID, --video FILE or both")
    _check_output(args.video, "--video", tuple(args.logs))
    trajs = _load_logs(args, args.logs)
    if args.video:
        if len(trajs) != 1:
            raise CommandError(f"--video writes one run; the logs hold {len(trajs)}")
        write_video(trajs[0], args.video)
        print(f"wrote {args.video} ({len(trajs[0])} frames at 2 fps, lossless)")
    if args.minari:
        path = export_dataset(trajs, args.minari, overwrite=args.overwrite, author=args.author)
        steps = sum(len(t) - 1 for t in trajs)
        print(f"wrote Minari dataset {args.minari} ({len(trajs)} episodes, {steps} steps) to {path}")
    return 0


def cmd_live(args) -> int:
    import json

    from diva.controller import DivaController
    from diva.live import StreamError, open_source, run_live
    from diva.model import ValueModel

    model_files = _model_files(args.model)
    _check_output(args.record, "--record", (args.source, *model_files))
    if args.record and Path(args.record).exists():
        raise CommandError(f"--record {args.record}: already exists")
    controller = DivaController(ValueModel.load(args.model))
    capture, is_file = open_source(args.source)

    def emit(decision) -> None:
        print(json.dumps(decision.as_json()), flush=True)  # one line per decision, at once

    meta = {"origin": args.source, "model": str(args.model)}
    try:
        n = run_live(
            controller, capture, is_file, emit, args.rate, args.record, args.max_steps, args.realtime, meta
        )
    except StreamError as exc:
        raise CommandError(f"{args.source}: {exc}") from None
    except KeyboardInterrupt:
        print(f"diva live: stopped by Ctrl-C{_recorded(args.record)}", file=sys.stderr)
        return 0
    print(
        f"diva live: {args.source}: end of stream after {n} decisions{_recorded(args.record)}",
        file=sys.stderr,
    )
    return 0


def _recorded(record: str | None) -> str:
    return f"; what it saw is in {record}" if record and Path(record).exists() else ""


def _experiment_config(args):
    from diva.controller import DEFAULT_MARGIN, DEFAULT_MODE
    from diva.experiments.paper import ExperimentConfig

    # without the sweeps (the demo): the paper's own controller beside the shipped one, no block sizes
    paper_only = (("delayed", 0.0), (DEFAULT_MODE, DEFAULT_MARGIN))
    variants = ExperimentConfig.variants if args.sweeps else paper_only
    return ExperimentConfig(
        trajectories=args.trajectories,
        steps=args.steps,
        episodes=args.episodes,
        sweep_episodes=args.sweep_episodes if args.sweeps else 0,
        variants=variants,
        max_steps=args.max_steps,
        workers=args.workers,
        noisy_frames=args.noisy,
        held_out_episodes=args.held_out_episodes,
        iterate_runs=args.iterate_runs,
    )


def cmd_evaluate(args) -> int:
    from diva.experiments.paper import run_experiment, summary_table

    if args.logs and not Path(args.logs).exists():
        raise CommandError(f"{args.logs}: no such logs folder")
    start = time.perf_counter()
    results = run_experiment(args.out, _experiment_config(args), logs=args.logs, quiet=args.quiet)
    print(summary_table(results))
    print(
        f"\nresults: {Path(args.out) / 'results.json'}; figures: {Path(args.out) / 'figures'} "
        f"({time.perf_counter() - start:.0f} s)"
    )
    return 0


def cmd_demo(args) -> int:
    print(
        "diva demo: record naive logs, train the paper's DiVA / NOISY-DiVA / REG-DiVA and the shipped "
        f"pipeline (every choice from the logs alone), evaluate, draw figures -> {args.out}/"
    )
    return cmd_evaluate(args)


# --------------------------------------------------------------------------------------------
# the parser
# --------------------------------------------------------------------------------------------
def _number(kind, positive: bool):
    """An argparse type: a number of ``kind`` that is positive, or else non-negative."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not (value > 0 if positive else value >= 0):
            raise argparse.ArgumentTypeError(f"must be {'positive' if positive else '>= 0'}, got {text}")
        return value

    return parse


def _positive(kind):
    return _number(kind, positive=True)


def _layout(text: str) -> str | None:
    from arena.layout import LAYOUT_NAMES

    if text == "random":
        return None
    if text not in LAYOUT_NAMES:
        raise argparse.ArgumentTypeError(f"unknown layout {text!r}; known: {sorted(LAYOUT_NAMES)} or random")
    return text


def _non_negative(kind):
    return _number(kind, positive=False)


def _bounded(low: int, high: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {text}")
        return value

    return parse


def _path(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path")
    return text


def build_parser() -> argparse.ArgumentParser:
    from arena.actions import ACTION_SETS
    from diva import __version__
    from diva.controller import MODES
    from diva.experiments.evaluation import EVAL_MAX_STEPS, EVAL_SEED
    from diva.experiments.recording import MAX_STEPS, RECORD_PROTOCOLS
    from diva.features import BLOCKS, DETECTORS
    from diva.logs import CONTROL_RATE_HZ
    from diva.rosbag_logs import DEFAULT_GAP_S

    parser = _Parser(prog="diva", description="Direct Value Learning for a robot follower.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    # -q is accepted after the subcommand too; SUPPRESS keeps the subcommand from resetting it
    quiet = _Parser(add_help=False)
    quiet.add_argument(
        "-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress bars"
    )
    sub = _SubcommandAdder(parser.add_subparsers(dest="command", required=True, parser_class=_Parser), quiet)
    bags = _Parser(add_help=False)
    group = bags.add_argument_group("ROS bags")
    group.add_argument("--topic", help="the image topic (default: the bag's only one)")
    group.add_argument(
        "--rate",
        type=_positive(float),
        default=CONTROL_RATE_HZ,
        help="control rate in Hz: frames resampled to it",
    )
    group.add_argument(
        "--gap",
        type=_positive(float),
        default=DEFAULT_GAP_S,
        help="seconds without a frame that start a new trajectory",
    )

    p = sub.add_parser("record", help="record naive trajectories in the simulator (both robots GoAhead)")
    p.add_argument(
        "--out", required=True, type=_path, help="folder for the logs (traj_000, ..., speed_000, ...)"
    )
    existing = p.add_mutually_exclusive_group()
    existing.add_argument(
        "--append", action="store_true", help="add runs to a folder that holds some, numbered after them"
    )
    existing.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what the folder holds (a complete new copy is renamed into place)",
    )
    p.add_argument(
        "--minari",
        metavar="ID",
        help="also write the folder's runs as this Minari dataset (namespace/name-v0)",
    )
    p.add_argument("--trajectories", type=_positive(int), default=11)
    p.add_argument("--steps", type=_bounded(2, MAX_STEPS), default=128)
    p.add_argument("--seed", type=_non_negative(int), default=0)
    p.add_argument(
        "--layout", type=_layout, default="lab", help="lab, empty, or random (drawn from the seed)"
    )
    p.add_argument(
        "--protocol",
        choices=RECORD_PROTOCOLS,
        default="both",
        help="go_ahead (the paper's), speed_mismatch (the leader slower or faster), or both "
        "(default: --trajectories of each); undock for the docking task",
    )
    p.add_argument(
        "--task",
        choices=("follow", "dock"),
        default="follow",
        help="dock: naive undocking runs for DiVADock-v0 (the dock drives away, the robot holds still)",
    )
    p.set_defaults(func=cmd_record)

    p = sub.add_parser(
        "train",
        help="learn a value model from logs (sim or real); every setting chosen from the logs alone",
        parents=[bags],
    )
    p.add_argument("logs", nargs="+", help=LOGS_HELP)
    p.add_argument(
        "--out",
        required=True,
        type=_path,
        help="model path (.npz; a readable .json copy is written beside it)",
    )
    p.add_argument(
        "--actions",
        choices=("auto", *ACTION_SETS),
        default="auto",
        help="action set (default auto: the one the selection criterion scores best)",
    )
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's pipeline instead: FAST threshold 20, C by leave-one-out tau, paper actions",
    )
    p.add_argument(
        "--method",
        choices=("diva", "reg"),
        default="diva",
        help="RankSVM (diva) or ridge (reg, implies --paper)",
    )
    p.add_argument("--detector", choices=DETECTORS, default="fast", help="other than fast: with --paper")
    p.add_argument("--block", type=int, choices=BLOCKS, default=4)
    p.add_argument(
        "--threshold",
        type=_positive(int),
        help="detector threshold (default: selected; with --paper 20, or 100 for hessian)",
    )
    p.add_argument("--C", type=_positive(float), help="RankSVM C (default: selected)")
    p.add_argument(
        "--alpha", type=_positive(float), help="ridge alpha (default: chosen by leave-one-out tau)"
    )
    p.add_argument(
        "--noisy",
        type=_non_negative(int),
        default=0,
        help="NOISY lesion (implies --paper): prepend N simulated irrelevant views to each trajectory",
    )
    p.add_argument(
        "--noisy-frames",
        help="NOISY lesion with your own irrelevant frames (an image folder; implies --paper)",
    )
    p.add_argument("--seed", type=_non_negative(int), default=0)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("run", help="run a controller in DiVAFollow-v0 (or DiVADock-v0) for seeded episodes")
    p.add_argument(
        "--task", choices=("follow", "dock"), default="follow", help="dock: DiVADock-v0, the share docked"
    )
    p.add_argument("--controller", choices=("diva", "go_ahead", "random", "oracle"), default="diva")
    p.add_argument("--model", help="a model from 'diva train' (for --controller diva)")
    p.add_argument(
        "--actions",
        choices=tuple(ACTION_SETS),
        help="the env's action set (default: the model's; paper for the other controllers)",
    )
    p.add_argument("--mode", choices=MODES, help="override the model's controller mode")
    p.add_argument("--margin", type=_non_negative(float), help="override the model's margin")
    p.add_argument("--episodes", type=_bounded(1, MAX_EPISODES), default=20)
    p.add_argument("--seed", type=_non_negative(int), default=EVAL_SEED, help="seed of the first episode")
    p.add_argument("--max-steps", type=_positive(int), default=EVAL_MAX_STEPS)
    p.add_argument("--leader", choices=("braitenberg", "go_ahead"), default="braitenberg")
    p.add_argument(
        "--layout", type=_layout, default="lab", help="lab, empty, or random (drawn from the seed)"
    )
    p.add_argument("--workers", type=_positive(int), default=2)
    p.add_argument("--video", type=_path, help="write an MP4 of the first episode (top-down and camera)")
    p.add_argument("--json", type=_path, help="write the follow durations as JSON")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser(
        "replay", help="run a controller offline over logs, frame by frame (CSV)", parents=[bags]
    )
    p.add_argument("logs", nargs="+", help=LOGS_HELP)
    p.add_argument("--model", required=True)
    p.add_argument("--mode", choices=MODES, help="override the model's controller mode")
    p.add_argument("--margin", type=_non_negative(float), help="override the model's margin")
    p.add_argument("--out", type=_path, help="CSV file (default: standard output)")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser(
        "export", help="write logs as a Minari dataset (offline RL) or a lossless video", parents=[bags]
    )
    p.add_argument("logs", nargs="+", help=LOGS_HELP)
    p.add_argument("--video", type=_path, help="write one run's frames as a lossless video (.mkv, .avi)")
    p.add_argument(
        "--minari",
        metavar="ID",
        help="dataset id (namespace/name-v0), written under $MINARI_DATASETS_PATH or ~/.minari/datasets",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a dataset of that id")
    p.add_argument("--author", help="the dataset's author (Minari metadata)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser(
        "live", help="drive from a camera, video or stream: one JSON decision per line on stdout"
    )
    p.add_argument("--model", required=True, help="a model from 'diva train'")
    p.add_argument("--source", required=True, help="camera index (0), video file or stream URL")
    p.add_argument("--rate", type=_positive(float), default=CONTROL_RATE_HZ, help="decisions per second (Hz)")
    p.add_argument("--record", type=_path, help="write the decided frames and actions as a log folder")
    p.add_argument("--max-steps", type=_positive(int), help="stop after this many decisions")
    p.add_argument("--realtime", action="store_true", help="read a video file at its own speed, as a camera")
    p.set_defaults(func=cmd_live)

    for name, help_text, default_out in (
        ("evaluate", "run the whole paper experiment: results.json and figures", "diva-results"),
        ("demo", "the main job with every default: record, train, evaluate, figures, summary", DEMO_DIR),
    ):
        p = sub.add_parser(name, help=help_text)
        p.add_argument(
            "--out", type=_path, default=default_out, help=f"output folder (default: {default_out})"
        )
        p.add_argument("--logs", help="reuse go-ahead logs instead of recording them")
        p.add_argument("--trajectories", type=_positive(int), default=11)
        p.add_argument("--steps", type=_positive(int), default=128)
        p.add_argument("--episodes", type=_bounded(1, MAX_EPISODES), default=100)
        p.add_argument(
            "--sweep-episodes", type=_non_negative(int), default=50, help="episodes of each block size d"
        )
        if name == "demo":
            p.add_argument(
                "--sweeps",
                action="store_true",
                help="also the paper pipeline's margin and block-size sweeps (what diva evaluate runs)",
            )
        p.add_argument("--max-steps", type=_positive(int), default=EVAL_MAX_STEPS)
        p.add_argument(
            "--noisy", type=_non_negative(int), default=10, help="irrelevant frames per trajectory"
        )
        p.add_argument(
            "--held-out-episodes",
            type=_non_negative(int),
            default=100,
            help="the headline controllers again on seeds 20000.. (0: skip)",
        )
        p.add_argument(
            "--iterate-runs",
            type=_non_negative(int),
            default=11,
            help="closed-loop runs added for iterative DiVA (0: skip)",
        )
        p.add_argument("--workers", type=_positive(int), default=2)
        p.set_defaults(func=cmd_demo if name == "demo" else cmd_evaluate, sweeps=name == "evaluate")
    return parser


class _SubcommandAdder:
    """``add_subparsers()``'s adder, giving every subcommand the shared options (``-q``)."""

    def __init__(self, subparsers, *parents: argparse.ArgumentParser) -> None:
        self.subparsers, self.parents = subparsers, list(parents)

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        parents = [*self.parents, *kwargs.pop("parents", [])]
        return self.subparsers.add_parser(name, parents=parents, **kwargs)


def main(argv: list[str] | None = None) -> int:
    import warnings

    parser = build_parser()
    args = parser.parse_args(argv)
    prefix = f"diva {args.command}"  # the prefix argparse gives the subcommand's usage errors
    warnings.formatwarning = lambda message, *args, **kwargs: f"{prefix}: warning: {message}\n"
    from diva.logs import LogError
    from diva.model import ModelFileError

    try:
        return args.func(args)
    except BrokenPipeError:  # the reader went away (e.g. "| head"): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (CommandError, LogError, ModelFileError, ValueError, OSError, RuntimeError) as exc:
        print(f"{prefix}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("diva: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
