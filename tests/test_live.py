"""diva live: a trained controller deciding on a video, a camera or a stream at 2 Hz."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import cv2
import gymnasium as gym
import numpy as np
import pytest

from diva.cli import main
from diva.method.controller import DivaController
from diva.method.model import ValueModel
from diva.robot.live import StreamError, run_live
from diva.sources.read import read_trajectory


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    root = tmp_path_factory.mktemp("live")
    args = ["record", "--out", str(root / "logs"), "--trajectories", "2", "--steps", "16"]
    assert main(["-q", *args]) == 0
    assert main(["-q", "train", str(root / "logs"), "--out", str(root / "model.npz")]) == 0
    return root / "model.npz"


@pytest.fixture(scope="module")
def camera_frames():
    """300 frames of the follower's camera (the leader moving in and out of view)."""
    env = gym.make("diva_gym:DiVAFollow-v0", max_episode_steps=100)
    frames, seed = [], 0
    obs, _ = env.reset(seed=seed)
    while len(frames) < 300:
        frames.append(obs[:, :, 0])
        action = (len(frames) // 7) % 3  # blocks of AHEAD, RIGHT, LEFT
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            seed += 1
            obs, _ = env.reset(seed=seed)
    env.close()
    return np.stack(frames)


def write_video(path, frames, fps):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (320, 240), isColor=False)
    for frame in frames:
        writer.write(frame)
    writer.release()
    return path


def expected_decisions(model_path, frames):
    controller = DivaController(ValueModel.load(model_path))
    out = []
    for frame in frames:
        action = controller.act(frame)
        out.append((action.name, [float(v) for v in controller.last_values]))
    return out


@pytest.mark.parametrize("fps", [10.0, 25.0])
def test_a_30_second_video_gives_one_decision_per_half_second(model, camera_frames, tmp_path, capsys, fps):
    frames = (
        camera_frames if fps == 10.0 else np.concatenate([camera_frames, camera_frames, camera_frames[:150]])
    )
    assert len(frames) / fps == 30.0
    video = write_video(tmp_path / "run.mkv", frames, fps)
    assert main(["-q", "live", "--model", str(model), "--source", str(video)]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert len(lines) == 60 and [d["t"] for d in lines] == list(range(60))
    # the frame of control time k/2 s is the first one at or after it: index ceil(k * fps / 2)
    picked = [int(np.ceil(k * fps / 2 - 1e-9)) for k in range(60)]
    assert [d["time_s"] for d in lines] == pytest.approx([i / fps for i in picked])
    expected = expected_decisions(model, frames[picked])
    assert [d["action"] for d in lines] == [name for name, _ in expected]
    for line, (_, values) in zip(lines, expected, strict=True):
        assert list(line["values"].values()) == pytest.approx(values, rel=1e-12)
    assert len({d["action"] for d in lines}) > 1  # the frames make it turn, not only go ahead
    assert "end of stream after 60 decisions" in captured.err


def test_a_camera_of_another_size_is_said_once_and_fitted_on_every_frame(
    model, camera_frames, tmp_path, capsys
):
    # 16:9 frames, 640 x 360: the 4:3 lab view scaled to 480 x 360 between two grey bands
    wide = np.full((40, 360, 640), 128, np.uint8)
    wide[:, :, 80:560] = [
        cv2.resize(f, (480, 360), interpolation=cv2.INTER_LINEAR) for f in camera_frames[:40]
    ]
    path = tmp_path / "wide.mkv"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (640, 360), isColor=False)
    for frame in wide:
        writer.write(frame)
    writer.release()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["-q", "live", "--model", str(model), "--source", str(path)]) == 0
    said = [str(w.message) for w in caught if "fitted alike" in str(w.message)]
    assert len(said) == 1 and said[0].startswith("frame 0: 640x360 ") and "resized to 320x240" in said[0], (
        said
    )
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 8  # 4 s at 2 Hz: every frame decided on, fitted, and one warning


def test_record_writes_what_it_saw_as_a_log(model, camera_frames, tmp_path, capsys):
    video = write_video(tmp_path / "run.mkv", camera_frames[:40], 10.0)
    record = tmp_path / "seen"
    assert main(["-q", "live", "--model", str(model), "--source", str(video), "--record", str(record)]) == 0
    actions = [json.loads(line)["action"] for line in capsys.readouterr().out.splitlines()]
    log = read_trajectory(record)
    assert np.array_equal(log.frames, camera_frames[:40:5])
    assert [int(a) for a in log.actions] == [["AHEAD", "RIGHT", "LEFT", "STOP"].index(a) for a in actions]
    assert np.allclose(log.times, np.arange(8) * 0.5) and log.meta["recorded_by"] == "diva live"
    again = ["-q", "train", str(record), "--paper", "--C", "0.001", "--out", str(tmp_path / "again.npz")]
    assert main(again) == 0  # training data (one run: the selection needs two, so the paper's)
    assert main(["-q", "live", "--model", str(model), "--source", str(video), "--record", str(record)]) == 2
    assert "--record" in capsys.readouterr().err


def test_a_video_cut_mid_stream_stops_with_what_it_decided(model, camera_frames, tmp_path, capsys):
    video = write_video(tmp_path / "cut.avi", camera_frames, 10.0)
    with open(video, "r+b") as f:
        f.truncate(os.path.getsize(video) // 2)  # the header still declares 300 frames
    record = tmp_path / "seen"
    assert main(["-q", "live", "--model", str(model), "--source", str(video), "--record", str(record)]) == 2
    captured = capsys.readouterr()
    decided = len(captured.out.splitlines())
    assert 10 < decided < 40
    error = captured.err.strip().splitlines()
    assert len(error) == 1 and error[0].startswith(f"diva live: error: {video}: the stream failed after ")
    assert f"of its 300; {decided} decision(s) made, recorded in {record}" in error[0]
    assert len(read_trajectory(record)) == decided


class _Camera:
    """A camera that gives ``frames`` then fails, as an unplugged one does."""

    def __init__(self, frames):
        self.frames, self.i = list(frames), 0

    def read(self):
        if self.i == len(self.frames):
            return False, None
        self.i += 1
        return True, cv2.cvtColor(self.frames[self.i - 1], cv2.COLOR_GRAY2BGR)

    def get(self, prop):
        return 0.0

    def release(self):
        self.released = True


def test_a_camera_that_stops_giving_frames_is_a_stream_error(model, camera_frames, tmp_path):
    camera, decisions = _Camera(camera_frames[:5]), []
    controller = DivaController(ValueModel.load(model))
    with pytest.raises(StreamError, match="the stream failed after 5 frame"):
        run_live(controller, camera, False, decisions.append, record=tmp_path / "seen")
    assert camera.released and len(decisions) >= 1  # wall-clock time: at least the first frame
    assert len(read_trajectory(tmp_path / "seen")) == len(decisions)
    assert run_live(controller, _Camera(camera_frames[:5]), False, decisions.append, max_steps=1) == 1


def test_unreadable_sources_are_one_line_errors(model, tmp_path, capsys):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video" * 100)
    for source, what in ((str(junk), "video file"), ("rtsp://127.0.0.1:1/none", "stream")):
        assert main(["-q", "live", "--model", str(model), "--source", source]) == 2
        err = capsys.readouterr().err
        assert (
            err
            == f"diva live: error: {source}: the {what} cannot be opened (not a video OpenCV can decode?)\n"
        )
    missing = tmp_path / "nonexist.mp4"  # a typo: said at once, not "cannot be opened"
    assert main(["-q", "live", "--model", str(model), "--source", str(missing)]) == 2
    assert capsys.readouterr().err == (
        f"diva live: error: {missing}: no such file (nor a camera index such as 0, nor a URL)\n"
    )
    if os.path.exists("/dev/null"):  # a character device is a camera's kind of path (/dev/video0)
        assert main(["-q", "live", "--model", str(model), "--source", "/dev/null"]) == 2
        assert "/dev/null: the camera cannot be opened" in capsys.readouterr().err


def test_ctrl_c_stops_cleanly_and_keeps_the_record(model, camera_frames, tmp_path):
    video = write_video(tmp_path / "run.mkv", camera_frames, 10.0)
    record = tmp_path / "seen"
    command = [sys.executable, "-m", "diva", "-q", "live", "--model", str(model), "--source", str(video)]
    process = subprocess.Popen(
        [*command, "--realtime", "--record", str(record)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell without job control starts background jobs with SIGINT ignored, and Python
        # then never raises KeyboardInterrupt: give the child the default Ctrl-C whatever
        # way the test suite was started
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    lines = [process.stdout.readline() for _ in range(3)]  # three decisions: 1 s of video time
    time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert "stopped by Ctrl-C" in err and "Traceback" not in err
    decided = len(lines) + len(out.splitlines())
    assert 3 <= decided < 60
    assert len(read_trajectory(record)) == decided


def test_frames_without_texture_are_blind_decisions_and_the_lab_gives_none(
    model, camera_frames, tmp_path, capsys
):
    flat = write_video(tmp_path / "flat.mkv", np.full((40, 240, 320), 90, np.uint8), 10.0)
    with pytest.warns(UserWarning, match="8 of 8 decisions were blind"):
        assert main(["-q", "live", "--model", str(model), "--source", str(flat)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 8 and all(d["blind"] for d in lines) and {d["action"] for d in lines} == {"AHEAD"}
    assert len({v for d in lines for v in d["values"].values()}) == 1  # one value for every action
    lab = write_video(tmp_path / "lab.mkv", camera_frames[:40], 10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning at all
        assert main(["-q", "live", "--model", str(model), "--source", str(lab)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == 8 and not any(d["blind"] for d in lines)


def test_replay_marks_blind_frames_in_its_csv(model, camera_frames, tmp_path, capsys):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, frame in enumerate([camera_frames[0], np.full((240, 320), 90, np.uint8), camera_frames[1]]):
        cv2.imwrite(str(folder / f"{i}.png"), frame)
    with pytest.warns(UserWarning, match="1 of 3 decisions were blind"):
        assert (
            main(["-q", "replay", str(folder), "--model", str(model), "--out", str(tmp_path / "r.csv")]) == 0
        )
    import csv

    rows = list(csv.DictReader((tmp_path / "r.csv").open()))
    assert [r["blind"] for r in rows] == ["0", "1", "0"]


def test_a_video_file_named_as_an_image_sequence_is_refused_before_it_opens(
    model, camera_frames, tmp_path, capsys
):
    for i in range(3):  # what OpenCV would read for "f%d.png" in place of the file
        cv2.imwrite(str(tmp_path / f"f{i}.png"), camera_frames[i])
    given = tmp_path / "f%d.png"
    given.write_bytes((tmp_path / "f0.png").read_bytes())
    assert main(["-q", "live", "--model", str(model), "--source", str(given)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""  # no decision was made on the other files
    error = captured.err.strip().splitlines()
    assert len(error) == 1 and f"{given}: OpenCV reads '%d' in a file name" in error[0]


def test_the_model_keeps_its_training_rate_and_live_decides_at_it(model, camera_frames, tmp_path, capsys):
    """A model trained at 5 Hz (on 10 fps video) decides at 5 Hz unless told otherwise: 30 s
    of video give 150 decisions, not the default 2 Hz's 60; another --rate is warned of."""
    video = write_video(tmp_path / "run.mkv", camera_frames, 10.0)  # 30 s
    fast = tmp_path / "fast.npz"
    assert main(["-q", "train", str(video), "--rate", "5", "--out", str(fast)]) == 0
    assert json.loads(fast.with_suffix(".json").read_text())["notes"]["control_rate_hz"] == 5.0
    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["-q", "live", "--model", str(fast), "--source", str(video)]) == 0
        assert main(["-q", "live", "--model", str(fast), "--source", str(video), "--rate", "5"]) == 0
        assert [str(w.message) for w in caught if "--rate" in str(w.message)] == []
        assert main(["-q", "live", "--model", str(fast), "--source", str(video), "--rate", "2"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 150 + 150 + 60
    (said,) = [str(w.message) for w in caught if "--rate" in str(w.message)]
    assert said.startswith("--rate 2 Hz: the model was trained on steps at 5 Hz")
    # the module's model was trained on 2 Hz log folders at the default rate
    assert json.loads(model.with_suffix(".json").read_text())["notes"]["control_rate_hz"] == 2.0
    # log folders at 2 Hz read at --rate 5 keep their frames, one a step: 2 Hz steps
    slow = tmp_path / "slow.npz"
    assert main(["-q", "train", str(model.parent / "logs"), "--rate", "5", "--out", str(slow)]) == 0
    assert json.loads(slow.with_suffix(".json").read_text())["notes"]["control_rate_hz"] == 2.0


def test_a_model_that_records_no_rate_decides_at_two_hertz(model, camera_frames, tmp_path, capsys):
    """Models written before their notes kept the rate (or notes edited by hand) keep the
    default 2 Hz."""
    old = ValueModel.load(model)
    path = old.save(tmp_path / "old.npz", notes={"method": "diva"})
    video = write_video(tmp_path / "run.mkv", camera_frames, 10.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["-q", "live", "--model", str(path), "--source", str(video)]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 60 and caught == []


def test_a_model_trained_on_frames_slower_than_the_rate_keeps_their_rate():
    """A 1 fps video at --rate 2 is one frame a step, 1 s apart: the model's rate is 1 Hz."""
    from diva.cli.train import step_rate
    from diva.sources.trajectory import Trajectory

    def run(times):
        return Trajectory(
            np.zeros((len(times), 240, 320), np.uint8), np.zeros(len(times), int), np.array(times)
        )

    assert step_rate([run([0.0, 1.0, 2.0, 3.0]), run([0.0, 1.0])], 2.0) == 1.0
    assert step_rate([run([0.0, 0.5, 1.0])], 2.0) == 2.0  # at the rate: the rate as given
    assert step_rate([run([0.0, 0.52, 1.04])], 2.0) == 2.0  # a clock's jitter is not another rate
    assert step_rate([run([0.0])], 5.0) == 5.0  # no interval to measure


def test_a_video_named_with_digits_is_a_file_not_a_camera(
    model, camera_frames, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    write_video(tmp_path / "0.mkv", camera_frames[:40], 10.0).rename(tmp_path / "0")  # 4 s
    assert main(["-q", "live", "--model", str(model), "--source", "0"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 8


def test_max_steps_is_said_as_the_reason_to_stop_not_the_end_of_the_stream(
    model, camera_frames, tmp_path, capsys
):
    """A 30 s video stopped by --max-steps 5: five decisions, and the line says why it
    stopped (an "end of stream" would read as a camera that died)."""
    video = write_video(tmp_path / "run.mkv", camera_frames, 10.0)
    assert main(["-q", "live", "--model", str(model), "--source", str(video), "--max-steps", "5"]) == 0
    captured = capsys.readouterr()
    assert len(captured.out.splitlines()) == 5
    assert captured.err.splitlines()[-1] == f"diva live: {video}: --max-steps reached after 5 decisions"
