"""Train DiVA on a video, as a robot's footage would be: here a video of the simulated
follower's camera on a naive run, written at 25 fps, then read at the control rate, trained
on (one run: the settings the selection chooses most often) and replayed.

    python examples/train_on_video.py --out video-demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np

import diva_gym  # noqa: F401
from diva.cli import main as diva


def record_video(path: Path, seconds: float, fps: float = 25.0) -> None:
    """A naive run (both robots straight ahead) filmed at ``fps``: each 0.5 s control step's
    frame held for as long as it lasts."""
    env = gym.make("DiVAFollow-v0", leader="go_ahead", max_episode_steps=10_000)
    obs, _ = env.reset(seed=0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (320, 240), isColor=False)
    for i in range(int(seconds * fps)):
        if i and np.floor(i / fps * 2) > np.floor((i - 1) / fps * 2):  # a new control step
            obs, *_ = env.step(0)
        writer.write(obs[:, :, 0])
    writer.release()
    env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--out", type=Path, default=Path("video-demo"))
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    video = args.out / "run.mkv"
    record_video(video, args.seconds)
    model = args.out / "model.npz"
    assert diva(["train", str(video), "--out", str(model)]) == 0  # one run: no selection
    assert diva(["replay", str(video), "--model", str(model), "--out", str(args.out / "replay.csv")]) == 0
    print(f"trained {model} on {video}; its decisions, frame by frame: {args.out / 'replay.csv'}")


if __name__ == "__main__":
    main()
