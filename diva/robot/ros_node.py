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
from diva.method.validation import finite_number
from diva.robot.live import Decision
from diva.sources.log_folder import TrajectoryWriter
from diva.sources.ros_bags import image_of_message
from diva.sources.trajectory import fit_frame, warn_fitted

ROS_INSTALL = (
    "apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs, then make "
    "Debian's Python packages importable: echo /usr/lib/python3/dist-packages > "
    "$(python -c 'import site; print(site.getsitepackages()[0])')/debian-dist-packages.pth"
)
IMAGE_TYPES = ("sensor_msgs/Image", "sensor_msgs/CompressedImage")


STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)  # kill, and a terminal or ssh session that hangs up
POLL_S = 0.05  # s: the longest sleep between checks of ROS's shutdown and the watchdog
MIN_SLEEP_S = 0.001  # s: the shortest (a frame exactly as old as the timeout is still good)
MAX_TIMEOUT_S = 60.0  # s: the longest --timeout (an infinite one would switch the watchdog off)


class Stopped(Exception):
    """A signal (SIGTERM, SIGHUP) or ROS itself (``rosnode kill``) asked the node to stop;
    the message says which."""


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
        self.fitted = False  # whether a frame had to be fitted (said once)

    def callback(self, message: Any) -> None:
        try:
            kind = message._connection_header["type"]
            if kind not in IMAGE_TYPES:
                raise LogError(f"the image topic carries {kind}, not {' or '.join(IMAGE_TYPES)}")
            import sensor_msgs.msg

            decoded = getattr(sensor_msgs.msg, kind.split("/")[1])().deserialize(message._buff)
            where = f"the image topic's message {self.count}"
            frame, note = fit_frame(image_of_message(decoded, kind, where), where, strict=False, fit=self.fit)
            if note and not self.fitted:
                self.fitted = True
                warn_fitted(where, note)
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
    """image, cmd: the topics; rate: decisions per second (Hz); timeout: the oldest frame
    (s since it came) the robot acts on: past it, and before the first frame, the robot is
    stopped, within ``timeout`` whatever the rate; fit: how frames of another shape become
    4:3; max_steps: stop after this many decisions (None: until stopped)."""

    image: str = "/camera/image_raw"
    cmd: str = "/cmd_vel"
    rate: float = 2.0
    timeout: float = 1.0
    fit: str = "crop"
    max_steps: int | None = None

    def __post_init__(self) -> None:
        if not (finite_number(self.timeout) and 0 < self.timeout <= MAX_TIMEOUT_S):
            raise ValueError(
                f"--timeout must be a number of seconds in (0, {MAX_TIMEOUT_S:g}], got {self.timeout!r}"
            )
        if not (finite_number(self.rate) and self.rate > 0):
            raise ValueError(f"--rate must be a positive number of Hz, got {self.rate!r}")
        for name in ("image", "cmd"):
            _check_topic(name, getattr(self, name))


def _check_topic(option: str, name: str) -> None:
    """A ROS graph resource name (``/camera/image_raw``, ``cmd_vel``, ``~image``), or a
    ValueError naming the option: rospy would only log that it cannot register it."""
    from rosgraph.names import is_legal_name

    if not (isinstance(name, str) and name and is_legal_name(name)):
        raise ValueError(f"--{option} {name!r} is not a legal ROS topic name")


def run_node(
    load: Callable[[], DivaController],
    speeds: Speeds,
    settings: NodeSettings,
    emit: Callable[[Decision], None],
    record: str | os.PathLike | None = None,
    on_stall: Callable[[float, int], None] | None = None,
) -> int:
    """Connect, command zero, build the controller (``load()``), then drive until stopped;
    returns the number of decisions. Whatever ends it (Ctrl-C, SIGTERM or SIGHUP as
    :class:`Stopped`, ``rosnode kill``, a model that cannot be loaded, a bad message,
    max_steps), the last command is zero. ``on_stall(seconds, frames)`` is called once each
    time the watchdog stops the robot: the age of the latest frame (or the time since the
    start) and the number of frames come so far."""
    rospy = import_ros()
    from geometry_msgs.msg import Twist

    check_master()
    rospy.init_node("diva_follower", anonymous=True, disable_signals=True)
    publisher = rospy.Publisher(settings.cmd, Twist, queue_size=10)
    # rosnode kill: rospy runs its client shutdown hooks while publishing still works (the
    # loop's commands after them are dropped without a word); from then on the loop sends
    # nothing, so the zeros are the last word
    halted = threading.Event()

    def halt() -> None:
        halted.set()
        _zero_burst(publisher, Twist)

    rospy.on_shutdown(halt)
    inbox = FrameInbox(settings.fit)
    rospy.Subscriber(settings.image, rospy.AnyMsg, inbox.callback, queue_size=1, buff_size=2**24)
    writer = None
    previous = {number: signal.signal(number, _raise_stopped) for number in STOP_SIGNALS}
    try:
        _publish(publisher, Twist, 0.0, 0.0)
        controller = load()
        writer = TrajectoryWriter(record) if record is not None else None

        def send(linear: float, angular: float) -> None:
            if not halted.is_set():
                _publish(publisher, Twist, linear, angular)

        loop = DriveLoop(settings, inbox, send, on_stall, rospy.core.is_shutdown_requested)
        return loop.run(controller, speeds, emit, writer)
    finally:
        _stop(publisher, Twist)
        for number, handler in previous.items():
            signal.signal(number, handler)
        if writer is not None and writer.count:
            writer.close({"source": "real", "recorded_by": "diva ros", "rate_hz": settings.rate})
        elif writer is not None:
            writer.abort()
        rospy.signal_shutdown("diva ros stopped")


class DriveLoop:
    """The node's control loop, apart from ROS: at each period (1 / ``settings.rate`` s) it
    decides on the latest frame if a new one has come and sends its command, and sends zero
    while the latest frame is older than ``settings.timeout`` or none has come. Between
    periods it wakes when the latest frame grows too old, so the robot is stopped within the
    timeout however slow the rate. One command per frame decided, never one repeated: the
    simulated robot of ``diva sim-ros`` takes the first command after each frame as that
    frame's.

    inbox: ``latest() -> (frame, count, received)`` and ``error`` (a :class:`FrameInbox`);
    command(linear m/s, angular rad/s); on_stall(seconds, frames): called once per stall;
    shut_down() -> bool: ROS is shutting down (the loop raises :class:`Stopped`); clock and
    sleep: ``time.monotonic`` and ``time.sleep`` (a test gives its own).
    """

    def __init__(self, settings, inbox, command, on_stall=None, shut_down=lambda: False,
                 clock=time.monotonic, sleep=time.sleep) -> None:  # fmt: skip
        self.settings, self.inbox, self.command = settings, inbox, command
        self.on_stall, self.shut_down, self.clock, self.sleep = on_stall, shut_down, clock, sleep
        self.stalled = False
        self.last = (0.0, 0.0)  # the last command sent

    def run(self, controller, speeds: Speeds, emit, writer=None) -> int:
        """Drive until max_steps decisions (forever without); returns the decisions made."""
        period = 1.0 / self.settings.rate
        decided, seen = 0, 0
        start = next_tick = self.clock()
        while self.settings.max_steps is None or decided < self.settings.max_steps:
            next_tick += period
            self._wait_until(next_tick)
            frame, count, received = self.inbox.latest()
            if self._too_old(count, received):  # no frame, or none new enough: stopped (again, every period)
                self._send(0.0, 0.0)
                continue
            if count == seen:  # no new frame this period: the robot goes on with the last command
                continue
            seen = count
            action = controller.act(frame)
            self._send(*speeds.of(action))
            emit(Decision.of(controller, decided, self.clock() - start, action))
            if writer is not None:
                writer.append(frame, int(action), self.clock() - start)
            decided += 1
        return decided

    def _wait_until(self, tick: float) -> None:
        """Sleep until ``tick``, in steps of at most POLL_S, stopping the robot the moment the
        latest frame grows older than the timeout; raise a bad message's error, and
        :class:`Stopped` when ROS shuts down."""
        while True:
            if self.inbox.error is not None:
                raise self.inbox.error
            if self.shut_down():
                raise Stopped("ROS shut the node down (rosnode kill?)")
            now = self.clock()
            if now >= tick:
                return
            _, count, received = self.inbox.latest()
            if self._too_old(count, received):
                if self.last != (0.0, 0.0):
                    self._send(0.0, 0.0)
                wake = tick
            else:
                wake = min(tick, received + self.settings.timeout)
            self.sleep(min(max(wake - now, MIN_SLEEP_S), POLL_S, tick - now))

    def _too_old(self, count: int, received: float) -> bool:
        """Whether the latest frame (``count`` come so far, the latest at ``received``; the
        start before the first) is older than the timeout; the first time after a fresh
        frame, the stall is reported."""
        age = self.clock() - received
        if age <= self.settings.timeout:
            self.stalled = False
            return False
        if not self.stalled and self.on_stall is not None:
            self.on_stall(age, count)
        self.stalled = True
        return True

    def _send(self, linear: float, angular: float) -> None:
        self.command(linear, angular)
        self.last = (linear, angular)


def _stop(publisher: Any, twist_type: Any) -> None:
    """A zero command, sent three times so that it is delivered before the node goes; a
    robot that subscribed a moment ago (up to 1 s) is waited for."""
    deadline = time.monotonic() + 1.0
    while publisher.get_num_connections() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    _zero_burst(publisher, twist_type)


def _zero_burst(publisher: Any, twist_type: Any) -> None:
    """Three zero commands 50 ms apart, time for rospy's queue to write each."""
    for _ in range(3):
        _publish(publisher, twist_type, 0.0, 0.0)
        time.sleep(0.05)


def _publish(publisher: Any, twist_type: Any, linear: float, angular: float) -> None:
    twist = twist_type()
    twist.linear.x, twist.angular.z = float(linear), float(angular)
    publisher.publish(twist)


def _raise_stopped(signum, frame) -> None:
    raise Stopped(f"stopped by {signal.Signals(signum).name}")
