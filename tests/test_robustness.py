"""Bad input, faults and concurrency: each finding of the audit, repeated as written, gives a
one-line error (exit 2) or correct data, and no file is lost."""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import struct
import subprocess
import sys
import time
import zlib
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from diva.cli import main
from diva.errors import LogError
from diva.method.model import ModelFileError, ValueModel
from diva.sources.read import read_trajectories


def one_line_error(capsys, *args: str) -> str:
    """Run the command; it must exit 2 with one line on standard error. Returns that line."""
    try:
        status = main(list(args))
    except SystemExit as exc:  # a usage error, refused by the parser
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err, err
    return err


def png_claiming(width: int, height: int) -> bytes:
    """A small PNG whose header claims ``width`` x ``height`` grey pixels."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data))
            + kind
            + data
            + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
        )

    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(b"\0" * 64))
        + chunk(b"IEND", b"")
    )


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust") / "logs"
    assert main(["-q", "record", "--out", str(out), "--trajectories", "2", "--steps", "12"]) == 0
    return out


@pytest.fixture(scope="module")
def model(logs):
    path = logs.parent / "model.npz"
    given = ["--actions", "speed", "--threshold", "60", "--C", "1e-6", "--no-wrap"]
    assert main(["-q", "train", str(logs), *given, "--out", str(path)]) == 0
    return path


# --------------------------------------------------------------------------------------------
# crashes
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("size", [(100_000, 100_000), (20_000, 20_000)])
def test_an_image_whose_header_claims_a_huge_size_is_refused_unread(tmp_path, capsys, model, size):
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), np.zeros((240, 320), np.uint8))
    (folder / "1.png").write_bytes(png_claiming(*size))
    for command in (["train", str(folder)], ["replay", str(folder), "--model", str(model)]):
        err = one_line_error(capsys, "-q", *command, "--out", str(tmp_path / "out.npz"))
        assert f"1.png: the image's header gives {size[0]}x{size[1]} pixels" in err


def _jpeg_after_a_64_kib_segment(width: int, height: int) -> bytes:
    """A 16 x 16 JPEG whose frame header says ``width`` x ``height``, pushed past the first
    64 KiB by an APP1 segment of 65,533 bytes."""
    data = bytearray(cv2.imencode(".jpg", np.zeros((16, 16), np.uint8))[1].tobytes())
    sof = data.find(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", height, width)
    return bytes(data[:2] + b"\xff\xe1\xff\xff" + bytes(65533) + data[2:])


def test_a_jpeg_size_past_the_first_64_kib_is_found_and_bounded_before_decoding():
    from diva.sources.images import decode_image

    with pytest.raises(LogError, match="big.jpg: the image's header gives 20000x20000 pixels"):
        decode_image(_jpeg_after_a_64_kib_segment(20_000, 20_000), "big.jpg")
    assert decode_image(_jpeg_after_a_64_kib_segment(16, 16), "small.jpg").shape == (16, 16)
    no_frame = cv2.imencode(".jpg", np.zeros((16, 16), np.uint8))[1].tobytes()
    no_frame = no_frame.replace(b"\xff\xc0", b"\xff\xfe")  # the frame header made a comment
    with pytest.raises(LogError, match="cut.jpg: a JPEG without a frame header"):
        decode_image(no_frame, "cut.jpg")


@pytest.mark.parametrize("ext", [".png", ".jpg"])
def test_an_image_cut_short_is_named_as_such_without_the_decoders_own_lines(tmp_path, capfd, model, ext):
    rng = np.random.default_rng(7)
    frame = cv2.GaussianBlur(rng.integers(0, 256, (240, 320)).astype(np.uint8), (9, 9), 3)
    whole = cv2.imencode(ext, frame)[1].tobytes()
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / f"0{ext}").write_bytes(whole)
    (folder / f"1{ext}").write_bytes(whole[: len(whole) - 20])  # a copy that did not finish
    capfd.readouterr()
    status = main(["-q", "replay", str(folder), "--model", str(model), "--out", str(tmp_path / "r.csv")])
    kind = {".png": "a PNG cut short (no IEND chunk", ".jpg": "a JPEG cut short (no end-of-image marker"}[ext]
    err = capfd.readouterr().err
    assert status == 2 and err == f"diva replay: error: {folder / f'1{ext}'}: {kind} at its end)\n"
    # whole files decode as they are, a JPEG with a camera's zero padding after its end too
    from diva.sources.images import decode_image

    expected = cv2.imdecode(np.frombuffer(whole, np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(decode_image(whole, "whole"), expected)
    if ext == ".jpg":
        np.testing.assert_array_equal(decode_image(whole + bytes(5000), "padded"), expected)


def test_a_compressed_image_with_no_data_or_a_huge_header_and_a_width_0_image_name_the_message():
    from diva.sources.ros_bags import image_of_message

    with pytest.raises(LogError, match="m 3.*an empty image"):
        image_of_message(SimpleNamespace(data=b"", format="png"), "sensor_msgs/msg/CompressedImage", "m 3")
    with pytest.raises(LogError, match="m 4.*header gives 100000x100000"):
        message = SimpleNamespace(data=png_claiming(100_000, 100_000), format="png")
        image_of_message(message, "sensor_msgs/msg/CompressedImage", "m 4")
    empty = SimpleNamespace(data=b"", encoding="mono8", height=240, width=0, step=0)
    with pytest.raises(LogError, match="m 5: an image of 0x240 pixels"):
        image_of_message(empty, "sensor_msgs/msg/Image", "m 5")


def test_minari_observations_of_two_channels_and_times_out_of_range_are_refused():
    from diva.sources.minari_datasets import _trajectory

    two = SimpleNamespace(observations=np.zeros((3, 240, 320, 2), np.uint8), infos={})
    with pytest.raises(LogError, match="ep 0: observations of 2 channels"):
        _trajectory(two, {}, "ep 0", "crop")
    frames = np.zeros((3, 240, 320, 1), np.uint8)
    for infos, message in (
        ({"time_s": [0.0, 1.0, 0.5]}, "goes back in time at row 2"),
        ({"time_s": [0.0, np.nan, 1.0]}, "column 'time_s' out of range at row 1"),
        ({"distance": [0.5, -1.0, 0.5]}, "column 'distance' out of range at row 1"),
    ):
        with pytest.raises(LogError, match=message):
            _trajectory(SimpleNamespace(observations=frames, infos=infos), {}, "ep 1", "crop")


def test_rates_and_lesions_too_large_are_refused_before_any_allocation(tmp_path, capsys, logs):
    pytest.importorskip("rosbags")
    from diva.sources.ros_bags import read_bag
    from tests.bag_writer import write_bag

    frames = [np.zeros((240, 320), np.uint8)] * 4  # 10 kHz for 0.2 ms, then 2000 s later one more
    stamps = [10**18, 10**18 + 100_000, 10**18 + 200_000, 10**18 + 2000 * 10**9]
    bag = write_bag(tmp_path / "b.bag", {"/cam": (frames, stamps)})
    out = ["--out", str(tmp_path / "m.npz")]
    err = one_line_error(capsys, "-q", "train", str(bag), "--rate", "1e6", *out)
    assert "--rate: must be in [0.001, 1000] Hz, got 1e6" in err
    for tiny in ("1e-300", "1e-12"):  # a period too long for nanoseconds: an overflow before
        err = one_line_error(
            capsys, "-q", "replay", str(logs / "traj_000"), "--model", "m.npz", "--rate", tiny
        )
        assert f"--rate: must be in [0.001, 1000] Hz, got {tiny}" in err
    with pytest.raises(ValueError, match=r"rate must be a number of Hz in \[0.001, 1000\], got 1e-12"):
        read_bag(bag, rate=1e-12)
    with pytest.raises(LogError, match="2000.0 s at 1000 Hz would be 2,000,001 control steps"):
        read_bag(bag, rate=1000.0, gap=3000.0)  # a bound the library keeps too, before any array
    err = one_line_error(capsys, "-q", "train", str(logs), "--noisy", "20000", *out)
    assert "--noisy: must be in [0, 1000], got 20000" in err


# --------------------------------------------------------------------------------------------
# silent acceptance
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda rows: ["t,action,time_s,time_s", *(r + ",0" for r in rows[1:])], "names 'time_s' twice"),
        (lambda rows: [rows[0], rows[1] + ",9", *rows[2:]], "row 0 has 4 fields"),
        (lambda rows: [rows[0], "0,0,1_0", *rows[2:]], "'1_0' is not a number"),
    ],
)
def test_a_steps_csv_with_twice_a_column_ragged_rows_or_underscores_is_refused(tmp_path, logs, edit, message):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(logs / "traj_000", run)
    steps = run / "steps.csv"
    rows = [",".join(line.split(",")[:3]) for line in steps.read_text().splitlines()]
    steps.write_text("\n".join(edit(rows)) + "\n")
    with pytest.raises(LogError, match=message):
        read_trajectories([run])


def test_weights_that_overflow_the_value_are_refused(tmp_path, model):
    loaded = ValueModel.load(model)
    loaded.estimator.coef_ = np.full(4800, 1e308)
    huge = ValueModel(loaded.features, loaded.estimator, loaded.controller)
    huge.save(tmp_path / "huge.npz")
    with pytest.raises(ModelFileError, match="huge.npz: field 'weights' is so large that V overflows"):
        ValueModel.load(tmp_path / "huge.npz")


def test_live_on_a_file_that_decodes_nothing_is_an_error(tmp_path, capsys, model):
    (tmp_path / "frame.png").write_text("not an image")
    err = one_line_error(capsys, "-q", "live", "--model", str(model), "--source", str(tmp_path / "frame.png"))
    assert f"{tmp_path / 'frame.png'}: the stream failed after 0 frame(s)" in err  # names the file


def test_a_c_that_fits_no_value_is_refused(tmp_path, capsys, logs):
    for C in ("1e-320", "1e308"):
        err = one_line_error(capsys, "-q", "train", str(logs), "--C", C, "--out", str(tmp_path / "m.npz"))
        assert f"--C: must be in [1e-12, 1e+12], got {C}" in err


def test_a_path_that_standard_output_cannot_encode_still_exits_0(tmp_path, logs):
    out = os.fsencode(tmp_path) + b"/\xff.npz"
    env = {**os.environ, "PYTHONIOENCODING": "utf-8", "LC_ALL": "C.UTF-8"}
    args = [os.fsencode(sys.executable), b"-m", b"diva", b"-q", b"train", os.fsencode(logs)]
    given = [b"--actions", b"speed", b"--threshold", b"60", b"--C", b"1e-6", b"--no-wrap", b"--out", out]
    done = subprocess.run([*args, *given], env=env, capture_output=True)
    assert done.returncode == 0, done.stderr
    assert os.path.exists(out)


# --------------------------------------------------------------------------------------------
# data lost
# --------------------------------------------------------------------------------------------
def test_a_video_writer_that_writes_nothing_leaves_the_old_video(tmp_path, capsys, logs, monkeypatch):
    target = tmp_path / "run.mkv"
    assert main(["-q", "export", str(logs / "traj_000"), "--video", str(target)]) == 0
    before = target.read_bytes()
    monkeypatch.setattr(cv2.VideoWriter, "write", lambda self, frame: None)  # a full disk
    err = one_line_error(capsys, "-q", "export", str(logs / "traj_001"), "--video", str(target))
    assert "run.mkv" in err and "read back" in err
    assert target.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["run.mkv"]


def test_two_exports_to_one_video_leave_one_whole_run(tmp_path, logs):
    target = tmp_path / "same.mkv"
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "diva", "-q", "export", str(logs / run), "--video", str(target)]
        )
        for run in ("traj_000", "traj_001")
    ]
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    (back,) = read_trajectories([target])
    runs = [t.frames for t in read_trajectories([logs / "traj_000", logs / "traj_001"])]
    assert any(np.array_equal(back.frames, frames) for frames in runs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.mkv"]


def test_evaluate_and_demo_refuse_a_folder_that_holds_anything(tmp_path, capsys):
    (tmp_path / "results.json").write_text("{}")
    for command in ("evaluate", "demo"):
        err = one_line_error(capsys, "-q", command, "--out", str(tmp_path), "--trajectories", "2")
        assert "holds" in err and "--out" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_the_models_json_copy_never_replaces_another_file(tmp_path, capsys, logs):
    (tmp_path / "exp.json").write_text('{"controller": "DiVA", "follow_steps": [1, 2]}')
    err = one_line_error(capsys, "-q", "train", str(logs), "--out", str(tmp_path / "exp.npz"))
    assert "exp.json" in err and "not a model's" in err
    assert json.loads((tmp_path / "exp.json").read_text())["follow_steps"] == [1, 2]


def test_a_dataset_id_is_resolved_before_the_overlap_check(tmp_path, capsys, logs, monkeypatch, model):
    pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    assert main(["-q", "export", str(logs), "--minari", "diva/naive-v0"]) == 0
    meta = tmp_path / "minari" / "diva" / "naive-v0" / "data" / "metadata.json"
    before = meta.read_bytes()
    err = one_line_error(capsys, "-q", "replay", "diva/naive-v0", "--model", str(model), "--out", str(meta))
    assert "would write over the input diva/naive-v0" in err and meta.read_bytes() == before


# --------------------------------------------------------------------------------------------
# hangs
# --------------------------------------------------------------------------------------------
def test_a_frame_that_is_a_named_pipe_is_refused_at_once(tmp_path, capsys, model):
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "0.png"), np.zeros((240, 320), np.uint8))
    os.mkfifo(folder / "1.png")
    done = subprocess.run(
        [sys.executable, "-m", "diva", "-q", "replay", str(folder), "--model", str(model)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "1.png: not a regular file" in done.stderr


def test_a_stream_that_never_answers_times_out_and_ctrl_c_stops_the_wait(model):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)  # accepts, then says nothing
    port = server.getsockname()[1]
    url = f"http://127.0.0.1:{port}/stream.mjpg"
    start = time.monotonic()
    live = [sys.executable, "-m", "diva", "-q", "live", "--model", str(model), "--source", url, "--timeout"]
    done = subprocess.run([*live, "2"], capture_output=True, text=True, timeout=60)
    opened_not = "the stream cannot be opened" in done.stderr or "did not open within 2 s" in done.stderr
    assert done.returncode == 2 and opened_not and time.monotonic() - start < 30
    server.close()
    server = socket.socket()  # a fresh one: no connection of the first run left in its queue
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    server.settimeout(60)
    live[live.index(url)] = f"http://127.0.0.1:{server.getsockname()[1]}/stream.mjpg"
    default_sigint = lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)  # noqa: E731
    live = subprocess.Popen([*live, "30"], stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    connection, _ = server.accept()  # the stream is being opened: imports are done, the wait is on
    live.send_signal(signal.SIGINT)
    stopped = time.monotonic()
    assert live.wait(timeout=20) in (0, 130)
    assert time.monotonic() - stopped < 5
    connection.close()
    server.close()


# --------------------------------------------------------------------------------------------
# outputs checked before the work
# --------------------------------------------------------------------------------------------
def test_outputs_are_checked_before_any_work(tmp_path, capsys, model, monkeypatch):
    import diva.experiments.recording as recording

    run = ["-q", "run", "--model", str(model), "--episodes", "1"]
    err = one_line_error(capsys, *run, "--video", str(tmp_path / "v.txt"))
    assert "v.txt" in err and ".mp4" in err
    assert main([*run, "--max-steps", "5", "--json", str(tmp_path / "missing" / "dir" / "x.json")]) == 0
    assert json.loads((tmp_path / "missing" / "dir" / "x.json").read_text())["episodes"] == 1
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))

    def never(*args, **kwargs):
        raise AssertionError("recorded before checking the dataset id")

    monkeypatch.setattr(recording, "record_logs", never)
    for bad in ("../x-v0", "no version", "a/./b-v0"):
        err = one_line_error(capsys, "-q", "record", "--out", str(tmp_path / "logs"), "--minari", bad)
        assert "--minari: " in err and "namespace/name-v0" in err
    for bad in ("x/follow-v0", "a.b/ok-v0"):  # ids of our pattern that Minari's own rules refuse
        for command in (["record", "--out", str(tmp_path / "logs")], ["export", str(model.parent / "logs")]):
            err = one_line_error(capsys, "-q", *command, "--minari", bad)
            assert f"--minari: Minari dataset id {bad!r}: Minari refuses it (Malformed dataset ID" in err
    assert not (tmp_path / "minari").exists() and not (tmp_path / "logs").exists()


# --------------------------------------------------------------------------------------------
# errors that name nothing, memory out of proportion
# --------------------------------------------------------------------------------------------
def test_the_paper_pipeline_on_frames_without_texture_says_why(tmp_path, capsys):
    folder = tmp_path / "grey"
    for run in ("a", "b"):
        (folder / run).mkdir(parents=True)
        for i in range(4):
            cv2.imwrite(str(folder / run / f"{i}.png"), np.full((240, 320), 120, np.uint8))
    err = one_line_error(
        capsys, "-q", "train", str(folder / "a"), str(folder / "b"), "--paper", "--out", str(tmp_path / "m")
    )
    assert "hold no fast keypoint at threshold 20" in err and "--threshold" in err


def test_a_steps_csv_of_more_rows_than_frames_is_refused_before_it_is_read(tmp_path, logs):
    import shutil
    import tracemalloc

    run = tmp_path / "run"
    shutil.copytree(logs / "traj_000", run)
    rows = "".join(f"{t},0,{t * 0.5}\n" for t in range(200_000))
    (run / "steps.csv").write_text("t,action,time_s\n" + rows)
    tracemalloc.start()
    with pytest.raises(LogError, match="steps.csv: more rows than frames/ holds frames \\(12\\)"):
        read_trajectories([run])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6  # read row by row and stopped: the 200,000 rows are never all held


def test_a_version_1_models_metadata_has_a_size_cap(tmp_path, model):
    loaded = ValueModel.load(model)
    arrays = {
        "weights": loaded.weights,
        "intercept": np.array(0.0),
        "grid_shape": np.array(loaded.features.grid_shape),
    }
    np.savez(tmp_path / "old.npz", **arrays)  # the pair format: arrays here, metadata in the .json
    meta = json.loads(model.with_suffix(".json").read_text())
    meta.update(version=2, padding="x" * 11_000_000)
    (tmp_path / "old.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="old.json: .*bytes, more than a model's metadata"):
        ValueModel.load(tmp_path / "old.npz")


# --------------------------------------------------------------------------------------------
# from a review of the command line (bad input, partial outputs)
# --------------------------------------------------------------------------------------------
def test_a_failed_evaluate_leaves_no_folder_that_would_block_its_rerun(tmp_path, capsys):
    """A --logs folder that holds no run fails after the run made its folders: they go, so the
    same command runs again once the logs are fixed."""
    empty = tmp_path / "empty_logs"
    empty.mkdir()
    out = tmp_path / "results"
    args = ["--out", str(out), "--logs", str(empty), "--trajectories", "2", "--steps", "8", "--episodes", "1"]
    err = one_line_error(capsys, "-q", "evaluate", *args, "--held-out-episodes", "0", "--iterate-runs", "0")
    assert "empty_logs" in err and not out.exists()
    err = one_line_error(capsys, "-q", "demo", "--out", str(out), "--steps", "999999999")
    assert "--steps: must be in [2, 1000000]" in err and not out.exists()


def test_a_source_given_twice_or_inside_another_is_refused(tmp_path, capsys, logs):
    for twice in (
        [str(logs), str(logs / "traj_000")],
        [str(logs / "traj_000"), str(logs / "traj_000") + "/"],
    ):
        err = one_line_error(capsys, "-q", "train", *twice, "--out", str(tmp_path / "m.npz"))
        assert "which is or holds the same runs" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "LOGS", "--threshold", "300"], "--threshold: must be in [1, 255], got 300"),
        (["replay", "LOGS", "--model", "MODEL", "--gap", "1e300"], "--gap: must be in [0.001, 86400]"),
        (["evaluate", "--trajectories", "1"], "--trajectories: must be in [2, 10000], got 1"),
    ],
)
def test_options_out_of_range_are_refused_by_the_parser(tmp_path, capsys, logs, model, args, message):
    given = [str(logs) if a == "LOGS" else str(model) if a == "MODEL" else a for a in args]
    assert message in one_line_error(capsys, "-q", *given, "--out", str(tmp_path / "o.npz"))


def test_record_under_a_file_names_the_file(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("")
    err = one_line_error(capsys, "-q", "record", "--out", str(tmp_path / "notes.txt" / "logs"))
    assert "notes.txt is a file, so no folder can be made under it" in err


def test_export_checks_the_dataset_id_first_and_writes_the_video_at_its_frames_rate(tmp_path, capsys, logs):
    """A bad --minari id is refused before the video is written; the video's rate is that of
    the frames read: the log's own 2 Hz, though --rate asks for 4 (a log slower than the
    control rate keeps its frames), and a 30 fps video read at 10 Hz is written at 10."""
    video = tmp_path / "run.mkv"
    err = one_line_error(
        capsys, "-q", "export", str(logs / "traj_000"), "--video", str(video), "--minari", "bad id"
    )
    assert "must look like 'namespace/name-v0'" in err and not video.exists()
    assert main(["-q", "export", str(logs / "traj_000"), "--video", str(video), "--rate", "4"]) == 0
    assert cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FPS) == 2.0
    fast = tmp_path / "fast.avi"  # 24 frames at 30 fps: 0.77 s, 8 control steps at 10 Hz
    writer = cv2.VideoWriter(str(fast), cv2.VideoWriter_fourcc(*"FFV1"), 30, (320, 240), isColor=False)
    for k in range(24):
        writer.write(np.full((240, 320), 10 * k, np.uint8))
    writer.release()
    again = tmp_path / "again.mkv"
    assert main(["-q", "export", str(fast), "--video", str(again), "--rate", "10"]) == 0
    capture = cv2.VideoCapture(str(again))
    assert (capture.get(cv2.CAP_PROP_FPS), capture.get(cv2.CAP_PROP_FRAME_COUNT)) == (10.0, 8.0)


def test_what_commands_write_is_as_readable_as_what_the_user_makes(tmp_path, logs):
    """mkdtemp and mkstemp make 0700 folders and 0600 files; the outputs get the umask's mode."""
    old = os.umask(0o022)
    try:
        assert (
            main(["-q", "record", "--out", str(tmp_path / "rec"), "--trajectories", "1", "--steps", "3"]) == 0
        )
        assert main(["-q", "export", str(logs / "traj_000"), "--video", str(tmp_path / "v.mkv")]) == 0
    finally:
        os.umask(old)
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "rec", tmp_path / "rec" / "traj_000")}
    assert modes == {"rec": 0o755, "traj_000": 0o755}
    assert (tmp_path / "v.mkv").stat().st_mode & 0o777 == 0o644


def test_opencvs_own_log_lines_stay_off_standard_error(tmp_path, capfd, model):
    """A file that is no video: FFmpeg would print "moov atom not found" before the error."""
    fake = tmp_path / "fake.mp4"
    fake.write_bytes(b"\0" * 4096)
    code = subprocess.run(
        [sys.executable, "-m", "diva", "replay", str(fake), "--model", str(model)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert code.returncode == 2 and code.stderr.count("\n") == 1, code.stderr
    assert "fake.mp4: not a log folder nor a video" in code.stderr


def test_padding_a_strip_is_bounded_before_it_is_made():
    from diva.sources.trajectory import MAX_FRAME_PIXELS, fit_frame

    strip = np.zeros((1, 100_000), np.uint8)  # padded to 4:3: 100000 x 75000 pixels
    with pytest.raises(
        LogError, match=r"strip: frame is 100000x1: padded to 4:3 it would hold 7,500,000,000"
    ):
        fit_frame(strip, "strip", False, "pad")
    assert 100_000 * 75_000 > MAX_FRAME_PIXELS
    assert fit_frame(strip, "strip", False, "crop")[0].shape == (240, 320)  # a crop allocates nothing


def test_minari_infos_of_the_wrong_kind_or_length_and_huge_counts_are_named(tmp_path):
    from diva.sources.minari_datasets import _trajectory, check_dataset_size

    frames = np.zeros((3, 240, 320, 1), np.uint8)
    for infos, message in (
        ({"action": np.array([0, 0.5, 0])}, r"column 'action' out of range at row 1: 0.5"),
        ({"bearing": np.array([b"a", b"b", b"c"])}, "column 'bearing' must hold numbers"),
        ({"time_s": np.array(["0", "x", "1"])}, "column 'time_s' must hold numbers"),
        ({"visible": np.array([1.0, 0.3, 0.0])}, r"column 'visible' out of range at row 1: 0.3"),
        ({"distance": np.array([0.5, 0.5])}, r"infos\['distance'\] has shape \(2,\) for 3 observations"),
    ):
        with pytest.raises(LogError, match=message):
            _trajectory(SimpleNamespace(observations=frames, infos=infos), {}, "ep 1", "crop")
    with pytest.raises(LogError, match="ep 2: no observations"):
        _trajectory(
            SimpleNamespace(observations=np.zeros((0, 240, 320), np.uint8), infos={}), {}, "ep 2", "crop"
        )
    (tmp_path / "metadata.json").write_text(json.dumps({"total_episodes": 10**9}))
    with pytest.raises(LogError, match="'total_episodes' is 1000000000; at most 100,000"):
        check_dataset_size(tmp_path / "metadata.json", tmp_path)


def test_an_image_folders_times_are_numbers_as_a_csv_writes_them(tmp_path, capsys, model):
    for k in range(4):
        cv2.imwrite(str(tmp_path / f"{k:03d}.png"), np.zeros((240, 320), np.uint8))
    (tmp_path / "steps.csv").write_text("time_s\n0\n0.5\n1_0\n10.5\n")
    err = one_line_error(capsys, "-q", "replay", str(tmp_path), "--model", str(model))
    assert "column 'time_s' at row 2: '1_0' is not a number" in err


def test_training_on_a_run_of_one_frame_names_its_source(tmp_path, capsys):
    one = tmp_path / "one"
    one.mkdir()
    cv2.imwrite(str(one / "000.png"), np.zeros((240, 320), np.uint8))
    err = one_line_error(capsys, "-q", "train", str(one), "--out", str(tmp_path / "m.npz"))
    assert f"{one}: 1 step(s) at 2 Hz; each run needs 2 or more" in err


def test_a_scale_search_of_too_many_zooms_is_refused():
    from diva.method.settings import ControllerSettings

    with pytest.raises(ValueError, match="scales must be a tuple of 1 to 16 numbers"):
        ControllerSettings(actions="paper", scales=(1.0,) * 17)
    assert ControllerSettings(actions="paper", scales=(1.0, 0.7)).scales == (1.0, 0.7)


def test_a_multi_line_library_error_is_printed_on_one_line():
    from diva.cli import one_line

    assert (
        one_line("Could not load YAML:\n  while parsing\n\n  line 2 ")
        == "Could not load YAML:; while parsing; line 2"
    )


def test_workers_and_a_record_folder_that_exists_are_refused_plainly(tmp_path, capsys, model):
    err = one_line_error(capsys, "-q", "run", "--model", str(model), "--workers", "100000")
    assert "--workers: must be in [1, 256], got 100000" in err
    taken = tmp_path / "seen"
    taken.mkdir()
    err = one_line_error(capsys, "-q", "live", "--model", str(model), "--source", "0", "--record", str(taken))
    assert f"--record {taken}: already exists (give a new log folder)" in err


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_train_never_replaces_a_file_that_is_not_a_model(tmp_path, capsys, logs, suffix):
    given = [str(logs), "--actions", "paper", "--threshold", "20", "--C", "1", "--no-wrap"]
    given.append("--no-scale-search")
    notes = tmp_path / f"notes{suffix}"
    notes.write_text("important\n")
    err = one_line_error(capsys, "-q", "train", *given, "--out", str(tmp_path / "notes.npz"))
    assert f"{notes} exists and is not a" in err and "give another --out" in err
    assert notes.read_text() == "important\n"  # kept, byte for byte
    assert sorted(p.name for p in tmp_path.iterdir()) == [notes.name]  # and nothing written beside it
    # a model over a model is what --out is for
    assert main(["-q", "train", *given, "--out", str(tmp_path / "m.npz")]) == 0
    assert main(["-q", "train", *given, "--out", str(tmp_path / "m.npz")]) == 0


def test_a_video_of_huge_frames_is_refused_before_a_frame_is_decoded(tmp_path, capsys, model):
    big = tmp_path / "big.mkv"  # two black 8192 x 8192 frames: a few kB that decode to 67 M pixels each
    writer = cv2.VideoWriter(str(big), cv2.VideoWriter_fourcc(*"FFV1"), 2, (8192, 8192), isColor=False)
    for _ in range(2):
        writer.write(np.zeros((8192, 8192), np.uint8))
    writer.release()
    for command in (
        ["replay", str(big), "--model", str(model)],
        ["live", "--model", str(model), "--source", str(big)],
    ):
        err = one_line_error(capsys, "-q", *command)
        assert f"{big}: the video's frames are 8192x8192 pixels; at most 40,000,000 are read" in err


def test_counts_that_would_be_planned_or_held_in_memory_are_bounded_first(tmp_path, capsys, model):
    out = str(tmp_path / "out")
    for command, message in (
        (
            ["record", "--out", out, "--trajectories", "100000000"],
            "--trajectories: must be in [1, 10000]",
        ),
        (["evaluate", "--out", out, "--noisy", "5000"], "--noisy: must be in [0, 1000]"),
        (
            ["evaluate", "--out", out, "--held-out-episodes", "10000000"],
            "--held-out-episodes: must be in",
        ),
        (
            ["evaluate", "--out", out, "--iterate-runs", "10000000"],
            "--iterate-runs: must be in [0, 10000]",
        ),
        (
            ["evaluate", "--out", out, "--sweep-episodes", "10000000"],
            "--sweep-episodes: must be in",
        ),
        (
            ["run", "--controller", "go_ahead", "--max-steps", "10000000"],
            "--max-steps: must be in [1, 100000]",
        ),
        (
            ["run", "--controller", "go_ahead", "--max-steps", "20000", "--video", str(tmp_path / "v.mp4")],
            "--max-steps 20000: at most 10,000 with --video",
        ),
    ):
        err = one_line_error(capsys, "-q", *command)
        assert message in err, err
    assert not list(tmp_path.iterdir())  # nothing was recorded or written


def test_an_output_folder_that_refuses_files_is_found_before_the_work(tmp_path, capsys, logs):
    # /sys refuses new files even to root, whose os.access says it may write there
    if not (os.path.isdir("/sys") and os.access("/sys", os.W_OK)):
        pytest.skip("needs /sys where os.access says yes (as root) and a real write fails")
    given = ["--actions", "paper", "--threshold", "20", "--C", "1", "--no-wrap", "--no-scale-search"]
    err = one_line_error(capsys, "-q", "train", str(logs), *given, "--out", "/sys/m.npz")
    assert "--out /sys/m.npz: /sys is not a writable folder" in err
    err = one_line_error(capsys, "-q", "run", "--controller", "go_ahead", "--json", "/sys/x.json")
    assert "--json /sys/x.json: /sys is not a writable folder" in err


def test_a_deleted_frame_and_an_infinite_intercept_are_named_for_what_they_are(tmp_path, capsys, logs, model):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(logs / "traj_000", run)
    (run / "frames" / "000005.png").unlink()
    err = one_line_error(capsys, "-q", "replay", str(run), "--model", str(model))
    assert f"{run / 'frames' / '000005.png'}: missing, where frames up to 000011.png are" in err
    arrays = dict(np.load(model))  # the model rewritten, signed anew, with an infinite intercept
    arrays["intercept"] = np.array(np.inf)
    from diva.method.model_file import write_model_file

    meta = json.loads(str(arrays.pop("metadata")))
    arrays.pop("sha256")
    write_model_file(tmp_path / "inf.npz", arrays, meta)
    with pytest.raises(ModelFileError, match=r"inf.npz: field 'intercept' is inf, not a finite number"):
        ValueModel.load(tmp_path / "inf.npz")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("seed", 2**80, "field 'seed' must be a whole number in [0, 2**63), got 1208925819614629174706176"),
        ("seed", -5, "field 'seed' must be a whole number in [0, 2**63), got -5"),
        ("seed", "abc", "field 'seed' must be a whole number in [0, 2**63), got 'abc'"),
        ("source", 5, "field 'source' must be text, got 5"),
        ("protocol", [1, 2], "field 'protocol' must be text, got [1, 2]"),
        ("camera", {"width": 320, "hfov": float("nan")}, "field 'camera.hfov' is nan, not a finite number"),
    ],
)
def test_a_logs_meta_fields_of_the_wrong_type_are_refused_naming_them(
    tmp_path, capsys, logs, field, value, message
):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(logs / "traj_000", run)
    meta = json.loads((run / "meta.json").read_text())
    meta[field] = value
    (run / "meta.json").write_text(json.dumps(meta))  # json writes NaN as NaN, which it reads back
    err = one_line_error(capsys, "-q", "export", str(run), "--video", str(tmp_path / "v.mkv"))
    assert f"{run / 'meta.json'}: {message}" in err
    assert not (tmp_path / "v.mkv").exists()


def _mjpg_video(path, frames: int = 3) -> bytes:
    """A short MJPG video (a camera's kind of file, not what diva writes); its bytes."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5.0, (320, 240), isColor=False)
    for i in range(frames):
        writer.write(np.full((240, 320), 40 * i, np.uint8))
    writer.release()
    return path.read_bytes()


def test_an_output_never_replaces_a_file_of_another_kind(tmp_path, capsys, logs, model):
    """A mistyped output path must not cost a user their footage, notes or model: each
    output replaces only a file of its own kind, and nothing is written."""
    notes = tmp_path / "notes.txt"
    notes.write_text("field notes\n")
    footage = tmp_path / "footage.avi"
    footage_bytes = _mjpg_video(footage)
    phone = tmp_path / "phone.mp4"
    phone.write_bytes(footage_bytes)  # an MP4 path whose video diva did not write
    run = ["run", "--model", str(model), "--episodes", "1", "--max-steps", "3"]
    cases = [
        (["replay", str(logs), "--model", str(model), "--out", str(notes)], "a replay's CSV"),
        ([*run, "--json", str(notes)], "a run's JSON"),
        ([*run, "--video", str(phone)], "mp4v"),
        (["export", str(logs / "traj_000"), "--video", str(footage)], "FFV1"),
    ]
    for args, kind in cases:
        err = one_line_error(capsys, "-q", *args)
        assert "exists and is not" in err and kind in err, err
    assert notes.read_text() == "field notes\n"
    assert footage.read_bytes() == phone.read_bytes() == footage_bytes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["footage.avi", "notes.txt", "phone.mp4"]


def test_an_output_replaces_its_own_kind(tmp_path, logs, model):
    """A rerun replaces what the command wrote before: a replay's CSV, a run's JSON, its MP4,
    an export's FFV1 video."""
    csv_out, json_out, mp4, mkv = (tmp_path / n for n in ("r.csv", "r.json", "r.mp4", "r.mkv"))
    run = ["-q", "run", "--model", str(model), "--episodes", "1", "--max-steps", "3"]
    for _ in range(2):
        replay = ["-q", "replay", str(logs / "traj_000"), "--model", str(model)]
        assert main([*replay, "--out", str(csv_out)]) == 0
        assert main([*run, "--json", str(json_out), "--video", str(mp4)]) == 0
        assert main(["-q", "export", str(logs / "traj_000"), "--video", str(mkv)]) == 0
    assert csv_out.read_text().startswith("trajectory,t,action,")
    assert json.loads(json_out.read_text())["episodes"] == 1


def test_an_output_on_a_device_or_a_pipe_is_refused_and_left_as_it_is(tmp_path, capsys, logs, model):
    """The output is renamed over its path: on a FIFO (or /dev/null, as root) that would put a
    regular file where the device was."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    err = one_line_error(capsys, "-q", "replay", str(logs), "--model", str(model), "--out", str(fifo))
    assert "is not a regular file" in err and str(fifo) in err
    assert stat.S_ISFIFO(fifo.stat().st_mode)


def test_an_error_line_that_quotes_megabytes_is_cut_in_its_middle(tmp_path, capsys, model):
    """A model whose controller lists 10^6 scales (an audit's) made a 5 MB error line:
    the line keeps its start, which names the file and the field, and its end."""
    meta = json.loads(model.with_suffix(".json").read_text())
    meta["controller"]["scales"] = [0.5] * 200_000  # 1 MB of metadata, within the reader's bound
    bad = ValueModel.load(model)
    from diva.method.model_file import write_model_file

    arrays = {
        "weights": bad.weights,
        "intercept": np.array(bad.intercept, dtype=np.float64),
        "grid_shape": np.array(bad.features.grid_shape, dtype=np.int64),
    }
    write_model_file(tmp_path / "big.npz", arrays, meta)
    err = one_line_error(capsys, "-q", "replay", str(tmp_path), "--model", str(tmp_path / "big.npz"))
    assert len(err) < 1100 and "big.npz" in err and "characters cut" in err, err[:300]


def test_an_image_whose_size_is_not_read_before_decoding_is_refused(tmp_path, capsys):
    """An audit's 279 KB TIFF named f9.png declared 16000 x 12000 pixels (600 MB decoded, and
    eight decoded at once): only the formats whose header gives the size are decoded."""
    folder = tmp_path / "images"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"f{i}.png"), np.full((240, 320), 50 * i, np.uint8))
    ok, tiff = cv2.imencode(".tiff", np.zeros((480, 640), np.uint8))
    assert ok
    (folder / "f3.png").write_bytes(tiff.tobytes())
    err = one_line_error(capsys, "-q", "train", str(folder), "--out", str(tmp_path / "m.npz"))
    assert "f3.png: not a PNG, JPEG, PGM/PPM or BMP image" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["images"]


@pytest.mark.parametrize(
    "args",
    [
        ["replay", "LOGS", "--model", "MODEL", "--margin", "inf"],
        ["run", "--model", "MODEL", "--margin", "nan"],
        ["ros", "--model", "MODEL", "--linear", "inf"],
        ["live", "--model", "MODEL", "--source", "0", "--timeout", "inf"],
        ["train", "LOGS", "--out", "OUT", "--fps", "inf"],
    ],
)
def test_a_number_that_is_not_finite_is_refused_by_the_parser_before_any_log_is_read(
    tmp_path, capsys, logs, model, args
):
    """An audit's --margin inf was refused only after every log was read, in words that named
    no option; an infinite speed would have been sent to a robot."""
    given = [
        str(logs) if a == "LOGS" else str(model) if a == "MODEL" else str(tmp_path / "o") if a == "OUT" else a
        for a in args
    ]
    err = one_line_error(capsys, "-q", *given)
    option = args[-2]
    assert f"argument {option}: must be a finite number, got {args[-1]}" in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "args",
    [
        ["train", "LOGS", "--out", "OUT", "--noisy-frames", ""],
        ["replay", "LOGS", "--model", ""],
        ["run", "--model", "", "--episodes", "1"],
        ["live", "--model", "MODEL", "--source", ""],
    ],
)
def test_an_empty_path_is_refused_not_taken_as_none_given(tmp_path, capsys, logs, model, args):
    """An audit's --noisy-frames "" trained the shipped pipeline instead of the lesion, rc 0."""
    names = {"LOGS": str(logs), "MODEL": str(model), "OUT": str(tmp_path / "m.npz")}
    err = one_line_error(capsys, "-q", *[names.get(a, a) for a in args])
    assert f"argument {args[args.index('') - 1]}: an empty path" in err
    assert list(tmp_path.iterdir()) == []


def test_a_model_whose_notes_are_not_an_object_runs_at_the_default_rate(tmp_path, capsys, model):
    """ValueModel.load takes any notes; the rate's reader must too (a traceback in diva ros
    would come before its zero Twist)."""
    from diva.cli.common import decision_rate
    from diva.method.model_file import write_model_file

    loaded = ValueModel.load(model)
    meta = json.loads(model.with_suffix(".json").read_text())
    arrays = {
        "weights": loaded.weights,
        "intercept": np.array(loaded.intercept, dtype=np.float64),
        "grid_shape": np.array(loaded.features.grid_shape, dtype=np.int64),
    }
    for notes in (None, "x", [1], {"control_rate_hz": "5"}, {"control_rate_hz": 1e9}):
        path = tmp_path / "m.npz"
        write_model_file(path, arrays, {**meta, "notes": notes})
        ValueModel.load(path)  # the loader takes it
        assert decision_rate(None, str(path)) == 2.0
    assert decision_rate(None, str(tmp_path / "missing.npz")) == 2.0  # the loop's load says why


def test_an_empty_positional_log_path_is_refused_not_read_as_this_folder(
    tmp_path, capsys, logs, model, monkeypatch
):
    monkeypatch.chdir(logs / "traj_000")  # "" is "." to pathlib: this run
    for args in (
        ["train", "", "--out", str(tmp_path / "m.npz")],
        ["replay", "", "--model", str(model)],
        ["export", "", "--video", str(tmp_path / "v.mkv")],
    ):
        assert "an empty path" in one_line_error(capsys, "-q", *args)
    assert list(tmp_path.iterdir()) == []


def test_a_rerun_replaces_a_large_run_json_and_an_empty_file(tmp_path):
    """A run of 100,000 episodes writes more than 1 MiB of JSON: still a run's JSON to its
    rerun; an empty file (a failed "> out.csv") holds nothing to lose."""
    from diva.cli.common import check_output, first_line_starts, json_object_with

    big = tmp_path / "run.json"
    big.write_text(json.dumps({"controller": "DiVA", "actions": "speed", "steps": [123.456789] * 100_000}))
    assert big.stat().st_size > 1 << 20
    check_output(str(big), "--json", (), ("a run's JSON", json_object_with("controller", "actions")))
    empty = tmp_path / "out.csv"
    empty.write_bytes(b"")
    check_output(str(empty), "--out", (), ("a replay's CSV", first_line_starts("trajectory,t,action,")))
