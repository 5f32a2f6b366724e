"""The camera's ray-caster written with whole-array NumPy operations: a test oracle.

This is the formulation the compiled kernels (``arena.raycast.cast_columns`` and
``arena.imaging``) replaced, with OpenCV's remap, blur and saturating arithmetic.
It is slow (some sixty array calls a frame) but easy to check by eye; the tests
require the two to give bit-identical frames.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from arena.camera import Camera
from arena.raycast import LAYERS, NEAR
from arena.textures import FLOOR_PX_PER_M, PX_PER_M


def numpy_render(
    camera: Camera,
    pose: np.ndarray,
    leader_pose: np.ndarray | None,
    walker_legs: np.ndarray,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The frame, uint8 (height, width), as ``camera.render(..., rng)`` draws it."""
    x, y, heading = (float(v) for v in pose)
    eye = np.array([x, y])
    seg = camera.scene(eye, leader_pose, walker_legs)
    cam = camera.config
    f = camera.focal
    w, h = cam.width, cam.height
    k = camera._k
    rows = camera._y
    fwd = np.array([math.cos(heading), math.sin(heading)])
    right = np.array([math.sin(heading), -math.cos(heading)])

    q0 = seg.start - eye
    q1 = q0 + seg.extent
    d0, d1 = q0 @ fwd, q1 @ fwd
    l0, l1 = q0 @ right, q1 @ right
    kmax = float(k[-1]) * 1.05
    ahead = (d0 > 0) & (d1 > 0)
    keep = (np.maximum(d0, d1) > NEAR) & ~((l0 > kmax * d0) & (l1 > kmax * d1) & ahead)
    keep &= ~((l0 < -kmax * d0) & (l1 < -kmax * d1) & ahead)
    q, ext = q0[keep], seg.extent[keep]
    height, u0, u_scale = seg.height[keep], seg.u0[keep], seg.u_scale[keep]
    seg_len = np.linalg.norm(ext, axis=1)

    dx = fwd[0] + k * right[0]
    dy = fwd[1] + k * right[1]
    denom = dx[None, :] * ext[:, 1:2] - dy[None, :] * ext[:, 0:1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (q[:, 0:1] * ext[:, 1:2] - q[:, 1:2] * ext[:, 0:1]) / denom
        s = (q[:, 0:1] * dy[None, :] - q[:, 1:2] * dx[None, :]) / denom
    hit = (s >= 0.0) & (s <= 1.0) & (t > NEAR)
    t = np.where(hit, t, np.inf)
    top = (cam.mount_height - height)[:, None] * f / t

    map_x = np.empty((h, w), dtype=np.float32)
    map_y = np.empty((h, w), dtype=np.float32)
    upper = rows <= 0
    map_x[upper] = camera.atlas.ceiling[0]
    map_y[upper] = camera.atlas.ceiling[1]
    c, s_ = math.cos(heading), math.sin(heading)
    fx0, fy0 = camera.atlas.floor_origin
    floor_t, floor_a = camera._floor_t.T, camera._floor_a.T  # the camera keeps them column-major
    map_x[~upper] = cv2.addWeighted(
        np.ascontiguousarray(floor_t), c, np.ascontiguousarray(floor_a), s_, fx0 + x * FLOOR_PX_PER_M
    )
    map_y[~upper] = cv2.addWeighted(
        np.ascontiguousarray(floor_t), s_, np.ascontiguousarray(floor_a), -c, fy0 + y * FLOOR_PX_PER_M
    )

    layers = []
    if len(t):
        columns = np.arange(w)
        limit_t = np.zeros(w)
        limit_top = np.full(w, np.inf)
        for _ in range(LAYERS):
            candidate = np.where((t > limit_t + 1e-6) & (top < limit_top - 0.5), t, np.inf)
            idx = np.argmin(candidate, axis=0)
            t_k = candidate[idx, columns]
            found = np.isfinite(t_k)
            if not found.any():
                break
            top_k = np.where(found, top[idx, columns], np.inf)
            bottom_k = np.where(found, cam.mount_height * f / np.where(found, t_k, 1.0), -np.inf)
            u_k = u0[idx] + s[idx, columns] * seg_len[idx] * u_scale[idx]
            layers.append((top_k, np.minimum(bottom_k, limit_top), u_k, np.where(found, t_k, 0.0)))
            limit_t = np.where(found, t_k, np.inf)
            limit_top = np.where(found, top_k, -np.inf)
    image_y = np.repeat(rows[:, None], w, axis=1)
    surface_alpha = camera._surface_alpha
    for top_k, bottom_k, u_k, t_k in reversed(layers):  # far to near: the nearer one shows
        r0 = int(np.searchsorted(rows, np.min(top_k)))
        r1 = int(np.searchsorted(rows, np.max(bottom_k), side="right"))
        band = slice(r0, max(r0, r1))
        mask = (top_k.astype(np.float32) <= image_y[band]) & (image_y[band] <= bottom_k.astype(np.float32))
        beta = (t_k * (PX_PER_M / f)).astype(np.float32)
        surface_y = image_y[band] * beta + surface_alpha
        np.copyto(map_y[band], surface_y, where=mask)
        np.copyto(map_x[band], np.broadcast_to(u_k.astype(np.float32), mask.shape), where=mask)

    frame = cv2.remap(camera.atlas.image, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    if cam.blur_sigma > 0:
        frame = cv2.GaussianBlur(frame, (3, 3), cam.blur_sigma)
    if rng is not None and cam.noise_std > 0:
        size = frame.size
        offset = int(rng.integers(0, len(camera._noise_pos) - size))
        frame = cv2.add(frame, camera._noise_pos[offset : offset + size].reshape(frame.shape))
        frame = cv2.subtract(frame, camera._noise_neg[offset : offset + size].reshape(frame.shape))
    return frame
