"""Go-ahead recordings (§4.4) and the irrelevant views of the NOISY lesion, in the simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from arena.actions import Action
from arena.config import ArenaConfig
from arena.sim import Arena
from diva.logs import Trajectory, write_trajectory


def record_go_ahead(index_seed: int, steps: int, layout: str | None = "lab") -> Trajectory:
    """One go-ahead trajectory: both robots on GoAhead for ``steps`` frames, with ground truth."""
    arena = Arena(ArenaConfig(layout=layout), leader="go_ahead")
    frame, gt = arena.reset(seed=index_seed)
    frames, truths = [frame], [gt]
    for _ in range(steps - 1):
        frame, gt = arena.step(Action.AHEAD)
        frames.append(frame)
        truths.append(gt)
    truth = {
        "visible": np.array([g.visible for g in truths]),
        "bearing": np.array([g.bearing for g in truths]),
        "distance": np.array([g.distance for g in truths]),
        "gt_action": np.array([int(g.gt_action) for g in truths]),
    }
    cam = arena.config.camera
    meta = {
        "source": "sim",
        "seed": index_seed,
        "leader_policy": "go_ahead",
        "follower_policy": "go_ahead",
        "layout": layout,
        "camera": {"width": cam.width, "height": cam.height, "hfov": cam.hfov},
        "notes": "DiVA training run (paper §4.4): follower placed behind the leader, both GoAhead",
    }
    return Trajectory(np.stack(frames), np.zeros(steps, dtype=int), None, truth, meta)


def record_logs(
    out_dir: str | Path,
    trajectories: int = 11,
    steps: int = 128,
    seed: int = 0,
    layout: str | None = "lab",
    progress=None,
) -> list[Path]:
    """Record and write ``trajectories`` go-ahead logs as out_dir/traj_000, traj_001, ..."""
    out = Path(out_dir)
    paths = []
    for k in range(trajectories):
        traj = record_go_ahead(seed + k, steps, layout)
        paths.append(write_trajectory(traj, out / f"traj_{k:03d}", overwrite=True))
        if progress:
            progress(1)
    return paths


def irrelevant_views(count: int, seed: int = 0, layout: str | None = "lab") -> np.ndarray:
    """Frames a robot records before it really follows: a wall close up, or a person's legs.

    Like the paper's Fig. 2 (the whiteboard, the experimenter's feet): the leader is
    never in view. Returns uint8 (count, 240, 320).
    """
    arena = Arena(ArenaConfig(layout=layout), leader="go_ahead")
    arena.reset(seed=seed)
    rng = np.random.default_rng(seed)
    half = arena.config.robot.size / 2
    frames = []
    while len(frames) < count:
        legs = arena.walker_legs()
        if len(legs) and rng.random() < 0.4:  # the experimenter's feet
            target = legs[int(rng.integers(len(legs)))]
            heading = float(rng.uniform(-math.pi, math.pi))
            dist = float(rng.uniform(0.35, 0.6))
            x, y = target[0] - dist * math.cos(heading), target[1] - dist * math.sin(heading)
        else:  # a wall close up
            wall = int(rng.integers(4))
            along = float(
                rng.uniform(0.8, 0.8 + (arena.layout.width if wall % 2 == 0 else arena.layout.depth) - 1.6)
            )
            dist = float(rng.uniform(0.3, 0.6))
            x, y, heading = {
                0: (along, dist, -math.pi / 2),
                1: (arena.layout.width - dist, along, 0.0),
                2: (along, arena.layout.depth - dist, math.pi / 2),
                3: (dist, along, math.pi),
            }[wall]
            heading += float(rng.normal(0, 0.2))
        if not arena.world.is_free(x, y, half * 1.2):
            continue
        back = (x - 2.0 * math.cos(heading), y - 2.0 * math.sin(heading), heading)
        arena.place(
            np.array([x - half * math.cos(heading), y - half * math.sin(heading), heading]), np.array(back)
        )
        if arena.ground_truth().visible:
            continue
        frames.append(arena.render_frame())
    return np.stack(frames)
