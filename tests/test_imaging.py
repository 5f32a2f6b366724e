"""The compiled image formation against the OpenCV calls it replaced, bit for bit."""

from __future__ import annotations

import math

import cv2
import numba
import numpy as np
import pytest

from arena.imaging import floor_and_ceiling, gaussian_taps, sample_and_blur, texel_index

NO_BLUR = np.array([0, 256, 0], dtype=np.int64)


@numba.njit
def texels_of(map_u: np.ndarray, map_v: np.ndarray, n_columns: int, n_rows: int) -> np.ndarray:
    """Each pixel's texel_index, from (W, H) float32 atlas columns and rows."""
    out = np.empty(map_u.shape, dtype=np.uint32)
    for c in range(map_u.shape[0]):
        for r in range(map_u.shape[1]):
            out[c, r] = texel_index(map_u[c, r], map_v[c, r], n_columns, n_rows)
    return out


def identity_texels(height: int, width: int) -> np.ndarray:
    """Column-major (W, H) texels that read each pixel of a (height, width) image in place."""
    map_u = np.repeat(np.arange(width, dtype=np.float32)[:, None], height, axis=1)
    map_v = np.repeat(np.arange(height, dtype=np.float32)[None, :], width, axis=0)
    return texels_of(map_u, map_v, width, height)


@pytest.mark.parametrize("sigma", [0.05, 0.3, 0.7, 0.8, 0.85, 1.0, 1.7, 3.0, 6.0])
@pytest.mark.parametrize("shape", [(240, 320), (7, 5), (2, 2), (1, 4), (3, 1)])
def test_blur_equals_opencv_gaussian_blur(sigma, shape):
    rng = np.random.default_rng(int(sigma * 100) + shape[0])
    image = rng.integers(0, 256, shape, dtype=np.uint8)
    image[: shape[0] // 2] = np.where(image[: shape[0] // 2] > 128, 255, 0)  # hard edges and saturation
    columns = np.empty(image.T.shape, dtype=np.uint8)
    sample_and_blur(np.ascontiguousarray(image.T), identity_texels(*shape), gaussian_taps(sigma), columns)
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
    sample_and_blur(np.ascontiguousarray(atlas.T), texels_of(map_u, map_v, 4130, 556), NO_BLUR, columns)
    # map_u, map_v are (W, H): OpenCV reads them as the x (column) and y (row) of a (H, W) image
    expected = cv2.remap(
        atlas, map_u.T.copy(), map_v.T.copy(), cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
    )
    np.testing.assert_array_equal(columns.T, expected)


def test_floor_and_ceiling_equal_opencv_add_weighted():
    rng = np.random.default_rng(4)
    width, height, floor_rows, n_columns, n_rows = 320, 240, 120, 4130, 556
    floor_t = rng.uniform(0, 800, (width, floor_rows)).astype(np.float32)
    floor_a = rng.uniform(-600, 600, (width, floor_rows)).astype(np.float32)
    texels = np.empty((width, height), dtype=np.uint32)
    for _ in range(50):
        heading, x, y = rng.uniform(-math.pi, math.pi), rng.uniform(0, 8), rng.uniform(0, 6)
        c, s = math.cos(heading), math.sin(heading)
        gu, gv = 7.3 + 50 * x, 3.1 + 50 * y
        floor_and_ceiling(floor_t, floor_a, c, s, gu, gv, 4100.0, 2.0, n_columns, n_rows, texels)
        map_u = cv2.addWeighted(floor_t, c, floor_a, s, gu)
        map_v = cv2.addWeighted(floor_t, s, floor_a, -c, gv)
        np.testing.assert_array_equal(texels[:, floor_rows:], texels_of(map_u, map_v, n_columns, n_rows))
        assert (texels[:, :floor_rows] == 4100 * n_rows + 2).all()
