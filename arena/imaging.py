"""The camera's image formation, compiled: from texture coordinates to the final frame.

:func:`develop` takes the ray-caster's per-pixel texture coordinates and makes
the frame in one pass over its pixels: it samples the texture atlas, applies
the lens's 3 x 3 Gaussian blur and adds the sensor noise. :func:`floor_and_ceiling`
writes the coordinates of the pixels that show no surface.

Each step reproduces, bit for bit, the OpenCV call it replaced (the tests
compare them on real and synthetic frames), so that recorded results stand:

* ``cv2.addWeighted`` on float32 arrays: ``fma(a, alpha, fma(b, beta, gamma))``
  with float32 weights;
* ``cv2.remap`` with ``INTER_NEAREST`` and ``BORDER_REPLICATE``: coordinates
  rounded half to even and clamped to the atlas;
* ``cv2.GaussianBlur`` of a uint8 image with a 3 x 3 kernel: OpenCV's bit-exact
  fixed-point filter, taps in 1/256, one rounding at the end, borders reflected
  without repeating the edge (``BORDER_REFLECT_101``);
* ``cv2.add`` and ``cv2.subtract`` on uint8: saturating.

Doing it in one compiled pass saves the calls' overhead and the traffic of
three intermediate images, about half the time of a frame.
"""

from __future__ import annotations

import math

import numpy as np

from arena.jit import compile_kernel, fma32

_ROUNDING = np.float32(1.5 * 2**23)  # x + this - this rounds a float32 |x| < 2**22 half to even


@compile_kernel
def _texel(coordinate: np.float32, last: np.float32) -> np.uint32:
    """The atlas index that ``cv2.remap`` (nearest, replicated border) reads for a coordinate:
    rounded half to even and clamped to [0, last]; NaN reads the last texel, as OpenCV's does.

    Branch-free (selects) and unsigned, so that the loop calling it vectorises and numba
    indexes with it without a negative-index check.
    """
    beyond = last + np.float32(1.0)  # float32 throughout: the rounding needs it
    x = coordinate if coordinate < beyond else beyond  # NaN too
    x = x if x > np.float32(-1.0) else np.float32(-1.0)
    x = (x + _ROUNDING) - _ROUNDING
    x = x if x < last else last
    x = x if x > 0 else np.float32(0.0)
    return np.uint32(np.int32(x))


@compile_kernel
def floor_and_ceiling(
    floor_t: np.ndarray,
    floor_a: np.ndarray,
    cos_heading: float,
    sin_heading: float,
    floor_u0: float,
    floor_v0: float,
    ceiling_u: float,
    ceiling_v: float,
    map_u: np.ndarray,
    map_v: np.ndarray,
) -> None:
    """Write the ceiling's and the floor's atlas coordinates into ``map_u``/``map_v``.

    floor_t, floor_a: (W, H_floor) float32, each floor pixel's depth and lateral offset
    in atlas pixels for a camera at the origin facing +x; the floor rows are the last
    H_floor of the image. cos_heading, sin_heading: the camera's heading; floor_u0,
    floor_v0: the camera's position in atlas coordinates; ceiling_u, ceiling_v: the
    atlas pixel of the ceiling. map_u, map_v: (W, H) float32, column-major, written.
    """
    width, height = map_u.shape
    first_floor_row = height - floor_t.shape[1]
    cu, su = np.float32(cos_heading), np.float32(sin_heading)
    nc = np.float32(-cos_heading)
    gu, gv = np.float32(floor_u0), np.float32(floor_v0)
    cu_ceiling, cv_ceiling = np.float32(ceiling_u), np.float32(ceiling_v)
    for c in range(width):
        column_u = map_u[c]
        column_v = map_v[c]
        for r in range(first_floor_row):
            column_u[r] = cu_ceiling
            column_v[r] = cv_ceiling
        depth = floor_t[c]
        lateral = floor_a[c]
        for k in range(floor_t.shape[1]):
            column_u[first_floor_row + k] = fma32(depth[k], cu, fma32(lateral[k], su, gu))
            column_v[first_floor_row + k] = fma32(depth[k], su, fma32(lateral[k], nc, gv))


@compile_kernel
def develop(
    atlas_columns: np.ndarray,
    map_u: np.ndarray,
    map_v: np.ndarray,
    blur_taps: np.ndarray,
    noise_pos: np.ndarray,
    noise_neg: np.ndarray,
    noise_offset: int,
    frame: np.ndarray,
) -> None:
    """Sample, blur and add noise: the frame ``frame`` (H, W) uint8, written in place.

    atlas_columns: (columns, rows) uint8, the texture atlas transposed, so that a column of
    a surface reads contiguous memory; map_u, map_v: (W, H) float32, each pixel's atlas
    column and row, column-major; blur_taps: (3,) int64, the 1-D kernel in 1/256
    (symmetric, summing to 256), or empty for no blur; noise_pos, noise_neg: uint8
    buffers of signed noise, read from ``noise_offset`` in row-major pixel order, or
    empty for no noise.
    """
    width, height = map_u.shape
    n_columns, n_rows = atlas_columns.shape
    last_column, last_row = np.float32(n_columns - 1), np.float32(n_rows - 1)
    texels = atlas_columns.reshape(-1)
    stride = np.uint32(n_rows)
    sampled = np.empty((width, height), dtype=np.uint8)
    index = np.empty(height, dtype=np.uint32)
    for c in range(width):
        column_u, column_v, out = map_u[c], map_v[c], sampled[c]
        for r in range(height):  # vectorised
            index[r] = _texel(column_u[r], last_column) * stride + _texel(column_v[r], last_row)
        for r in range(height):  # a gather
            out[r] = texels[index[r]]

    if blur_taps.shape[0] == 3:
        side, centre = np.int32(blur_taps[0]), np.int32(blur_taps[1])
        # Exact integers, so the order of the two passes does not matter: first along a
        # column's contiguous rows, then across columns.
        along = np.empty((width, height), dtype=np.int32)
        for c in range(width):
            column, out = sampled[c], along[c]
            above, here, below = column[: height - 2], column[1 : height - 1], column[2:]
            inner = out[1 : height - 1]
            for k in range(height - 2):
                inner[k] = side * (np.int32(above[k]) + np.int32(below[k])) + centre * np.int32(here[k])
            out[0] = 2 * side * np.int32(column[1]) + centre * np.int32(column[0])
            out[height - 1] = 2 * side * np.int32(column[height - 2]) + centre * np.int32(column[height - 1])
        blurred = np.empty((width, height), dtype=np.uint8)
        for c in range(width):
            left = along[1] if c == 0 else along[c - 1]
            right = along[width - 2] if c == width - 1 else along[c + 1]
            middle, out = along[c], blurred[c]
            for r in range(height):
                out[r] = min((side * (left[r] + right[r]) + centre * middle[r] + 32768) >> 16, 255)
        sampled = blurred
    # column-major to the frame's row-major
    for r in range(height):
        row = frame[r]
        for c in range(width):
            row[c] = sampled[c, r]

    if noise_pos.shape[0] > 0:
        flat = frame.reshape(-1)
        size = flat.shape[0]
        plus = noise_pos[noise_offset : noise_offset + size]
        minus = noise_neg[noise_offset : noise_offset + size]
        for i in range(size):
            value = min(np.int32(flat[i]) + np.int32(plus[i]), 255) - np.int32(minus[i])
            flat[i] = max(value, 0)


def gaussian_taps(sigma: float) -> np.ndarray:
    """OpenCV's fixed-point 3-tap Gaussian for ``sigma`` (px): (3,) int64 in 1/256.

    As ``cv2.GaussianBlur`` builds it for uint8 images: the double-precision
    kernel, its side taps rounded half to even to 1/256, the centre taking the rest.
    """
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0, got {sigma!r}")
    side = math.exp(-0.125 / (sigma * sigma) * 4.0)
    norm = 1.0 / (2.0 * side + 1.0)
    side_fixed = round(side * norm * 256.0)  # Python rounds half to even, as cvRound does
    return np.array([side_fixed, 256 - 2 * side_fixed, side_fixed], dtype=np.int64)
