"""``diva export``: logs written as a Minari dataset (offline RL) or a lossless video."""

from __future__ import annotations

from diva.cli.common import LOGS_HELP, CommandError, check_output, load_logs, path


def add_parser(sub, sources) -> None:
    p = sub.add_parser(
        "export", help="write logs as a Minari dataset (offline RL) or a lossless video", parents=[sources]
    )
    p.add_argument("logs", nargs="+", help=LOGS_HELP)
    p.add_argument("--video", type=path, help="write one run's frames as a lossless video (.mkv, .avi)")
    p.add_argument(
        "--minari",
        metavar="ID",
        help="dataset id (namespace/name-v0), written under $MINARI_DATASETS_PATH or ~/.minari/datasets",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a dataset of that id")
    p.add_argument("--author", help="the dataset's author (Minari metadata)")
    p.set_defaults(func=run)


def run(args) -> int:
    from diva.sources.minari_datasets import export_dataset
    from diva.sources.video import write_video

    if not (args.minari or args.video):
        raise CommandError("give --minari ID, --video FILE or both")
    check_output(args.video, "--video", tuple(args.logs))
    trajs = load_logs(args, args.logs)
    if args.video:
        if len(trajs) != 1:
            raise CommandError(f"--video writes one run; the logs hold {len(trajs)}")
        write_video(trajs[0], args.video)
        print(f"wrote {args.video} ({len(trajs[0])} frames at 2 fps, lossless)")
    if args.minari:
        dataset = export_dataset(trajs, args.minari, overwrite=args.overwrite, author=args.author)
        steps = sum(len(t) - 1 for t in trajs)
        print(f"wrote Minari dataset {args.minari} ({len(trajs)} episodes, {steps} steps) to {dataset}")
    return 0
