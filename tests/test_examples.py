"""The examples run, each with a tiny budget (their defaults are a user's)."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(script: str, *args: str, cwd: Path) -> str:
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=600, cwd=cwd
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.mark.parametrize("script", ["ppo_camera.py", "ppo_keypoints.py"])
def test_sb3_examples_train_and_evaluate(script, tmp_path):
    pytest.importorskip("stable_baselines3")
    out = run(script, "--timesteps", "256", "--episodes", "1", cwd=tmp_path)
    assert "after 256 steps" in out and "follow steps" in out


def test_diva_as_a_reward(tmp_path):
    pytest.importorskip("stable_baselines3")
    args = ["--timesteps", "256", "--runs", "2", "--steps", "16", "--episodes", "1", "--mode", "replace"]
    assert "DiVA's value (replace) after 256 steps" in run("diva_reward.py", *args, cwd=tmp_path)


def test_training_on_a_video(tmp_path):
    out = run("train_on_video.py", "--out", str(tmp_path / "demo"), "--seconds", "8", cwd=tmp_path)
    rows = list(csv.DictReader((tmp_path / "demo" / "replay.csv").open()))
    assert len(rows) == 16  # 8 s at 25 fps, read at 2 Hz: one row a control step
    assert "trained" in out and "one run" in out
