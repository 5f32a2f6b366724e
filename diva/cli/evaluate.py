"""``diva evaluate`` and ``diva demo``: the whole experiment in the simulated lab
(record, train, evaluate, figures); the demo is the main job with every default."""

from __future__ import annotations

import time
from pathlib import Path

from diva.cli.common import (
    MAX_EPISODE_STEPS,
    MAX_EPISODES,
    MAX_TRAJECTORIES,
    MAX_WORKERS,
    CommandError,
    bounded,
    check_output,
    path,
)

DEMO_DIR = "diva-demo"
COMMANDS = (
    ("evaluate", "run the whole paper experiment: results.json and figures", "diva-results"),
    ("demo", "the main job with every default: record, train, evaluate, figures, summary", DEMO_DIR),
)


def add_parsers(sub) -> None:
    for name, help_text, default_out in COMMANDS:
        p = sub.add_parser(name, help=help_text)
        _add_arguments(p, name, default_out)
        p.set_defaults(func=run_demo if name == "demo" else run, sweeps=name == "evaluate")


def _add_arguments(p, name: str, default_out: str) -> None:
    from diva.experiments.protocol import EVAL_MAX_STEPS, MAX_STEPS

    p.add_argument("--out", type=path, default=default_out, help=f"output folder (default: {default_out})")
    p.add_argument("--logs", type=path, help="reuse go-ahead logs instead of recording them")
    p.add_argument(
        "--trajectories", type=bounded(2, MAX_TRAJECTORIES), default=11, help="runs of each protocol"
    )
    p.add_argument("--steps", type=bounded(2, MAX_STEPS), default=128, help="frames of each run")
    p.add_argument("--episodes", type=bounded(1, MAX_EPISODES), default=100, help="evaluation episodes")
    p.add_argument(
        "--sweep-episodes",
        type=bounded(0, MAX_EPISODES),
        default=50,
        help="episodes of each block size d" + (" (with --sweeps)" if name == "demo" else ""),
    )
    if name == "demo":
        p.add_argument(
            "--sweeps",
            action="store_true",
            help="also the paper pipeline's margin and block-size sweeps (what diva evaluate runs)",
        )
    p.add_argument(
        "--max-steps",
        type=bounded(1, MAX_EPISODE_STEPS),
        default=EVAL_MAX_STEPS,
        help="time limit of an episode",
    )
    p.add_argument("--noisy", type=bounded(0, 1000), default=10, help="irrelevant frames per trajectory")
    p.add_argument(
        "--held-out-episodes",
        type=bounded(0, MAX_EPISODES),
        default=100,
        help="the headline controllers again on seeds 20000.. (0: skip)",
    )
    p.add_argument(
        "--iterate-runs",
        type=bounded(0, MAX_TRAJECTORIES),
        default=11,
        help="closed-loop runs added for iterative DiVA (0: skip)",
    )
    p.add_argument("--workers", type=bounded(1, MAX_WORKERS), default=2, help="processes that run episodes")


def experiment_config(args):
    """The :class:`~diva.experiments.paper.ExperimentConfig` that ``args`` give."""
    from diva.experiments.paper import ExperimentConfig
    from diva.method.settings import DEFAULT_MARGIN, DEFAULT_MODE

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


def run(args) -> int:
    from diva.experiments.paper import run_experiment, summary_table

    if args.logs and not Path(args.logs).exists():
        raise CommandError(f"{args.logs}: no such logs folder")
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CommandError(
            f"--out {args.out}: holds files already, which the run would replace (logs, models, "
            "results.json): give a new folder, or remove it"
        )
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {args.out}: is a file, not a folder")
    check_output(str(out / "results.json"), "--out")
    start = time.perf_counter()
    config = experiment_config(args)
    existed = out.exists()
    try:
        results = run_experiment(args.out, config, logs=args.logs, quiet=args.quiet)
    except BaseException:
        remove_empty_folders(out, keep_top=existed)  # what the run left empty would block a rerun
        raise
    print(summary_table(results))
    print(
        f"\nresults: {Path(args.out) / 'results.json'}; figures: {Path(args.out) / 'figures'} "
        f"({time.perf_counter() - start:.0f} s)"
    )
    return 0


def remove_empty_folders(top: Path, keep_top: bool = False) -> None:
    """Remove the folders under ``top`` that hold no file, deepest first, then ``top`` if it
    is empty and not ``keep_top``; a folder that holds a file, or cannot be removed, stays."""
    if not top.is_dir():
        return
    for folder in sorted((p for p in top.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        try:
            folder.rmdir()  # only an empty folder goes
        except OSError:
            pass
    if not keep_top:
        try:
            top.rmdir()
        except OSError:
            pass


def run_demo(args) -> int:
    print(
        "diva demo: record naive logs, train the paper's DiVA / NOISY-DiVA / REG-DiVA and the shipped "
        f"pipeline (every choice from the logs alone), evaluate, draw figures -> {args.out}/"
    )
    return run(args)
