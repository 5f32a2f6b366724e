"""The ROS node's control loop (diva.robot.ros_node.DriveLoop) on a clock of its own: when it
decides, what it commands between frames, and how soon the watchdog stops the robot. No ROS
is needed: the camera is a schedule of frame times, the robot a list of the commands sent."""

from __future__ import annotations

import numpy as np
import pytest

from arena.actions import Action
from diva.robot.ros_node import POLL_S, DriveLoop, NodeSettings, Speeds, Stopped

SPEEDS = Speeds(0.12, 0.5)
AHEAD = SPEEDS.of(Action.AHEAD)  # (0.12, 0.0)
ZERO = (0.0, 0.0)


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.now += seconds


class Camera:
    """An inbox whose frames come at the scheduled times (s); before the first, ``received``
    is the start (0 s), as a FrameInbox's is its creation."""

    def __init__(self, clock: Clock, times: list[float]) -> None:
        self.clock, self.times, self.error = clock, times, None

    def latest(self):
        came = [t for t in self.times if t <= self.clock.now]
        frame = np.full((240, 320), len(came), np.uint8) if came else None
        return frame, len(came), came[-1] if came else 0.0


class Model:
    """A controller that always goes AHEAD, and remembers the frames it decided on."""

    actions = (Action.AHEAD, Action.RIGHT, Action.LEFT)
    last_values = np.array([1.0, 0.0, 0.0])

    def __init__(self) -> None:
        self.frames = []

    def act(self, frame):
        self.frames.append(int(frame[0, 0]))
        return Action.AHEAD


def drive(rate: float, timeout: float, frames: list[float], until: float, repeat_rate: float = 0.0):
    """Run the loop until the clock passes ``until`` (ROS "shuts down" then): the commands
    sent as (time, command), the stalls reported as (age, frames), the frames decided on."""
    clock, model, sent, stalls = Clock(), Model(), [], []
    settings = NodeSettings(rate=rate, timeout=timeout, repeat_rate=repeat_rate)
    loop = DriveLoop(
        settings,
        Camera(clock, frames),
        lambda linear, angular: sent.append((clock.now, (linear, angular))),
        on_stall=lambda age, count: stalls.append((age, count)),
        shut_down=lambda: clock.now > until,
        clock=clock,
        sleep=clock.sleep,
    )
    with pytest.raises(Stopped, match="ROS shut the node down"):
        loop.run(model, SPEEDS, emit=lambda decision: None)
    return sent, stalls, model.frames


def test_a_timeout_shorter_than_the_period_stops_the_robot_within_the_timeout():
    # camera at 5 Hz from 0.1 s to 2.1 s, decisions at 1 Hz, timeout 0.3 s. Worked by hand:
    # decisions at 1 s (on frame 5, of 0.9 s) and 2 s (frame 10, of 1.9 s); the frame of 2.1 s
    # grows too old at 2.4 s, when the robot is stopped, between two periods; at 3, 4 and 5 s
    # the latest frame is too old to act on (0.9 s and more), so the command is zero again
    frames = [round(0.1 + 0.2 * i, 10) for i in range(11)]
    sent, stalls, decided = drive(rate=1.0, timeout=0.3, frames=frames, until=5.01)
    times = [t for t, _ in sent]
    assert [command for _, command in sent] == [AHEAD, AHEAD, ZERO, ZERO, ZERO, ZERO]
    assert times[:2] == pytest.approx([1.0, 2.0]) and times[3:] == pytest.approx([3.0, 4.0, 5.0])
    assert 2.4 < times[2] <= 2.4 + POLL_S + 1e-9  # not at the next period (3 s)
    assert decided == [5, 10]  # never the frame of 2.1 s, which was 0.9 s old at 3 s
    assert len(stalls) == 1 and stalls[0][1] == 11 and stalls[0][0] == pytest.approx(0.3, abs=POLL_S + 1e-9)


def test_no_frame_at_all_is_a_zero_every_period_and_one_stall_that_says_so():
    # timeout 0.8 s, decisions at 2 Hz: from 0.8 s on, a zero every period (1, 1.5, ... 3 s)
    sent, stalls, decided = drive(rate=2.0, timeout=0.8, frames=[], until=3.01)
    assert [command for _, command in sent] == [ZERO] * 5
    assert [t for t, _ in sent] == pytest.approx([1.0, 1.5, 2.0, 2.5, 3.0])
    assert decided == [] and len(stalls) == 1 and stalls[0][1] == 0  # "no frame yet"
    assert 0.8 < stalls[0][0] <= 0.8 + POLL_S + 1e-9


def test_each_new_frame_is_decided_once_and_commanded_once():
    # camera at 1 Hz, decisions at 4 Hz, timeout 1.5 s: one decision and one command at the
    # first period after each frame (0.25, 1.25 and 2.25 s), nothing sent in between
    sent, stalls, decided = drive(rate=4.0, timeout=1.5, frames=[0.1, 1.1, 2.1], until=3.01)
    assert [t for t, _ in sent] == pytest.approx([0.25, 1.25, 2.25])
    assert [command for _, command in sent] == [AHEAD] * 3 and stalls == []
    assert decided == [1, 2, 3]


@pytest.mark.parametrize("timeout", [0.0, -1.0, float("inf"), float("nan"), 61.0])
def test_a_timeout_that_would_switch_the_watchdog_off_is_refused(timeout):
    with pytest.raises(ValueError, match=r"--timeout must be a number of seconds in \(0, 60\]"):
        NodeSettings(timeout=timeout)


def test_a_repeat_rate_sends_the_command_again_between_decisions():
    # camera at 1 Hz (0.1, 1.1, 2.1 s), decisions at 1 Hz (1, 2, 3 s), timeout 1.5 s, repeats at
    # 4 Hz. Worked by hand: each decision's AHEAD at 1, 2 and 3 s, and again every 0.25 s in
    # between while the frame it was decided on is 1.5 s old or less (1.25 and 1.5 s for the
    # frame of 0.1 s); at 1.75 s that frame is 1.65 s old, so the repeat is a zero, though a
    # newer frame (1.1 s) has come: it is decided on at the next period. Nothing before the
    # first decision; each frame decided once
    sent, stalls, decided = drive(rate=1.0, timeout=1.5, frames=[0.1, 1.1, 2.1], until=3.01, repeat_rate=4.0)
    assert [t for t, _ in sent] == pytest.approx([1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0])
    assert [command for _, command in sent] == [AHEAD, AHEAD, AHEAD, ZERO] * 2 + [AHEAD]
    assert stalls == [] and decided == [1, 2, 3]


def test_repeats_never_outlive_the_frame_they_were_decided_on():
    # one frame at 0.1 s, decided on at 1 s; timeout 1.2 s: AHEAD at 1 and 1.25 s, then the frame
    # grows too old at 1.3 s: from then on every command, repeated or of a period, is zero, and
    # no gap between two commands is longer than a repeat's 0.25 s (and a poll)
    sent, stalls, decided = drive(rate=1.0, timeout=1.2, frames=[0.1], until=2.51, repeat_rate=4.0)
    times, commands = [t for t, _ in sent], [command for _, command in sent]
    assert commands[:2] == [AHEAD, AHEAD] and times[:2] == pytest.approx([1.0, 1.25])
    assert set(commands[2:]) == {ZERO} and 1.3 < times[2] <= 1.3 + POLL_S + 1e-9
    assert max(np.diff(times)) <= 0.25 + POLL_S + 1e-9 and times[-1] > 2.25
    assert decided == [1] and len(stalls) == 1


@pytest.mark.parametrize("repeat_rate", [-1.0, float("inf"), float("nan"), 101.0])
def test_a_repeat_rate_out_of_range_is_refused(repeat_rate):
    with pytest.raises(ValueError, match=r"--repeat-rate must be a number of Hz in \[0, 100\]"):
        NodeSettings(repeat_rate=repeat_rate)


def test_a_decision_said_has_been_recorded_first():
    """A signal that lands as a decision is said (``emit`` raises, as the signal's handler
    would) finds that decision already in the record: a decision said is one kept."""
    clock, appended = Clock(), []

    class Writer:
        def append(self, frame, action, time_s):
            appended.append((int(frame[0, 0]), action, time_s))

    def emit(decision):
        raise Stopped("stopped by SIGTERM")

    loop = DriveLoop(
        NodeSettings(rate=1.0, timeout=1.5),
        Camera(clock, [0.1]),
        lambda *c: None,
        clock=clock,
        sleep=clock.sleep,
    )
    with pytest.raises(Stopped, match="SIGTERM"):
        loop.run(Model(), SPEEDS, emit, Writer())
    assert appended == [(1, int(Action.AHEAD), pytest.approx(1.0))]


def test_a_repeat_rate_no_faster_than_the_decisions_is_said_to_repeat_nothing():
    with pytest.warns(UserWarning, match=r"--repeat-rate 2 Hz is no faster than the decisions \(2 Hz\)"):
        NodeSettings(rate=2.0, repeat_rate=2.0)


def test_a_stop_signal_only_notes_itself_and_the_first_one_names_the_stop():
    """SIGTERM, then SIGINT, delivered to this process inside StopSignals: neither raises
    where it lands (a record or the zeros are never cut half-way), the first names the
    stop, and the handlers of before are back on leaving."""
    import signal

    from diva.robot.ros_node import StopSignals

    before = {number: signal.getsignal(number) for number in (signal.SIGTERM, signal.SIGINT)}
    with StopSignals() as stops:
        assert stops.reason is None
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)  # a second one, while the node winds down
        reason = stops.reason
    assert reason == "stopped by SIGTERM"
    assert {number: signal.getsignal(number) for number in before} == before
