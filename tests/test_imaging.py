"""The compiled image formation against the OpenCV calls it replaced, bit for bit."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from arena.imaging import floor_and_ceiling, gaussian_taps, sample_and_blur

NO_BLUR = np.array([0, 256, 0], dtype=np.int64)


def identity_maps(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Column-major (W, H) maps that read each pixel of a (height, width) image in place."""
    map_u = np.repeat(np.arange(width, dtype=np.float32)[:, None], height, axis=1)
    map_v = np.repeat(np.arange(height, dtype=np.float32)[None, :], width, axis=0)
    return map_u, map_v


@pytest.mark.parametrize("sigma", [0.05, 0.3, 0.7, 0.8, 0.85, 1.0, 1.7, 3.0, 6.0])
@pytest.mark.parametrize("shape", [(240, 320), (7, 5), (2, 2), (1, 4), (3, 1)])
def test_blur_equals_opencv_gaussian_blur(sigma, shape):
    rng = np.random.default_rng(int(sigma * 100) + shape[0])
    image = rng.integers(0, 256, shape, dtype=np.uint8)
    image[: shape[0] // 2] = np.where(image[: shape[0] // 2] > 128, 255, 0)  # hard edges and saturation
    columns = np.empty(image.T.shape, dtype=np.uint8)
    sample_and_blur(np.ascontiguousarray(image.T), *identity_maps(*shape), gaussian_taps(sigma), columns)
    np.testing.assert_array_equal(columns.T, cv2.GaussianBlur(image, (3, 3), sigma))


def test_gaussian_taps_sum_to_one_and_reject_negative_sigma():
    taps = gaussian_taps(0.8)
    assert taps.sum() == 256 and taps[0] == taps[2] < taps[1]
    assert gaussian_taps(0.0).tolist() == [0, 256, 0]  # no blur
    for bad in (-0.5, float("nan")):
        with pytest.raises(ValueError, match="sigma"):
            gaussian_taps(bad)


def test_sampling_equals_opencv_remap_nearest_replicate():
    rng = np.random.default_rng(2)
    atlas = rng.integers(0, 256, (556, 4130), dtype=np.uint8)
    height, width = 240, 320
    map_u = rng.uniform(-100, 4230, (width, height)).astype(np.float32)
    map_v = rng.uniform(-100, 656, (width, height)).astype(np.float32)
    map_u[:, ::3] = np.rint(map_u[:, ::3] * 2) / 2  # ties round half to even
    map_v[:, ::3] = np.rint(map_v[:, ::3] * 2) / 2
    special = np.array(
        [np.nan, np.inf, -np.inf, 3e9, -3e9, 4e4, -4e4, 0.5, 1.5, -0.5, -1.5, 4129.5, 4130.4, 555.5],
        dtype=np.float32,
    )
    for target in (map_u, map_v):
        target.flat[rng.integers(0, target.size, 3000)] = rng.choice(special, 3000)
    columns = np.empty((width, height), dtype=np.uint8)
    sample_and_blur(np.ascontiguousarray(atlas.T), map_u, map_v, NO_BLUR, columns)
    # map_u, map_v are (W, H): OpenCV reads them as the x (column) and y (row) of a (H, W) image
    expected = cv2.remap(
        atlas, map_u.T.copy(), map_v.T.copy(), cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
    )
    np.testing.assert_array_equal(columns.T, expected)


def test_floor_and_ceiling_equal_opencv_add_weighted():
    rng = np.random.default_rng(4)
    width, height, floor_rows = 320, 240, 120
    floor_t = rng.uniform(0, 800, (width, floor_rows)).astype(np.float32)
    floor_a = rng.uniform(-600, 600, (width, floor_rows)).astype(np.float32)
    map_u = np.empty((width, height), dtype=np.float32)
    map_v = np.empty((width, height), dtype=np.float32)
    for _ in range(50):
        heading, x, y = rng.uniform(-math.pi, math.pi), rng.uniform(0, 8), rng.uniform(0, 6)
        c, s = math.cos(heading), math.sin(heading)
        floor_and_ceiling(floor_t, floor_a, c, s, 7.3 + 50 * x, 3.1 + 50 * y, 4100.0, 2.0, map_u, map_v)
        np.testing.assert_array_equal(
            map_u[:, floor_rows:], cv2.addWeighted(floor_t, c, floor_a, s, 7.3 + 50 * x)
        )
        np.testing.assert_array_equal(
            map_v[:, floor_rows:], cv2.addWeighted(floor_t, s, floor_a, -c, 3.1 + 50 * y)
        )
        assert (map_u[:, :floor_rows] == 4100.0).all() and (map_v[:, :floor_rows] == 2.0).all()
