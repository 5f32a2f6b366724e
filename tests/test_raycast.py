"""The compiled camera against the whole-array NumPy and OpenCV formulation it replaced."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arena.config import ArenaConfig, RobotConfig
from arena.sim import Arena
from tests.numpy_raycast import numpy_render


@pytest.mark.parametrize("layout", ["lab", None])
def test_compiled_frames_equal_the_numpy_formulation(layout):
    arena = Arena(ArenaConfig(layout=layout), leader="braitenberg")
    arena.reset(seed=11)
    actions = np.random.default_rng(2).integers(0, 3, 80)
    compared = leader_seen = 0
    for i, action in enumerate(actions):
        arena.step(int(action), render=False)
        pose, leader, legs = arena.camera_pose(), arena.world.leader.pose, arena.walker_legs()
        noise = None if i % 2 else i  # every other frame with sensor noise, from twin Generators
        compiled = arena.camera.render(
            pose, leader, legs, None if noise is None else np.random.default_rng(noise)
        )
        oracle = numpy_render(
            arena.camera, pose, leader, legs, None if noise is None else np.random.default_rng(noise)
        )
        np.testing.assert_array_equal(compiled, oracle)
        compared += 1
        leader_seen += arena.ground_truth().visible
    assert compared == 80 and leader_seen > 0


def test_compiled_frames_equal_the_numpy_formulation_from_random_poses():
    arena = Arena(ArenaConfig(layout="lab"))
    arena.reset(seed=0)
    rng = np.random.default_rng(4)
    legs = arena.walker_legs()
    for _ in range(40):
        x, y = rng.uniform([0.2, 0.2], [arena.layout.width - 0.2, arena.layout.depth - 0.2])
        pose = np.array([x, y, rng.uniform(-np.pi, np.pi)])
        # the leader close ahead, off to a side, or absent
        offset = rng.uniform(0.2, 1.5)
        leader = pose + np.array([offset * np.cos(pose[2]), offset * np.sin(pose[2]), 0.3])
        leader[1] += rng.uniform(-0.3, 0.3)
        for leader_pose in (leader, None):
            np.testing.assert_array_equal(
                arena.camera.render(pose, leader_pose, legs, None),
                numpy_render(arena.camera, pose, leader_pose, legs),
            )


def test_renders_where_numba_finds_no_writable_cache_folder():
    """A read-only install with a read-only home: the kernel compiles without its disk cache."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="tests.no_numba_cache.NoCacheFolder")
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")])
    code = "from arena.sim import Arena; frame, _ = Arena().reset(seed=0); print(frame.shape, frame.dtype)"
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "(240, 320) uint8"


def test_an_edit_of_a_function_the_kernel_inlines_from_another_file_recompiles_it(tmp_path):
    """render_columns (raycast.py) inlines the blur of imaging.py; numba stamps its cache with
    raycast.py alone, so the kernel's cache is stamped with every kernel file. In a copy of
    the package: a frame rendered and cached, then the blur's rounding edited in imaging.py,
    must give the frame that a compile without any cache gives, not the cached one."""
    root = Path(__file__).resolve().parents[1]
    shutil.copytree(root / "arena", tmp_path / "arena", ignore=shutil.ignore_patterns("__pycache__"))
    code = (
        "import hashlib; from arena.sim import Arena; frame, _ = Arena().reset(seed=0); "
        "print(hashlib.sha256(frame.tobytes()).hexdigest())"
    )

    def frame_hash(**extra) -> str:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(root)]), **extra)
        env.pop("NUMBA_CACHE_DIR", None)
        done = subprocess.run(
            [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
        )
        assert done.returncode == 0, done.stderr
        return done.stdout.strip()

    before = frame_hash()
    assert list((tmp_path / "arena" / "__pycache__").glob("raycast.render_columns-*.nbi"))
    imaging = tmp_path / "arena" / "imaging.py"
    text = imaging.read_text()
    rounding = "_HALF = np.float32(32768.0)"
    assert text.count(rounding) == 1
    imaging.write_text(text.replace(rounding, "_HALF = np.float32(0.0)"))  # the blur floors
    after = frame_hash()
    uncached = frame_hash(NUMBA_CACHE_LOCATOR_CLASSES="tests.no_numba_cache.NoCacheFolder")
    assert after == uncached != before


@pytest.mark.parametrize("size", [0.25, 0.34])
def test_leader_faces_are_its_corners_seen_from_anywhere(size):
    """The compiled scene puts the leader's faces where NumPy's rotation of its corners does:
    exactly for the default robot (its half size is a power of two), and to the last bit
    of rounding for others."""
    arena = Arena(ArenaConfig(layout="lab", robot=RobotConfig(size=size)))
    arena.reset(seed=0)
    camera, rng = arena.camera, np.random.default_rng(5)
    half = size / 2
    local = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    for _ in range(200):
        eye = rng.uniform(0, 6, 2)
        lx, ly, heading = rng.uniform(0, 6), rng.uniform(0, 6), rng.uniform(-np.pi, np.pi)
        c, s = np.cos(heading), np.sin(heading)
        corners = local @ np.array([[c, s], [-s, c]]) + np.array([lx, ly])
        seg = camera.scene(eye, np.array([lx, ly, heading]), arena.walker_legs())
        faces = slice(len(seg.start) - 4, None)
        if size == 0.25:
            np.testing.assert_array_equal(seg.start[faces], corners)
        else:
            np.testing.assert_allclose(seg.start[faces], corners, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(seg.extent[faces], seg.start[faces][[1, 2, 3, 0]] - seg.start[faces])
    without = camera.scene(eye, None, arena.walker_legs())
    assert len(without.start) == len(seg.start) - 4
