"""Draw the pictures of the arena and the env into docs/.

python docs/make_pictures.py
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from arena.sim import Arena

OUT = Path(__file__).resolve().parent


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    cv2.rectangle(img, (0, 0), (img.shape[1], 18), (0, 0, 0), -1)
    cv2.putText(img, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def follow_render() -> None:
    """DiVAFollow-v0's render: the top-down view beside the follower's camera."""
    import gymnasium as gym

    import diva_gym  # noqa: F401

    env = gym.make("DiVAFollow-v0", render_mode="rgb_array")
    env.reset(seed=3)
    for _ in range(12):
        env.step(0)
    cv2.imwrite(str(OUT / "follow_render.png"), env.render()[:, :, ::-1])
    env.close()


def main() -> None:
    arena = Arena(leader="braitenberg")
    arena.reset(seed=3)
    for _ in range(20):
        arena.step(0)
    cv2.imwrite(str(OUT / "arena_top_down.png"), arena.top_down()[:, :, ::-1])
    follow_render()

    # camera frames with the leader at several distances and bearings, from one spot of the lab
    half = arena.config.robot.size / 2
    eye = np.array([2.0, 2.2])
    heading = 0.35
    tiles = []
    for distance in (0.6, 1.2, 2.4):
        row = []
        for bearing_deg in (20, 0, -20):
            b = heading + math.radians(bearing_deg)
            leader = np.array(
                [eye[0] + distance * math.cos(b), eye[1] + distance * math.sin(b), heading + 0.3]
            )
            follower = np.array(
                [eye[0] - half * math.cos(heading), eye[1] - half * math.sin(heading), heading]
            )
            arena.place(follower, leader)
            frame = arena.render_frame()
            gt = arena.ground_truth()
            row.append(_label(frame, f"{distance:.1f} m, bearing {bearing_deg:+d} deg, visible={gt.visible}"))
        tiles.append(np.hstack(row))
    cv2.imwrite(str(OUT / "camera_frames.png"), np.vstack(tiles))

    detector = cv2.FastFeatureDetector_create(threshold=20)
    follower = np.array([eye[0] - half * math.cos(heading), eye[1] - half * math.sin(heading), heading])
    arena.place(follower, np.array([eye[0] + math.cos(heading), eye[1] + math.sin(heading), heading]))
    frame = arena.render_frame()
    shown = cv2.drawKeypoints(frame, detector.detect(frame), None, color=(0, 0, 255))
    cv2.imwrite(str(OUT / "camera_fast_keypoints.png"), _label(shown, "FAST keypoints, leader at 1 m"))


if __name__ == "__main__":
    main()
