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
import warnings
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


# Ctrl-C (and roslaunch's stop, and a `kill -INT` of a node started with `&`, which Python leaves
# ignored), kill, and a terminal or ssh session that hangs up
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
POLL_S = 0.05  # s: the longest sleep between checks of ROS's shutdown and the watchdog
MIN_SLEEP_S = 0.001  # s: the shortest (a frame exactly as old as the timeout is still good)
MAX_TIMEOUT_S = 60.0  # s: the longest --timeout (an infinite one would switch the watchdog off)
# s since 1970 (2001-09-09): a clock below it counts from another start than the epoch (a
# simulation's time, a camera's time since boot, ROS's simulated clock before a /clock), so a
# stamp and ROS's clock on either side of it are on two clocks, and the frame's age is taken
# from its arrival; on the same side, however far apart, the stamp says the age
EPOCH_CLOCK_S = 1e9
STAMP_AGES = ("header", "arrival")  # --stamps: how a frame's age is judged
NODE_NAME = "diva_follower"  # not anonymous: a second node of this name shuts the first down
CONNECT_WAIT_S = 1.0  # s: how long a zero command waits for the robot to connect
MAX_REPEAT_HZ = 100.0  # Hz: the fastest --repeat-rate


class Stopped(Exception):
    """A signal (SIGINT, SIGTERM, SIGHUP) or ROS itself (``rosnode kill``) asked the node to
    stop; the message says which."""


ROS_SHUTDOWN = "ROS shut the node down (rosnode kill, or a new node of its name?)"


class StopSignals:
    """:data:`STOP_SIGNALS` caught while the node runs (a context manager: the handlers of
    before are put back on leaving). A signal only notes which it was; the loop stops at its
    next check (within ``POLL_S``), so no command or record is ever cut half-way, and a
    second signal while the node winds down changes nothing."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.previous: dict = {}

    def __enter__(self) -> StopSignals:
        self.previous = {number: signal.signal(number, self._note) for number in STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for number, handler in self.previous.items():
            signal.signal(number, handler)

    def _note(self, signum: int, frame) -> None:
        name = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else signal.Signals(signum).name
        self.reason = self.reason or f"stopped by {name}"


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
    """The ROS master's URI, once it answers within ``timeout`` seconds; else a LogError.
    The URI is the one rospy connects to: ``__master:=`` on the command line, else
    ``ROS_MASTER_URI``, else localhost's."""
    import rosgraph

    try:
        uri = rosgraph.get_master_uri()
    except ValueError as exc:  # __master:= with no URI
        raise LogError(str(exc)) from None
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(timeout)
    try:
        deadline = time.monotonic() + timeout
        while not rosgraph.is_master_online(master_uri=uri):
            if time.monotonic() > deadline:
                raise LogError(
                    f"the ROS master at {uri} does not answer "
                    "(__master:= or ROS_MASTER_URI; is roscore running?)"
                )
            time.sleep(0.2)
    finally:
        socket.setdefaulttimeout(previous)
    return uri


class FrameInbox:
    """The latest frame of an image topic, filled by rospy's callback thread: the frame
    (uint8 240 x 320), its number, and when it was taken (``time.monotonic()`` s): its
    arrival, less the age its ``header.stamp`` gives it then, against ``ros_time()`` (ROS's
    clock, s), with ``stamps="header"``. A frame with no stamp (zero), a stamp on another
    clock (one of the two counting from the epoch, the other not: :data:`EPOCH_CLOCK_S`, said
    once) or ``stamps="arrival"`` is taken when it came. An error stops the node."""

    def __init__(self, fit: str, stamps: str = "header", ros_time: Callable[[], float] = time.time) -> None:
        if stamps not in STAMP_AGES:
            raise ValueError(f"stamps must be one of {STAMP_AGES}, got {stamps!r}")
        self.fit, self.stamps, self.ros_time, self.lock = fit, stamps, ros_time, threading.Lock()
        self.frame: np.ndarray | None = None
        self.count, self.received, self.error = 0, time.monotonic(), None
        self.fitted = False  # whether a frame had to be fitted (said once)
        self.other_clock = False  # whether the stamps were found on another clock (said once)
        self.age_on_arrival = 0.0  # s: how old the latest frame was when it came, by its stamp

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
            age = self._age_on_arrival(decoded.header.stamp.to_sec())
        except Exception as exc:  # any bad message stops the node, as one line
            self.error = (
                exc if isinstance(exc, (LogError, ValueError)) else LogError(f"{type(exc).__name__}: {exc}")
            )
            return
        with self.lock:
            self.frame, self.count, self.received = frame, self.count + 1, time.monotonic() - age
            self.age_on_arrival = age

    def _age_on_arrival(self, stamp: float) -> float:
        """How old (s) a frame stamped ``stamp`` (s of ROS time; 0: none) is as it comes."""
        if self.stamps == "arrival" or stamp <= 0:
            return 0.0
        now = self.ros_time()
        if now == 0:  # use_sim_time before the first /clock: ROS's clock has not started
            return 0.0
        age = now - stamp
        if (stamp < EPOCH_CLOCK_S) != (now < EPOCH_CLOCK_S):  # a simulation's time, a boot clock
            if not self.other_clock:
                self.other_clock = True
                warnings.warn(
                    f"the image topic's header stamps are {abs(age):.0f} s "
                    f"{'behind' if age > 0 else 'ahead of'} ROS's clock, so on another clock: each "
                    "frame's age is taken from its arrival",
                    stacklevel=2,
                )
            return 0.0
        return max(age, 0.0)  # a stamp ahead of the clock (clocks a little apart): just taken

    def latest(self) -> tuple[np.ndarray | None, int, float]:
        with self.lock:
            return self.frame, self.count, self.received


@dataclass(frozen=True)
class NodeSettings:
    """image, cmd: the topics (relative names resolve in the node's namespace, as ROS's
    drivers name theirs); rate: decisions per second (Hz); timeout: the oldest frame (s since
    it was taken, see ``stamps``) the robot acts on: past it, and before the first frame, the
    robot is stopped, within ``timeout`` whatever the rate; fit: how frames of another shape
    become 4:3; max_steps: stop after this many decisions (None: until stopped); stamps: a
    frame's age is judged by its ``header.stamp`` ("header") or by its arrival ("arrival");
    repeat_rate: the last command is sent again at this rate (Hz) between decisions, for a
    base that stops when its commands pause (0: one command per decision, as
    teleop_twist_keyboard's ``repeat_rate``)."""

    image: str = "camera/image_raw"
    cmd: str = "cmd_vel"
    rate: float = 2.0
    timeout: float = 1.0
    fit: str = "crop"
    max_steps: int | None = None
    stamps: str = "header"
    repeat_rate: float = 0.0

    def __post_init__(self) -> None:
        if not (finite_number(self.timeout) and 0 < self.timeout <= MAX_TIMEOUT_S):
            raise ValueError(
                f"--timeout must be a number of seconds in (0, {MAX_TIMEOUT_S:g}], got {self.timeout!r}"
            )
        if not (finite_number(self.rate) and self.rate > 0):
            raise ValueError(f"--rate must be a positive number of Hz, got {self.rate!r}")
        for name in ("image", "cmd"):
            _check_topic(name, getattr(self, name))
        if self.stamps not in STAMP_AGES:
            raise ValueError(f"--stamps must be one of {STAMP_AGES}, got {self.stamps!r}")
        if not (finite_number(self.repeat_rate) and 0 <= self.repeat_rate <= MAX_REPEAT_HZ):
            raise ValueError(
                f"--repeat-rate must be a number of Hz in [0, {MAX_REPEAT_HZ:g}], got {self.repeat_rate!r}"
            )
        if 0 < self.repeat_rate <= self.rate:
            warnings.warn(
                f"--repeat-rate {self.repeat_rate:g} Hz is no faster than the decisions ({self.rate:g} Hz): "
                "it repeats nothing",
                stacklevel=3,
            )


@dataclass(frozen=True)
class Stall:
    """What the watchdog stopped the robot for: the latest frame's age (s; since the start
    before the first), the frames come so far, the image ``topic`` as ROS resolved it, and
    how old the latest frame already was when it came (s, by its header stamp)."""

    seconds: float
    frames: int
    topic: str
    age_on_arrival: float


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
    on_stall: Callable[[Stall], None] | None = None,
) -> int:
    """Connect, command zero, build the controller (``load()``), then drive until stopped;
    returns the number of decisions. Whatever ends it (Ctrl-C, SIGINT, SIGTERM or SIGHUP as
    :class:`Stopped`, ``rosnode kill``, a new node of the same name, a model that cannot be
    loaded, a bad message, max_steps), the last command is zero; a second signal while it
    stops is ignored, so the zeros go out and the ``record`` folder is written.
    ``on_stall(stall)`` is called once each time the watchdog stops the robot
    (:class:`Stall`)."""
    rospy = import_ros()
    from geometry_msgs.msg import Twist

    check_master()
    rospy.init_node(NODE_NAME, disable_signals=True)  # __name:= gives another name
    _warn_unread_parameters(rospy)
    publisher = rospy.Publisher(settings.cmd, Twist, queue_size=10)
    commands = Commands(publisher, Twist)
    rospy.on_shutdown(commands.halt)
    inbox = FrameInbox(settings.fit, settings.stamps, rospy.get_time)
    camera = rospy.Subscriber(settings.image, rospy.AnyMsg, inbox.callback, queue_size=1, buff_size=2**24)

    def stalled(seconds: float, frames: int) -> None:
        if on_stall is not None:
            on_stall(Stall(seconds, frames, camera.resolved_name, inbox.age_on_arrival))

    writer = None
    with StopSignals() as stops:
        try:
            _wait_for_robot(publisher)  # a zero sent before the robot connects is lost
            _publish(publisher, Twist, 0.0, 0.0)
            controller = load()
            writer = TrajectoryWriter(record) if record is not None else None

            def shut_down() -> str | None:
                if stops.reason is not None:
                    return stops.reason
                return ROS_SHUTDOWN if rospy.core.is_shutdown_requested() else None

            loop = DriveLoop(settings, inbox, commands.send, stalled, shut_down)
            return loop.run(controller, speeds, emit, writer)
        finally:
            _wind_down(rospy, publisher, Twist, writer, settings.rate)


class Commands:
    """The loop's Twists to ``publisher`` until :meth:`halt`, rospy's shutdown hook (``rosnode
    kill``: rospy runs it while publishing still works, and drops what comes after without a
    word): from then on the loop sends nothing, so the hook's zeros are the last word."""

    def __init__(self, publisher: Any, twist_type: Any) -> None:
        self.publisher, self.twist_type = publisher, twist_type
        self.halted, self.lock = threading.Event(), threading.Lock()

    def send(self, linear: float, angular: float) -> None:
        with self.lock:  # not between halt's flag and its zeros
            if not self.halted.is_set():
                _publish(self.publisher, self.twist_type, linear, angular)

    def halt(self) -> None:
        with self.lock:
            self.halted.set()
        _zero_burst(self.publisher, self.twist_type)


def _wind_down(rospy: Any, publisher: Any, twist_type: Any, writer, rate: float) -> None:
    """The node's last acts, each done whatever the one before raised: zeros to the robot,
    the record written (or dropped when it holds no decision), rospy shut down."""
    try:  # after rospy's shutdown (rosnode kill) its hook has sent the zeros: no robot to wait for
        _stop(publisher, twist_type, 0.0 if rospy.core.is_shutdown() else CONNECT_WAIT_S)
    finally:
        try:
            if writer is not None and writer.count:
                writer.close({"source": "real", "recorded_by": "diva ros", "rate_hz": rate})
            elif writer is not None:
                writer.abort()
        finally:
            rospy.signal_shutdown("diva ros stopped")


def _warn_unread_parameters(rospy: Any) -> None:
    """Warn of the node's private ROS parameters (``_rate:=10``, a launch file's
    ``<param>``): the node takes its settings from its options only."""
    try:
        prefix = rospy.get_name() + "/"
        mine = sorted(n for n in rospy.get_param_names() if n.startswith(prefix))
    except Exception:  # the master's parameter server out of reach: nothing to warn of
        return
    if mine:
        names = ", ".join("~" + n[len(prefix) :] for n in mine)
        warnings.warn(
            f"ROS parameters are not read: {names} (set on the command line, by a launch file or by "
            "an earlier run); give the settings as options (diva ros --help)",
            stacklevel=2,
        )


class DriveLoop:
    """The node's control loop, apart from ROS: at each period (1 / ``settings.rate`` s) it
    decides on the latest frame if a new one has come and sends its command, and sends zero
    while the latest frame is older than ``settings.timeout`` or none has come. Between
    periods it wakes when the latest frame grows too old, so the robot is stopped within the
    timeout however slow the rate. One command per frame decided, repeated only at
    ``settings.repeat_rate`` (default never: the simulated robot of ``diva sim-ros`` takes
    the first command after each frame as that frame's), and a repeat never outlives the
    frame decided on: once that frame is older than the timeout, the repeat is a zero.

    inbox: ``latest() -> (frame, count, received)`` and ``error`` (a :class:`FrameInbox`);
    command(linear m/s, angular rad/s); on_stall(seconds, frames): called once per stall;
    shut_down() -> a reason (str), True (ROS is shutting down) or a false value: the loop
    then raises :class:`Stopped`; clock and sleep: ``time.monotonic`` and ``time.sleep`` (a
    test gives its own).
    """

    def __init__(self, settings, inbox, command, on_stall=None, shut_down=lambda: False,
                 clock=time.monotonic, sleep=time.sleep) -> None:  # fmt: skip
        self.settings, self.inbox, self.command = settings, inbox, command
        self.on_stall, self.shut_down, self.clock, self.sleep = on_stall, shut_down, clock, sleep
        self.stalled = False
        self.last = (0.0, 0.0)  # the last command sent
        self.sent_at: float | None = None  # when it was sent (the clock's s); None: none yet
        self.decided_on = -math.inf  # when the frame of the last decision was taken (the clock's s)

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
            seen, self.decided_on = count, received
            action = controller.act(frame)
            self._send(*speeds.of(action))
            now = self.clock() - start
            if writer is not None:  # recorded before it is said: a decision said is one kept
                writer.append(frame, int(action), now)
            emit(Decision.of(controller, decided, now, action))
            decided += 1
        return decided

    def _wait_until(self, tick: float) -> None:
        """Sleep until ``tick``, in steps of at most POLL_S, stopping the robot the moment the
        latest frame grows older than the timeout; raise a bad message's error, and
        :class:`Stopped` when ROS shuts down."""
        while True:
            if self.inbox.error is not None:
                raise self.inbox.error
            reason = self.shut_down()
            if reason:  # a signal's name, or True: ROS shuts down
                raise Stopped(reason if isinstance(reason, str) else ROS_SHUTDOWN)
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
            wake = min(wake, self._repeat(now, tick))
            self.sleep(min(max(wake - now, MIN_SLEEP_S), POLL_S, tick - now))

    def _repeat(self, now: float, tick: float) -> float:
        """Send the last command again if ``repeat_rate`` says it is due (the stale frame's
        zero replaced it first) and the next period's, at ``tick``, is not; when the next
        repeat is due (inf: never)."""
        rate = self.settings.repeat_rate
        if not rate or self.sent_at is None:
            return math.inf
        if now >= self.sent_at + 1.0 / rate - 1e-9 and tick - now > 1e-6:
            outlived = now - self.decided_on > self.settings.timeout  # its frame is too old now
            self._send(*((0.0, 0.0) if outlived else self.last))
        return self.sent_at + 1.0 / rate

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
        self.last, self.sent_at = (linear, angular), self.clock()


def _stop(publisher: Any, twist_type: Any, wait: float = CONNECT_WAIT_S) -> None:
    """A zero command, sent three times so that it is delivered before the node goes; a
    robot that subscribed a moment ago is waited for (up to ``wait`` s)."""
    _wait_for_robot(publisher, wait)
    _zero_burst(publisher, twist_type)


def _wait_for_robot(publisher: Any, wait: float = CONNECT_WAIT_S) -> None:
    """Wait up to ``wait`` s for a subscriber of the command topic to connect (rospy drops
    what is published before)."""
    deadline = time.monotonic() + wait
    while publisher.get_num_connections() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)


def _zero_burst(publisher: Any, twist_type: Any) -> None:
    """Three zero commands 50 ms apart, time for rospy's queue to write each."""
    for _ in range(3):
        _publish(publisher, twist_type, 0.0, 0.0)
        time.sleep(0.05)


def _publish(publisher: Any, twist_type: Any, linear: float, angular: float) -> None:
    twist = twist_type()
    twist.linear.x, twist.angular.z = float(linear), float(angular)
    publisher.publish(twist)
