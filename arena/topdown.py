"""A top-down picture of the arena for people (uint8 RGB)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from arena.layout import Layout

PX_PER_M = 60
MARGIN = 10

FLOOR = (232, 228, 220)
WALL = (40, 40, 40)
BOX = (150, 120, 90)
POST = (90, 90, 90)
WALKER = (70, 110, 200)
LEADER = (40, 160, 60)
FOLLOWER = (200, 60, 50)
FOV = (230, 150, 40)


def _px(layout: Layout, x: float, y: float) -> tuple[int, int]:
    """World metres to image pixels (y up in the world, down in the image)."""
    return int(round(MARGIN + x * PX_PER_M)), int(round(MARGIN + (layout.depth - y) * PX_PER_M))


def _robot(img: np.ndarray, layout: Layout, pose: np.ndarray, size: float, colour: tuple) -> None:
    x, y, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    half = size / 2
    corners = [
        (x + c * a - s * b, y + s * a + c * b)
        for a, b in ((-half, -half), (half, -half), (half, half), (-half, half))
    ]
    pts = np.array([_px(layout, *p) for p in corners], dtype=np.int32)
    cv2.fillPoly(img, [pts], colour, lineType=cv2.LINE_AA)
    nose = _px(layout, x + c * size * 0.9, y + s * size * 0.9)
    cv2.line(img, _px(layout, x, y), nose, (255, 255, 255), 2, cv2.LINE_AA)


def render_top_down(
    layout: Layout,
    leader_pose: np.ndarray,
    follower_pose: np.ndarray,
    walker_legs: np.ndarray,
    robot_size: float,
    hfov: float,
    view_range: float,
) -> np.ndarray:
    """The room, furniture, walkers, both robots with headings and the camera's field of view.

    Returns uint8 (H, W, 3) at 60 px/m.
    """
    w = int(layout.width * PX_PER_M) + 2 * MARGIN
    h = int(layout.depth * PX_PER_M) + 2 * MARGIN
    img = np.full((h, w, 3), 255, dtype=np.uint8)
    cv2.rectangle(img, _px(layout, 0, layout.depth), _px(layout, layout.width, 0), FLOOR, -1)
    for box in layout.boxes:
        pts = np.array([_px(layout, *p) for p in box.corners()], dtype=np.int32)
        cv2.fillPoly(img, [pts], BOX, lineType=cv2.LINE_AA)
    for post in layout.posts:
        cv2.circle(
            img,
            _px(layout, post.x, post.y),
            max(2, int(post.radius * PX_PER_M)),
            POST,
            -1,
            cv2.LINE_AA,
        )
    for i, leg in enumerate(walker_legs.reshape(-1, 2)):
        radius = layout.walkers[i // 2].leg_radius
        cv2.circle(img, _px(layout, *leg), int(radius * PX_PER_M), WALKER, -1, cv2.LINE_AA)
    x, y, heading = follower_pose
    overlay = img.copy()
    arc = [(x, y)] + [
        (x + view_range * math.cos(heading + a), y + view_range * math.sin(heading + a))
        for a in np.linspace(hfov / 2, -hfov / 2, 16)
    ]
    cv2.fillPoly(overlay, [np.array([_px(layout, *p) for p in arc], dtype=np.int32)], FOV, cv2.LINE_AA)
    img = cv2.addWeighted(overlay, 0.25, img, 0.75, 0)
    cv2.rectangle(img, _px(layout, 0, layout.depth), _px(layout, layout.width, 0), WALL, 3)
    _robot(img, layout, leader_pose, robot_size, LEADER)
    _robot(img, layout, follower_pose, robot_size, FOLLOWER)
    return img
