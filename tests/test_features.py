"""diva.method.features: keypoint-count grids."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest

from diva.method.features import KeypointGrid


def textured_blob(col: int, row: int = 120, size: int = 40) -> np.ndarray:
    frame = np.full((240, 320), 128, dtype=np.uint8)
    rng = np.random.default_rng(0)
    for r in range(row - size // 2, row + size // 2 - 6, 12):
        for c in range(col - size // 2, col + size // 2 - 6, 12):
            frame[r : r + 6, c : c + 6] = rng.integers(200, 256)
    # a lens blur and sensor noise, as real and simulated frames have (they break FAST's ties)
    noisy = cv2.GaussianBlur(frame, (3, 3), 0.8) + rng.normal(0, 2, frame.shape)
    return np.clip(noisy, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    ("block", "shape"), [(1, (240, 320)), (2, (120, 160)), (4, (60, 80)), (16, (15, 20))]
)
def test_grid_shapes(block, shape):
    grid = KeypointGrid(block=block)(textured_blob(160))
    assert grid.shape == shape and grid.dtype == np.float32


try:
    import skimage  # noqa: F401 (the hessian extra)

    no_skimage = False
except ImportError:
    no_skimage = True
needs_skimage = pytest.mark.skipif(no_skimage, reason="the hessian detector needs scikit-image")


@pytest.mark.parametrize("detector", ["fast", "orb", "sift", pytest.param("hessian", marks=needs_skimage)])
def test_counts_sum_to_keypoints_and_sit_on_the_texture(detector):
    features = KeypointGrid(detector=detector)
    frame = textured_blob(240)
    grid = features(frame)
    pts = features.keypoints(frame)
    assert grid.sum() == len(pts) > 0
    rows, cols = np.nonzero(grid)
    inside = (abs(cols * 4 - 240) <= 30) & (abs(rows * 4 - 120) <= 30)
    assert grid[rows[inside], cols[inside]].sum() >= 0.9 * grid.sum()  # where the blob is


def test_counting_matches_a_python_loop():
    features = KeypointGrid(block=4)
    frame = cv2.GaussianBlur(
        np.random.default_rng(1).integers(0, 256, (240, 320)).astype(np.uint8), (5, 5), 1
    )
    expected = np.zeros((60, 80), dtype=np.float32)
    for x, y in features.keypoints(frame):
        expected[int(y) // 4, int(x) // 4] += 1
    np.testing.assert_array_equal(features(frame), expected)


def test_empty_frame_has_no_keypoints():
    assert KeypointGrid()(np.zeros((240, 320), dtype=np.uint8)).sum() == 0


def test_transform_stacks_flat_rows():
    features = KeypointGrid()
    frames = np.stack([textured_blob(100), textured_blob(200)])
    X = features.transform(frames)
    assert X.shape == (2, 4800) and X.dtype == np.float32
    np.testing.assert_array_equal(X[1], features(frames[1]).ravel())


@pytest.mark.parametrize("detector", ["fast", "orb"])
def test_transform_in_threads_counts_what_a_hand_loop_counts(detector):
    from arena.sim import Arena

    arena = Arena(leader="braitenberg")
    frames = [arena.reset(seed=3)[0]]
    for t in range(47):  # 48 frames: 3 detector threads of 16 on 2 cores or more
        frames.append(arena.step(t % 3)[0])
    frames = np.stack(frames)
    features = KeypointGrid(detector, threshold=30)
    expected = np.zeros((len(frames), 60, 80), dtype=np.float32)
    detect = (
        cv2.FastFeatureDetector_create(30, True)
        if detector == "fast"
        else cv2.ORB_create(1000, fastThreshold=30)
    )
    for i, frame in enumerate(frames):
        for keypoint in detect.detect(frame, None):
            x, y = keypoint.pt
            if 0 <= x < 320 and 0 <= y < 240:
                expected[i, int(y) // 4, int(x) // 4] += 1
    got = features.transform(frames)
    assert expected.sum() > 1000
    np.testing.assert_array_equal(got, expected.reshape(len(frames), -1))


def test_channel_axis_is_accepted():
    frame = textured_blob(160)
    np.testing.assert_array_equal(KeypointGrid()(frame[:, :, None]), KeypointGrid()(frame))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"detector": "surf"}, "detector"), ({"block": 3}, "block"), ({"threshold": 0}, "threshold")],
)
def test_bad_settings(kwargs, field):
    with pytest.raises(ValueError, match=field):
        KeypointGrid(**kwargs)


def test_bad_frames():
    with pytest.raises(ValueError, match="shape"):
        KeypointGrid()(np.zeros((240, 321), dtype=np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        KeypointGrid()(np.zeros((240, 320), dtype=np.float32))


def test_core_imports_neither_pymunk_nor_the_env():
    """Every module of the method, the sources, the RL wrappers and the live loop runs on a
    real robot's logs: importing them all loads neither the simulator nor the env."""
    code = (
        "import importlib, pkgutil, sys\n"
        "import diva.method, diva.sources, diva.rl\n"
        "names = ['diva.robot.live', 'diva.robot.ros_node']\n"
        "for package in (diva.method, diva.sources, diva.rl):\n"
        "    names += [m.name for m in pkgutil.iter_modules(package.__path__, package.__name__ + '.')]\n"
        "for name in names:\n"
        "    importlib.import_module(name)\n"
        "assert len(names) > 15, names\n"
        "bad = [m for m in ('pymunk', 'diva_gym', 'arena.sim', 'arena.world') if m in sys.modules]\n"
        "print(bad); sys.exit(1 if bad else 0)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_grid_of_counts_points_and_drops_those_outside():
    features = KeypointGrid(block=4)
    grid = features.grid_of(np.array([[0.0, 0.0], [3.9, 3.9], [319.5, 239.5], [320.0, 10.0], [-1.0, 5.0]]))
    assert grid[0, 0] == 2 and grid[59, 79] == 1 and grid.sum() == 3
    frame = textured_blob(160)
    np.testing.assert_array_equal(features.grid_of(features.keypoints(frame)), features(frame))


def test_farther_detects_anew_on_the_downscaled_frame():
    features = KeypointGrid(block=4)
    frame = textured_blob(200, size=80)
    same = features.farther(frame, 1.0)
    np.testing.assert_array_equal(same, features(frame))
    half = features.farther(frame, 0.5)
    rows, cols = np.nonzero(half)
    # the blob's centre (200, 120) moves halfway to the frame's centre: column 180 px = block 45
    assert abs(np.average(cols, weights=half[rows, cols]) - 45) < 2
    assert 0 < half.sum() < same.sum()  # the small squares lose corners
    # by hand: FAST on the frame resized to 160 x 120 (area interpolation), each keypoint
    # moved by the (80, 60) px that centre the small image in the frame, counted per 4-px block
    small = cv2.resize(frame, (160, 120), interpolation=cv2.INTER_AREA)
    expected = np.zeros((60, 80))
    for keypoint in cv2.FastFeatureDetector_create(features.threshold, True).detect(small):
        x, y = keypoint.pt
        expected[int((y + 60) // 4), int((x + 80) // 4)] += 1
    np.testing.assert_array_equal(half, expected)
    with pytest.raises(ValueError, match="factor"):
        features.farther(frame, 1.5)


@needs_skimage
def test_fast_hessian_keypoints_are_the_scale_space_maxima_above_the_threshold():
    from diva.method.hessian import FILTER_SIZES, fast_hessian_keypoints, hessian_determinants

    image = cv2.GaussianBlur(np.random.default_rng(2).integers(0, 256, (96, 128)).astype(np.uint8), (7, 7), 2)
    dets = hessian_determinants(image)
    assert dets.shape == (len(FILTER_SIZES), 96, 128)
    threshold = float(np.percentile(dets, 90))
    expected = set()
    for s in range(1, len(FILTER_SIZES) - 1):  # inner scales only, as SURF
        for r in range(96):
            for c in range(128):
                around = dets[s - 1 : s + 2, max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
                border = FILTER_SIZES[s] // 2 + 1
                inside = border <= r < 96 - border and border <= c < 128 - border
                if inside and dets[s, r, c] > threshold and dets[s, r, c] == around.max():
                    expected.add((c, r))
    found = {(int(c), int(r)) for c, r in fast_hessian_keypoints(image, threshold)}
    assert found == expected and len(found) > 5


@needs_skimage
def test_fast_hessian_finds_a_blob_at_its_centre_and_its_threshold_prunes():
    from diva.method.hessian import fast_hessian_keypoints

    frame = np.full((240, 320), 40, dtype=np.uint8)
    cv2.circle(frame, (200, 100), 9, 220, -1)
    points = fast_hessian_keypoints(frame, 100)
    assert len(points) >= 1 and np.abs(points - [200, 100]).max(axis=1).min() <= 1
    assert len(fast_hessian_keypoints(frame, 10**9)) == 0
    faint = KeypointGrid("hessian")(cv2.GaussianBlur(frame, (0, 0), 20) // 8 + 100)  # no contrast: none
    assert faint.sum() == 0 and KeypointGrid("hessian").threshold == 100


def test_the_hessian_detector_without_scikit_image_names_its_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "skimage.feature", None)
    with pytest.raises(ImportError, match=r"pip install 'diva-rl\[hessian\]'"):
        KeypointGrid("hessian")


def test_the_keypoint_table_gives_every_thresholds_counts_from_one_detection():
    """FAST at t equals FAST at a lower base keeping the scores >= t: the table's counts
    against a detector run at each threshold, on camera frames of the lab."""
    import scipy.sparse as sp

    from diva.method.features import KeypointTable
    from diva_gym.follow_env import DiVAFollowEnv

    env = DiVAFollowEnv()
    obs, _ = env.reset(seed=3)
    frames = [obs[..., 0]]
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, *_ = env.step(int(rng.integers(3)))
        frames.append(obs[..., 0])
    env.close()
    runs = [np.stack(frames[:33]), np.stack(frames[33:])]  # 33 and 8 frames: runs of two lengths
    table = KeypointTable(runs, block=4, base=20)
    assert table.n_frames == 41 and list(table.lengths) == [33, 8]
    for threshold in (20, 21, 40, 60, 100, 120, 160, 200, 255):
        expected = np.concatenate([KeypointGrid("fast", 4, threshold).transform(r) for r in runs])
        got = table.counts(threshold)
        assert sp.isspmatrix_csr(got) and got.dtype == np.float64
        np.testing.assert_array_equal(got.toarray(), expected)
    assert table.counts(20).nnz > table.counts(120).nnz > 0  # the thresholds differ here
    with pytest.raises(ValueError, match="19"):
        table.counts(19)  # below the base: keypoints were never looked for there


def test_the_settings_are_read_only_so_the_grid_cannot_disagree_with_them():
    grid = KeypointGrid("fast", 4, 20)
    for name, value in (("threshold", 120), ("block", 16), ("detector", "orb"), ("grid_shape", (15, 20))):
        with pytest.raises(AttributeError):
            setattr(grid, name, value)
    assert (grid.detector, grid.block, grid.threshold, grid.grid_shape) == ("fast", 4, 20, (60, 80))


def test_transform_takes_one_frame_with_its_channel_axis_as_a_stack_of_one():
    frame = textured_blob(160)
    grid = KeypointGrid()
    expected = grid(frame).ravel()[None]
    np.testing.assert_array_equal(grid.transform(frame[:, :, None]), expected)
    np.testing.assert_array_equal(grid.transform(frame[None, :, :, None]), expected)
    wrong = r"frames must be a stack \(N, 240, 320\).*got shape \(2, 320, 240\)"
    with pytest.raises(ValueError, match=wrong):
        grid.transform(np.zeros((2, 320, 240), np.uint8))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"detector": "fast", "threshold": 256}, r"fast threshold must be an integer in \[1, 255\], got 256"),
        ({"detector": "hessian", "threshold": 100_001}, r"hessian threshold .* \[1, 100000\], got 100001"),
        ({"detector": "fast", "threshold": True}, "got True"),
    ],
)
def test_each_detector_takes_the_thresholds_it_has(kwargs, message):
    with pytest.raises(ValueError, match=message):
        KeypointGrid(**kwargs)


@needs_skimage
def test_a_hessian_threshold_above_255_is_opencvs_usual_range_and_prunes():
    frame = textured_blob(160)
    low, high = KeypointGrid("hessian", 4, 100), KeypointGrid("hessian", 4, 400)
    assert high.threshold == 400
    assert 0 < high(frame).sum() < low(frame).sum()


def test_a_grid_pickled_before_its_settings_were_read_only_still_loads():
    """An object pickled before (its settings in detector, block, threshold and grid_shape)
    by multiprocessing or a cache: the same grid, the same counts."""
    import copy
    import pickle

    grid = KeypointGrid("fast", 16, 60)
    old = object.__new__(KeypointGrid)
    old.__dict__.update({"detector": "fast", "block": 16, "threshold": 60, "grid_shape": (15, 20)})
    again = pickle.loads(pickle.dumps(old))  # __getstate__ of the old dict, __setstate__ of today's
    assert again == grid and again.grid_shape == (15, 20)
    frame = textured_blob(160)
    np.testing.assert_array_equal(again(frame), grid(frame))
    np.testing.assert_array_equal(copy.deepcopy(grid)(frame), grid(frame))


def test_a_sift_grid_keeps_the_threshold_a_saved_model_records():
    """sift ignores its threshold; a model saved with one (diva train once took --threshold 40
    with --detector sift) must still load; diva train refuses one now."""
    frame = textured_blob(160)
    np.testing.assert_array_equal(KeypointGrid("sift", 4, 40)(frame), KeypointGrid("sift", 4, 20)(frame))
