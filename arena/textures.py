"""Procedural textures for the lab, packed into one grey-level atlas.

The atlas has two parts:

* the *surface* band, ``SURFACE_ROWS`` rows tall, for everything that stands
  on the floor: row ``v`` is the height ``z = (SURFACE_ROWS - v) / PX_PER_M``
  (so the texture reads upright), and each surface owns a run of columns;
* the *floor* band below it, a top view of the floor at ``FLOOR_PX_PER_M``,
  plus a small constant patch for the ceiling.

Everything carries texture so that FAST/ORB fire as in a cluttered room; the
leader wears a high-contrast checkerboard, a strong source of keypoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

PX_PER_M = 100.0  # surface texels per metre, vertically and (by default) along surfaces
SURFACE_ROWS = 256  # heights 0 .. 2.56 m
FLOOR_PX_PER_M = 50.0
CEILING_VALUE = 205


@dataclass
class Atlas:
    """The packed texture image and where each part of it lies.

    image: uint8 (rows, cols). surface_columns: name -> first column of a surface.
    floor_origin: (col, row) of the floor's (0, 0) corner. ceiling: (col, row).
    """

    image: np.ndarray
    surface_columns: dict[str, int]
    floor_origin: tuple[int, int]
    ceiling: tuple[float, float]


def _grain(rng: np.random.Generator, shape: tuple[int, int], amplitude: float) -> np.ndarray:
    """Smooth low-contrast grain (blurred noise), float32."""
    noise = rng.normal(0.0, 1.0, size=shape).astype(np.float32)
    return cv2.GaussianBlur(noise, (0, 0), 1.5) * amplitude * 2.0


def _rect(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, value: float) -> None:
    img[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = value


def wall_texture(rng: np.random.Generator, length_m: float, height_m: float) -> np.ndarray:
    """A lab wall: paint, skirting, posters, shelves of books, doors, sockets."""
    w = int(round(length_m * PX_PER_M))
    h = SURFACE_ROWS
    img = np.full((h, w), float(rng.uniform(140, 175)), dtype=np.float32)
    top = h - int(height_m * PX_PER_M)
    img[:top] = CEILING_VALUE
    floor_row = h  # z = 0
    _rect(img, 0, floor_row - 10, w, floor_row, 70)  # skirting board
    x = int(rng.integers(10, 60))
    while x < w - 40:
        kind = rng.choice(list(_WALL_ITEMS), p=[0.3, 0.25, 0.1, 0.1, 0.1, 0.15])
        width = int(rng.integers(40, 130))
        width = _WALL_ITEMS[kind](img, rng, x, width, floor_row)
        x += width + int(rng.integers(10, 80))
    img += _grain(rng, img.shape, 4.0)
    img[:top] = CEILING_VALUE
    return np.clip(img, 0, 255).astype(np.uint8)


def _poster(img: np.ndarray, rng: np.random.Generator, x: int, width: int, floor_row: int) -> int:
    """A poster with figures and text blocks on it; each wall item returns its width (px)."""
    y1 = floor_row - int(rng.uniform(0.9, 1.4) * PX_PER_M)
    y0 = y1 - int(rng.integers(40, 90))
    _rect(img, x, y0, x + width, y1, rng.uniform(30, 240))
    for _ in range(int(rng.integers(3, 9))):
        px = x + int(rng.integers(2, max(width - 10, 3)))
        py = y0 + int(rng.integers(2, max(y1 - y0 - 8, 3)))
        _rect(img, px, py, px + int(rng.integers(4, 24)), py + int(rng.integers(3, 14)), rng.uniform(0, 255))
    return width


def _shelf(img: np.ndarray, rng: np.random.Generator, x: int, width: int, floor_row: int) -> int:
    """Two to four shelves of books."""
    for level in range(int(rng.integers(2, 5))):
        base = floor_row - 15 - level * int(rng.integers(30, 40))
        _rect(img, x, base, x + width, base + 3, 50)
        bx = x
        while bx < x + width - 3:
            bw = int(rng.integers(2, 7))
            _rect(img, bx, base - int(rng.integers(15, 27)), bx + bw, base, rng.uniform(20, 230))
            bx += bw + int(rng.integers(0, 2))
    return width


def _door(img: np.ndarray, rng: np.random.Generator, x: int, width: int, floor_row: int) -> int:
    """A door with its panel and handle, 90 px wide."""
    width = 90
    _rect(img, x, floor_row - 205, x + width, floor_row, rng.uniform(90, 120))
    _rect(img, x + 6, floor_row - 199, x + width - 6, floor_row - 110, rng.uniform(110, 140))
    _rect(img, x + width - 14, floor_row - 105, x + width - 6, floor_row - 100, 230)
    return width


def _board(img: np.ndarray, rng: np.random.Generator, x: int, width: int, floor_row: int) -> int:
    """A whiteboard with lines of writing, 60 px wider than drawn."""
    _rect(img, x, floor_row - 180, x + width + 60, floor_row - 90, 235)
    for _ in range(int(rng.integers(5, 15))):
        px = x + int(rng.integers(5, width + 50))
        py = floor_row - 175 + int(rng.integers(0, 80))
        _rect(img, px, py, px + int(rng.integers(6, 30)), py + 2, 40)
    return width + 60


def _socket(img: np.ndarray, rng: np.random.Generator, x: int, width: int, floor_row: int) -> int:
    """A wall socket, 14 px wide."""
    width = 14
    _rect(img, x, floor_row - 35, x + width, floor_row - 25, 235)
    _rect(img, x + 4, floor_row - 32, x + 6, floor_row - 28, 30)
    return width


def _gap(img: np.ndarray, rng: np.random.Generator, x: int, width: int, floor_row: int) -> int:
    """Bare wall."""
    return width


# what a wall holds, in the order of their probabilities in wall_texture
_WALL_ITEMS = {
    "poster": _poster,
    "shelf": _shelf,
    "door": _door,
    "board": _board,
    "socket": _socket,
    "gap": _gap,
}


def box_texture(rng: np.random.Generator, length_m: float, height_m: float) -> np.ndarray:
    """A cardboard box or cabinet face: flat colour, tape, labels, handles."""
    w = max(int(round(length_m * PX_PER_M)), 4)
    img = np.full((SURFACE_ROWS, w), float(rng.uniform(60, 200)), dtype=np.float32)
    top = SURFACE_ROWS - int(round(height_m * PX_PER_M))
    _rect(img, 0, top, w, top + 3, 40)  # the lid's edge
    for _ in range(int(rng.integers(1, 4))):
        lx = int(rng.integers(0, max(w - 12, 1)))
        ly = int(rng.integers(top + 5, SURFACE_ROWS - 10))
        _rect(
            img,
            lx,
            ly,
            lx + int(rng.integers(8, 25)),
            ly + int(rng.integers(5, 15)),
            rng.uniform(0, 255),
        )
    tape = int(rng.integers(0, w))
    _rect(img, tape, top, tape + 4, SURFACE_ROWS, 225)
    img += _grain(rng, img.shape, 5.0)
    return np.clip(img, 0, 255).astype(np.uint8)


def leg_texture(value: float, width: int = 16) -> np.ndarray:
    """A metal leg: dark with a bright highlight stripe, a rubber foot."""
    img = np.full((SURFACE_ROWS, width), value, dtype=np.uint8)
    img[:, width // 3 : width // 3 + 2] = min(value + 110, 255)
    img[-4:] = 20
    return img


def trouser_texture(rng: np.random.Generator, width: int = 16) -> np.ndarray:
    """A person's leg: trousers with folds, a shoe."""
    img = np.full((SURFACE_ROWS, width), float(rng.uniform(30, 110)), dtype=np.float32)
    for _ in range(6):
        row = int(rng.integers(SURFACE_ROWS - 85, SURFACE_ROWS - 12))
        img[row : row + 2] += 35
    img[-10:] = rng.uniform(180, 240)
    img[-12:-10] = 20
    return np.clip(img, 0, 255).astype(np.uint8)


LEADER_PX_PER_M = 400.0


def leader_texture(face_m: float, height_m: float) -> np.ndarray:
    """The leader's face: black wheels, a marker band of separated bright squares on
    black (each square has four L-corners, which FAST and ORB fire on; a checkerboard's
    X-junctions would not), and a light top plate.

    Sampled at ``LEADER_PX_PER_M`` along the face so that the marker stays sharp.
    """
    w = int(round(face_m * LEADER_PX_PER_M))
    img = np.full((SURFACE_ROWS, w), 25, dtype=np.uint8)
    top = SURFACE_ROWS - int(round(height_m * PX_PER_M))
    pattern = np.random.default_rng(7)  # the same marker on every face and in every episode
    square_rows, square_cols = 3, int(0.03 * LEADER_PX_PER_M)  # 3 cm x 3 cm squares
    gap_rows, gap_cols = 2, int(0.02 * LEADER_PX_PER_M)
    y = top + 5
    while y + square_rows < SURFACE_ROWS - 6:
        x = gap_cols // 2 + int(pattern.integers(0, gap_cols))
        while x + square_cols < w:
            img[y : y + square_rows, x : x + square_cols] = int(pattern.integers(170, 256))
            x += square_cols + gap_cols + int(pattern.integers(0, gap_cols // 2))
        y += square_rows + gap_rows
    img[top : top + 3] = 235
    img[SURFACE_ROWS - 5 :] = 10
    return img


def floor_texture(rng: np.random.Generator, width_m: float, depth_m: float) -> np.ndarray:
    """Lab floor tiles of 0.5 m with grout lines and scuffs; row 0 is y = 0."""
    w = int(round(width_m * FLOOR_PX_PER_M))
    h = int(round(depth_m * FLOOR_PX_PER_M))
    img = np.full((h, w), 120.0, dtype=np.float32)
    tile = int(0.5 * FLOOR_PX_PER_M)
    shades = rng.uniform(-12, 12, size=(h // tile + 1, w // tile + 1))
    img += np.kron(shades, np.ones((tile, tile)))[:h, :w]
    img[::tile, :] = 85
    img[:, ::tile] = 85
    for _ in range(int(width_m * depth_m * 1.5)):  # scuffs and stains
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.circle(img, (x, y), int(rng.integers(1, 4)), float(rng.uniform(60, 180)), -1)
    img += _grain(rng, img.shape, 3.0)
    return np.clip(img, 0, 255).astype(np.uint8)


def build_atlas(parts: dict[str, np.ndarray], floor: np.ndarray) -> Atlas:
    """Pack surface textures (each ``SURFACE_ROWS`` tall) side by side, the floor below."""
    columns: dict[str, int] = {}
    x = 0
    for name, tex in parts.items():
        if tex.shape[0] != SURFACE_ROWS:
            raise ValueError(f"surface texture {name!r} must have {SURFACE_ROWS} rows")
        columns[name] = x
        x += tex.shape[1] + 2  # a gutter so that nearest sampling never bleeds
    width = max(x, floor.shape[1] + 8)
    image = np.full((SURFACE_ROWS + floor.shape[0], width), CEILING_VALUE, dtype=np.uint8)
    for name, tex in parts.items():
        c = columns[name]
        image[:SURFACE_ROWS, c : c + tex.shape[1]] = tex
    image[SURFACE_ROWS:, : floor.shape[1]] = floor
    ceiling = (float(floor.shape[1] + 4), float(SURFACE_ROWS + 2))
    return Atlas(image, columns, (0, SURFACE_ROWS), ceiling)
