"""``diva run``: a controller in DiVAFollow-v0 (or DiVADock-v0) for seeded episodes."""

from __future__ import annotations

from pathlib import Path

from diva.cli.common import (
    MAX_EPISODE_STEPS,
    MAX_EPISODES,
    MAX_VIDEO_STEPS,
    MAX_WORKERS,
    CommandError,
    add_layout,
    bounded,
    check_mp4,
    check_output,
    json_object_with,
    model_files,
    non_negative,
    path,
    write_mp4,
)

DOCK_MAX_STEPS = 200  # DiVADock-v0's own time limit


def add_parser(sub) -> None:
    from arena.actions import ACTION_SETS
    from diva.experiments.protocol import EVAL_MAX_STEPS, EVAL_SEED
    from diva.method.settings import MODES

    p = sub.add_parser("run", help="run a controller in DiVAFollow-v0 (or DiVADock-v0) for seeded episodes")
    p.add_argument(
        "--task", choices=("follow", "dock"), default="follow", help="dock: DiVADock-v0, the share docked"
    )
    p.add_argument(
        "--controller",
        choices=("diva", "go_ahead", "random", "oracle"),
        default="diva",
        help="DiVA (a --model), the naive GoAhead, random actions, or the Oracle (reads the ground truth)",
    )
    p.add_argument("--model", type=path, help="a model from 'diva train' (for --controller diva)")
    p.add_argument(
        "--actions",
        choices=tuple(ACTION_SETS),
        help="the env's action set (default: the model's; paper for the other controllers)",
    )
    p.add_argument("--mode", choices=MODES, help="override the model's controller mode")
    p.add_argument("--margin", type=non_negative(float), help="override the model's margin")
    p.add_argument(
        "--lookahead",
        type=bounded(1, 3),
        help="override the model's lookahead: value each action by the best view after N steps",
    )
    p.add_argument("--episodes", type=bounded(1, MAX_EPISODES), default=20, help="seeded episodes to run")
    p.add_argument("--seed", type=non_negative(int), default=EVAL_SEED, help="seed of the first episode")
    p.add_argument(
        "--max-steps",
        type=bounded(1, MAX_EPISODE_STEPS),
        default=EVAL_MAX_STEPS,
        help="time limit of an episode",
    )
    p.add_argument(
        "--leader", choices=("braitenberg", "go_ahead"), default="braitenberg", help="the leader's policy"
    )
    add_layout(p)
    p.add_argument("--workers", type=bounded(1, MAX_WORKERS), default=2, help="processes that run episodes")
    p.add_argument("--video", type=path, help="write an MP4 of the first episode (top-down and camera)")
    p.add_argument("--json", type=path, help="write the follow durations as JSON")
    p.set_defaults(func=run)


def policy_spec(args):
    """The evaluation policy that ``args`` name."""
    from diva.experiments.policies import PolicySpec
    from diva.method.model import ValueModel

    if args.controller == "diva":
        if not args.model:
            raise CommandError("--controller diva needs --model PATH")
        model = ValueModel.load(args.model)
        if args.actions is not None and args.actions != model.controller.actions:
            raise CommandError(
                f"{args.model}: the model was made for actions={model.controller.actions!r}, "
                f"not {args.actions!r}"
            )
        return PolicySpec.from_model("DiVA", model, args.mode, args.margin, args.lookahead)
    if args.model:
        raise CommandError(f"--model is only for --controller diva, not {args.controller}")
    for option, value in (("--lookahead", args.lookahead), ("--mode", args.mode), ("--margin", args.margin)):
        if value is not None:
            raise CommandError(f"{option} is only for --controller diva, not {args.controller}")
    return PolicySpec(args.controller, args.controller, seed=args.seed, actions=args.actions or "paper")


def run(args) -> int:
    from diva.experiments.evaluation import summarise, summarise_docking
    from diva.experiments.protocol import DOCK_ENV, FOLLOW_ENV

    models = model_files(args.model)
    check_output(args.json, "--json", models, ("a run's JSON", json_object_with("controller", "actions")))
    check_mp4(args.video, "--video", models)
    if args.video and args.max_steps > MAX_VIDEO_STEPS:
        raise CommandError(
            f"--max-steps {args.max_steps}: at most {MAX_VIDEO_STEPS:,} with --video (its frames are held "
            "in memory for the MP4)"
        )
    spec = policy_spec(args)
    if args.task == "dock":
        env_id, env_kwargs, max_steps = DOCK_ENV, {"layout": args.layout}, min(args.max_steps, DOCK_MAX_STEPS)
    else:
        env_id, env_kwargs, max_steps = (
            FOLLOW_ENV,
            {"leader": args.leader, "layout": args.layout},
            args.max_steps,
        )
    results = _episodes(args, spec, env_id, env_kwargs, max_steps)
    if args.task == "dock":
        s = summarise_docking(results)
        print(_docking_line(args, spec, s))
        record = {"controller": spec.name, "actions": spec.actions, "task": "dock", **s}
    else:
        s = summarise(results)
        print(_follow_line(args, spec, s))
        print("follow steps:", " ".join(str(v) for v in s["follow_steps"]))
        record = {"controller": spec.name, "actions": spec.actions, **s}
    if args.json:
        from diva.fileio import write_json

        write_json(Path(args.json), record)
    if args.video:
        _write_first_episode(args, spec, env_id, env_kwargs, max_steps)
    return 0


def _episodes(args, spec, env_id: str, env_kwargs: dict, max_steps: int):
    from tqdm import tqdm

    from diva.experiments.evaluation import evaluate_policies

    with tqdm(total=args.episodes, desc=f"{spec.name} episodes", unit="ep", disable=args.quiet) as bar:
        return evaluate_policies(
            [spec], args.episodes, args.seed, env_kwargs, max_steps, args.workers, bar.update, env_id
        )[spec.name]


def _follow_line(args, spec, s: dict) -> str:
    lo, hi = s["mean_ci"]
    return (
        f"{spec.name} (actions={spec.actions}): {s['episodes']} episodes (seeds {args.seed}.."
        f"{args.seed + args.episodes - 1}), follow steps mean {s['mean']:.1f} [95% CI {lo:.1f}, {hi:.1f}], "
        f"median {s['median']:.1f}, {100 * s['share_over_60']:.0f}% over 60 steps"
    )


def _docking_line(args, spec, s: dict) -> str:
    from diva.experiments.protocol import DOCK_ENV

    lo, hi = s["docked_share_ci"]
    to_dock = "-" if s["steps_to_dock_mean"] is None else f"{s['steps_to_dock_mean']:.1f}"
    return (
        f"{spec.name} (actions={spec.actions}) in {DOCK_ENV}: docked in {sum(s['docked'])} of "
        f"{s['episodes']} episodes (seeds {args.seed}..{args.seed + args.episodes - 1}), "
        f"{100 * s['docked_share']:.0f}% [95% CI {100 * lo:.0f}, {100 * hi:.0f}], "
        f"{to_dock} steps to dock on average"
    )


def _write_first_episode(args, spec, env_id: str, env_kwargs: dict, max_steps: int) -> None:
    from diva.experiments.evaluation import run_episode

    frames: list = []
    run_episode(spec, args.seed, env_kwargs, max_steps, frames_out=frames, env_id=env_id)
    write_mp4(Path(args.video), frames)
    print(f"wrote {args.video} ({len(frames)} frames, episode seed {args.seed})")
