"""diva.logs: the trajectory log format, real-user inputs, the NOISY lesion."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arena.actions import Action
from diva.experiments.training import prepend_irrelevant
from diva.method.features import KeypointGrid
from diva.method.training_data import training_set
from diva.sources.log_folder import write_trajectory
from diva.sources.read import read_trajectories, read_trajectory
from diva.sources.trajectory import LogError, Trajectory


def small_trajectory(n: int = 5, truth: bool = True) -> Trajectory:
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (n, 240, 320)).astype(np.uint8)
    t = {
        "visible": np.array([True] * (n - 1) + [False]),
        "bearing": np.linspace(0, 0.4, n),
        "distance": np.linspace(0.8, 1.2, n),
        "gt_action": np.array([0, 0, 2, 2, 1][:n] + [0] * max(0, n - 5)),
    }
    return Trajectory(
        frames,
        np.array([0, 1, 2, 0, 0][:n] + [0] * max(0, n - 5)),
        truth=t if truth else None,
        meta={"source": "sim", "seed": 3, "leader": "go_ahead"},
    )


def test_round_trip(tmp_path):
    traj = small_trajectory()
    path = write_trajectory(traj, tmp_path / "run0")
    assert sorted(p.name for p in path.iterdir()) == ["frames", "meta.json", "steps.csv"]
    assert len(list((path / "frames").glob("*.png"))) == 5
    back = read_trajectory(path)
    np.testing.assert_array_equal(back.frames, traj.frames)
    np.testing.assert_array_equal(back.actions, traj.actions)
    np.testing.assert_allclose(back.times, traj.times)
    for key in traj.truth:
        np.testing.assert_allclose(back.truth[key], traj.truth[key])
    assert back.meta["seed"] == 3 and back.meta["format"] == "diva-trajectory"
    header = (path / "steps.csv").read_text().splitlines()[0]
    assert header == "t,action,time_s,visible,bearing,distance,gt_action"


def test_write_is_atomic(tmp_path, monkeypatch):
    traj = small_trajectory()
    calls = {"n": 0}
    real = cv2.imencode

    def failing(ext, img):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # an interrupted recording
        return real(ext, img)

    monkeypatch.setattr(cv2, "imencode", failing)
    with pytest.raises(KeyboardInterrupt):
        write_trajectory(traj, tmp_path / "run0")
    assert list(tmp_path.iterdir()) == []  # neither a half trajectory nor a temporary folder


def test_refuses_to_overwrite(tmp_path):
    write_trajectory(small_trajectory(), tmp_path / "run0")
    with pytest.raises(LogError, match="already exists"):
        write_trajectory(small_trajectory(), tmp_path / "run0")
    write_trajectory(small_trajectory(3), tmp_path / "run0", overwrite=True)
    assert len(read_trajectory(tmp_path / "run0")) == 3


def test_plain_image_folder_is_a_go_ahead_trajectory(tmp_path):
    rng = np.random.default_rng(1)
    for name, ext in (("b", ".png"), ("a", ".pgm"), ("c", ".jpg")):
        cv2.imwrite(str(tmp_path / f"{name}{ext}"), rng.integers(0, 256, (240, 320)).astype(np.uint8))
    (tmp_path / "notes.txt").write_text("ignored")
    traj = read_trajectory(tmp_path)
    assert traj.frames.shape == (3, 240, 320) and (traj.actions == 0).all() and traj.truth is None
    np.testing.assert_array_equal(traj.frames[0], cv2.imread(str(tmp_path / "a.pgm"), 0))  # sorted by name


def test_other_sizes_are_resized_with_a_warning_or_refused(tmp_path):
    colour = np.random.default_rng(2).integers(0, 256, (480, 640, 3)).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "000.png"), colour)
    with pytest.warns(UserWarning, match="resized"):
        traj = read_trajectory(tmp_path)
    assert traj.frames.shape == (1, 240, 320)
    with pytest.raises(LogError, match="strict"):
        read_trajectory(tmp_path, strict=True)


def test_video_file(tmp_path):
    path = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 2, (320, 240))
    for i in range(4):
        writer.write(np.full((240, 320, 3), 40 * i, dtype=np.uint8))
    writer.release()
    traj = read_trajectory(path)
    assert traj.frames.shape == (4, 240, 320) and (traj.actions == 0).all()
    assert abs(int(traj.frames[3].mean()) - 120) < 5


def test_corrupt_frame_and_missing_columns(tmp_path):
    path = write_trajectory(small_trajectory(), tmp_path / "run0")
    (path / "frames" / "000002.png").write_bytes(b"garbage")
    with pytest.raises(LogError, match="000002.png"):
        read_trajectory(path)
    path = write_trajectory(small_trajectory(), tmp_path / "run1")
    lines = (path / "steps.csv").read_text().splitlines()
    (path / "steps.csv").write_text("\n".join(line.split(",", 1)[1] for line in lines))
    with pytest.raises(LogError, match="missing column.*t"):
        read_trajectory(path)
    path = write_trajectory(small_trajectory(), tmp_path / "run2")
    (path / "meta.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(LogError, match="format"):
        read_trajectory(path)
    with pytest.raises(LogError, match="no such"):
        read_trajectory(tmp_path / "nowhere")


def test_empty_trajectory_is_refused(tmp_path):
    with pytest.raises(LogError, match="non-empty"):
        Trajectory(np.zeros((0, 240, 320), dtype=np.uint8), np.zeros(0))
    path = write_trajectory(small_trajectory(), tmp_path / "run0")
    (path / "steps.csv").write_text("t,action,time_s\n")
    with pytest.raises(LogError, match="empty"):
        read_trajectory(path)
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogError, match="neither"):
        read_trajectory(tmp_path / "empty")


def test_mismatched_shapes_are_refused():
    frames = np.zeros((3, 240, 320), dtype=np.uint8)
    with pytest.raises(LogError, match="actions"):
        Trajectory(frames, np.zeros(2))
    with pytest.raises(LogError, match="uint8"):
        Trajectory(np.zeros((3, 240, 320)), np.zeros(3))
    with pytest.raises(LogError, match="visible"):
        Trajectory(frames, np.zeros(3), truth={"visible": np.zeros(2)})


def test_read_trajectories_expands_a_folder_of_logs(tmp_path):
    for i in range(3):
        write_trajectory(small_trajectory(), tmp_path / f"run{i}")
    assert len(read_trajectories([tmp_path])) == 3


def test_training_set_and_single_state_trajectories():
    # two runs of different frames (the second is not the first's prefix), so that a
    # mix-up of run order or of frames shows
    other = np.random.default_rng(1).integers(0, 256, (5, 240, 320)).astype(np.uint8)
    trajs = [small_trajectory(4), Trajectory(other, np.zeros(5, dtype=int))]
    features = KeypointGrid(block=16)
    X, y, groups = training_set(trajs, features)
    expected = np.stack([features(frame).ravel() for traj in trajs for frame in traj.frames])
    np.testing.assert_array_equal(X, expected)  # each frame's own grid, in run and time order
    assert expected.any(axis=1).all()  # every frame has keypoints: the check compares something
    assert y.tolist() == [0, -1, -2, -3, 0, -1, -2, -3, -4]  # y = -t within each run
    assert groups.tolist() == [0] * 4 + [1] * 5
    with pytest.raises(LogError, match="no pair"):
        training_set([small_trajectory(1)], KeypointGrid(block=16))


def test_prepend_irrelevant_frames():
    traj = small_trajectory()
    walls = np.full((3, 240, 320), 77, dtype=np.uint8)
    noisy = prepend_irrelevant(traj, walls)
    assert len(noisy) == 8 and (noisy.frames[:3] == 77).all()
    np.testing.assert_array_equal(noisy.frames[3:], traj.frames)
    assert not noisy.truth["visible"][:3].any() and noisy.meta["noisy_prefix"] == 3
    assert (np.diff(noisy.times) > 0).all()
    with pytest.raises(LogError, match="irrelevant"):
        prepend_irrelevant(traj, np.zeros((2, 10, 10), dtype=np.uint8))


def test_image_folders_are_read_in_natural_order(tmp_path):
    for i in range(12):  # frame_0 ... frame_11: text order would put frame_10 after frame_1
        cv2.imwrite(str(tmp_path / f"frame_{i}.png"), np.full((240, 320), 10 * i, dtype=np.uint8))
    traj = read_trajectory(tmp_path)
    np.testing.assert_array_equal(traj.frames[:, 0, 0], 10 * np.arange(12))
    cv2.imwrite(str(tmp_path / "frame_01.png"), np.zeros((240, 320), dtype=np.uint8))
    with pytest.raises(LogError, match="frame_01.png.*same time order|frame_1.png.*same time order"):
        read_trajectory(tmp_path)


def test_a_video_that_ends_early_is_read_with_a_warning_or_refused(tmp_path):
    path = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 2, (320, 240))
    for i in range(20):
        writer.write(np.full((240, 320, 3), 10 * i, dtype=np.uint8))
    writer.release()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # cut: the header still declares 20 frames
    with pytest.warns(UserWarning, match=r"ends early: \d+ of its 20 frames"):
        traj = read_trajectory(path)
    assert 0 < len(traj) < 20
    with pytest.raises(LogError, match="ends early"):
        read_trajectory(path, strict=True)


def test_frames_beyond_the_last_step_are_reported(tmp_path):
    path = write_trajectory(small_trajectory(5), tmp_path / "log")
    (path / "frames" / "000005.png").write_bytes((path / "frames" / "000004.png").read_bytes())
    with pytest.warns(UserWarning, match=r"1 frame\(s\) beyond the last step"):
        assert len(read_trajectory(path)) == 5
    with pytest.raises(LogError, match="beyond the last step"):
        read_trajectory(path, strict=True)


def _edit_steps(path, row: int, column: str, value: str) -> None:
    steps = path / "steps.csv"
    lines = steps.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[1 + row].split(",")
    cells[header.index(column)] = value
    lines[1 + row] = ",".join(cells)
    steps.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("time_s", "nan", "'time_s' out of range"),
        ("time_s", "inf", "'time_s' out of range"),
        ("time_s", "0", "goes back in time"),
        ("distance", "-0.5", "'distance' out of range"),
        ("distance", "inf", "'distance' out of range"),
        ("bearing", "7", "'bearing' out of range"),
        ("gt_action", "9", "'gt_action' out of range"),
        ("visible", "2", "'visible' must be 0 or 1"),
        ("action", "7", r"column 'action' out of range at row 3: 7 \(actions are 0 AHEAD"),
    ],
)
def test_steps_csv_columns_are_range_checked(tmp_path, column, value, message):
    path = write_trajectory(small_trajectory(5), tmp_path / "log")
    _edit_steps(path, 3, column, value)
    with pytest.raises(LogError, match=message) as info:
        read_trajectory(path)
    assert "log" in str(info.value)


def test_steps_csv_with_a_bom_is_read_and_a_binary_one_refused(tmp_path):
    path = write_trajectory(small_trajectory(5), tmp_path / "log")
    steps = path / "steps.csv"
    steps.write_bytes(b"\xef\xbb\xbf" + steps.read_bytes())
    assert len(read_trajectory(path)) == 5
    steps.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(LogError, match=r"steps\.csv"):
        read_trajectory(path)


@settings(max_examples=120, deadline=None, derandomize=True)
@given(
    column=st.sampled_from(["t", "action", "time_s", "visible", "bearing", "distance", "gt_action"]),
    row=st.integers(0, 4),
    value=st.text(max_size=6) | st.floats().map(repr) | st.integers(-10, 10).map(str),
)
def test_any_steps_csv_cell_gives_a_trajectory_or_a_log_error(tmp_path_factory, column, row, value):
    """Property: whatever one cell of steps.csv holds, reading gives a LogError naming the
    file, or a trajectory whose columns are all in range; never another exception."""
    if "," in value or "\n" in value or "\r" in value or '"' in value:
        value = value.replace(",", "").replace("\n", "").replace("\r", "").replace('"', "")
    path = write_trajectory(small_trajectory(5), tmp_path_factory.mktemp("p") / "log")
    _edit_steps(path, row, column, value)
    try:
        traj = read_trajectory(path)
    except LogError as exc:
        assert "log" in str(exc)
        return
    assert np.isfinite(traj.times).all() and (np.diff(traj.times) >= 0).all()
    assert np.isin(traj.actions, [int(a) for a in Action]).all()
    distance = traj.truth["distance"]  # NaN: unknown (the NOISY lesion's frames)
    assert (np.isnan(distance) | np.isfinite(distance) & (distance >= 0)).all()


def test_deeply_nested_meta_json_is_refused_not_a_crash(tmp_path):
    path = write_trajectory(small_trajectory(3), tmp_path / "log")
    (path / "meta.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(LogError, match=r"meta\.json: not valid JSON"):
        read_trajectory(path)


def test_the_writer_leaves_nothing_when_its_block_fails(tmp_path):
    from diva.sources.log_folder import TrajectoryWriter

    with pytest.raises(RuntimeError), TrajectoryWriter(tmp_path / "log", ("visible",)) as writer:
        writer.append(np.zeros((240, 320), dtype=np.uint8), 0, 0.0, {"visible": True})
        raise RuntimeError("the robot's camera died")
    assert list(tmp_path.iterdir()) == []
    with TrajectoryWriter(tmp_path / "log") as writer:
        with pytest.raises(LogError, match="uint8"):
            writer.append(np.zeros((10, 10)), 0, 0.0)
        with pytest.raises(LogError, match="no steps"):
            writer.close({})
    assert list(tmp_path.iterdir()) == []


def _full_disk_for(monkeypatch, names: tuple[str, ...]) -> None:
    """The log writer's files whose name ends with one of ``names`` are opened on /dev/full,
    where the kernel refuses every write with ENOSPC, as on a full disk."""
    import builtins
    import os

    import diva.sources.log_folder as log_folder

    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")

    def opened(path, mode="r", *args, **kwargs):
        full = str(path).endswith(names)
        return builtins.open("/dev/full" if full else path, mode, *args, **kwargs)

    monkeypatch.setattr(log_folder, "open", opened, raising=False)


@pytest.mark.parametrize("names", [("000002.png",), ("steps.csv",), ("000002.png", "steps.csv")])
def test_a_full_disk_is_named_by_the_log_and_leaves_nothing(tmp_path, monkeypatch, names):
    # the last: a frame fails while steps.csv holds rows it cannot write either, as on a
    # disk that is full; closing steps.csv then must not hide the frame's error
    _full_disk_for(monkeypatch, names)
    with pytest.raises(LogError) as caught:
        write_trajectory(small_trajectory(), tmp_path / "run0")
    # one line naming the log the user asked for (not its temporary folder) and why
    message = str(caught.value)
    assert message.startswith(f"{tmp_path / 'run0'}: ") and "partial" not in message
    assert "No space left on device" in message and "\n" not in message
    if names == ("steps.csv",):  # found only when close() flushes the rows
        assert "steps.csv and meta.json could not be written" in message
    else:
        assert "frame 2 could not be written" in message
    assert list(tmp_path.iterdir()) == []  # no half log, no temporary folder


def test_atomic_write_names_its_target_not_the_temporary_file(tmp_path):
    import errno
    import os

    from diva.fileio import atomic_write

    target = tmp_path / "model.json"
    target.write_text("old")

    def disk_full(f):
        f.write(b"new, in part")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as f.write raises it

    with pytest.raises(OSError) as caught:
        atomic_write(target, disk_full)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(target)
    assert str(caught.value) == f"[Errno 28] No space left on device: '{target}'"
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["model.json"]
    # a folder that is not there: refused by mkstemp, and named as the target
    with pytest.raises(FileNotFoundError) as caught:
        atomic_write(tmp_path / "gone" / "model.json", lambda f: f.write(b"x"))
    assert caught.value.filename == str(tmp_path / "gone" / "model.json")


@pytest.mark.parametrize("suffix", [".mpeg", ".mpg", ".m4v", ".ts", ".bin"])
def test_any_video_opencv_can_open_is_read_whatever_its_extension(tmp_path, suffix):
    made = tmp_path / "drive.avi"
    writer = cv2.VideoWriter(str(made), cv2.VideoWriter_fourcc(*"MJPG"), 2, (320, 240))
    for i in range(3):
        writer.write(np.full((240, 320, 3), 50 * i, dtype=np.uint8))
    writer.release()
    renamed = made.rename(tmp_path / f"drive{suffix}")  # decided by opening it, not by its name
    assert len(read_trajectory(renamed)) == 3


def test_a_file_no_decoder_opens_is_refused_naming_it(tmp_path):
    path = tmp_path / "notes.mpeg"
    path.write_text("not a video at all")
    with pytest.raises(LogError, match=r"notes\.mpeg: not a log folder nor a video OpenCV can decode"):
        read_trajectory(path)


def test_noisy_trajectories_are_written_and_read_back(tmp_path):
    noisy = prepend_irrelevant(small_trajectory(4), np.zeros((3, 240, 320), dtype=np.uint8))
    back = read_trajectory(write_trajectory(noisy, tmp_path / "noisy"))
    np.testing.assert_array_equal(back.times, noisy.times)  # negative times before the run
    assert np.isnan(back.truth["distance"][:3]).all() and len(back) == 7


def test_times_are_written_exactly(tmp_path):
    traj = small_trajectory(3)
    traj.times = np.array([1712345678.25, 1712345678.75, 1712345679.3])  # a real robot's clock
    back = read_trajectory(write_trajectory(traj, tmp_path / "log"))
    np.testing.assert_array_equal(back.times, traj.times)


def test_image_names_with_other_digits_are_ordered_not_a_crash(tmp_path):
    for name in ("a1.png", "a\u00b2.png", "a10.png"):  # a superscript two is not a number
        cv2.imwrite(str(tmp_path / name), np.zeros((240, 320), dtype=np.uint8))
    assert len(read_trajectory(tmp_path)) == 3


def test_a_huge_action_value_is_a_log_error(tmp_path):
    path = write_trajectory(small_trajectory(5), tmp_path / "log")
    _edit_steps(path, 1, "action", "9" * 40)
    with pytest.raises(LogError, match=r"log/steps.csv: column 'action' must hold numbers"):
        read_trajectory(path)


def test_a_blank_line_ends_a_steps_csv_but_cannot_sit_between_rows(tmp_path):
    path = write_trajectory(small_trajectory(5), tmp_path / "log")
    steps = path / "steps.csv"
    lines = steps.read_text().splitlines()
    steps.write_text("\n".join(lines) + "\n\n\n")  # an editor's trailing newlines
    assert len(read_trajectory(path)) == 5
    steps.write_text("\n".join(lines[:3] + [""] + lines[3:]) + "\n")
    with pytest.raises(LogError, match=r"steps.csv: row 2 is a blank line, and rows follow it"):
        read_trajectory(path)


def test_a_csv_field_over_the_csv_limit_is_named_as_such(tmp_path):
    import csv

    path = write_trajectory(small_trajectory(5), tmp_path / "log")
    _edit_steps(path, 1, "time_s", "1" * (csv.field_size_limit() + 1))
    with pytest.raises(LogError, match=r"steps.csv: not a readable CSV file \(field larger than field limit"):
        read_trajectory(path)


def test_a_huge_meta_json_is_refused_unread(tmp_path, monkeypatch):
    import diva.fileio

    path = write_trajectory(small_trajectory(3), tmp_path / "log")
    size = (path / "meta.json").stat().st_size
    monkeypatch.setattr(diva.fileio, "MAX_JSON_BYTES", size - 1)
    with pytest.raises(
        LogError, match=rf"meta.json: {size:,} bytes; a diva-trajectory file of at most {size - 1:,}"
    ):
        read_trajectory(path)


def test_a_model_saved_onto_a_full_disk_leaves_the_old_pair_whole(tmp_path, monkeypatch):
    """The .npz and its .json copy are both written before either is renamed: a disk that
    fills on the .json (an audit's 44 KB tmpfs) must not leave a new .npz beside the old .json."""
    import errno
    import os

    import diva.fileio as fileio
    from diva.method.features import KeypointGrid
    from diva.method.model import ValueModel
    from diva.method.ranking import RankSVM

    features = KeypointGrid()

    def model(weight: float) -> ValueModel:
        estimator = RankSVM()
        estimator.coef_ = np.full(features.n_features, weight)  # as a fit leaves it
        return ValueModel(features, estimator)

    old = model(0.5)
    path = old.save(tmp_path / "m.npz")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real_fdopen = os.fdopen

    def fdopen(fd, mode):
        f = real_fdopen(fd, mode)
        if f.name != fd or ".m.json." not in os.readlink(f"/proc/self/fd/{fd}"):
            return f

        class Full:  # the .json's temporary file: the disk fills as it is written
            def __enter__(self):
                return self

            def __exit__(self, *exc):
                f.close()

            def write(self, data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        return Full()

    monkeypatch.setattr(fileio.os, "fdopen", fdopen)
    new = model(-1.0)
    with pytest.raises(OSError, match="No space left on device: '.*m.json'"):
        new.save(path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no temporary file either
    np.testing.assert_array_equal(ValueModel.load(path).weights, old.weights)


def test_a_key_or_a_column_given_twice_is_refused_not_read_as_its_last(tmp_path, capsys):
    """Python's json and csv keep the last of two members of one name without a word: a
    model's second "features", a log's second "source", an image folder's second time_s."""
    from diva.fileio import loads_strict
    from diva.method.model_file import ModelFileError, _parse_metadata
    from diva.sources.images import read_image_folder

    assert loads_strict('{"a": 1, "b": {"a": 2}}') == {"a": 1, "b": {"a": 2}}  # one per object
    with pytest.raises(ValueError, match="the key 'a' is given twice in one object"):
        loads_strict('{"b": [{"a": 1, "a": 2}]}')
    text = '{"format": "diva-value-model", "version": 2, "features": {"threshold": 20}, "features": {}}'
    with pytest.raises(ModelFileError, match="m.json: not valid JSON .*'features' is given twice"):
        _parse_metadata(text, tmp_path / "m.json")
    folder = tmp_path / "images"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"{i:03d}.png"), np.full((240, 320), 60 * i, np.uint8))
    (folder / "steps.csv").write_text("time_s,time_s\n0,0\n0.5,9\n1.0,10\n")
    with pytest.raises(LogError, match="steps.csv: the header names 'time_s' twice"):
        read_image_folder(folder)


def test_an_action_that_is_not_a_code_is_named_with_the_codes(tmp_path):
    """An audit's action column of JUMP said only "'JUMP' is not an integer"."""
    from diva.sources.log_folder import _columns, read_steps

    path = tmp_path / "steps.csv"
    path.write_text("t,action,time_s\n0,0,0.0\n1,JUMP,0.5\n")
    with pytest.raises(LogError) as caught:
        _columns(path, *read_steps(path, 10))
    said = str(caught.value)
    assert "column 'action' at row 1: 'JUMP' is not an integer (actions are 0 AHEAD, 1 RIGHT, 2 LEFT" in said
