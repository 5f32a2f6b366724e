"""``diva ros``: a ROS 1 node that drives a robot with a DiVA model.

It subscribes to a ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` topic, keeps
the latest frame, and at each control period decides on it, if a new one has come, and
publishes the action as a ``geometry_msgs/Twist``: each action's forward speed and turn
rate are ``arena.actions.VELOCITY_UNITS`` times the robot's own (:class:`Speeds`), so no
command ever exceeds them. It publishes a zero Twist when it starts, when it stops (Ctrl-C,
SIGTERM, an error), and while no frame has come for ``timeout`` seconds (a watchdog).

ROS 1 comes from Debian's packages (``apt-get install ros-core python3-rospy
python3-sensor-msgs python3-geometry-msgs``), made importable in a virtual environment by
a ``.pth`` file that appends ``/usr/lib/python3/dist-packages`` to its path; it is never a
pip dependency, and nothing here imports it until a node starts.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from arena.actions import VELOCITY_UNITS, Action
from diva.errors import LogError
from diva.method.controller import DivaController
from diva.robot.live import Decision
from diva.sources.log_folder import TrajectoryWriter
from diva.sources.ros_bags import image_of_message
from diva.sources.trajectory import fit_frame

ROS_INSTALL = (
    "apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs, then make "
    "Debian's Python packages importable: echo /usr/lib/python3/dist-packages > "
    "$(python -c 'import site; print(site.getsitepackages()[0])')/debian-dist-packages.pth"
)
IMAGE_TYPES = ("sensor_msgs/Image", "sensor_msgs/CompressedImage")


class Stopped(Exception):
    """SIGTERM asked the node to stop."""


@dataclass(frozen=True)
class Speeds:
    """A robot's velocity commands: ``linear`` (m/s), the forward speed of AHEAD and of the
    turns' arcs, and ``angular`` (rad/s), the turn rate of RIGHT and LEFT and of the turns in
    place (SPIN_RIGHT, SPIN_LEFT)."""

    linear: float
    angular: float

    def __post_init__(self) -> None:
        for name in ("linear", "angular"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 < value <= 100):
                raise ValueError(f"--{name} must be a number in (0, 100], got {value!r}")

    def of(self, action: Action | int) -> tuple[float, float]:
        """The (linear m/s, angular rad/s) command of ``action``."""
        forward, turn = VELOCITY_UNITS[Action(action)]
        return forward * float(self.linear), turn * float(self.angular)

    def action_of(self, linear: float, angular: float, actions: tuple[Action, ...]) -> Action | None:
        """The action of ``actions`` a command stands for (the nearest, in units of these
        speeds); None for a zero command when the set has no STOP (the robot halts)."""
        if linear == 0 and angular == 0 and Action.STOP not in actions:
            return None
        units = np.array([linear / self.linear, angular / self.angular])
        return min(actions, key=lambda a: float(np.sum((np.array(VELOCITY_UNITS[a]) - units) ** 2)))


def import_ros() -> Any:
    """rospy, or a LogError that says how to install ROS 1."""
    try:
        import rospy
    except ImportError:
        raise LogError(f"ROS 1 (rospy) is not importable: {ROS_INSTALL}") from None
    return rospy


MASTER_TIMEOUT_S = 5.0


def check_master(timeout: float = MASTER_TIMEOUT_S) -> str:
    """The ROS master's URI, once it answers within ``timeout`` seconds; else a LogError."""
    import rosgraph

    uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(timeout)
    try:
        deadline = time.monotonic() + timeout
        while not rosgraph.is_master_online(master_uri=uri):
            if time.monotonic() > deadline:
                raise LogError(
                    f"the ROS master at {uri} does not answer (ROS_MASTER_URI; is roscore running?)"
                )
            time.sleep(0.2)
    finally:
        socket.setdefaulttimeout(previous)
    return uri


class FrameInbox:
    """The latest frame of an image topic, filled by rospy's callback thread: the frame
    (uint8 240 x 320), its number and when it came; an error stops the node."""

    def __init__(self, fit: str) -> None:
        self.fit, self.lock = fit, threading.Lock()
        self.frame: np.ndarray | None = None
        self.count, self.received, self.error = 0, time.monotonic(), None

    def callback(self, message: Any) -> None:
        try:
            kind = message._connection_header["type"]
            if kind not in IMAGE_TYPES:
                raise LogError(f"the image topic carries {kind}, not {' or '.join(IMAGE_TYPES)}")
            import sensor_msgs.msg

            decoded = getattr(sensor_msgs.msg, kind.split("/")[1])().deserialize(message._buff)
            where = f"the image topic's message {self.count}"
            frame, _ = fit_frame(image_of_message(decoded, kind, where), where, strict=False, fit=self.fit)
        except Exception as exc:  # any bad message stops the node, as one line
            self.error = (
                exc if isinstance(exc, (LogError, ValueError)) else LogError(f"{type(exc).__name__}: {exc}")
            )
            return
        with self.lock:
            self.frame, self.count, self.received = frame, self.count + 1, time.monotonic()

    def latest(self) -> tuple[np.ndarray | None, int, float]:
        with self.lock:
            return self.frame, self.count, self.received


@dataclass(frozen=True)
class NodeSettings:
    """image, cmd: the topics; rate: decisions per second (Hz); timeout: seconds without a
    frame after which the robot is stopped; fit: how frames of another shape become 4:3;
    max_steps: stop after this many decisions (None: until stopped)."""

    image: str = "/camera/image_raw"
    cmd: str = "/cmd_vel"
    rate: float = 2.0
    timeout: float = 1.0
    fit: str = "crop"
    max_steps: int | None = None


def run_node(
    load: Callable[[], DivaController],
    speeds: Speeds,
    settings: NodeSettings,
    emit: Callable[[Decision], None],
    record: str | os.PathLike | None = None,
    on_stall: Callable[[float], None] | None = None,
) -> int:
    """Connect, command zero, build the controller (``load()``), then drive until stopped;
    returns the number of decisions. Whatever ends it (Ctrl-C, SIGTERM as :class:`Stopped`,
    a model that cannot be loaded, a bad message, max_steps), the last command is zero."""
    rospy = import_ros()
    from geometry_msgs.msg import Twist

    check_master()
    rospy.init_node("diva_follower", anonymous=True, disable_signals=True)
    publisher = rospy.Publisher(settings.cmd, Twist, queue_size=10)
    inbox = FrameInbox(settings.fit)
    rospy.Subscriber(settings.image, rospy.AnyMsg, inbox.callback, queue_size=1, buff_size=2**24)
    writer = None
    previous = signal.signal(signal.SIGTERM, _raise_stopped)
    try:
        _publish(publisher, Twist, 0.0, 0.0)
        controller = load()
        writer = TrajectoryWriter(record) if record is not None else None
        send = lambda linear, angular: _publish(publisher, Twist, linear, angular)  # noqa: E731
        return _drive(controller, speeds, settings, inbox, send, emit, writer, on_stall)
    finally:
        _stop(publisher, Twist)
        signal.signal(signal.SIGTERM, previous)
        if writer is not None and writer.count:
            writer.close({"source": "real", "recorded_by": "diva ros", "rate_hz": settings.rate})
        elif writer is not None:
            writer.abort()
        rospy.signal_shutdown("diva ros stopped")


def _drive(controller, speeds, settings, inbox, command, emit, writer, on_stall) -> int:
    period = 1.0 / settings.rate
    decided, seen, stalled = 0, 0, False
    start = next_tick = time.monotonic()
    while settings.max_steps is None or decided < settings.max_steps:
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
        if inbox.error is not None:
            raise inbox.error
        frame, count, received = inbox.latest()
        if count == seen:  # no new frame this period
            if count and time.monotonic() - received > settings.timeout:
                command(0.0, 0.0)
                if not stalled and on_stall is not None:
                    on_stall(time.monotonic() - received)
                stalled = True
            continue
        seen, stalled = count, False
        action = controller.act(frame)
        command(*speeds.of(action))
        values = {a.name: float(v) for a, v in zip(controller.actions, controller.last_values, strict=True)}
        emit(Decision(decided, time.monotonic() - start, action, values))
        if writer is not None:
            writer.append(frame, int(action), time.monotonic() - start)
        decided += 1
    return decided


def _stop(publisher: Any, twist_type: Any) -> None:
    """A zero command, sent three times so that it is delivered before the node goes; a
    robot that subscribed a moment ago (up to 1 s) is waited for."""
    deadline = time.monotonic() + 1.0
    while publisher.get_num_connections() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    for _ in range(3):
        _publish(publisher, twist_type, 0.0, 0.0)
        time.sleep(0.05)


def _publish(publisher: Any, twist_type: Any, linear: float, angular: float) -> None:
    twist = twist_type()
    twist.linear.x, twist.angular.z = float(linear), float(angular)
    publisher.publish(twist)


def _raise_stopped(signum, frame) -> None:
    raise Stopped()
