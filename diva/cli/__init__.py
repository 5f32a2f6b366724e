"""The ``diva`` command (also ``python -m diva``): one module per subcommand, each adding its
own sub-parser beside its handler; this module only assembles them and runs one.

An error prints one line (``diva SUBCOMMAND: error: ...``) and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from diva.cli import evaluate, export, live, record, replay, ros, run, train
from diva.cli.common import CommandError, Parser, SubcommandAdder, source_options

__all__ = ["CommandError", "build_parser", "main"]

EXAMPLES = """examples:
  diva demo                                  the main job: record, train, evaluate, draw, in diva-demo/
  diva train run.mp4 --out model.npz         a model from your robot's own video (or bags, image folders)
  diva run --model model.npz --episodes 20   the model in 20 seeded episodes of DiVAFollow-v0

'diva COMMAND --help' gives each command's options and their defaults."""


def build_parser() -> argparse.ArgumentParser:
    from diva import __version__

    parser = Parser(prog="diva", description="Direct Value Learning for a robot follower.", epilog=EXAMPLES)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bars or notes on standard error"
    )
    # -q is accepted after the subcommand too; SUPPRESS keeps the subcommand from resetting it
    quiet = Parser(add_help=False)
    quiet.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        default=argparse.SUPPRESS,
        help="no progress bars or notes on standard error",
    )
    sub = SubcommandAdder(parser.add_subparsers(dest="command", required=True, parser_class=Parser), quiet)
    sources = source_options()
    record.add_parser(sub)
    train.add_parser(sub, sources)
    run.add_parser(sub)
    replay.add_parser(sub, sources)
    export.add_parser(sub, sources)
    live.add_parser(sub)
    ros.add_parsers(sub)
    evaluate.add_parsers(sub)
    return parser


ROS_COMMANDS = ("ros", "sim-ros")


def without_ros_arguments(argv: list[str]) -> list[str]:
    """``argv`` without ROS's own arguments (``__name:=follower``, ``camera/image_raw:=/cam/image``) after
    a ROS subcommand: roslaunch appends them, and rospy reads them from ``sys.argv`` itself
    (rospy.myargv's rule: any argument holding ``:=``)."""
    command = next((i for i, a in enumerate(argv) if not a.startswith("-")), None)
    if command is None or argv[command] not in ROS_COMMANDS:
        return argv
    return argv[: command + 1] + [a for a in argv[command + 1 :] if ":=" not in a]


MAX_MESSAGE_CHARS = 1000  # an error line's length: a value it quotes is cut in its middle


def one_line(message: str) -> str:
    """An error message on one line: a library's multi-line text (a YAML parser's, say)
    joined with "; ", and at most ``MAX_MESSAGE_CHARS`` long (a model's list of a million
    scales once made a 5 MB line): its start and its end are kept."""
    line = "; ".join(part.strip() for part in message.splitlines() if part.strip())
    if len(line) <= MAX_MESSAGE_CHARS:
        return line
    cut = len(line) - (MAX_MESSAGE_CHARS - 200)
    return f"{line[: MAX_MESSAGE_CHARS - 400]} ... ({cut:,} characters cut) ... {line[-200:]}"


def main(argv: list[str] | None = None) -> int:
    import warnings

    for stream in (sys.stdout, sys.stderr):  # a path the terminal cannot show is escaped, not a crash
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    args = parser.parse_args(without_ros_arguments(sys.argv[1:] if argv is None else list(argv)))
    prefix = f"diva {args.command}"  # the prefix argparse gives the subcommand's usage errors
    warnings.formatwarning = lambda message, *args, **kwargs: f"{prefix}: warning: {message}\n"
    from diva.errors import LogError
    from diva.method.model_file import ModelFileError
    from diva.sources.video import quiet_video_logs

    quiet_video_logs()

    try:
        return args.func(args)
    except BrokenPipeError:  # the reader went away (e.g. "| head"): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (CommandError, LogError, ModelFileError, ValueError, OSError, RuntimeError) as exc:
        print(f"{prefix}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except MemoryError as exc:  # a source or a size beyond this machine's memory
        print(f"{prefix}: error: out of memory ({one_line(str(exc)) or 'no detail'})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("diva: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
