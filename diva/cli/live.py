"""``diva live``: decide from a camera, video or stream, one JSON decision per line on stdout."""

from __future__ import annotations

import sys
from pathlib import Path

from diva.cli.common import (
    CommandError,
    check_output,
    counted,
    decision_rate,
    model_files,
    path,
    positive,
    rate,
    warn_blind,
    write_line,
)


def add_parser(sub) -> None:
    from diva.sources.trajectory import CONTROL_RATE_HZ

    p = sub.add_parser(
        "live", help="drive from a camera, video or stream: one JSON decision per line on stdout"
    )
    p.add_argument("--model", required=True, type=path, help="a model from 'diva train'")
    p.add_argument("--source", required=True, type=path, help="camera index (0), video file or stream URL")
    p.add_argument(
        "--rate",
        type=rate,
        help="decisions per second (Hz; default: the rate the model was trained at, "
        f"else {CONTROL_RATE_HZ:g})",
    )
    p.add_argument("--record", type=path, help="write the decided frames and actions as a log folder")
    p.add_argument("--max-steps", type=positive(int), help="stop after this many decisions")
    p.add_argument("--realtime", action="store_true", help="read a video file at its own speed, as a camera")
    p.add_argument(
        "--timeout",
        type=positive(float),
        default=10.0,
        help="seconds a stream may take to open or to give a frame",
    )
    p.add_argument(
        "--fit",
        choices=("crop", "pad"),
        default="crop",
        help="frames whose aspect ratio is not 4:3 are centre-cropped or padded to 4:3, then resized",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    import json

    from diva.method.controller import DivaController
    from diva.method.model import ValueModel
    from diva.robot.live import StreamError, open_source, run_live

    if args.record and Path(args.record).exists():  # a new log folder is made there
        raise CommandError(f"--record {args.record}: already exists (give a new log folder)")
    check_output(args.record, "--record", (args.source, *model_files(args.model)))
    controller = DivaController(ValueModel.load(args.model))
    control_rate = decision_rate(args.rate, args.model)
    capture, is_file = open_source(args.source, args.timeout)

    blind = []

    def emit(decision) -> None:
        blind.append(decision.blind)
        write_line(json.dumps(decision.as_json()))  # one line per decision, at once

    meta = {"origin": args.source, "model": str(args.model)}
    try:
        n = run_live(
            controller,
            capture,
            is_file,
            emit,
            control_rate,
            args.record,
            args.max_steps,
            args.realtime,
            meta,
            args.fit,
        )
    except StreamError as exc:
        warn_blind(sum(blind), len(blind))
        raise CommandError(f"{args.source}: {exc}") from None
    except KeyboardInterrupt:
        warn_blind(sum(blind), len(blind))
        print(f"diva live: stopped by Ctrl-C{_recorded(args.record)}", file=sys.stderr)
        return 0
    warn_blind(sum(blind), n)
    if n == 0:
        raise CommandError(f"{args.source}: no frame could be decoded: not a video, camera or stream")
    ended = "--max-steps reached" if n == args.max_steps else "end of stream"
    print(
        f"diva live: {args.source}: {ended} after {counted(n, 'decision')}{_recorded(args.record)}",
        file=sys.stderr,
    )
    return 0


def _recorded(record: str | None) -> str:
    return f"; what it saw is in {record}" if record and Path(record).exists() else ""
