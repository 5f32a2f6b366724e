"""The benchmarks keep working: their quick modes run in CI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def test_sb3_baselines_quick(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = subprocess.run(
        [sys.executable, str(BENCH / "sb3_baselines.py"), "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads((tmp_path / "sb3_baselines_quick.json").read_text())
    methods = {(r["method"], r["observation"]) for r in report["rows"]}
    for name in ("DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Oracle"):
        assert any(m == name for m, _ in methods)
    for algo in ("PPO", "A2C", "DQN"):
        assert (algo, "image") in methods and (algo, "features") in methods
    for r in report["rows"]:
        assert 0 <= r["mean"] <= report["max_steps"] and r["episodes"] == report["episodes"]
        assert r["reward"] == (r["method"] in ("PPO", "A2C", "DQN"))
    assert "only 1 seed" in report["notes"][0]
    table = (tmp_path / "sb3_baselines_quick.md").read_text()
    assert table.startswith("| method | observation | env steps of data | reward |")
    assert (tmp_path / "sb3_follow_vs_steps_quick.png").stat().st_size > 10_000
    assert list((tmp_path / "models").glob("*.zip"))  # models stay under the ignored folder


def test_drift_calibration_prints_the_paper_beside_the_simulation():
    out = subprocess.run(
        [sys.executable, str(BENCH / "drift_calibration.py"), "--episodes", "20"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    assert "simulated" in out and "paper" in out and "52.7" in out and "ratio" in out


def test_env_speed_prints_paired_ratios():
    pytest.importorskip("Box2D")  # CarRacing-v3, the baseline
    out = subprocess.run(
        [sys.executable, str(BENCH / "env_speed.py"), "--steps", "60", "--repeats", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()[2:5]}
    assert set(rows) == {"DiVAFollow-v0", "CarRacing-v3", "ratio"}
    assert all(float(v) > 0 for v in rows["DiVAFollow-v0"] + rows["CarRacing-v3"])
    assert rows["ratio"][0].endswith("x") and "target >= 20x" in out
