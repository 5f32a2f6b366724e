"""The camera's compiled inner loop: one ray per image column against every surface.

``surface_layers`` takes the scene's vertical surfaces as floor segments and
finds what each column sees; ``paint_column`` writes, for every pixel of a column
that shows a surface, the texel of the texture atlas to sample, over the floor's
and ceiling's. ``render_columns`` does the whole frame, column by column: texels,
sampling and the lens blur (:mod:`arena.imaging`).

Each column keeps up to ``LAYERS`` hits: the nearest, then the nearest farther
one whose top rises above it in the image, and so on, so that a nearer, lower
object hides the bottom of a taller one behind it. The arithmetic follows the
earlier NumPy formulation operation for operation (float64 geometry, float32
texture coordinates), so frames are bit-identical to it.

Compiled with numba because a vectorised NumPy version spends most of its time
in the overhead of some sixty small array calls per frame.
"""

from __future__ import annotations

import math

import numpy as np

from arena.imaging import (
    blur_across_columns,
    floor_and_ceiling_column,
    floor_parameters,
    sample_and_blur_column,
    texel_index,
)
from arena.jit import compile_kernel, fma

NEAR = 0.02  # metres: nearer hits are ignored
LAYERS = 3
_DEPTH_EPS = 1e-6  # metres: a farther layer must be at least this much farther
_TOP_EPS = 0.5  # pixels: ... and rise at least this much above the nearer one


@compile_kernel
def surface_layers(
    surfaces: tuple,
    pose: np.ndarray,
    slopes: np.ndarray,
    rows_y: np.ndarray,
    mount_height: float,
    focal: float,
):
    """Each column's visible surfaces: up to ``LAYERS`` of them, nearest first.

    Shapes and units:
      surfaces: (start, extent, height, u0, u_scale): start, extent (N, 2) m, each surface's
      floor segment as start and start-to-end vector; height (N,) m; u0 (N,) atlas column of
      the segment's start; u_scale (N,) atlas columns per metre along it;
      pose: (3,) the camera's x (m), y (m) and heading (rad);
      slopes: (W,) each column's rightward ray slope (x - cx) / f, evenly spaced, ascending;
      rows_y: (H,) float32, each row's image y below the horizon (px), ascending;
      mount_height: m; focal: px.

    Returns the layers, a tuple of (LAYERS, W) arrays: depth t (m), top and bottom image y
    (px; +inf and -inf where a column has no such layer) and atlas column u; and two
    (LAYERS,) arrays: the first and one past the last row any column of each layer covers.
    """
    start, extent, height, u0, u_scale = surfaces
    hit_count, hit_seg, hit_t, hit_s, seg_len = _ray_hits(start, extent, pose, slopes)
    layers = _nearest_layers(hit_count, hit_seg, hit_t, hit_s, seg_len, surfaces, mount_height, focal)
    band_start, band_end = _layer_bands(layers[1], layers[2], rows_y)
    return layers[0], layers[1], layers[2], layers[3], band_start, band_end


@compile_kernel
def _ray_hits(start: np.ndarray, extent: np.ndarray, pose: np.ndarray, slopes: np.ndarray):
    """Every ray-segment hit, segment by segment: per column its number of hits (W,), and
    for each hit its segment, depth t (m) and position s (0..1) along the segment (W, N);
    and each segment's length (N,) m.

    A segment wholly behind the camera or wholly outside one side of the view is culled;
    the others only need the columns between the slopes of their end points (the whole
    width when one is behind)."""
    n_seg = start.shape[0]
    width = slopes.shape[0]
    eye_x, eye_y, heading = pose[0], pose[1], pose[2]
    fwd_x, fwd_y = math.cos(heading), math.sin(heading)
    right_x, right_y = math.sin(heading), -math.cos(heading)
    kmax = slopes[width - 1] * 1.05
    cx = 0.5 * (width - 1)
    per_slope = (width - 1) / (slopes[width - 1] - slopes[0])  # columns per unit of slope
    hit_count = np.zeros(width, dtype=np.int64)
    hit_seg = np.empty((width, max(n_seg, 1)), dtype=np.int64)
    hit_t = np.empty((width, max(n_seg, 1)))
    hit_s = np.empty((width, max(n_seg, 1)))
    seg_len = np.empty(n_seg)  # m
    for i in range(n_seg):
        ex, ey = extent[i, 0], extent[i, 1]
        qx, qy = start[i, 0] - eye_x, start[i, 1] - eye_y
        px, py = qx + ex, qy + ey
        d0 = qx * fwd_x + qy * fwd_y
        d1 = px * fwd_x + py * fwd_y
        l0 = qx * right_x + qy * right_y
        l1 = px * right_x + py * right_y
        ahead = d0 > 0 and d1 > 0
        if max(d0, d1) <= NEAR:
            continue
        if ahead and (l0 > kmax * d0 and l1 > kmax * d1 or l0 < -kmax * d0 and l1 < -kmax * d1):
            continue
        seg_len[i] = math.sqrt(ex * ex + ey * ey)
        c_lo, c_hi = 0, width - 1
        if d0 > NEAR and d1 > NEAR:
            k0, k1 = l0 / d0, l1 / d1
            c_lo = max(c_lo, int(math.floor(cx + min(k0, k1) * per_slope)) - 2)
            c_hi = min(c_hi, int(math.ceil(cx + max(k0, k1) * per_slope)) + 2)
        num_t = qx * ey - qy * ex
        for c in range(c_lo, c_hi + 1):
            dx = fwd_x + slopes[c] * right_x  # un-normalised ray direction with unit depth
            dy = fwd_y + slopes[c] * right_y
            denom = dx * ey - dy * ex
            t = num_t / denom  # depth along the optical axis
            s = (qx * dy - qy * dx) / denom  # position along the segment, 0..1
            if s >= 0.0 and s <= 1.0 and t > NEAR:
                n = hit_count[c]
                hit_seg[c, n], hit_t[c, n], hit_s[c, n] = i, t, s
                hit_count[c] = n + 1
    return hit_count, hit_seg, hit_t, hit_s, seg_len


@compile_kernel
def _nearest_layers(hit_count, hit_seg, hit_t, hit_s, seg_len, surfaces: tuple, mount_height, focal):
    """Per column and layer, from :func:`_ray_hits`' hits: depth, top and bottom image rows,
    atlas column, each (LAYERS, W). A layer is the nearest hit farther than the layer in
    front of it whose top rises above that layer's top."""
    _, _, height, u0, u_scale = surfaces
    width = hit_count.shape[0]
    layer_t = np.zeros((LAYERS, width))
    layer_top = np.full((LAYERS, width), np.inf)
    layer_bottom = np.full((LAYERS, width), -np.inf)
    layer_u = np.zeros((LAYERS, width))
    top_col = np.empty(hit_seg.shape[1])
    for c in range(width):
        n_hits = hit_count[c]
        for h in range(n_hits):
            # image y of the hit's top edge
            top_col[h] = (mount_height - height[hit_seg[c, h]]) * focal / hit_t[c, h]
        limit_t = 0.0
        limit_top = np.inf
        for layer in range(LAYERS):
            best = np.inf
            best_h = -1
            for h in range(n_hits):
                t = hit_t[c, h]
                if t > limit_t + _DEPTH_EPS and top_col[h] < limit_top - _TOP_EPS and t < best:
                    best = t
                    best_h = h
            if best_h < 0:
                break
            i = hit_seg[c, best_h]
            layer_t[layer, c] = best
            layer_top[layer, c] = top_col[best_h]
            # a farther layer only shows above the nearer one
            layer_bottom[layer, c] = min(mount_height * focal / best, limit_top)
            layer_u[layer, c] = u0[i] + hit_s[c, best_h] * seg_len[i] * u_scale[i]
            limit_t = best
            limit_top = top_col[best_h]
    return layer_t, layer_top, layer_bottom, layer_u


@compile_kernel
def _layer_bands(layer_top: np.ndarray, layer_bottom: np.ndarray, rows_y: np.ndarray):
    """The band of rows each layer can cover, over all columns: its first row and one past
    its last, each (LAYERS,)."""
    n_rows = rows_y.shape[0]
    band_start = np.zeros(LAYERS, dtype=np.int64)
    band_end = np.zeros(LAYERS, dtype=np.int64)
    for layer in range(LAYERS):
        min_top = np.inf
        max_bottom = -np.inf
        for c in range(layer_top.shape[1]):
            min_top = min(min_top, layer_top[layer, c])
            max_bottom = max(max_bottom, layer_bottom[layer, c])
        r0 = 0
        while r0 < n_rows and rows_y[r0] < min_top:
            r0 += 1
        r1 = r0
        while r1 < n_rows and rows_y[r1] <= max_bottom:
            r1 += 1
        band_start[layer], band_end[layer] = r0, r1
    return band_start, band_end


@compile_kernel
def paint_column(
    c: int,
    layers: tuple,
    rows_y: np.ndarray,
    surface_rows_per_depth: float,
    surface_alpha: np.float32,
    atlas_columns: int,
    atlas_rows: int,
    texels: np.ndarray,
) -> None:
    """Write the texels of column ``c``'s surfaces into ``texels`` (H,) uint32, far layers
    first, each only over the rows it covers; other rows keep what they held (floor and
    ceiling).

    layers: what :func:`surface_layers` returns; surface_rows_per_depth: atlas rows per
    image row per metre of depth; surface_alpha: atlas row of the horizon at depth 0;
    atlas_columns, atlas_rows: the atlas's size. A texel is
    :func:`arena.imaging.texel_index` of the float32 atlas column and row.
    """
    layer_t, layer_top, layer_bottom, layer_u, band_start, band_end = layers
    for layer in range(LAYERS - 1, -1, -1):
        r0, r1 = band_start[layer], band_end[layer]
        lo = np.float32(layer_top[layer, c])
        hi = np.float32(layer_bottom[layer, c])
        if not lo <= hi:
            continue
        # rows_y rises by one pixel per row: start near lo and hi, then settle exactly
        r = min(max(int(lo - rows_y[0]), r0), r1)
        while r > r0 and rows_y[r - 1] >= lo:
            r -= 1
        while r < r1 and rows_y[r] < lo:
            r += 1
        end = min(max(int(hi - rows_y[0]), r), r1)
        while end > r and rows_y[end - 1] > hi:
            end -= 1
        while end < r1 and rows_y[end] <= hi:
            end += 1
        beta = np.float32(layer_t[layer, c] * surface_rows_per_depth)
        u = np.float32(layer_u[layer, c])
        # 1-D views indexed from 0 spare numba's negative-index check, so the loop vectorises
        column = texels[r:end]
        column_y = rows_y[r:end]
        for k in range(end - r):
            column[k] = texel_index(u, column_y[k] * beta + surface_alpha, atlas_columns, atlas_rows)


@compile_kernel
def render_columns(
    surfaces: tuple,
    pose: np.ndarray,
    slopes: np.ndarray,
    rows_y: np.ndarray,
    optics: tuple,
    floor_t: np.ndarray,
    floor_a: np.ndarray,
    floor_view: tuple,
    atlas_columns: np.ndarray,
    blur_taps: np.ndarray,
    columns: np.ndarray,
) -> None:
    """The blurred, noise-free frame, column by column, into ``columns`` (W, H) uint8.

    For each column: the floor's and the ceiling's texels
    (:func:`arena.imaging.floor_and_ceiling_column`), the surfaces' over them
    (:func:`paint_column`), then the atlas sampled and blurred along the column
    (:func:`arena.imaging.sample_and_blur_column`), all while the column is in cache;
    then the blur across columns. surfaces, pose, slopes, rows_y: as :func:`surface_layers`;
    optics: (mount_height m, focal px, surface_rows_per_depth, surface_alpha float32), as
    :func:`surface_layers` and :func:`paint_column`; floor_t, floor_a and floor_view (cos and
    sin of the heading, floor_u0, floor_v0, ceiling_u, ceiling_v): as
    :func:`arena.imaging.floor_and_ceiling`; atlas_columns: the (columns, rows) uint8 atlas
    transposed; blur_taps: (3,) int64 in 1/256.
    """
    mount_height, focal, surface_rows_per_depth, surface_alpha = optics
    cos_heading, sin_heading, floor_u0, floor_v0, ceiling_u, ceiling_v = floor_view
    width, height_px = columns.shape
    n_columns, n_rows = atlas_columns.shape
    flat = atlas_columns.reshape(-1)
    layers = surface_layers(surfaces, pose, slopes, rows_y, mount_height, focal)
    cu, su, gu, gv, ceiling = floor_parameters(
        cos_heading, sin_heading, floor_u0, floor_v0, ceiling_u, ceiling_v, n_columns, n_rows
    )
    side, centre = np.int32(blur_taps[0]), np.int32(blur_taps[1])
    texels = np.empty(height_px, dtype=np.uint32)
    sampled = np.empty(height_px, dtype=np.float32)
    along = np.empty((width, height_px), dtype=np.uint16)
    for c in range(width):
        floor_and_ceiling_column(floor_t[c], floor_a[c], cu, su, gu, gv, ceiling, n_columns, n_rows, texels)
        paint_column(c, layers, rows_y, surface_rows_per_depth, surface_alpha, n_columns, n_rows, texels)
        sample_and_blur_column(flat, texels, side, centre, sampled, along[c])
    blur_across_columns(along, side, centre, columns)


@compile_kernel
def moving_surfaces(
    fixed: np.ndarray,
    moving: np.ndarray,
    radius: np.ndarray,
    eye_x: float,
    eye_y: float,
    leader_local: np.ndarray,
    leader_pose: np.ndarray,
    start: np.ndarray,
    extent: np.ndarray,
) -> None:
    """The surfaces that move with the eye or in the scene, as floor segments.

    Thin round legs are billboards: segments across each leg, facing the eye. fixed:
    (N, 2) m, then moving: (M, 2) m, the legs' centres; radius: (N + M,) m; eye_x,
    eye_y: m. The leader's four faces follow: leader_local, (4, 2) m, its corners in its
    own frame; leader_pose, (x m, y m, cos heading, sin heading), or empty for no leader.
    start, extent: (N + M + 4, 2) m, each segment's start and start-to-end vector (a leg's
    from its left edge to its right as the eye sees it), written.
    """
    n_fixed = fixed.shape[0]
    n_legs = n_fixed + moving.shape[0]
    for i in range(n_legs):
        if i < n_fixed:
            x, y = fixed[i, 0], fixed[i, 1]
        else:
            x, y = moving[i - n_fixed, 0], moving[i - n_fixed, 1]
        to_x, to_y = x - eye_x, y - eye_y
        scale = radius[i] / max(math.sqrt(to_x * to_x + to_y * to_y), 1e-6)
        right_x, right_y = to_y * scale, -to_x * scale
        start[i, 0] = x - right_x
        start[i, 1] = y - right_y
        extent[i, 0] = 2 * right_x
        extent[i, 1] = 2 * right_y
    if leader_pose.shape[0] == 0:
        return
    lx, ly, c, s = leader_pose[0], leader_pose[1], leader_pose[2], leader_pose[3]
    # corners = leader_local @ [[c, s], [-s, c]] + (lx, ly), rounded as NumPy's matmul
    # (BLAS: one fused multiply-add per element) rounds it
    for k in range(4):
        a, b = leader_local[k, 0], leader_local[k, 1]
        start[n_legs + k, 0] = fma(b, -s, a * c) + lx
        start[n_legs + k, 1] = fma(b, c, a * s) + ly
    for k in range(4):
        following = n_legs + (k + 1) % 4
        extent[n_legs + k, 0] = start[following, 0] - start[n_legs + k, 0]
        extent[n_legs + k, 1] = start[following, 1] - start[n_legs + k, 1]
