"""diva ros and diva sim-ros: a closed loop over ROS 1, a safety stop, and bad input.

Each test runs ``roscore`` on a free loopback port and the commands as separate processes,
as a robot would. ROS 1 comes from Debian's packages (``.ci/run`` installs them); where it
is missing, the tests skip and say so.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from arena.config import ArenaConfig
from diva.cli import main

ROOT = Path(__file__).resolve().parents[1]
try:
    import rosgraph
    import rospy  # noqa: F401
except ImportError:
    pytest.skip(
        "ROS 1 is not installed: apt-get install ros-core python3-rospy python3-sensor-msgs "
        "python3-geometry-msgs, and a .pth file appending /usr/lib/python3/dist-packages",
        allow_module_level=True,
    )
if shutil.which("roscore") is None:
    pytest.skip(
        "ROS 1 is not installed: no roscore on the PATH (apt-get install ros-core)", allow_module_level=True
    )

LAB = ArenaConfig()
COMMANDS = {
    (0.0, 0.0),
    (LAB.robot.speed, 0.0),
    (LAB.robot.speed, LAB.turn_rate),
    (LAB.robot.speed, -LAB.turn_rate),
    (0.0, LAB.turn_rate),  # the spins
    (0.0, -LAB.turn_rate),
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ros(tmp_path_factory):
    """A roscore of its own, and the environment that points processes at it."""
    home = tmp_path_factory.mktemp("ros")
    port = _free_port()
    env = {
        **os.environ,
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_IP": "127.0.0.1",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
        "PYTHONPATH": str(ROOT),
    }
    core = subprocess.Popen(
        ["roscore", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 30
    while not rosgraph.is_master_online(master_uri=env["ROS_MASTER_URI"]):
        assert time.monotonic() < deadline and core.poll() is None, "roscore did not start"
        time.sleep(0.2)
    yield env
    os.killpg(core.pid, signal.SIGINT)
    try:
        core.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(core.pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("ros_models")
    assert main(["-q", "record", "--out", str(root / "logs"), "--trajectories", "2", "--steps", "24"]) == 0
    out = {}
    for actions, extra in (("spin", []), ("paper", ["--scale-search"])):
        given = ["--actions", actions, "--threshold", "60", "--C", "1e-6", "--no-wrap", *extra]
        assert main(["-q", "train", str(root / "logs"), *given, "--out", str(root / f"{actions}.npz")]) == 0
        out[actions] = root / f"{actions}.npz"
    return out


STARTED: list[subprocess.Popen] = []  # every process a test started, stopped after it


@pytest.fixture(autouse=True)
def _no_process_left():
    """A test that fails half-way must not leave a node driving (or a robot listening) for
    the next tests: whatever it started and left running is killed after it."""
    yield
    while STARTED:
        process = STARTED.pop()
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=30)


def _diva(env, *args, **kwargs) -> subprocess.Popen:
    process = subprocess.Popen(
        [sys.executable, "-m", "diva", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )
    STARTED.append(process)
    return process


def _lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def _follow_steps_of_diva_run(model, episodes: list[str], capsys) -> list[int]:
    """The follow steps ``diva run`` prints for ``model`` on ``episodes``, run in this process."""
    assert main(["-q", "run", "--model", str(model), *episodes]) == 0
    return [int(v) for v in capsys.readouterr().out.splitlines()[-1].split(":")[1].split()]


def test_episodes_over_ros_equal_diva_run_episode_for_episode(ros, models, capsys):
    episodes = ["--episodes", "5", "--max-steps", "40", "--seed", "10000"]
    sim = _diva(ros, "sim-ros", *episodes, "--cmd-timeout", "5")  # the default robot takes every action
    node = _diva(ros, "ros", "--model", str(models["spin"]), "--rate", "50", "--timeout", "3")
    sim_out, sim_err = sim.communicate(timeout=240)
    node.send_signal(signal.SIGTERM)
    node_out, node_err = node.communicate(timeout=30)
    assert sim.returncode == 0, sim_err
    over_ros = [r["follow_steps"] for r in _lines(sim_out) if "follow_steps" in r]
    assert over_ros == _follow_steps_of_diva_run(models["spin"], episodes, capsys) and len(over_ros) == 5
    end = _lines(sim_out)[-1]
    received = {tuple(c) for c in end["received"]}
    assert received <= COMMANDS  # every Twist one of the six, within the speeds
    assert received & {(0.0, LAB.turn_rate), (0.0, -LAB.turn_rate)}  # spins went over ROS too
    assert len(end["received"]) > 1 and node.returncode == 0 and "last command was zero" in node_err
    decisions = _lines(node_out)
    assert len(decisions) == sum(r["steps"] for r in _lines(sim_out) if "steps" in r)


@pytest.mark.parametrize(
    "kill",
    [signal.SIGTERM, signal.SIGHUP, "rosnode kill", signal.SIGKILL],
    ids=["TERM", "HUP", "rosnode", "KILL"],
)
def test_a_killed_node_leaves_the_robot_stopped(ros, models, kill):
    sim = _diva(ros, "sim-ros", "--episodes", "1", "--actions", "paper", "--cmd-timeout", "2")
    # the arguments roslaunch appends: ROS's own, not the command's
    name = f"diva_test_follower_{os.getpid()}"
    node = _diva(
        ros, "ros", "--model", str(models["paper"]), "--rate", "20", "--timeout", "3", f"__name:={name}",
        "__log:=/dev/null",
    )  # fmt: skip
    for _ in range(5):  # five decisions made: the robot is driving
        assert node.stdout.readline().startswith("{"), node.stderr.read()
    if kill == "rosnode kill":  # rospy shuts down inside the node: its publishers go quiet
        subprocess.run(["rosnode", "kill", f"/{name}"], env=ros, check=True, capture_output=True, timeout=30)
    else:
        node.send_signal(kill)
    _, node_err = node.communicate(timeout=30)
    sim_out, sim_err = sim.communicate(timeout=60)
    records = _lines(sim_out)
    end = records[-1]
    assert end["event"] == "end" and sim.returncode == 2, sim_err
    if kill != signal.SIGKILL:  # the node's own last word: a zero Twist, so the robot halts
        assert end["last_received"] == {"linear": 0.0, "angular": 0.0}, node_err
        assert any(r.get("event") == "halt" for r in records)
        said = "ROS shut the node down" if kill == "rosnode kill" else f"stopped by {kill.name}"
        assert node.returncode == 0 and f"diva ros: {said}" in node_err, node_err
    else:  # nothing from a killed node: the sim's command timeout stops the robot
        assert "no command for 2 s: the sim stopped the robot" == end["reason"]


def test_a_camera_that_never_publishes_is_named_and_the_robot_held_at_zero(ros, models):
    robot = _robot(ros)  # a robot, but no camera on the node's image topic
    node = _diva(
        ros, "ros", "--model", str(models["spin"]), "--image", "/camera/image_rect", "--timeout", "0.5"
    )
    said = _lines_until(node.stderr, "no frame on", 30.0)  # however slowly the node starts
    time.sleep(2)  # zeros every period (0.5 s) from then on
    node.send_signal(signal.SIGTERM)
    err = "".join(said) + node.communicate(timeout=30)[1]
    heard = _heard(robot)
    assert "no frame on /camera/image_rect after" in err and "is the camera publishing there?" in err, err
    assert err.count("no frame on") == 1  # said once, not once a period
    # zeros every period from the timeout on (the robot may have connected after the start's)
    assert len(heard) >= 4 and all(h == {"linear": 0.0, "angular": 0.0} for h in heard)


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--image", "camera image", "--image 'camera image' is not a legal ROS topic name"),
        ("--cmd", "cmd vel", "--cmd 'cmd vel' is not a legal ROS topic name"),
        ("--cmd", "/a//b", "--cmd '/a//b' is not a legal ROS topic name"),
        ("--timeout", "inf", "argument --timeout: must be a finite number, got inf (see 'diva ros --help')"),
        ("--timeout", "1e300", "--timeout must be a number of seconds in (0, 60], got 1e+300"),
    ],
)
def test_topic_names_rospy_cannot_register_and_a_timeout_that_never_fires_are_refused(
    ros, models, option, value, message
):
    node = _diva(ros, "ros", "--model", str(models["spin"]), option, value)
    try:
        _, err = node.communicate(timeout=60)
    finally:  # a node that took the name would run on: stopped, not left behind
        node.kill()
    assert node.returncode == 2 and err == f"diva ros: error: {message}\n", err


def _robot(env, *args) -> subprocess.Popen:
    robot = subprocess.Popen(
        [sys.executable, "-m", "tests.ros_helper", *args],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    STARTED.append(robot)
    assert json.loads(robot.stdout.readline()) == {"ready": True}
    return robot


def _heard(robot) -> list[dict]:
    robot.terminate()
    return _lines(robot.communicate(timeout=30)[0])


def test_an_image_of_another_encoding_is_an_error_and_a_zero_twist(ros, models):
    robot = _robot(ros, "--encoding", "16UC1")
    node = _diva(ros, "ros", "--model", str(models["spin"]))  # at the model's rate: no warning
    _, err = node.communicate(timeout=60)
    time.sleep(0.5)
    heard = _heard(robot)
    assert node.returncode == 2 and err.count("\n") == 1, err
    assert "image encoding '16UC1' is not read (grey, colour, Bayer or YUV 4:2:2:" in err, err
    assert heard and heard[-1] == {"linear": 0.0, "angular": 0.0}


def test_a_model_of_the_wrong_kind_is_an_error_and_a_zero_twist(ros, tmp_path):
    robot = _robot(ros)
    wrong = tmp_path / "weights.npz"
    np.savez(wrong, weights=np.zeros(4800))  # an .npz, but not a DiVA model
    node = _diva(ros, "ros", "--model", str(wrong))
    _, err = node.communicate(timeout=60)
    time.sleep(0.5)
    heard = _heard(robot)
    assert node.returncode == 2 and err.count("\n") == 1 and "weights.npz" in err, err
    assert heard and heard[-1] == {"linear": 0.0, "angular": 0.0}


def test_the_inbox_fits_a_camera_of_another_size_and_says_so_once():
    import io
    import warnings
    from types import SimpleNamespace

    from sensor_msgs.msg import Image

    from diva.robot.ros_node import FrameInbox

    inbox = FrameInbox("crop")
    rng = np.random.default_rng(3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):  # 640 x 480 grey frames: 4:3, twice the size
            pixels = rng.integers(0, 256, (480, 640), dtype=np.uint8)
            image = Image(height=480, width=640, encoding="mono8", is_bigendian=0, step=640)
            image.data = pixels.tobytes()
            buffer = io.BytesIO()
            image.serialize(buffer)
            inbox.callback(
                SimpleNamespace(_connection_header={"type": "sensor_msgs/Image"}, _buff=buffer.getvalue())
            )
    frame, count, _ = inbox.latest()
    assert inbox.error is None and count == 3
    np.testing.assert_array_equal(frame, cv2.resize(pixels, (320, 240), interpolation=cv2.INTER_AREA))
    said = [str(w.message) for w in caught]
    assert len(said) == 1 and said[0].startswith("the image topic's message 0: 640x480 resized to 320x240"), (
        said
    )


def test_an_unreachable_master_is_a_one_line_error_within_10_s(models):
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{_free_port()}", "ROS_IP": "127.0.0.1"}
    start = time.monotonic()
    node = _diva(env, "ros", "--model", str(models["spin"]))
    _, err = node.communicate(timeout=60)
    assert time.monotonic() - start < 15  # 10 s of waiting, and the start of a Python process
    assert node.returncode == 2 and err.count("\n") == 1 and "does not answer" in err, err


def _message(image, kind: str = "sensor_msgs/Image"):
    """A serialized message as rospy's AnyMsg hands it to the inbox's callback."""
    import io
    from types import SimpleNamespace

    buffer = io.BytesIO()
    image.serialize(buffer)
    return SimpleNamespace(_connection_header={"type": kind}, _buff=buffer.getvalue())


def test_a_frame_is_as_old_as_its_header_stamp_says_unless_it_has_none_or_another_clock():
    """A frame stamped 7 s before ROS's clock arrived 7 s old; one unstamped, stamped ahead
    of the clock, or stamped on another clock (a simulation's 5 s) is as old as its arrival,
    and the other clock is said once; with stamps="arrival" every frame is."""
    import warnings

    import rospy
    from sensor_msgs.msg import Image

    from diva.robot.ros_node import FrameInbox

    now = 1_800_000_000.0  # s: ROS's clock, as the wall clock gives it
    cases = [
        (now - 7.0, 7.0),
        (0.0, 0.0),  # no stamp
        (now + 0.4, 0.0),  # ahead of the clock
        (5.0, 0.0),  # a simulation's time: another clock, said once
        (4.5, 0.0),
        (now - 0.25, 0.25),
        (now - 7200.0, 7200.0),  # a latched frame of a camera gone two hours ago: that old
    ]
    inbox = FrameInbox("crop", "header", ros_time=lambda: now)
    by_arrival = FrameInbox("crop", "arrival", ros_time=lambda: now)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for stamp, age in cases:
            image = Image(height=240, width=320, encoding="mono8", is_bigendian=0, step=320)
            image.data = bytes(240 * 320)
            image.header.stamp = rospy.Time.from_sec(stamp)
            for box, expected in ((inbox, age), (by_arrival, 0.0)):
                before = time.monotonic()
                box.callback(_message(image))
                _, _, taken = box.latest()
                assert box.error is None
                assert before - expected - 0.05 <= taken <= time.monotonic() - expected, (stamp, expected)
                assert box.age_on_arrival == pytest.approx(expected, abs=1e-3)
        simulated = FrameInbox("crop", "header", ros_time=lambda: 120.0)  # use_sim_time, a /clock
        image.header.stamp = rospy.Time.from_sec(117.5)
        simulated.callback(_message(image))
        assert simulated.age_on_arrival == pytest.approx(2.5) and not simulated.other_clock
        unstarted = FrameInbox("crop", "header", ros_time=lambda: 0.0)  # use_sim_time, no /clock yet
        image.header.stamp = rospy.Time.from_sec(now - 7.0)
        unstarted.callback(_message(image))
        assert unstarted.age_on_arrival == 0.0 and not unstarted.other_clock  # taken as it came, unsaid
    said = [str(w.message) for w in caught]
    assert said == [
        "the image topic's header stamps are 1799999995 s behind ROS's clock, so on another clock: "
        "each frame's age is taken from its arrival"
    ]


def _lines_until(stream, text: str, seconds: float) -> list[str]:
    """The lines a process writes to ``stream`` up to the first holding ``text`` (within
    ``seconds``; all it wrote by then if none does)."""
    return _read_lines(stream, seconds, stop_at=text)


def _read_lines(stream, seconds: float, stop_at: str | None = None) -> list[str]:
    """The lines a process writes to ``stream`` within ``seconds`` (or up to one holding
    ``stop_at``), read from the pipe itself: nothing is left in the stream's own buffer, so a
    later ``communicate()`` reads the rest."""
    import selectors

    chunks, selector = [], selectors.DefaultSelector()
    selector.register(stream, selectors.EVENT_READ)
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0 and selector.select(left):
        chunk = os.read(stream.fileno(), 1 << 16)
        if not chunk:
            break
        chunks.append(chunk)
        if stop_at is not None and stop_at.encode() in b"".join(chunks):
            break
    selector.close()
    return b"".join(chunks).decode().splitlines(keepends=True)


@pytest.mark.parametrize("stamps", ["header", "arrival"])
def test_frames_older_by_their_stamps_than_the_timeout_are_never_decided_on(ros, models, stamps):
    """A camera whose frames come 5 s after their stamps (a slow link, a latched topic): by
    their header stamps no frame is new enough, so the robot is held at zero and the node
    says why; judged by arrival (--stamps arrival), it drives on them."""
    robot = _robot(ros, "--encoding", "mono8", "--stamp-age", "5", "--seconds", "8")
    node = _diva(ros, "ros", "--model", str(models["spin"]), "--rate", "5", "--stamps", stamps)
    if stamps == "header":  # stalled: then more frames and periods, none decided on
        said = _lines_until(node.stderr, "the latest frame on", 30.0)
        time.sleep(1)
    else:  # driving
        said = _lines_until(node.stdout, '"t": 4,', 30.0)
    node.send_signal(signal.SIGTERM)
    out, err = node.communicate(timeout=30)
    lines = out.splitlines() + ([] if stamps == "header" else said)
    err = ("".join(said) if stamps == "header" else "") + err
    decisions = [line for line in lines if line.startswith("{")]
    heard = _heard(robot)
    if stamps == "header":
        assert decisions == [] and all(h == {"linear": 0.0, "angular": 0.0} for h in heard), err
        assert (
            "the latest frame on /camera/image_raw is 5." in err and "by its header.stamp (it came 5." in err
        )
        assert err.count("the latest frame on") == 1, err  # once, not every period
    else:
        assert len(decisions) >= 5 and any(h != {"linear": 0.0, "angular": 0.0} for h in heard), err
    assert node.returncode == 0 and heard[-1] == {"linear": 0.0, "angular": 0.0}


def test_a_zero_reaches_a_robot_subscribed_before_the_node_starts(ros, models):
    """The start's zero waits for the robot to connect (rospy drops what is published
    before): heard at once, not only when a long --timeout has passed."""
    robot = _robot(ros)  # subscribed to the command topic; no camera
    node = _diva(ros, "ros", "--model", str(models["spin"]), "--timeout", "60")
    heard = [json.loads(line) for line in _lines_until(robot.stdout, "{", 10.0) if line.startswith("{")]
    node.send_signal(signal.SIGTERM)
    node.communicate(timeout=30)
    _heard(robot)
    assert heard and heard[0] == {"linear": 0.0, "angular": 0.0}


def test_a_second_node_of_the_name_stops_the_first_with_a_zero(ros, models):
    """Two followers must not drive one robot: the node's name is not anonymous, so ROS
    shuts the first down when a second one starts, and the first's last command is zero."""
    robot = _robot(ros, "--encoding", "mono8", "--seconds", "30")
    first = _diva(ros, "ros", "--model", str(models["spin"]), "--rate", "5")
    assert first.stdout.readline().startswith("{"), first.stderr.read()  # driving
    second = _diva(ros, "ros", "--model", str(models["spin"]), "--rate", "5")
    try:
        _, first_err = first.communicate(timeout=30)
    finally:
        second.send_signal(signal.SIGTERM)
        second.communicate(timeout=30)
    heard = _heard(robot)
    assert first.returncode == 0 and "ROS shut the node down" in first_err, first_err
    assert heard[-1] == {"linear": 0.0, "angular": 0.0}


def test_topics_are_in_the_node_namespace_and_named_as_remapped(ros, models):
    """Relative default topics, as ROS drivers name theirs: __ns:= moves them, a remap
    renames the camera, and the stall line names the topic subscribed, not the default;
    private parameters (_rate:=10) are said to be unread; __master:= is the master used."""
    elsewhere = {**ros, "ROS_MASTER_URI": f"http://127.0.0.1:{_free_port()}"}
    node = _diva(
        elsewhere, "ros", "--model", str(models["spin"]), "--timeout", "0.5", "__ns:=robot1",
        "camera/image_raw:=front/image", "_rate:=10", f"__master:={ros['ROS_MASTER_URI']}",
    )  # fmt: skip
    said = _lines_until(node.stderr, "no frame on", 30.0)  # connected, subscribed, and stalled
    topics = subprocess.run(
        ["rostopic", "list"], env=ros, capture_output=True, text=True, timeout=30, check=True
    ).stdout.split()
    node.send_signal(signal.SIGTERM)
    err = "".join(said) + node.communicate(timeout=30)[1]
    assert node.returncode == 0, err
    assert "/robot1/front/image" in topics and "/robot1/cmd_vel" in topics, topics
    assert "no frame on /robot1/front/image after" in err, err
    assert "ROS parameters are not read: ~rate (set on the command line" in err, err


def test_sigint_stops_a_node_started_in_the_background(ros, models):
    """A shell's `diva ros ... &` starts it with SIGINT ignored, and Python then installs no
    Ctrl-C handler: the node handles SIGINT itself (roslaunch stops nodes with it)."""
    robot = _robot(ros, "--encoding", "mono8", "--seconds", "30")
    node = _diva(
        ros, "ros", "--model", str(models["spin"]), "--rate", "5",
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )  # fmt: skip
    assert node.stdout.readline().startswith("{"), node.stderr.read()
    node.send_signal(signal.SIGINT)
    _, err = node.communicate(timeout=30)
    heard = _heard(robot)
    assert node.returncode == 0 and "diva ros: stopped by Ctrl-C (SIGINT)" in err, err
    assert heard[-1] == {"linear": 0.0, "angular": 0.0}


def test_a_second_signal_while_stopping_keeps_the_record(ros, models, tmp_path):
    """Ctrl-C pressed twice: the second comes while the zeros go out, and is ignored, so
    the decided frames are still written as a log folder."""
    robot = _robot(ros, "--encoding", "mono8", "--seconds", "30")
    record = tmp_path / "drive"
    node = _diva(ros, "ros", "--model", str(models["spin"]), "--rate", "5", "--record", str(record))
    for _ in range(3):
        assert node.stdout.readline().startswith("{"), node.stderr.read()
    node.send_signal(signal.SIGTERM)
    time.sleep(0.05)  # the zeros take 150 ms or more
    node.send_signal(signal.SIGTERM)
    _, err = node.communicate(timeout=30)
    _heard(robot)
    assert node.returncode == 0, err
    rows = (record / "steps.csv").read_text().splitlines()[1:] if (record / "meta.json").is_file() else []
    assert len(rows) >= 3, err  # every decision made, recorded


def _with_package(ros) -> dict:
    """The ROS environment with this repository's ROS package on ROS_PACKAGE_PATH, and this
    Python's scripts (the ``diva`` command the package's nodes run) first on the PATH."""
    path = f"{Path(sys.executable).parent}{os.pathsep}{ros.get('PATH', '')}"
    return {**ros, "ROS_PACKAGE_PATH": str(ROOT / "ros"), "PATH": path}


def test_roslaunch_finds_the_package_and_gives_the_follower_its_options_and_remaps(ros, tmp_path):
    env = _with_package(ros)
    found = subprocess.run(
        ["rospack", "find", "diva_ros"], env=env, capture_output=True, text=True, timeout=60
    )
    assert found.stdout.strip() == str(ROOT / "ros" / "diva_ros"), found.stderr
    model = str(tmp_path / "diva.npz")
    args = [f"model:={model}", "image:=/front/image_raw", "cmd:=/base/cmd_vel", "options:=--rate 2"]
    shown = subprocess.run(
        ["roslaunch", "--args", "diva_follower", "diva_ros", "follower.launch", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert shown.returncode == 0, shown.stderr
    command = shown.stdout.split()
    script = ROOT / "ros" / "diva_ros" / "scripts" / "diva_follower"
    assert command[command.index(str(script)) :] == [
        str(script),
        *("--model", model, "--rate", "2"),
        "camera/image_raw:=/front/image_raw",
        "cmd_vel:=/base/cmd_vel",
        "__name:=diva_follower",
    ]
    assert os.access(script, os.X_OK) and os.access(script.with_name("diva_sim"), os.X_OK)


def test_roslaunch_runs_the_follower_in_the_lab_as_diva_run_does(ros, models, capsys):
    """The package's follow_sim.launch: the lab's episodes over ROS give diva run's follow
    steps, episode for episode; when the lab is done, roslaunch stops the follower, which
    sends its zero."""
    episodes = ["--episodes", "2", "--max-steps", "30", "--seed", "10000"]
    launch = subprocess.Popen(
        [
            "roslaunch",
            "diva_ros",
            "follow_sim.launch",
            f"model:={models['spin']}",
            "episodes:=2",
            "sim_options:=--max-steps 30 --seed 10000 --cmd-timeout 5",
            "options:=--rate 50 --timeout 3",
        ],
        env=_with_package(ros),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    STARTED.append(launch)
    out, _ = launch.communicate(timeout=300)
    assert launch.returncode == 0, out
    over_ros = [r["follow_steps"] for r in _lines(out) if "follow_steps" in r]
    assert over_ros == _follow_steps_of_diva_run(models["spin"], episodes, capsys) and len(over_ros) == 2
    assert "last command was zero" in out
