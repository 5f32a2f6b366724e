"""Naive recordings in the simulator, and the irrelevant views of the NOISY lesion.

Two protocols, both Murphy's law (§3.1): the follower starts in the ideal pose behind
the leader, both drive straight ahead, and every later state is worse.

* ``"go_ahead"`` (the paper's, §4.4): both robots on GoAhead; drift bends their paths
  apart, so the leader drifts sideways out of view.
* ``"speed_mismatch"``: the same, but the leader drives slower or faster than the
  follower (a speed factor 1 - m or 1 + m, m drawn uniformly in [0.2, 0.5]; slower in
  the even runs, faster in the odd ones), so that the distance drifts too: the
  follower runs into a slower leader, or a faster one shrinks into the distance.
  These runs teach V that a leader too near or too far is worse than the start.

And one for the docking task (§5, ``arena.docking``):

* ``"undock"``: both robots start docked (the follower's camera 0.2 m behind the dock's
  centre); the dock undocks, driving away on GoAhead with drift at half the nominal
  speed, while the follower holds still (STOP): the dock shrinks and slides out of view.
"""

from __future__ import annotations

import math
import shutil
import warnings
from pathlib import Path

import numpy as np

from arena.actions import Action
from arena.config import MIN_START_DISTANCE, ArenaConfig
from arena.docking import UNDOCK_SPEED_FACTOR, undock_arena, undock_curvature
from arena.leader import GoAhead
from arena.sim import Arena
from diva.experiments.protocol import FOLLOW_PROTOCOLS, MAX_STEPS, RECORD_PROTOCOLS
from diva.fileio import loads_strict
from diva.sources.log_folder import TrajectoryWriter
from diva.sources.runs_folder import debris, folder_lock, is_empty, next_index, replace_folder, staging_folder
from diva.sources.trajectory import STEP_SECONDS, TRUTH_COLUMNS, LogError, Trajectory

FOLDER_PREFIX = {"go_ahead": "traj", "speed_mismatch": "speed", "undock": "undock"}
SPEED_MISMATCH = (0.2, 0.5)  # range of m in the leader's speed factor 1 -/+ m
WRITE_MODES = ("new", "append", "overwrite")


def speed_factor(seed: int, index: int) -> float:
    """The leader's speed factor of speed-mismatch run ``index`` of a recording seeded ``seed``."""
    m = float(np.random.default_rng([seed, index]).uniform(*SPEED_MISMATCH))
    return 1.0 - m if index % 2 == 0 else 1.0 + m


def undock_run(index_seed: int, steps: int, layout: str | None = "lab", curvature: float = 0.0):
    """One naive undocking run (``arena.docking``), streamed as :func:`naive_run`: the
    follower holds still (STOP) while the dock drives away from the docked pose along an
    arc of ``curvature`` (1/m)."""
    arena = undock_arena(layout, curvature)
    cam = arena.config.camera
    meta = {
        "source": "sim",
        "seed": index_seed,
        "protocol": "undock",
        "task": "dock",
        "leader_policy": "go_ahead",
        "leader_speed_factor": UNDOCK_SPEED_FACTOR,
        "leader_curvature": float(curvature),
        "follower_policy": "stop",
        "layout": layout,
        "camera": {"width": cam.width, "height": cam.height, "hfov": cam.hfov},
        "notes": "DiVA docking run (paper §5): the robots start docked; the dock drives away, "
        "the follower holds still",
    }

    def frames():
        yield arena.reset(seed=index_seed, start_distance=MIN_START_DISTANCE)
        for _ in range(steps - 1):
            yield arena.step(Action.STOP)

    return meta, frames(), Action.STOP


def naive_run(index_seed: int, steps: int, layout: str | None = "lab", leader_speed_factor: float = 1.0):
    """One naive run, streamed: its metadata, an iterator of its ``steps`` (frame, ground
    truth) pairs and the follower's action, both robots on GoAhead, the leader at
    ``leader_speed_factor`` times the nominal speed (1.0: the paper's protocol)."""
    arena = Arena(ArenaConfig(layout=layout), leader=GoAhead(leader_speed_factor))
    cam = arena.config.camera
    protocol = "go_ahead" if leader_speed_factor == 1.0 else "speed_mismatch"
    meta = {
        "source": "sim",
        "seed": index_seed,
        "protocol": protocol,
        "leader_policy": "go_ahead",
        "leader_speed_factor": float(leader_speed_factor),
        "follower_policy": "go_ahead",
        "layout": layout,
        "camera": {"width": cam.width, "height": cam.height, "hfov": cam.hfov},
        "notes": "DiVA training run (paper §4.4): follower placed behind the leader, both GoAhead"
        + ("" if protocol == "go_ahead" else f", the leader at {leader_speed_factor:.3f} x the speed"),
    }

    def frames():
        yield arena.reset(seed=index_seed)
        for _ in range(steps - 1):
            yield arena.step(Action.AHEAD)

    return meta, frames(), Action.AHEAD


def _truth_row(gt) -> dict:
    return {
        "visible": gt.visible,
        "bearing": gt.bearing,
        "distance": gt.distance,
        "gt_action": int(gt.gt_action),
    }


def record_go_ahead(
    index_seed: int, steps: int, layout: str | None = "lab", leader_speed_factor: float = 1.0
) -> Trajectory:
    """One naive trajectory in memory (:func:`naive_run`), with ground truth."""
    meta, run, action = naive_run(index_seed, steps, layout, leader_speed_factor)
    frames, truths = zip(*run, strict=True)
    rows = [_truth_row(gt) for gt in truths]
    truth = {c: np.array([r[c] for r in rows]) for c in TRUTH_COLUMNS}
    return Trajectory(np.stack(frames), np.full(steps, int(action)), None, truth, meta)


def write_naive_run(
    path: Path,
    index_seed: int,
    steps: int,
    layout: str | None = "lab",
    leader_speed_factor: float = 1.0,
    protocol: str | None = None,
    curvature: float = 0.0,
) -> Path:
    """One naive run written as a log folder frame by frame: its frames are never all held.
    ``protocol`` "undock" records :func:`undock_run` (its dock's arc ``curvature``, 1/m);
    otherwise :func:`naive_run`."""
    if protocol == "undock":
        meta, run, action = undock_run(index_seed, steps, layout, curvature)
    else:
        meta, run, action = naive_run(index_seed, steps, layout, leader_speed_factor)
    with TrajectoryWriter(path, TRUTH_COLUMNS) as writer:
        for t, (frame, gt) in enumerate(run):
            writer.append(frame, action, t * STEP_SECONDS, _truth_row(gt))
        return writer.close(meta)


def record_logs(
    out_dir: str | Path,
    trajectories: int = 11,
    steps: int = 128,
    seed: int = 0,
    layout: str | None = "lab",
    progress=None,
    protocol: str = "go_ahead",
    mode: str = "new",
) -> list[Path]:
    """Record and write ``trajectories`` naive runs of each protocol asked for.

    ``protocol``: "go_ahead" (out_dir/traj_000, traj_001, ..., reset seeds seed, seed + 1,
    ...), "speed_mismatch" (out_dir/speed_000, ..., reset seeds seed + trajectories, ...)
    or "both" (both sets). ``progress(1)`` after each run.

    ``mode``: "new" refuses a folder that holds anything; "append" numbers the new runs
    after the last ones (and their seeds with them; a run whose protocol and seed the folder
    already holds is refused); "overwrite" records a complete new folder beside the old one
    and renames it into place. One writer at a time: a second one is refused.
    """
    if protocol not in RECORD_PROTOCOLS:
        raise ValueError(f"protocol must be one of {RECORD_PROTOCOLS}, got {protocol!r}")
    if mode not in WRITE_MODES:
        raise ValueError(f"mode must be one of {WRITE_MODES}, got {mode!r}")
    if not (isinstance(steps, int) and 2 <= steps <= MAX_STEPS):
        raise ValueError(f"steps must be an integer in [2, {MAX_STEPS}], got {steps!r}")
    out = _record_folder(out_dir)
    with folder_lock(out):
        for left in debris(out):
            warnings.warn(
                f"{left}: left by an interrupted write; not used (delete it when sure)", stacklevel=2
            )
        if mode == "new" and not is_empty(out):
            raise LogError(
                f"{out}: already holds files; pass --append to add runs or --overwrite to replace them"
            )
        target = staging_folder(out) if mode == "overwrite" and out.exists() else out
        try:
            paths = _record_into(
                target,
                out if mode == "append" else None,
                trajectories,
                steps,
                seed,
                layout,
                progress,
                protocol,
            )
            if target != out:
                replace_folder(target, out)
                paths = [out / p.name for p in paths]
        finally:
            if target != out and target.exists():
                shutil.rmtree(target, ignore_errors=True)
    return paths


def _record_folder(out_dir) -> Path:
    """The folder to record into, resolved (so that the lock and the renames act on the folder
    itself, whatever path names it); refused when it is empty, a file, or holds the working
    folder."""
    if not str(out_dir).strip():
        raise ValueError("out_dir: an empty path (give the folder to record into)")
    out = Path(out_dir).resolve()
    if out.exists() and not out.is_dir():
        raise LogError(f"{out_dir}: is a file, not a folder to record into")
    above = next((a for a in out.parents if a.exists()), None)
    if above is not None and not above.is_dir():
        raise LogError(f"{out_dir}: {above} is a file, so no folder can be made under it")
    if out == Path.cwd().resolve() or out in Path.cwd().resolve().parents:
        raise LogError(f"{out_dir}: is the working folder or holds it; record into a folder of its own")
    return out


def _planned(
    existing: Path | None, trajectories: int, seed: int, protocol: str
) -> list[tuple[str, int, int]]:
    """(protocol, run number, reset seed) of every run to record, checked against what
    ``existing`` holds (append) before any is written."""
    held = _recorded_seeds(existing) if existing is not None else set()
    plan = []
    for name in FOLLOW_PROTOCOLS if protocol == "both" else (protocol,):
        start = next_index(existing, FOLDER_PREFIX[name]) if existing is not None else 0
        first_seed = seed + trajectories if name == "speed_mismatch" else seed
        for k in range(start, start + trajectories):
            if (name, first_seed + k) in held:
                raise LogError(
                    f"{existing}: already holds a {name} run with seed {first_seed + k}; pass another --seed"
                )
            plan.append((name, k, first_seed + k))
    return plan


def _record_into(target: Path, existing: Path | None, trajectories, steps, seed, layout, progress, protocol):
    """The runs, written into ``target``; numbered after those of ``existing`` (append)."""
    paths = []
    for name, k, run_seed in _planned(existing, trajectories, seed, protocol):
        factor = speed_factor(seed, k) if name == "speed_mismatch" else 1.0
        curvature = undock_curvature(seed, k) if name == "undock" else 0.0
        path = target / f"{FOLDER_PREFIX[name]}_{k:03d}"
        paths.append(write_naive_run(path, run_seed, steps, layout, factor, name, curvature))
        if progress:
            progress(1)
    return paths


def _recorded_seeds(folder: Path) -> set[tuple[str, int]]:
    """(protocol, seed) of the runs a log folder holds, from their meta.json."""
    held = set()
    for meta_path in folder.glob("*/meta.json") if folder.exists() else []:
        try:
            meta = loads_strict(meta_path.read_text())
        except (OSError, ValueError, RecursionError) as exc:
            raise LogError(f"{meta_path}: unreadable ({type(exc).__name__}: {exc})") from None
        seed = meta.get("seed") if isinstance(meta, dict) else None
        if isinstance(seed, int) and not isinstance(seed, bool):
            held.add((str(meta.get("protocol", "go_ahead")), seed))
    return held


def protocol_of(trajectory: Trajectory) -> str:
    """The naive protocol a trajectory was recorded with ("go_ahead" when its log says none)."""
    return str(trajectory.meta.get("protocol", "go_ahead"))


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


def record_closed_loop(spec, seed: int, max_steps: int = 128, layout: str | None = "lab") -> Trajectory:
    """One episode of ``spec``'s policy (a :class:`~diva.experiments.policies.PolicySpec`)
    with the Braitenberg leader, recorded as a log (its frames, its actions, ground truth)
    until the track is lost or ``max_steps`` frames: the test runs that §5 adds to the
    training logs of iterative DiVA."""
    import gymnasium as gym

    import diva_gym  # noqa: F401

    env = gym.make("DiVAFollow-v0", leader="braitenberg", layout=layout, actions=spec.actions)
    policy = spec.build()
    policy.reset(seed=seed)
    obs, info = env.reset(seed=seed)
    frames, actions, infos = [obs[:, :, 0]], [], [info]
    while len(frames) < max_steps:
        action = policy.act(obs, info)
        obs, _reward, terminated, _truncated, info = env.step(int(action))
        actions.append(int(action))
        if terminated:
            break
        frames.append(obs[:, :, 0])
        infos.append(info)
    actions = (actions + [int(Action.AHEAD)])[: len(frames)]  # the action taken at each kept frame
    truth = {
        "visible": np.array([i["visible"] for i in infos]),
        "bearing": np.array([i["leader_bearing"] for i in infos]),
        "distance": np.array([i["leader_distance"] for i in infos]),
        "gt_action": np.array([i["gt_action"] for i in infos]),
    }
    meta = {
        "source": "sim",
        "seed": seed,
        "protocol": "closed_loop",
        "leader_policy": "braitenberg",
        "follower_policy": spec.name,
        "layout": layout,
        "notes": "iterative DiVA (paper §5): the controller's own run behind a Braitenberg leader",
    }
    return Trajectory(np.stack(frames), np.array(actions), None, truth, meta)
