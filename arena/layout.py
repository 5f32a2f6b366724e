"""Lab layouts: the room, its furniture and its walking people, as plain data.

A layout is a description only (no pymunk); :mod:`arena.world` builds the
physics from it and :mod:`arena.camera` renders it. Positions in metres, the
origin at the room's lower-left corner, angles in radians (CCW).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ROOM_WIDTH = 8.0
ROOM_DEPTH = 6.0
WALL_HEIGHT = 2.5


@dataclass(frozen=True)
class Box:
    """A box or cabinet: a rotated rectangle standing on the floor."""

    x: float
    y: float
    width: float
    depth: float
    angle: float
    height: float

    def corners(self) -> np.ndarray:
        """The four corners, shape (4, 2), counter-clockwise."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        hw, hd = self.width / 2, self.depth / 2
        local = np.array([[-hw, -hd], [hw, -hd], [hw, hd], [-hw, hd]])
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.array([self.x, self.y])


@dataclass(frozen=True)
class Post:
    """A thin vertical cylinder: a table or chair leg."""

    x: float
    y: float
    radius: float
    height: float


@dataclass(frozen=True)
class Walker:
    """A person walking back and forth between two points; seen as two legs."""

    start: tuple[float, float]
    end: tuple[float, float]
    speed: float = 0.15
    leg_radius: float = 0.06
    leg_height: float = 0.85
    stance: float = 0.25


@dataclass(frozen=True)
class Layout:
    """A lab: a closed rectangular room with boxes, posts and walkers."""

    name: str
    boxes: tuple[Box, ...]
    posts: tuple[Post, ...]
    walkers: tuple[Walker, ...]
    width: float = ROOM_WIDTH
    depth: float = ROOM_DEPTH
    wall_height: float = WALL_HEIGHT

    def wall_segments(self) -> np.ndarray:
        """The room's four walls as segments, shape (4, 2, 2), CCW order."""
        w, d = self.width, self.depth
        corners = np.array([[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]])
        return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)


def _table(x: float, y: float, angle: float, width: float = 1.4, depth: float = 0.7) -> list[Post]:
    box = Box(x, y, width - 0.1, depth - 0.1, angle, 0.74)
    return [Post(float(px), float(py), 0.025, 0.74) for px, py in box.corners()]


def _chair(x: float, y: float, angle: float) -> list[Post]:
    box = Box(x, y, 0.4, 0.4, angle, 0.45)
    return [Post(float(px), float(py), 0.015, 0.45) for px, py in box.corners()]


def _lab() -> Layout:
    posts: list[Post] = []
    for tx in (1.2, 4.0, 6.8):
        posts += _table(tx, 5.45, 0.0)
        posts += _chair(tx, 4.75, 0.1 * (tx - 4.0))
    posts += _table(7.45, 2.6, math.pi / 2)
    posts += _chair(6.75, 2.6, 0.2)
    # Boxes stand flush against a wall or well clear of it: a gap narrower than a
    # robot's diagonal would wedge it.
    boxes = (
        Box(0.27, 0.27, 0.5, 0.5, 0.0, 0.6),
        Box(2.6, 0.22, 0.8, 0.4, 0.0, 0.9),
        Box(5.4, 0.85, 0.45, 0.45, 0.3, 0.45),
        Box(0.27, 3.0, 0.5, 0.7, 0.0, 1.2),
        Box(3.4, 3.0, 0.35, 0.35, 0.5, 0.35),
        Box(5.3, 3.6, 0.3, 0.3, -0.4, 0.3),
    )
    walkers = (
        Walker(start=(1.6, 4.0), end=(6.2, 4.0)),
        Walker(start=(6.2, 0.9), end=(6.2, 3.3), speed=0.1),
    )
    return Layout("lab", boxes, tuple(posts), walkers)


def _random_layout(rng: np.random.Generator) -> Layout:
    """Tables and chairs along the walls, boxes scattered, one to three walkers."""
    taken: list[tuple[float, float, float]] = []  # (x, y, radius) of placed items

    def free(x: float, y: float, r: float, clearance: float = 0.45) -> bool:
        return all(math.hypot(x - ox, y - oy) > r + orad + clearance for ox, oy, orad in taken)

    posts: list[Post] = []
    for _ in range(int(rng.integers(2, 5))):
        for _attempt in range(50):
            side = int(rng.integers(4))
            along = float(rng.uniform(1.0, (ROOM_WIDTH if side % 2 == 0 else ROOM_DEPTH) - 1.0))
            if side == 0:
                x, y, a = along, 0.45, 0.0
            elif side == 1:
                x, y, a = ROOM_WIDTH - 0.45, along, math.pi / 2
            elif side == 2:
                x, y, a = along, ROOM_DEPTH - 0.45, 0.0
            else:
                x, y, a = 0.45, along, math.pi / 2
            if free(x, y, 0.8):
                taken.append((x, y, 0.8))
                posts += _table(x, y, a)
                inward = np.array([ROOM_WIDTH / 2 - x, ROOM_DEPTH / 2 - y])
                inward /= np.linalg.norm(inward)
                cx, cy = np.array([x, y]) + 0.7 * inward
                if free(float(cx), float(cy), 0.3, clearance=0.1):
                    taken.append((float(cx), float(cy), 0.3))
                    posts += _chair(float(cx), float(cy), float(rng.uniform(-0.4, 0.4)) + a)
                break
    boxes: list[Box] = []
    for _ in range(int(rng.integers(4, 9))):
        for _attempt in range(50):
            w, d = (float(v) for v in rng.uniform(0.3, 0.7, size=2))
            r = math.hypot(w, d) / 2  # clear of the walls whatever the rotation
            x = float(rng.uniform(0.4 + r, ROOM_WIDTH - 0.4 - r))
            y = float(rng.uniform(0.4 + r, ROOM_DEPTH - 0.4 - r))
            if free(x, y, r):
                taken.append((x, y, r))
                boxes.append(Box(x, y, w, d, float(rng.uniform(-0.5, 0.5)), float(rng.uniform(0.3, 1.2))))
                break
    walkers: list[Walker] = []
    for _ in range(int(rng.integers(1, 4))):
        start = (
            float(rng.uniform(1.0, ROOM_WIDTH - 1.0)),
            float(rng.uniform(1.0, ROOM_DEPTH - 1.0)),
        )
        heading = float(rng.uniform(0, 2 * math.pi))
        length = float(rng.uniform(1.5, 3.5))
        end = (
            float(np.clip(start[0] + length * math.cos(heading), 0.8, ROOM_WIDTH - 0.8)),
            float(np.clip(start[1] + length * math.sin(heading), 0.8, ROOM_DEPTH - 0.8)),
        )
        walkers.append(Walker(start=start, end=end, speed=float(rng.uniform(0.08, 0.2))))
    return Layout("random", tuple(boxes), tuple(posts), tuple(walkers))


def _empty() -> Layout:
    return Layout("empty", (), (), ())


_NAMED = {"lab": _lab, "empty": _empty}
LAYOUT_NAMES = frozenset(_NAMED)


def make_layout(name: str | None, rng: np.random.Generator) -> Layout:
    """The named layout, or for ``None`` a random layout drawn from ``rng``."""
    if name is None:
        return _random_layout(rng)
    try:
        return _NAMED[name]()
    except KeyError:
        raise ValueError(f"unknown layout {name!r}; known: {sorted(LAYOUT_NAMES)}") from None
