"""``diva export``: logs written as a Minari dataset (offline RL) or a lossless video."""

from __future__ import annotations

from diva.cli.common import LOGS_HELP, CommandError, check_output, load_logs, path, video_coded_as


def add_parser(sub, sources) -> None:
    p = sub.add_parser(
        "export", help="write logs as a Minari dataset (offline RL) or a lossless video", parents=[sources]
    )
    p.add_argument("logs", nargs="+", type=path, help=LOGS_HELP)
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
    from pathlib import Path

    from diva.errors import LogError
    from diva.sources.minari_datasets import check_dataset_id, export_dataset, require_minari
    from diva.sources.video import VIDEO_SUFFIXES, write_video

    if not (args.minari or args.video):
        raise CommandError("give --minari ID, --video FILE or both")
    lossless = ("a lossless video that diva wrote (FFV1)", video_coded_as("FFV1"))
    check_output(args.video, "--video", tuple(args.logs), lossless)
    suffix = Path(args.video).suffix.lower() if args.video else None
    if args.video and suffix not in VIDEO_SUFFIXES:
        raise CommandError(
            f"--video {args.video}: a lossless video is {' or '.join(VIDEO_SUFFIXES)} (FFV1), "
            f"not {suffix or 'no suffix'!r}"
        )
    if args.minari:  # before any log is read or any file written
        try:
            check_dataset_id(args.minari, args.overwrite)
        except LogError as error:
            raise CommandError(
                f"--minari: {str(error).replace('pass overwrite', 'pass --overwrite')}"
            ) from None
        require_minari()
    trajs = load_logs(args, args.logs)
    if args.video:
        if len(trajs) != 1:
            raise CommandError(f"--video writes one run; the logs hold {len(trajs)}")
        fps = frame_rate(trajs[0].times, args.rate)
        write_video(trajs[0], args.video, fps=fps)
        print(f"wrote {args.video} ({len(trajs[0])} frames at {fps:g} fps, lossless)")
    if args.minari:
        dataset = export_dataset(trajs, args.minari, overwrite=args.overwrite, author=args.author)
        steps = sum(len(t) - 1 for t in trajs)
        print(f"wrote Minari dataset {args.minari} ({len(trajs)} episodes, {steps} steps) to {dataset}")
    return 0


def frame_rate(times, default: float) -> float:
    """The frame rate (Hz) of a run read at the control rate, from its frame times (s): the
    control rate, or a slower source's own rate, which reading keeps (``default`` for a
    single frame)."""
    import numpy as np

    steps = np.diff(np.asarray(times, dtype=np.float64))
    interval = float(np.median(steps)) if len(steps) else 0.0
    return 1.0 / interval if interval > 0 else float(default)
