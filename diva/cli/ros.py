"""``diva ros`` (a ROS 1 node that drives a robot with a model) and ``diva sim-ros`` (the
simulated lab as a ROS robot)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from diva.cli.common import (
    CommandError,
    add_layout,
    bounded,
    check_output,
    decision_rate,
    model_files,
    non_negative,
    path,
    positive,
    rate,
    warn_blind,
    write_line,
)


def add_parsers(sub) -> None:
    from arena.config import ArenaConfig

    lab = ArenaConfig()
    speeds = speed_options(lab.robot.speed, lab.turn_rate)
    p = sub.add_parser(
        "ros",
        help="a ROS 1 node: camera frames in, geometry_msgs/Twist out, at the control rate",
        parents=[speeds],
    )
    p.add_argument("--model", required=True, type=path, help="a model from 'diva train'")
    p.add_argument(
        "--image",
        default="camera/image_raw",
        help="the sensor_msgs/Image or CompressedImage topic (a relative name is in the node's "
        "namespace, __ns:=; remap it with camera/image_raw:=/your/topic)",
    )
    p.add_argument("--cmd", default="cmd_vel", help="the geometry_msgs/Twist topic (relative, as --image)")
    p.add_argument(
        "--rate",
        type=rate,
        help="decisions per second (Hz; default: the rate the model was trained at, else 2)",
    )
    p.add_argument(
        "--timeout",
        type=positive(float),
        default=1.0,
        help="the oldest frame (s, at most 60) it acts on: past it, or with no frame yet, it stops the robot",
    )
    p.add_argument(
        "--stamps",
        choices=("header", "arrival"),
        default="header",
        help="a frame's age is judged by its header.stamp against ROS's clock (default; a frame "
        "without a stamp, or stamped on another clock, by its arrival) or by its arrival",
    )
    p.add_argument(
        "--fit", choices=("crop", "pad"), default="crop", help="frames not 4:3 are cropped or padded"
    )
    p.add_argument(
        "--repeat-rate",
        type=non_negative(float),
        default=0.0,
        help="send the last command again at this rate (Hz, at most 100) between decisions, for a "
        "base that stops when commands pause (diff_drive_controller's cmd_vel_timeout); default 0: "
        "one command per decision, as diva sim-ros steps on",
    )
    p.add_argument("--record", type=path, help="write the decided frames and actions as a log folder")
    p.add_argument("--max-steps", type=positive(int), help="stop after this many decisions")
    p.set_defaults(func=run_node)
    _add_sim_parser(sub, speeds)


def speed_options(linear: float, angular: float):
    """The robot's speeds, shared by the node and the sim (a parent parser)."""
    from diva.cli.common import Parser

    parent = Parser(add_help=False)
    group = parent.add_argument_group("the robot's speeds (each action is a multiple of them)")
    group.add_argument(
        "--linear",
        type=positive(float),
        default=linear,
        help="forward speed (m/s) of AHEAD and of the turns' arcs",
    )
    group.add_argument(
        "--angular", type=positive(float), default=angular, help="turn rate (rad/s) of RIGHT and LEFT"
    )
    return parent


def _add_sim_parser(sub, speeds) -> None:
    from arena.actions import ACTION_SETS
    from diva.cli.common import MAX_EPISODES
    from diva.experiments.protocol import EVAL_MAX_STEPS, EVAL_SEED

    p = sub.add_parser(
        "sim-ros",
        help="the simulated lab as a ROS robot: camera out, /cmd_vel in, in lock-step (for tests and demos)",
        parents=[speeds],
    )
    p.add_argument("--episodes", type=bounded(1, MAX_EPISODES), default=5, help="seeded episodes to run")
    p.add_argument("--seed", type=non_negative(int), default=EVAL_SEED, help="seed of the first episode")
    p.add_argument("--max-steps", type=positive(int), default=EVAL_MAX_STEPS, help="time limit of an episode")
    p.add_argument(
        "--actions",
        choices=tuple(ACTION_SETS),
        default="spin",
        help="the robot's action set (default: spin, every action: any model's commands are its own)",
    )
    p.add_argument(
        "--leader", choices=("braitenberg", "go_ahead"), default="braitenberg", help="the leader's policy"
    )
    add_layout(p)
    p.add_argument("--image", default="camera/image_raw", help="the camera topic it publishes")
    p.add_argument("--cmd", default="cmd_vel", help="the command topic it takes")
    p.add_argument(
        "--truth", default="diva_sim/ground_truth", help="the ground-truth topic (evaluation only)"
    )
    p.add_argument(
        "--cmd-timeout",
        type=positive(float),
        default=2.0,
        help="seconds without a command after which it stops",
    )
    p.add_argument("--wait", type=positive(float), default=60.0, help="seconds to wait for a node to connect")
    p.set_defaults(func=run_sim)


def run_node(args) -> int:
    from diva.method.controller import DivaController
    from diva.method.model import ValueModel
    from diva.robot.ros_node import NodeSettings, Speeds, Stopped, import_ros
    from diva.robot.ros_node import run_node as drive

    import_ros()  # says how to install ROS before anything else
    if args.record and Path(args.record).exists():  # a new log folder is made there
        raise CommandError(f"--record {args.record}: already exists (give a new log folder)")
    check_output(args.record, "--record", model_files(args.model))
    speeds = Speeds(args.linear, args.angular)
    control_rate = decision_rate(args.rate, args.model)
    settings = NodeSettings(
        args.image,
        args.cmd,
        control_rate,
        args.timeout,
        args.fit,
        args.max_steps,
        args.stamps,
        args.repeat_rate,
    )
    blind = []

    def emit(decision) -> None:
        blind.append(decision.blind)
        write_line(json.dumps(decision.as_json()))

    def on_stall(stall) -> None:
        topic = stall.topic  # as remapped
        if stall.frames and stall.age_on_arrival > args.timeout / 2:  # half stale when it came
            say = (
                f"the latest frame on {topic} is {stall.seconds:.1f} s old by its header.stamp (it came "
                f"{stall.age_on_arrival:.1f} s after it: a latched topic, a slow link, or clocks apart; "
                "--stamps arrival judges by arrival): the robot is stopped"
            )
        elif stall.frames:
            since = stall.seconds - stall.age_on_arrival  # since the latest frame came
            say = f"no new frame on {topic} for {since:.1f} s: the robot is stopped"
        else:  # a wrong topic, or a camera that is not up: said once, not left to silence
            say = f"no frame on {topic} after {stall.seconds:.1f} s (is the camera publishing there?)"
            say += ": the robot is stopped"
        write_line(f"diva ros: {say}", sys.stderr)

    try:
        n = drive(
            lambda: DivaController(ValueModel.load(args.model)), speeds, settings, emit, args.record, on_stall
        )
    except KeyboardInterrupt:
        write_line("diva ros: stopped by Ctrl-C; the last command was zero", sys.stderr)
        return 0
    except Stopped as stop:
        write_line(f"diva ros: {stop}; the last command was zero", sys.stderr)
        return 0
    finally:
        warn_blind(sum(blind), len(blind))
    write_line(f"diva ros: {n} decisions; the last command was zero", sys.stderr)
    return 0


def run_sim(args) -> int:
    from diva.robot.ros_node import Speeds, import_ros
    from diva.robot.sim_ros import SimSettings
    from diva.robot.sim_ros import run_sim as simulate

    import_ros()
    settings = SimSettings(
        args.episodes,
        args.seed,
        args.max_steps,
        args.actions,
        args.leader,
        args.layout,
        args.image,
        args.cmd,
        args.truth,
        args.cmd_timeout,
        args.wait,
    )
    episodes = []

    def emit(record: dict) -> None:
        if "follow_steps" in record:
            episodes.append(record["follow_steps"])
        write_line(json.dumps(record))

    end = simulate(settings, Speeds(args.linear, args.angular), emit)
    if episodes:
        write_line("follow steps: " + " ".join(str(v) for v in episodes))
    if len(episodes) < args.episodes:
        raise CommandError(f"{end['reason']} after {len(episodes)} of {args.episodes} episodes")
    return 0
