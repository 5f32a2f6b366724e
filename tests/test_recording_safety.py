"""`diva record` never mixes or loses runs: a non-empty folder is refused unless told,
--append numbers after the last run, --overwrite renames a complete copy into place, one
writer at a time, and a kill at any moment leaves the old runs or the new ones, whole."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from diva.cli import main
from diva.sources.read import read_trajectories
from diva.sources.runs_folder import debris, folder_lock


def recorded(folder: Path) -> dict[str, int]:
    """Each run's folder name and the reset seed its meta.json records."""
    return {p.name: json.loads((p / "meta.json").read_text())["seed"] for p in sorted(folder.iterdir())}


def record(folder: Path, *extra: str) -> int:
    return main(["-q", "record", "--out", str(folder), "--steps", "4", "--protocol", "go_ahead", *extra])


def test_a_folder_that_holds_runs_is_refused_and_left_as_it_was(tmp_path, capsys):
    logs = tmp_path / "logs"
    assert record(logs, "--trajectories", "2") == 0
    before = recorded(logs)
    assert record(logs, "--trajectories", "1", "--seed", "50") == 2
    err = capsys.readouterr().err
    assert "already holds files" in err and "--append" in err and "--overwrite" in err
    assert recorded(logs) == before


def test_append_numbers_after_the_last_run_and_refuses_a_seed_it_holds(tmp_path, capsys):
    logs = tmp_path / "logs"
    assert record(logs, "--trajectories", "2", "--seed", "10") == 0
    assert record(logs, "--trajectories", "2", "--append") == 0  # runs 2 and 3: seeds 0 + 2, 0 + 3
    assert recorded(logs) == {"traj_000": 10, "traj_001": 11, "traj_002": 2, "traj_003": 3}
    capsys.readouterr()
    assert record(logs, "--trajectories", "1", "--append", "--seed", "7") == 2  # run 4: 7 + 4 = 11, held
    assert "already holds a go_ahead run with seed 11" in capsys.readouterr().err
    assert len(recorded(logs)) == 4


def test_overwrite_replaces_the_whole_folder(tmp_path):
    logs = tmp_path / "logs"
    assert record(logs, "--trajectories", "3", "--seed", "100") == 0
    (logs / "notes.txt").write_text("the old recording's notes")
    assert record(logs, "--trajectories", "1", "--overwrite") == 0
    assert recorded(logs) == {"traj_000": 0}
    assert debris(logs) == [] and sorted(p.name for p in tmp_path.iterdir()) == [".logs.lock", "logs"]


def test_a_second_writer_is_refused(tmp_path, capsys):
    logs = tmp_path / "logs"
    with folder_lock(logs):  # another recording holds the folder
        assert record(logs, "--trajectories", "1") == 2
    assert "another process is writing into it" in capsys.readouterr().err
    assert not logs.exists() or not any(logs.iterdir())
    assert record(logs, "--trajectories", "1") == 0  # the lock is free again


@pytest.mark.parametrize(
    "bad", [["--out", ""], ["--out", "x", "--steps", "100000000"], ["--out", "x", "--steps", "1"]]
)
def test_bad_record_arguments(tmp_path, bad, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main(["record", *bad])
    assert exit_info.value.code == 2 and capsys.readouterr().err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def _killed_record(folder: Path, delay: float, *extra: str) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "diva",
            "-q",
            "record",
            "--out",
            str(folder),
            "--steps",
            "6",
            "--protocol",
            "go_ahead",
            "--trajectories",
            "3",
            *extra,
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


def test_a_killed_overwrite_leaves_the_old_runs_or_the_new_ones_whole(tmp_path):
    """SIGKILL at seeded moments (from before the imports end to after the last write)."""
    rng = np.random.default_rng(7)
    old_seeds = {"traj_000": 100, "traj_001": 101, "traj_002": 102}
    new_seeds = {"traj_000": 0, "traj_001": 1, "traj_002": 2}
    outcomes = set()
    for i, delay in enumerate(rng.uniform(0.5, 4.0, 8)):
        logs = tmp_path / f"logs{i}"
        assert record(logs, "--trajectories", "3", "--seed", "100") == 0
        _killed_record(logs, float(delay), "--overwrite")
        if not logs.exists():  # killed in the instant between the two renames: both copies kept
            left = debris(logs)
            assert any(p.suffix == ".old" for p in left) and any(p.suffix == ".recording" for p in left)
            outcomes.add("between")
            continue
        state = recorded(logs)
        assert state in (old_seeds, new_seeds), (delay, state)
        assert len(read_trajectories([logs])) == 3  # every run whole and readable
        assert not list(logs.glob(".*"))  # no partial run inside
        outcomes.add("old" if state == old_seeds else "new")
    assert outcomes <= {"old", "new", "between"}


def test_a_killed_new_recording_holds_only_whole_runs(tmp_path):
    rng = np.random.default_rng(11)
    for i, delay in enumerate(rng.uniform(0.5, 4.0, 6)):
        logs = tmp_path / f"logs{i}"
        _killed_record(logs, float(delay))
        runs = [p for p in logs.iterdir() if not p.name.startswith(".")] if logs.exists() else []
        assert [p.name for p in sorted(runs)] == [f"traj_{k:03d}" for k in range(len(runs))]
        if runs:
            trajs = read_trajectories(sorted(runs))
            assert all(len(t) == 6 for t in trajs)


def test_readers_skip_and_report_what_a_killed_writer_left(tmp_path):
    logs = tmp_path / "logs"
    assert record(logs, "--trajectories", "2") == 0
    (logs / ".traj_002.x1y2.partial" / "frames").mkdir(parents=True)
    with pytest.warns(UserWarning, match=r"\.traj_002\.x1y2\.partial: left by an interrupted write"):
        assert len(read_trajectories([logs])) == 2


def test_a_killed_train_leaves_the_old_model_or_the_new_one(tmp_path):
    """diva train writes one model file atomically: SIGKILL at seeded moments, then the
    model loads and is the old one or the new one."""
    from diva.method.model import ValueModel

    logs = tmp_path / "logs"
    assert record(logs, "--trajectories", "2", "--steps", "12") == 0
    model = tmp_path / "m.npz"

    def train(C: str) -> list[str]:
        return [
            sys.executable,
            "-m",
            "diva",
            "-q",
            "train",
            str(logs),
            "--out",
            str(model),
            "--paper",
            "--C",
            C,
        ]

    subprocess.run(train("1e-3"), check=True, capture_output=True)
    new = tmp_path / "new.npz"
    subprocess.run([*train("1e-5")[:-4], str(new), "--paper", "--C", "1e-5"], check=True, capture_output=True)
    versions = [ValueModel.load(p).weights for p in (model, new)]
    assert not np.array_equal(*versions)
    old_bytes = model.read_bytes()
    for delay in np.random.default_rng(3).uniform(0.5, 4.0, 5):
        model.write_bytes(old_bytes)  # the old model again
        proc = subprocess.Popen(train("1e-5"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(float(delay))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        weights = ValueModel.load(model).weights
        assert any(np.array_equal(weights, v) for v in versions), delay


def test_append_of_both_protocols_checks_every_seed_before_writing(tmp_path, capsys):
    logs = tmp_path / "logs"
    # speed runs 0 and 1 of seed 10: reset seeds 10 + 2 + 0 and 10 + 2 + 1 = 12, 13
    assert record(logs, "--protocol", "speed_mismatch", "--trajectories", "2", "--seed", "10") == 0
    before = recorded(logs)
    # seed 9, both: go-ahead runs 0-1 (seeds 9, 10) are new, but speed run 2 is 9 + 2 + 2 = 13: held
    assert record(logs, "--protocol", "both", "--trajectories", "2", "--seed", "9", "--append") == 2
    assert "already holds a speed_mismatch run with seed 13" in capsys.readouterr().err
    assert recorded(logs) == before  # not one go-ahead run was written before the check


@pytest.mark.parametrize("kind", ["file", "symlink"])
def test_overwrite_of_a_file_is_refused_and_a_symlinked_folder_locked_as_itself(tmp_path, kind, capsys):
    real = tmp_path / "real"
    assert record(real, "--trajectories", "1") == 0
    target = tmp_path / "target"
    if kind == "file":
        target.write_text("not a folder")
        assert record(target, "--trajectories", "1", "--overwrite") == 2
        assert "is a file" in capsys.readouterr().err and target.read_text() == "not a folder"
    else:
        target.symlink_to(real)
        with folder_lock(real.resolve()):  # a writer holds the folder under its own name
            assert record(target, "--trajectories", "1", "--overwrite") == 2
        assert "another process is writing" in capsys.readouterr().err
        assert recorded(real) == {"traj_000": 0}


def test_the_working_folder_is_never_recorded_over(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert record(Path("."), "--trajectories", "1", "--overwrite") == 2
    assert "working folder" in capsys.readouterr().err and list(tmp_path.iterdir()) == []
