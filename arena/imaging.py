"""The camera's image formation, compiled: from texture coordinates to the blurred frame.

:func:`floor_and_ceiling_column` writes the texels of a column's pixels that show
no surface; the ray-caster (:mod:`arena.raycast`) writes the others; then
:func:`sample_and_blur_column` samples the texture atlas and blurs along the
column, and :func:`blur_across_columns` finishes the lens's 3 x 3 Gaussian blur.
(The camera leaves transposing the frame and adding the sensor noise to OpenCV,
which does both faster.)

Each step reproduces, bit for bit, the OpenCV call it replaced (the tests
compare them on real and synthetic frames), so that recorded results stand:

* ``cv2.addWeighted`` on float32 arrays: ``fma(a, alpha, fma(b, beta, gamma))``
  with float32 weights;
* ``cv2.remap`` with ``INTER_NEAREST`` and ``BORDER_REPLICATE``: coordinates
  rounded half to even and clamped to the atlas;
* ``cv2.GaussianBlur`` of a uint8 image with a 3 x 3 kernel: OpenCV's bit-exact
  fixed-point filter, taps in 1/256, one rounding at the end, borders reflected
  without repeating the edge (``BORDER_REFLECT_101``).

Compiled passes save the calls' overhead and the traffic of intermediate images.
"""

from __future__ import annotations

import math

import numpy as np

from arena.jit import compile_kernel, fma

_ROUNDING = np.float32(1.5 * 2**23)  # x + this - this rounds a float32 |x| < 2**22 half to even
_HALF = np.float32(32768.0)  # half of the blur's 1 / 65536, in float32
_SCALE = np.float32(1.0 / 65536.0)


@compile_kernel
def texel(coordinate: np.float32, last: np.float32) -> np.uint32:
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
def texel_index(u: np.float32, v: np.float32, n_columns: int, n_rows: int) -> np.uint32:
    """The flat index, into the column-major (transposed) atlas of ``n_columns`` x ``n_rows``,
    of the texel that ``cv2.remap`` reads at atlas column ``u`` and row ``v``."""
    return texel(u, np.float32(n_columns - 1)) * np.uint32(n_rows) + texel(v, np.float32(n_rows - 1))


@compile_kernel
def floor_parameters(
    cos_heading: float,
    sin_heading: float,
    floor_u0: float,
    floor_v0: float,
    ceiling_u: float,
    ceiling_v: float,
    n_columns: int,
    n_rows: int,
):
    """What :func:`floor_and_ceiling_column` takes from a camera pose: the heading's cosine
    and sine and the camera's atlas position in float32 (``cv2.addWeighted``'s weights),
    and the ceiling's texel."""
    ceiling = texel_index(np.float32(ceiling_u), np.float32(ceiling_v), n_columns, n_rows)
    return (
        np.float32(cos_heading),
        np.float32(sin_heading),
        np.float32(floor_u0),
        np.float32(floor_v0),
        ceiling,
    )


@compile_kernel
def floor_and_ceiling_column(
    depth: np.ndarray,
    lateral: np.ndarray,
    cos_heading: np.float32,
    sin_heading: np.float32,
    floor_u0: np.float32,
    floor_v0: np.float32,
    ceiling: np.uint32,
    n_columns: int,
    n_rows: int,
    texels: np.ndarray,
) -> None:
    """One column of :func:`floor_and_ceiling`: depth, lateral (H_floor,) float32; the
    heading's cosine and sine and the camera's atlas position, float32; the ceiling's
    texel; texels (H,) uint32, written."""
    first_floor_row = texels.shape[0] - depth.shape[0]
    for r in range(first_floor_row):
        texels[r] = ceiling
    floor = texels[first_floor_row:]
    minus_cos = -cos_heading
    for k in range(depth.shape[0]):
        u = fma(depth[k], cos_heading, fma(lateral[k], sin_heading, floor_u0))
        v = fma(depth[k], sin_heading, fma(lateral[k], minus_cos, floor_v0))
        floor[k] = texel_index(u, v, n_columns, n_rows)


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
    n_columns: int,
    n_rows: int,
    texels: np.ndarray,
) -> None:
    """Write the texels of the ceiling and the floor into ``texels``: the whole frame at
    once, as the tests compare it with OpenCV (the camera works column by column).

    floor_t, floor_a: (W, H_floor) float32, each floor pixel's depth and lateral offset
    in atlas pixels for a camera at the origin facing +x; the floor rows are the last
    H_floor of the image. cos_heading, sin_heading: the camera's heading; floor_u0,
    floor_v0: the camera's position in atlas coordinates; ceiling_u, ceiling_v: the
    atlas pixel of the ceiling; n_columns, n_rows: the atlas's size. texels: (W, H) uint32,
    column-major, each pixel's :func:`texel_index`, written.
    """
    cu, su, gu, gv, ceiling = floor_parameters(
        cos_heading, sin_heading, floor_u0, floor_v0, ceiling_u, ceiling_v, n_columns, n_rows
    )
    for c in range(texels.shape[0]):
        floor_and_ceiling_column(
            floor_t[c], floor_a[c], cu, su, gu, gv, ceiling, n_columns, n_rows, texels[c]
        )


@compile_kernel
def sample_and_blur_column(
    flat_atlas: np.ndarray,
    texels: np.ndarray,
    side: np.int32,
    centre: np.int32,
    sampled: np.ndarray,
    along: np.ndarray,
) -> None:
    """Gather one column's texels from the flattened column-major atlas and blur them along
    the column: texels (H,) uint32; sampled (H,) float32 scratch; along (H,) uint16, the
    first-pass sums (at most 255 * 256), written. In float32, exact for these integers and
    vectorised, as in :func:`blur_across_columns`."""
    height = texels.shape[0]
    for r in range(height):  # a gather
        sampled[r] = flat_atlas[texels[r]]
    side, centre = np.float32(side), np.float32(centre)
    if height == 1:
        along[0] = np.uint16((2 * side + centre) * sampled[0])
        return
    above, here, below, inner = (
        sampled[: height - 2],
        sampled[1 : height - 1],
        sampled[2:],
        along[1 : height - 1],
    )
    for k in range(height - 2):
        inner[k] = np.uint16(side * (above[k] + below[k]) + centre * here[k])
    along[0] = np.uint16(2 * side * sampled[1] + centre * sampled[0])
    along[height - 1] = np.uint16(2 * side * sampled[height - 2] + centre * sampled[height - 1])


@compile_kernel
def blur_across_columns(along: np.ndarray, side: np.int32, centre: np.int32, columns: np.ndarray) -> None:
    """The blur's second pass, across the columns of the first-pass sums ``along`` (W, H)
    uint16, rounded once: the frame ``columns`` (W, H) uint8, written.

    In float32, which is exact here: every sum is an integer below 255 * 256 * 256 < 2**24,
    and 1 / 65536 is a power of two. numba would do integer arithmetic in int64, which
    AVX2 cannot multiply in vectors; float32 vectorises 8 wide (1.5x this pass).
    """
    width, height = along.shape
    weight_side, weight_centre = np.float32(side), np.float32(centre)
    for c in range(width):
        if width == 1:
            left = right = along[0]
        else:
            left = along[1] if c == 0 else along[c - 1]
            right = along[width - 2] if c == width - 1 else along[c + 1]
        middle, out = along[c], columns[c]
        for r in range(height):
            total = weight_side * (np.float32(left[r]) + np.float32(right[r])) + weight_centre * np.float32(
                middle[r]
            )
            out[r] = np.uint8(min(np.floor((total + _HALF) * _SCALE), np.float32(255.0)))


@compile_kernel
def sample_and_blur(
    atlas_columns: np.ndarray, texels: np.ndarray, blur_taps: np.ndarray, columns: np.ndarray
) -> None:
    """Sample the atlas and blur: the frame, column by column, into ``columns`` (W, H) uint8;
    the whole frame from a texel map, as the tests compare it with OpenCV.

    atlas_columns: (columns, rows) uint8, the texture atlas transposed, so that a column of
    a surface reads contiguous memory; texels: (W, H) uint32, each pixel's
    :func:`texel_index`; blur_taps: (3,) int64, the 1-D kernel in 1/256 (symmetric,
    summing to 256; (0, 256, 0) for no blur). The blur is done in exact integers, so the
    order of its two passes does not matter: first along each column as it is sampled,
    then across columns.
    """
    width, height = texels.shape
    flat = atlas_columns.reshape(-1)
    side, centre = np.int32(blur_taps[0]), np.int32(blur_taps[1])
    sampled = np.empty(height, dtype=np.float32)
    along = np.empty((width, height), dtype=np.uint16)
    for c in range(width):
        sample_and_blur_column(flat, texels[c], side, centre, sampled, along[c])
    blur_across_columns(along, side, centre, columns)


def gaussian_taps(sigma: float) -> np.ndarray:
    """OpenCV's fixed-point 3-tap Gaussian for ``sigma`` (px): (3,) int64 in 1/256.

    As ``cv2.GaussianBlur`` builds it for uint8 images: the double-precision
    kernel, its side taps rounded half to even to 1/256, the centre taking the rest.
    ``sigma`` = 0 gives (0, 256, 0), no blur.
    """
    if sigma == 0:
        return np.array([0, 256, 0], dtype=np.int64)
    if not sigma > 0:
        raise ValueError(f"sigma must be >= 0, got {sigma!r}")
    side = math.exp(-0.125 / (sigma * sigma) * 4.0)
    norm = 1.0 / (2.0 * side + 1.0)
    side_fixed = round(side * norm * 256.0)  # Python rounds half to even, as cvRound does
    return np.array([side_fixed, 256 - 2 * side_fixed, side_fixed], dtype=np.int64)
