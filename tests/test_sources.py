"""Logs from where robots keep them: ROS 1 and ROS 2 bags, Minari datasets, videos.

The bags are written with rosbags' own writers (tests/bag_writer.py) and the datasets
with Minari's own API, then read back through diva.
"""

from __future__ import annotations

import json
import warnings

import cv2
import numpy as np
import pytest

from arena.actions import Action
from diva.cli import main
from diva.experiments.recording import record_logs
from diva.method.model import ValueModel
from diva.sources.read import read_trajectories
from diva.sources.trajectory import LogError

rosbags = pytest.importorskip("rosbags")
minari = pytest.importorskip("minari")

from diva.sources import minari_datasets, ros_bags  # noqa: E402
from tests.bag_writer import write_bag  # noqa: E402

BASE_NS = 1_700_000_000 * 10**9  # an epoch time, as a real robot's clock gives
STEP_NS = 500_000_000


@pytest.fixture(autouse=True)
def minari_root(tmp_path, monkeypatch):
    """Every test writes its Minari datasets in its own root, never in ~/.minari."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    return tmp_path / "minari"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """One recording (three go-ahead runs of 16 steps with ground truth) stored five ways."""
    root = tmp_path_factory.mktemp("recording")
    record_logs(root / "folder", 3, 16, 7, protocol="go_ahead")
    trajs = read_trajectories([root / "folder"])
    videos = []  # diva export --video writes FFV1, lossless: the videos' frames are the folder's
    for i, run in enumerate(sorted((root / "folder").glob("traj_*"))):
        assert main(["-q", "export", str(run), "--video", str(root / f"run_{i}.mkv")]) == 0
        videos.append(root / f"run_{i}.mkv")
    # one bag, the three runs separated by 10 s pauses: one trajectory per pause
    frames = [f for t in trajs for f in t.frames]
    stamps = [BASE_NS + i * 10 * 10**9 + k * STEP_NS for i, t in enumerate(trajs) for k in range(len(t))]
    topic = {"/camera/image_raw": (frames, stamps)}
    bags = {
        "ros1": write_bag(root / "run.bag", topic, ros=1),
        "ros2_sqlite3": write_bag(root / "run_db3", topic, ros=2, storage="sqlite3"),
        "ros2_mcap": write_bag(root / "run_mcap", topic, ros=2, storage="mcap"),
    }
    return {"root": root, "trajs": trajs, "videos": videos, "bags": bags}


def _same_frames(a, b) -> bool:
    return len(a) == len(b) and all(np.array_equal(x.frames, y.frames) for x, y in zip(a, b, strict=True))


# --------------------------------------------------------------------------------------------
# the must-show: one recording, five storages, one model
# --------------------------------------------------------------------------------------------
def test_one_recording_stored_five_ways_trains_the_same_model(recording, minari_root, tmp_path):
    root, trajs = recording["root"], recording["trajs"]
    assert main(["-q", "export", str(root / "folder"), "--minari", "diva/follow-naive-v0"]) == 0
    sources = {
        "folder": [str(root / "folder")],
        "video": [str(v) for v in recording["videos"]],
        **{name: [str(bag), "--topic", "/camera/image_raw"] for name, bag in recording["bags"].items()},
        "minari": ["diva/follow-naive-v0"],
    }
    weights = {}
    for name, args in sources.items():
        out = tmp_path / f"{name}.npz"
        assert main(["-q", "train", *args, "--out", str(out)]) == 0, name
        model = ValueModel.load(out)
        settings = (model.features.params(), model.controller.params(), model.estimator.get_params())
        weights[name] = (model.weights, model.intercept, settings)
    for name, (w, b, settings) in weights.items():
        assert np.array_equal(w, weights["folder"][0]), name  # equal frames give equal weights
        assert b == weights["folder"][1] and settings == weights["folder"][2], name
    for name in ("ros1", "ros2_sqlite3", "ros2_mcap"):
        assert _same_frames(read_trajectories([recording["bags"][name]]), trajs)
    assert _same_frames(read_trajectories(["diva/follow-naive-v0"]), trajs)


# --------------------------------------------------------------------------------------------
# ROS bags
# --------------------------------------------------------------------------------------------
def test_bags_are_resampled_to_the_control_rate_by_their_header_stamps(tmp_path):
    rng = np.random.default_rng(0)
    n = 100  # a 30 Hz camera with jitter, for 3.3 s
    stamps = BASE_NS + (np.arange(n) * 1e9 / 30 + rng.uniform(-5e6, 5e6, n)).astype(np.int64)
    stamps[0] = BASE_NS
    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(n)]  # frame i shows the value i
    shuffled = rng.permutation(n)  # the bag's order is not the stamps' order
    bag = write_bag(tmp_path / "cam.bag", {"/cam": ([frames[i] for i in shuffled], list(stamps[shuffled]))})
    (traj,) = ros_bags.read_bag(bag)
    control = BASE_NS + STEP_NS * np.arange((stamps[-1] - BASE_NS) // STEP_NS + 1)
    latest = [int(np.flatnonzero(stamps <= c)[-1]) for c in control]  # the latest frame at or before
    assert [int(f[0, 0]) for f in traj.frames] == latest
    assert np.allclose(traj.times, control * 1e-9)
    assert (traj.actions == 0).all() and traj.meta["topic"] == "/cam" and traj.meta["rate_hz"] == 2.0
    (fast,) = ros_bags.read_bag(bag, rate=10.0)
    assert len(fast) == (stamps[-1] - BASE_NS) // (STEP_NS // 5) + 1


def test_gaps_in_the_stamps_split_trajectories_and_lone_steps_are_skipped(tmp_path):
    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(9)]
    seconds = [0, 0.5, 1.0, 1.5, 5.0, 5.5, 6.0, 20.0, 20.1]  # runs of 4, 3 and one control step
    bag = write_bag(tmp_path / "gaps.bag", {"/cam": (frames, [BASE_NS + int(s * 1e9) for s in seconds])})
    with pytest.warns(UserWarning, match="segment 2 spans one control step"):
        trajs = ros_bags.read_bag(bag)
    assert [[int(f[0, 0]) for f in t.frames] for t in trajs] == [[0, 1, 2, 3], [4, 5, 6]]
    assert [t.meta["segment"] for t in trajs] == [0, 1]
    assert len(ros_bags.read_bag(bag, gap=20.0)) == 1  # a longer gap joins them
    # seven lone frames, 10 s apart after the runs: one warning naming five and the count
    lone = [30.0 + 10 * k for k in range(7)]
    more = [np.full((240, 320), 9 + k, dtype=np.uint8) for k in range(7)]
    stamped = [BASE_NS + int(s * 1e9) for s in seconds + lone]
    bag = write_bag(tmp_path / "lone.bag", {"/cam": (frames + more, stamped)})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ros_bags.read_bag(bag)
    said = [str(w.message) for w in caught if "control step" in str(w.message)]
    assert said == [f"{bag} topic /cam: segments 2, 3, 4, 5, 6 and 3 more span one control step; skipped"]


def test_a_clock_that_starts_again_starts_a_new_run(tmp_path):
    """Two episodes of a simulator whose stamps start again (received one after the other):
    two runs, each in its own order, with a warning; a small step back is a reordering."""
    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(9)]
    seconds = [1.0, 1.5, 2.0, 2.5, 3.0, 1.0, 1.5, 2.2, 2.0]  # the last two swapped by 0.2 s
    received = [BASE_NS + k * STEP_NS for k in range(9)]  # the recorder's clock goes on
    stamps = [BASE_NS + int(s * 1e9) for s in seconds]
    bag = write_bag(tmp_path / "restart.bag", {"/cam": (frames, stamps)}, received=received)
    with pytest.warns(UserWarning, match=r"go back 2\.0 s at message 5; each restart"):
        first, second = ros_bags.read_bag(bag)
    assert [int(f[0, 0]) for f in first.frames] == [0, 1, 2, 3, 4]
    # frames no faster than the control rate keep their own stamps, sorted: 1.0, 1.5, 2.0, 2.2 s
    assert [int(f[0, 0]) for f in second.frames] == [5, 6, 8, 7]
    assert np.allclose(second.times, (BASE_NS + np.array([1.0, 1.5, 2.0, 2.2]) * 1e9) * 1e-9)
    assert second.meta["source_fps"] == pytest.approx(2.0)


def test_one_message_received_late_is_no_clock_restart(tmp_path):
    """A frame stamped 1.9 s that arrives after the one stamped 3.0 s, the stamps then going
    on at 3.5 s: it is sorted into its place in the one run, without a restart warning (a
    restart needs the stamps after it to stay below where the clock had got to)."""
    import warnings

    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(9)]
    seconds = [1.0, 1.5, 2.0, 2.5, 3.0, 1.9, 3.5, 4.0, 4.5]
    received = [BASE_NS + k * STEP_NS for k in range(9)]
    stamps = [BASE_NS + int(s * 1e9) for s in seconds]
    bag = write_bag(tmp_path / "late.bag", {"/cam": (frames, stamps)}, received=received)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (run,) = ros_bags.read_bag(bag)
    # frames no faster than the control rate keep their own stamps, sorted: 1.0, 1.5, 1.9, 2.0 s ...
    assert [int(f[0, 0]) for f in run.frames] == [0, 1, 5, 2, 3, 4, 6, 7, 8]


def test_a_restart_seen_at_the_last_message_still_splits(tmp_path):
    """A clock that starts again at the bag's very last message: that message is a piece of
    its own (dropped as one frame, with the warnings), the run before it stays whole."""
    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(5)]
    seconds = [1.0, 1.5, 2.0, 2.5, 0.0]
    received = [BASE_NS + k * STEP_NS for k in range(5)]
    stamps = [BASE_NS + int(s * 1e9) for s in seconds]
    bag = write_bag(tmp_path / "end.bag", {"/cam": (frames, stamps)}, received=received)
    with pytest.warns(UserWarning, match=r"go back 2\.5 s at message 4"):
        (run,) = ros_bags.read_bag(bag)
    assert [int(f[0, 0]) for f in run.frames] == [0, 1, 2, 3]


def test_a_bag_of_diva_sim_ros_reads_back_as_one_run_per_episode(tmp_path):
    """diva sim-ros stamps its frames with a clock that goes on across episodes: episodes of
    4 and 3 frames (the last step shows no frame) at 5.0-6.5 s and, after 2 s of steps and
    a 5 s pause, at 12.0-13.0 s. Read back: two runs, no warning."""
    import warnings

    from diva.robot.sim_ros import SimClock

    clock, stamps = SimClock(), []
    for shown in (4, 3):
        stamps += [clock.at(step) for step in range(shown)]
        clock.next_episode(shown)
    assert stamps == [5.0, 5.5, 6.0, 6.5, 12.0, 12.5, 13.0]
    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(7)]
    bag = write_bag(
        tmp_path / "sim.bag",
        {"/camera/image_raw": (frames, [int(t * 1e9) for t in stamps])},
        received=[BASE_NS + k * 10**8 for k in range(7)],  # the recorder's wall clock, faster
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        runs = ros_bags.read_bag(bag)
    assert [[int(f[0, 0]) for f in run.frames] for run in runs] == [[0, 1, 2, 3], [4, 5, 6]]


@pytest.mark.parametrize("encoding", ["mono8", "rgb8", "bgr8", "png", "jpeg"])
def test_image_encodings_and_compressed_images(tmp_path, encoding, recording):
    frames = list(recording["trajs"][0].frames[:4])
    stamps = [BASE_NS + k * STEP_NS for k in range(4)]
    bag = write_bag(tmp_path / "cam", {"/img": (frames, stamps)}, ros=2, encoding=encoding)
    (traj,) = ros_bags.read_bag(bag)
    error = np.abs(traj.frames.astype(int) - np.stack(frames)).mean()
    assert error == 0 if encoding != "jpeg" else error < 3  # JPEG is lossy: a measured bound


def test_a_zero_header_stamp_falls_back_to_the_receive_time(tmp_path, monkeypatch):
    from tests import bag_writer

    real = bag_writer.image_message
    monkeypatch.setattr(bag_writer, "image_message", lambda ts, f, s, e: real(ts, f, 0, e))
    frames = [np.full((240, 320), i, dtype=np.uint8) for i in range(3)]
    bag = write_bag(tmp_path / "zero.bag", {"/cam": (frames, [BASE_NS + k * STEP_NS for k in range(3)])})
    (traj,) = ros_bags.read_bag(bag)
    assert np.allclose(traj.times, (BASE_NS + STEP_NS * np.arange(3)) * 1e-9)


def test_a_ros2_storage_file_alone_reads_as_its_bag(recording):
    storage = next(recording["bags"]["ros2_sqlite3"].glob("*.db3"))
    assert ros_bags.is_bag(storage)
    assert _same_frames(read_trajectories([storage]), recording["trajs"])


def test_a_folder_of_bags_and_log_folders_reads_as_all_of_them_by_name(recording, tmp_path):
    import shutil

    root, bags, trajs = tmp_path / "robot_runs", recording["bags"], recording["trajs"]
    root.mkdir()
    shutil.copy(bags["ros1"], root / "b_morning.bag")
    shutil.copytree(bags["ros2_mcap"], root / "a_ros2")
    shutil.copytree(sorted((recording["root"] / "folder").glob("traj_*"))[0], root / "c_log")
    read = read_trajectories([root], topic="/camera/image_raw")
    assert _same_frames(read, [*trajs, *trajs, trajs[0]])  # a_ros2's three, b_morning's three, c_log
    assert [t.meta.get("origin", "").endswith("b_morning.bag") for t in read] == [False] * 3 + [True] * 3 + [
        False
    ]
    (root / "notes").mkdir()  # a folder that is no run among runs: named, not the folder
    with pytest.raises(
        LogError, match=r"robot_runs/notes: in the folder of runs .*robot_runs, not a run: it holds no"
    ):
        read_trajectories([root])
    (root / "notes" / "meta.json").write_text("{}")  # a log folder that lost its steps.csv
    with pytest.raises(LogError, match=r"robot_runs/notes: .* meta.json but no steps.csv"):
        read_trajectories([root])


def test_bag_errors_name_the_file_and_the_topic(tmp_path, capsys):
    frame = [np.zeros((240, 320), np.uint8)] * 2
    stamps = [BASE_NS, BASE_NS + STEP_NS]
    two = write_bag(tmp_path / "two.bag", {"/left": (frame, stamps), "/right": (frame, stamps)})
    none = write_bag(tmp_path / "none.bag", {}, other_topics=("/chatter",))
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    cases = [
        ([str(two)], f"{two}: several image topics; choose one with --topic: /left, /right"),
        ([str(two), "--topic", "/front"], f"{two}: no image topic '/front'; image topics: /left, /right"),
        ([str(none)], f"{none}: no sensor_msgs/Image or CompressedImage topic (topics: /chatter)"),
        ([str(junk)], f"{junk}: not a readable ROS bag"),
    ]
    for args, message in cases:
        assert main(["-q", "train", *args, "--out", str(tmp_path / "m.npz")]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"diva train: error: {message}") and err.count("\n") == 1, err
    assert not (tmp_path / "m.npz").exists()


def test_a_depth_encoding_is_refused(tmp_path, monkeypatch):
    from tests import bag_writer

    real = bag_writer.image_message

    def depth(ts, frame, stamp, encoding):
        message = real(ts, frame, stamp, encoding)
        message.encoding = "32FC1"
        return message

    monkeypatch.setattr(bag_writer, "image_message", depth)
    frames = [np.zeros((240, 320), np.uint8)] * 2
    bag = write_bag(tmp_path / "deep.bag", {"/depth": (frames, [BASE_NS, BASE_NS + STEP_NS])})
    with pytest.raises(
        LogError, match=r"deep.bag topic /depth message 0: image encoding '32FC1' is not read"
    ):
        ros_bags.read_bag(bag)


def _raw(encoding: str, pixels: np.ndarray, bigendian: int = 0):
    """A sensor_msgs/Image as the bag reader and the node see it: its fields, data as bytes."""
    from types import SimpleNamespace

    height, width = pixels.shape[:2]
    step = pixels.nbytes // height
    return SimpleNamespace(
        encoding=encoding,
        height=height,
        width=width,
        step=step,
        is_bigendian=bigendian,
        data=pixels.tobytes(),
    )


# a raw camera's 2 x 2 Bayer tile, by ROS's name: the colour of each of its four pixels
BAYER_TILES = {
    "bayer_rggb8": ("R", "G", "G", "B"),
    "bayer_bggr8": ("B", "G", "G", "R"),
    "bayer_gbrg8": ("G", "B", "R", "G"),
    "bayer_grbg8": ("G", "R", "B", "G"),
}


@pytest.mark.parametrize("encoding", sorted(BAYER_TILES))
@pytest.mark.parametrize("colour", [(30, 90, 200), (210, 40, 120)], ids=["reddish", "bluish"])
def test_a_bayer_mosaic_is_read_in_its_colours(encoding, colour):
    """A uniform colour (R, G, B) laid out as the sensor's mosaic, each pixel keeping its own
    channel, is demosaiced back to that colour (BGR, as OpenCV holds it) away from the edges."""
    red, green, blue = colour
    value = {"R": red, "G": green, "B": blue}
    tile = np.array([value[c] for c in BAYER_TILES[encoding]], np.uint8).reshape(2, 2)
    mosaic = np.tile(tile, (8, 8))  # 16 x 16 pixels
    image = ros_bags.image_of_message(_raw(encoding, mosaic), "sensor_msgs/msg/Image", "cam")
    assert image.shape == (16, 16, 3)
    np.testing.assert_array_equal(image[3:-3, 3:-3].reshape(-1, 3), [[blue, green, red]] * 100)


def test_yuv_422_and_16_bit_grey_are_read_by_their_byte_order():
    """ROS's yuv422 is UYVY (U Y0 V Y1), yuv422_yuy2 is YUYV; with no colour (U = V = 128)
    a luma Y of video range is grey (Y - 16) * 255 / 219: 98 for Y = 100 and 235 for Y = 218.
    mono16 keeps its high byte, read in the order is_bigendian says."""
    uyvy = np.array([128, 100, 128, 218] * 8, np.uint8).reshape(2, 8, 2)  # 2 rows of 8 pixels
    yuyv = np.array([100, 128, 218, 128] * 8, np.uint8).reshape(2, 8, 2)
    for encoding, pixels in (("yuv422", uyvy), ("uyvy", uyvy), ("yuv422_yuy2", yuyv), ("yuyv", yuyv)):
        image = ros_bags.image_of_message(_raw(encoding, pixels), "sensor_msgs/msg/Image", "cam")
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        expected = np.tile([round(84 * 255 / 219), round(202 * 255 / 219)], (2, 4))
        np.testing.assert_allclose(grey, expected, atol=1)
    pairs = np.array([0x12, 0x34, 0xAB, 0xCD], np.uint8).reshape(1, 2, 2)  # two pixels of two bytes
    little = ros_bags.image_of_message(_raw("mono16", pairs, 0), "sensor_msgs/msg/Image", "cam")
    big = ros_bags.image_of_message(_raw("mono16", pairs, 1), "sensor_msgs/msg/Image", "cam")
    np.testing.assert_array_equal(little, [[0x34, 0xCD]])  # 0x3412 and 0xCDAB
    np.testing.assert_array_equal(big, [[0x12, 0xAB]])  # 0x1234 and 0xABCD
    assert little.dtype == big.dtype == np.uint8
    odd = np.array([128, 100, 128, 218, 128, 100], np.uint8).reshape(1, 3, 2)  # 3 pixels: half a pair
    with pytest.raises(LogError, match=r"^cam: a yuv422 image of odd width 3 \(its pixels come in pairs\)$"):
        ros_bags.image_of_message(_raw("yuv422", odd), "sensor_msgs/msg/Image", "cam")


def test_bags_without_rosbags_installed_say_which_extra(tmp_path, monkeypatch, recording):
    import sys

    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)  # import fails as if absent
    with pytest.raises(
        LogError, match=r"run.bag: reading ROS bags needs rosbags: pip install 'diva-rl\[ros\]'"
    ):
        read_trajectories([recording["bags"]["ros1"]])


# --------------------------------------------------------------------------------------------
# Minari
# --------------------------------------------------------------------------------------------
def test_minari_export_round_trips_and_holds_the_env_quantities(recording, minari_root):
    from diva.sources.trajectory import Trajectory

    first = recording["trajs"][0]  # and a copy in which the leader leaves the view and comes back
    visible = np.array([1, 1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 0, 1, 1, 1, 0], dtype=bool)
    blinking = Trajectory(first.frames, first.actions, first.times, {**first.truth, "visible": visible})
    trajs = [*recording["trajs"][1:], blinking]
    path = minari_datasets.export_dataset(trajs, "diva/naive-v0")
    assert path == minari_root / "diva" / "naive-v0"
    back = minari_datasets.read_dataset("diva/naive-v0")
    for a, b in zip(trajs, back, strict=True):
        assert np.array_equal(a.frames, b.frames) and np.array_equal(a.actions, b.actions)
        assert np.array_equal(a.times, b.times)
        assert a.truth.keys() == b.truth.keys()
        for key in a.truth:
            assert np.array_equal(a.truth[key], b.truth[key], equal_nan=True), key
        assert {k: v for k, v in b.meta.items() if k != "origin"} == a.meta
    dataset = minari.load_dataset("diva/naive-v0")  # Minari's own reader
    assert dataset.total_episodes == 3 and dataset.total_steps == sum(len(t) - 1 for t in trajs)
    assert dataset.observation_space.shape == (240, 320, 1) and dataset.action_space.n == len(Action)
    episode = list(dataset.iterate_episodes())[-1]
    assert episode.observations.shape == (16, 240, 320, 1) and episode.actions.shape == (15,)
    assert list(episode.rewards) == [1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 0, 1, 1, 1, 0]  # visible after each step
    lost = [0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0]  # the env's rule: 3 unseen frames in a row
    assert list(episode.infos["lost"]) == [bool(x) for x in lost]
    assert list(episode.terminations) == [bool(x) for x in lost[1:]]  # the step into a lost frame
    assert episode.truncations[-1] and not episode.truncations[:-1].any()
    first = next(dataset.iterate_episodes())  # the leader always in view: no termination
    assert not first.terminations.any() and first.truncations[-1]


def test_minari_export_refuses_an_existing_id_and_leaves_nothing_when_it_fails(
    recording, minari_root, monkeypatch
):
    trajs = recording["trajs"]
    minari_datasets.export_dataset(trajs[:1], "diva/naive-v0")
    with pytest.raises(LogError, match="exists"):
        minari_datasets.export_dataset(trajs, "diva/naive-v0")
    minari_datasets.export_dataset(trajs, "diva/naive-v0", overwrite=True)
    assert len(minari_datasets.read_dataset("diva/naive-v0")) == 3

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(minari, "create_dataset_from_buffers", broken)
    with pytest.raises(OSError, match="disk full"):
        minari_datasets.export_dataset(trajs[:1], "diva/naive-v0", overwrite=True)
    assert len(minari_datasets.read_dataset("diva/naive-v0")) == 3  # the old dataset stands
    assert sorted(p.name for p in minari_root.iterdir()) == ["diva"]  # no staging debris
    with pytest.raises(LogError, match="must look like 'namespace/name-v0'"):
        minari_datasets.export_dataset(trajs, "no version")


def test_foreign_minari_datasets_read_as_naive_runs_and_bad_ones_are_refused(minari_root, capsys):
    import gymnasium as gym
    from minari.data_collector import EpisodeBuffer

    rng = np.random.default_rng(0)

    def make(dataset_id, observations, space):
        steps = len(observations) - 1
        episode = EpisodeBuffer(
            id=0,
            observations=observations,
            actions=np.zeros(steps, dtype=np.int64),
            rewards=[0.0] * steps,
            terminations=[False] * steps,
            truncations=[False] * (steps - 1) + [True],
            infos={},
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            minari.create_dataset_from_buffers(
                dataset_id, [episode], observation_space=space, action_space=gym.spaces.Discrete(2)
            )

    colour = rng.integers(0, 255, (5, 60, 80, 3), dtype=np.uint8)
    make("other/colour-v0", colour, gym.spaces.Box(0, 255, (60, 80, 3), np.uint8))
    with pytest.warns(UserWarning, match="resized"):
        (traj,) = read_trajectories(["other/colour-v0"])
    assert len(traj) == 5 and (traj.actions == 0).all() and traj.truth is None
    make("other/vector-v0", rng.normal(size=(5, 4)).astype(np.float32), gym.spaces.Box(-1, 1, (4,)))
    assert main(["-q", "train", "other/vector-v0", "--out", str(minari_root / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "other/vector-v0 episode 0: observations must be 8-bit images" in err and err.count("\n") == 1
    assert main(["-q", "train", "other/missing-v0", "--out", str(minari_root / "m.npz")]) == 2
    assert "other/missing-v0: no such log folder, video, ROS bag or local Minari dataset" in (
        capsys.readouterr().err
    )


def test_a_minari_dataset_declaring_huge_images_is_refused_before_they_are_read(minari_root, capsys):
    import gymnasium as gym
    import h5py
    from minari.data_collector import EpisodeBuffer

    episode = EpisodeBuffer(
        id=0,
        observations=np.zeros((5, 60, 80, 3), np.uint8),
        actions=np.zeros(4, dtype=np.int64),
        rewards=[0.0] * 4,
        terminations=[False] * 4,
        truncations=[False] * 3 + [True],
        infos={},
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            "other/huge-v0",
            [episode],
            observation_space=gym.spaces.Box(0, 255, (60, 80, 3), np.uint8),
            action_space=gym.spaces.Discrete(2),
        )
    with h5py.File(minari_root / "other" / "huge-v0" / "data" / "main_data.hdf5", "a") as file:
        del file["episode_0"]["observations"]  # in its place 12 colour images of 8192 x 8192, never written:
        file["episode_0"].create_dataset(  # a file of a few kB that would decode into 2.4 GB
            "observations",
            shape=(12, 8192, 8192, 3),
            dtype=np.uint8,
            chunks=(1, 1024, 1024, 3),
            compression="gzip",
        )
    assert main(["-q", "train", "other/huge-v0", "--out", str(minari_root / "m.npz")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert (
        len(error) == 1 and "other/huge-v0 episode_0: observations of shape (12, 8192, 8192, 3)" in error[0]
    )


def test_an_empty_minari_dataset_is_a_one_line_error(minari_root, capsys):
    import gymnasium as gym

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            "other/empty-v0",
            [],
            observation_space=gym.spaces.Box(0, 255, (240, 320, 1), np.uint8),
            action_space=gym.spaces.Discrete(4),
        )
    assert main(["-q", "train", "other/empty-v0", "--out", str(minari_root / "m.npz")]) == 2
    assert (
        capsys.readouterr().err == "diva train: error: other/empty-v0: the Minari dataset holds no episodes\n"
    )


def test_record_writes_a_minari_dataset_too(tmp_path, minari_root, capsys):
    args = ["-q", "record", "--out", str(tmp_path / "logs"), "--trajectories", "1", "--steps", "4"]
    assert main([*args, "--minari", "diva/recorded-v0"]) == 0
    assert "as Minari dataset diva/recorded-v0" in capsys.readouterr().out
    assert _same_frames(read_trajectories(["diva/recorded-v0"]), read_trajectories([tmp_path / "logs"]))
    description = json.loads(minari.load_dataset("diva/recorded-v0").storage.metadata["description"])
    assert sorted(t["protocol"] for t in description["trajectories"]) == ["go_ahead", "speed_mismatch"]


def test_export_video_writes_one_run_losslessly_and_refuses_the_rest(recording, tmp_path, capsys):
    folder = recording["root"] / "folder"
    video = recording["videos"][0]
    (traj,) = read_trajectories([video])
    assert np.array_equal(traj.frames, recording["trajs"][0].frames)
    cap = cv2.VideoCapture(str(video))
    assert cap.get(cv2.CAP_PROP_FPS) == 2.0  # the control rate
    cap.release()
    cases = [
        (
            ["export", str(folder), "--video", str(tmp_path / "all.mkv")],
            "--video writes one run; the logs hold 3",
        ),
        (["export", str(folder / "traj_000"), "--video", str(tmp_path / "a.mp4")], "not '.mp4'"),
        (["export", str(folder)], "give --minari ID, --video FILE or both"),
    ]
    for args, message in cases:
        assert main(["-q", *args]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "all.mkv").exists() and not (tmp_path / "a.mp4").exists()


# --------------------------------------------------------------------------------------------
# every source at the control rate, frames of any shape
# --------------------------------------------------------------------------------------------
def _held(frames, seconds: np.ndarray) -> list:
    """A camera's view at each time of ``seconds`` when it shows control frame k from 0.5 k -
    0.25 s to 0.5 k + 0.25 s: whatever the frame rate, the frame at or just before each
    control time (0.5 k) shows frame k."""
    return [frames[int(k)] for k in np.rint(2 * seconds).astype(int)]


def test_one_run_at_any_frame_rate_gives_the_same_steps_and_model(recording, tmp_path, capsys):
    """A 25 fps and a 10 fps video, an image folder with its times at 20 Hz, a 30 Hz bag and
    the 2 Hz log folder of one run: the same frames at the control rate, the same model."""
    run = sorted((recording["root"] / "folder").glob("traj_*"))[0]
    frames = read_trajectories([run])[0].frames
    last = 0.5 * (len(frames) - 1)
    sources = {"log folder": run}
    for fps in (25, 10):
        seconds = np.arange(int(np.ceil(last * fps)) + 1) / fps
        sources[f"{fps} fps video"] = tmp_path / f"run{fps}.mkv"
        writer = cv2.VideoWriter(
            str(sources[f"{fps} fps video"]), cv2.VideoWriter_fourcc(*"FFV1"), fps, (320, 240), False
        )
        for frame in _held(frames, seconds):
            writer.write(frame)
        writer.release()
    seconds = np.arange(int(last * 20) + 1) / 20
    seconds[1:-1] += 0.002 * np.sin(np.arange(1, len(seconds) - 1))  # a jittery clock, ends exact
    images = tmp_path / "images"
    images.mkdir()
    for i, frame in enumerate(_held(frames, seconds)):
        cv2.imwrite(str(images / f"img{i}.png"), frame)
    (images / "steps.csv").write_text("time_s\n" + "".join(f"{float(t)!r}\n" for t in 100.0 + seconds))
    sources["20 Hz image folder"] = images
    stamps = np.arange(int(last * 30) + 1) / 30
    sources["30 Hz bag"] = write_bag(
        tmp_path / "run30.bag",
        {"/cam": (_held(frames, stamps), [BASE_NS + int(round(s * 1e9)) for s in stamps])},
    )
    weights = {}
    for name, source in sources.items():
        (traj,) = read_trajectories([source])
        assert np.array_equal(traj.frames, frames), name
        assert np.allclose(traj.times - traj.times[0], 0.5 * np.arange(len(frames))), name
        assert main(["train", str(source), "--out", str(tmp_path / "m.npz")]) == 0, name
        err = capsys.readouterr().err
        assert f"-> {len(frames)} steps at 2 Hz" in err, (name, err)
        weights[name] = ValueModel.load(tmp_path / "m.npz").weights
    for name, w in weights.items():
        assert np.array_equal(w, weights["log folder"]), name
    assert "frames at 25 fps -> 16 steps" in describe(sources["25 fps video"])


def describe(source) -> str:
    from diva.cli.common import describe_source

    return describe_source(str(source), read_trajectories([source]), 2.0)


def test_an_image_folder_without_times_takes_fps_or_one_image_a_step(tmp_path):
    from diva.sources.read import SourceOptions

    folder = tmp_path / "images"
    folder.mkdir()
    for i in range(20):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((240, 320), i, np.uint8))
    with pytest.warns(
        UserWarning, match=r"no steps.csv and no --fps: each image is taken as one control step"
    ):
        (plain,) = read_trajectories([folder])  # said: a 30 fps folder would be read 15 times too slow
    assert [int(f[0, 0]) for f in plain.frames] == list(range(20)) and plain.times[1] == 0.5
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # with --fps, nothing to say
        (at_10,) = read_trajectories([folder], options=SourceOptions(fps=10.0))  # 2 s of images
    assert [int(f[0, 0]) for f in at_10.frames] == [0, 5, 10, 15]


def test_frames_of_another_shape_are_cropped_or_padded_not_squashed(tmp_path):
    from diva.sources.read import SourceOptions

    rng = np.random.default_rng(1)
    wide = rng.integers(0, 256, (272, 640), dtype=np.uint8)  # 640x272: 2.35:1
    folder = tmp_path / "wide"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), wide)
    cv2.imwrite(str(folder / "1.png"), wide)
    with pytest.warns(UserWarning, match=r"640x272 centre-cropped to 363x272 \(4:3\) and resized to 320x240"):
        (cropped,) = read_trajectories([folder])
    # by hand: 272 rows give 362.7 columns of 4:3; keep 363 about the centre (139 .. 501)
    expected = cv2.resize(wide[:, 138:501], (320, 240), interpolation=cv2.INTER_AREA)
    assert np.array_equal(cropped.frames[0], expected)
    with pytest.warns(UserWarning, match=r"640x272 padded to 640x480 \(4:3\)"):
        (padded,) = read_trajectories([folder], options=SourceOptions(fit="pad"))
    by_hand = np.vstack([np.repeat(wide[:1], 104, axis=0), wide, np.repeat(wide[-1:], 104, axis=0)])
    assert np.array_equal(padded.frames[0], cv2.resize(by_hand, (320, 240), interpolation=cv2.INTER_AREA))
    tall = rng.integers(0, 256, (480, 300), dtype=np.uint8)
    cv2.imwrite(str(folder / "0.png"), tall)
    cv2.imwrite(str(folder / "1.png"), tall)
    with pytest.warns(UserWarning, match=r"300x480 centre-cropped to 300x225"):
        (narrow,) = read_trajectories([folder])
    assert np.array_equal(
        narrow.frames[0], cv2.resize(tall[127:352], (320, 240), interpolation=cv2.INTER_AREA)
    )


@pytest.mark.parametrize("name", ["f%d.png", "clip%03d.mp4"])
def test_a_file_name_opencv_reads_as_an_image_sequence_is_refused_naming_it(tmp_path, capsys, name):
    # OpenCV opens "f%d.png" as the sequence f0.png, f1.png, ...: these three frames would be
    # trained on in place of the file given; the command must refuse it in one line, exit 2
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{name.split('%')[0]}{i:03d}.png"), np.full((240, 320), 60 * i, np.uint8))
        cv2.imwrite(str(tmp_path / f"{name.split('%')[0]}{i}.png"), np.full((240, 320), 60 * i, np.uint8))
    given = tmp_path / name
    given.write_bytes((tmp_path / "f0.png").read_bytes() if name.endswith(".png") else b"not a video")
    with pytest.raises(LogError, match="image-sequence pattern"):
        read_trajectories([given])
    other = tmp_path / "other"
    record_logs(other, 2, 4, 0, protocol="go_ahead")
    assert main(["-q", "train", str(other), str(given), "--out", str(tmp_path / "m.npz")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and f"{given}: OpenCV reads" in error[0] and "rename the file" in error[0]
    assert not (tmp_path / "m.npz").exists()


def test_a_bag_message_that_does_not_hold_its_type_is_refused_naming_it(tmp_path, capsys):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from tests.bag_writer import image_message

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    msgtype = "sensor_msgs/msg/Image"
    with Writer(tmp_path / "bag", version=9) as writer:
        connection = writer.add_connection("/camera/image_raw", msgtype, typestore=typestore)
        for i in range(6):
            raw = typestore.serialize_cdr(
                image_message(typestore, np.zeros((240, 320), np.uint8), i * 10**9, "mono8"), msgtype
            )
            writer.write(connection, i * 10**9 + 1, raw[:40] if i == 3 else raw)  # message 3 cut short
    with pytest.raises(
        LogError, match=r"topic /camera/image_raw message 3: not a readable sensor_msgs/msg/Image"
    ):
        ros_bags.read_bag(tmp_path / "bag")
    assert main(["-q", "train", str(tmp_path / "bag"), "--out", str(tmp_path / "m.npz")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "message 3: not a readable sensor_msgs/msg/Image" in error[0]


def test_a_damaged_ros1_bag_reads_or_is_refused_in_one_line_wherever_it_is_damaged(tmp_path):
    frames = [np.full((240, 320), 10 * k, np.uint8) for k in range(6)]
    bag = write_bag(tmp_path / "good.bag", {"/cam": (frames, [(k + 1) * 10**9 for k in range(6)])})
    data = bag.read_bytes()
    rng = np.random.default_rng(0)
    refused = 0
    # the records around the frames (the bag's header, its chunk, index and connection
    # records at the end) and a few places inside the frames' data
    head = rng.choice(4096, 20, replace=False)
    tail = len(data) - 4 - rng.choice(4096, 30, replace=False)
    middle = rng.choice(len(data) - 4, 5, replace=False)
    for offset in sorted({*head, *tail, *middle}):
        damaged = tmp_path / f"damaged_{offset}.bag"
        damaged.write_bytes(data[:offset] + b"\xff\xff\xff\x7f" + data[offset + 4 :])
        try:
            ros_bags.read_bag(damaged)
        except LogError as exc:  # any other exception fails the test: a traceback for the user
            refused += 1
            assert str(damaged) in str(exc) and "\n" not in str(exc)
    assert refused > 0  # the damage was seen somewhere: the check compares something


def test_an_image_folder_decodes_only_the_images_its_control_steps_take(tmp_path):
    # 30 images a second for 2 s: at 2 Hz the control times 0, 0.5, 1.0, 1.5 s take images
    # 0, 15, 30 and 45 (the latest at or before each); every other file is no image at all,
    # so that decoding it would fail
    taken = {0: 10, 15: 80, 30: 150, 45: 220}
    for i in range(60):
        path = tmp_path / f"frame_{i:03d}.png"
        if i in taken:
            cv2.imwrite(str(path), np.full((240, 320), taken[i], np.uint8))
        else:
            path.write_bytes(b"not an image")
    (tmp_path / "steps.csv").write_text("time_s\n" + "".join(f"{i / 30}\n" for i in range(60)))
    (trajectory,) = read_trajectories([tmp_path])
    assert [int(f[0, 0]) for f in trajectory.frames] == [10, 80, 150, 220]
    np.testing.assert_allclose(trajectory.times, [0.0, 0.5, 1.0, 1.5])
    assert trajectory.meta["source_frames"] == 60 and trajectory.meta["source_fps"] == pytest.approx(30.0)


def test_a_long_video_is_bounded_by_its_control_steps_not_its_frames():
    """An audit's 56-minute video at 30 fps (100,500 frames) was refused although at 2 Hz
    it is 6,700 steps: the bound on a trajectory is its control steps; frames read only
    for their times have a bound of their own."""
    from diva.sources.trajectory import MAX_CONTROL_STEPS, MAX_SOURCE_FRAMES, LogError, control_picks

    period = 500_000_000  # 2 Hz
    stamps = np.arange(150_000, dtype=np.int64) * 33_333_333  # 30 fps, 83 minutes
    times, picks = control_picks(stamps, period, "long.mp4")
    steps = int(stamps[-1]) // period + 1  # by hand: every 0.5 s from the first frame to the last
    assert len(times) == len(picks) == steps == 10_000
    k = 1234  # the latest frame at or before 617 s: frame floor(617 / (1/30 s)) = 18510
    assert times[k] == k * period and picks[k] == int(k * period // 33_333_333)
    slow = np.arange(MAX_CONTROL_STEPS + 1, dtype=np.int64) * 1_000_000_000  # 1 Hz: each frame a step
    with pytest.raises(LogError, match="100,001 frames, each a control step .*at most 100,000"):
        control_picks(slow, period, "slow.mp4")
    with pytest.raises(LogError, match="a source holds at most 10,000,000"):
        control_picks(np.arange(MAX_SOURCE_FRAMES + 1, dtype=np.int64), period, "huge.mp4")


def test_the_source_line_says_when_every_frame_is_a_step_and_counts_in_english():
    """An audit's 30 fps video at --rate 1000 was "240 steps at 1000 Hz": its frames come
    slower, so each is a step; and one run of one frame is not "1 runs, 1 frames"."""
    from diva.cli.common import describe_source
    from diva.sources.trajectory import Trajectory

    def run(steps: int, meta: dict) -> Trajectory:
        return Trajectory(np.zeros((steps, 240, 320), np.uint8), np.zeros(steps, int), meta=meta)

    video = {"source_frames": 240, "source_fps": 30.0}
    every = describe_source("v.mp4", [run(240, video)], 1000.0)
    assert (
        every
        == "v.mp4: 1 run, 240 frames at 30 fps -> 240 steps, one a frame (they come slower than 1000 Hz)"
    )
    assert (
        describe_source("v.mp4", [run(16, video)], 2.0)
        == "v.mp4: 1 run, 240 frames at 30 fps -> 16 steps at 2 Hz"
    )
    one = describe_source("f", [run(1, {})], 2.0)
    assert one == "f: 1 run, 1 frame with no times (one a control step) -> 1 step at 2 Hz"
