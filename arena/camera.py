"""The follower's forward camera: a column ray-caster.

One ray per image column is cast against every vertical surface of the scene
(walls, box faces, legs as camera-facing billboards, the leader's faces) by the
compiled kernel in :mod:`arena.raycast`, which keeps up to three hits a column
so that a nearer, lower object hides the bottom of a taller one behind it.
The same kernel then samples the texture atlas and applies the lens blur
(:mod:`arena.imaging`): surfaces by (position along the surface, height), the
floor by its world (x, y), which for a level pinhole camera depends only on the
row and the column's ray. OpenCV transposes the frame and adds the sensor noise.
No per-pixel Python loops.

Image convention: a frame is uint8 (height, width); column 0 is the left edge;
a bearing to the left of the optical axis is positive and shows left of centre.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import cv2
import numpy as np

from arena.config import CameraConfig, RobotConfig
from arena.imaging import gaussian_taps
from arena.layout import Layout
from arena.raycast import moving_surfaces, render_columns
from arena.textures import (
    FLOOR_PX_PER_M,
    LEADER_PX_PER_M,
    PX_PER_M,
    SURFACE_ROWS,
    Atlas,
    box_texture,
    build_atlas,
    floor_texture,
    leader_texture,
    leg_texture,
    trouser_texture,
    wall_texture,
)

LEG_TEX_WIDTH = 16


@dataclass
class Segments:
    """Vertical surfaces as floor segments: start (N, 2), extent (N, 2) m, height (N,) m,
    atlas column of their start (N,), and atlas columns per metre along them (N,)."""

    start: np.ndarray
    extent: np.ndarray
    height: np.ndarray
    u0: np.ndarray
    u_scale: np.ndarray

    @staticmethod
    def concat(parts: list[Segments]) -> Segments:
        return Segments(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in Segments.__dataclass_fields__)
        )


class Camera:
    """Renders the follower's view of a layout.

    ``render(pose, leader_pose, walker_legs, rng)`` returns a uint8 frame of
    shape (camera.height, camera.width); ``pose`` is the camera's (x, y, heading).
    """

    def __init__(
        self,
        layout: Layout,
        camera: CameraConfig,
        robot: RobotConfig,
        texture_rng: np.random.Generator,
        noise_rng_seed: int,
    ) -> None:
        self.config = camera
        self.robot = robot
        self.layout = layout
        self.focal = camera.focal_px
        self.atlas: Atlas = _lab_atlas(layout, robot, texture_rng)
        self._static = _static_segments(layout, self.atlas.surface_columns)
        self._init_billboards()
        self._init_rays()
        self._init_noise(noise_rng_seed)

    def twin(self) -> Camera:
        """A camera of the same scene with buffers of its own: it shares this camera's tables,
        which rendering only reads (the texture atlas, the rays' floor tables, the noise),
        so that cameras of one scene can render in turn, or in threads, from one copy."""
        twin = copy.copy(self)
        twin._init_billboards()
        twin._columns = np.empty_like(self._columns)
        return twin

    def _init_billboards(self) -> None:
        """The posts' and the walkers' legs (billboards that face the eye) and the leader's
        four faces, in one segment buffer after the static surfaces; ``scene`` only
        rewrites the rows that move."""
        layout, robot, cols, st = self.layout, self.robot, self.atlas.surface_columns, self._static
        posts = layout.posts
        self._post_centres = np.array([[p.x, p.y] for p in posts]).reshape(-1, 2)
        self._post_radius = np.array([p.radius for p in posts], dtype=float)
        self._post_height = np.array([p.height for p in posts], dtype=float)
        self._post_u0 = np.array(
            [cols["leg_table"] if p.height > 0.6 else cols["leg_chair"] for p in posts], dtype=float
        )
        self._walker_u0 = np.array([cols[f"walker{i}"] for i in range(len(layout.walkers))], dtype=float)
        self._walker_radius = np.array([wk.leg_radius for wk in layout.walkers], dtype=float)
        self._walker_height = np.array([wk.leg_height for wk in layout.walkers], dtype=float)
        board_radius = np.concatenate([self._post_radius, np.repeat(self._walker_radius, 2)])
        self._billboard_radius = board_radius
        board_height = np.concatenate([self._post_height, np.repeat(self._walker_height, 2)])
        board_u0 = np.concatenate([self._post_u0, np.repeat(self._walker_u0, 2)])
        n_board = len(self._post_centres) + 2 * len(layout.walkers)
        half = robot.size / 2
        self._leader_local = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        self._scene_buf = Segments(
            np.concatenate([st.start, np.zeros((n_board + 4, 2))]),
            np.concatenate([st.extent, np.zeros((n_board + 4, 2))]),
            np.concatenate([st.height, board_height, np.full(4, robot.body_height)]),
            np.concatenate([st.u0, board_u0, np.full(4, float(cols["leader"]))]),
            np.concatenate([st.u_scale, LEG_TEX_WIDTH / (2 * board_radius), np.full(4, LEADER_PX_PER_M)]),
        )
        n_seen = len(st.start) + n_board
        self._no_leader = np.zeros(0)
        self._scene_without_leader = Segments(
            *(getattr(self._scene_buf, name)[:n_seen] for name in Segments.__dataclass_fields__)
        )

    def _init_rays(self) -> None:
        """Each column's ray slope and each row's image y; the floor rows' depth and lateral
        offset (atlas pixels), column-major (W, H_floor) as the kernel draws the frame column
        by column; the atlas transposed; the blur taps; the frame buffer."""
        w, h, f = self.config.width, self.config.height, self.focal
        self._k = ((np.arange(w) + 0.5 - w / 2) / f).astype(np.float64)  # rightward slope per column
        self._y = (np.arange(h) + 0.5 - h / 2).astype(np.float32)  # rows below the horizon are > 0
        cam_h = self.config.mount_height
        lower = self._y > 0
        depth = np.zeros(h, dtype=np.float32)
        depth[lower] = cam_h * f / self._y[lower]
        # the floor rows, below the horizon, are the last ones
        floor_t = depth[lower][:, None] * FLOOR_PX_PER_M * np.ones((1, w))
        floor_a = depth[lower][:, None] * FLOOR_PX_PER_M * self._k[None, :]
        self._floor_t = np.ascontiguousarray(floor_t.astype(np.float32).T)
        self._floor_a = np.ascontiguousarray(floor_a.astype(np.float32).T)
        self._atlas_columns = np.ascontiguousarray(self.atlas.image.T)
        self._surface_alpha = np.float32(SURFACE_ROWS - cam_h * PX_PER_M)
        self._blur_taps = gaussian_taps(self.config.blur_sigma)
        self._columns = np.empty((w, h), dtype=np.uint8)  # the frame, column-major

    def _init_noise(self, seed: int) -> None:
        """Sensor noise: a seeded buffer of signed noise, read at a random offset each frame."""
        size = 4 * self.config.width * self.config.height + 1
        n = np.random.default_rng(seed).normal(0.0, self.config.noise_std, size=size)
        n = np.clip(np.rint(n), -40, 40)
        self._noise_pos = np.maximum(n, 0).astype(np.uint8)
        self._noise_neg = np.maximum(-n, 0).astype(np.uint8)
        self._noise_offsets = size - self.config.width * self.config.height  # a frame's offsets

    def scene(self, eye: np.ndarray, leader_pose: np.ndarray | None, walker_legs: np.ndarray) -> Segments:
        """Every surface seen from ``eye``: static ones, billboards, and the leader.

        The segments are views of one buffer, rewritten by the next call.
        """
        if leader_pose is None:
            leader = self._no_leader
        else:
            lx, ly, heading = np.asarray(leader_pose, dtype=np.float64).tolist()
            leader = np.array([lx, ly, math.cos(heading), math.sin(heading)])
        moving = slice(len(self._static.start), None)
        moving_surfaces(
            self._post_centres,
            walker_legs.reshape(-1, 2),
            self._billboard_radius,
            float(eye[0]),
            float(eye[1]),
            self._leader_local,
            leader,
            self._scene_buf.start[moving],
            self._scene_buf.extent[moving],
        )
        return self._scene_without_leader if leader_pose is None else self._scene_buf

    def kernel_arguments(
        self, pose: np.ndarray, leader_pose: np.ndarray | None, walker_legs: np.ndarray
    ) -> tuple:
        """The arguments of the frame kernel (:func:`arena.raycast.render_columns`) for the
        scene seen from ``pose`` = (x, y, heading); the kernel writes this camera's
        column-major frame buffer, which :meth:`render` transposes and adds noise to."""
        pose = np.asarray(pose, dtype=np.float64)
        x, y, heading = pose.tolist()
        seg = self.scene(pose[:2], leader_pose, walker_legs)
        fx0, fy0 = self.atlas.floor_origin
        ceiling_u, ceiling_v = self.atlas.ceiling
        return (
            (seg.start, seg.extent, seg.height, seg.u0, seg.u_scale),
            pose,
            self._k,
            self._y,
            (self.config.mount_height, self.focal, PX_PER_M / self.focal, self._surface_alpha),
            self._floor_t,
            self._floor_a,
            (
                math.cos(heading),
                math.sin(heading),
                fx0 + x * FLOOR_PX_PER_M,
                fy0 + y * FLOOR_PX_PER_M,
                ceiling_u,
                ceiling_v,
            ),
            self._atlas_columns,
            self._blur_taps,
            self._columns,
        )

    def render(
        self,
        pose: np.ndarray,
        leader_pose: np.ndarray | None,
        walker_legs: np.ndarray,
        rng: np.random.Generator | None,
    ) -> np.ndarray:
        """The camera frame, uint8 (height, width), seen from ``pose`` = (x, y, heading).

        ``rng`` draws this frame's sensor noise; ``None`` renders without noise.
        """
        render_columns(*self.kernel_arguments(pose, leader_pose, walker_legs))
        cam = self.config
        frame = cv2.transpose(self._columns)
        if rng is not None and cam.noise_std > 0:
            size = frame.size
            offset = int(rng.integers(0, self._noise_offsets))
            cv2.add(frame, self._noise_pos[offset : offset + size].reshape(frame.shape), dst=frame)
            cv2.subtract(frame, self._noise_neg[offset : offset + size].reshape(frame.shape), dst=frame)
        return frame


def _lab_atlas(layout: Layout, robot: RobotConfig, texture_rng: np.random.Generator) -> Atlas:
    """The texture atlas of a layout: its walls, box faces, legs, walkers, the leader and
    the floor, drawn from ``texture_rng`` in that order."""
    parts: dict[str, np.ndarray] = {}
    walls = layout.wall_segments()
    for i, (a, b) in enumerate(walls):
        parts[f"wall{i}"] = wall_texture(texture_rng, float(np.linalg.norm(b - a)), layout.wall_height)
    for i, box in enumerate(layout.boxes):
        corners = box.corners()
        for j in range(4):
            length = float(np.linalg.norm(corners[(j + 1) % 4] - corners[j]))
            parts[f"box{i}_{j}"] = box_texture(texture_rng, length, box.height)
    parts["leg_table"] = leg_texture(60)
    parts["leg_chair"] = leg_texture(35)
    for i in range(len(layout.walkers)):
        parts[f"walker{i}"] = trouser_texture(texture_rng)
    parts["leader"] = leader_texture(robot.size, robot.body_height)
    floor = floor_texture(texture_rng, layout.width, layout.depth)
    return build_atlas(parts, floor)


def _static_segments(layout: Layout, cols: dict) -> Segments:
    """The walls' and the boxes' faces as floor segments; ``cols``: the atlas's surface columns."""
    walls = layout.wall_segments()
    static = [
        Segments(
            walls[:, 0].copy(),
            walls[:, 1] - walls[:, 0],
            np.full(4, layout.wall_height),
            np.array([cols[f"wall{i}"] for i in range(4)], dtype=float),
            np.full(4, PX_PER_M),
        )
    ]
    for i, box in enumerate(layout.boxes):
        c = box.corners()
        static.append(
            Segments(
                c,
                np.roll(c, -1, axis=0) - c,
                np.full(4, box.height),
                np.array([cols[f"box{i}_{j}"] for j in range(4)], dtype=float),
                np.full(4, PX_PER_M),
            )
        )
    return Segments.concat(static)
