"""arena: a simulated lab with two drifting differential-drive robots.

Pure simulation (pymunk + NumPy + OpenCV); knows nothing of Gymnasium or of
learning. Heavy submodules are imported lazily so that ``arena.actions`` stays
light enough for DiVA's core to use on a real robot.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from arena.actions import Action

_LAZY = {
    "Arena": "arena.sim",
    "ArenaConfig": "arena.config",
    "CameraConfig": "arena.config",
    "DriftConfig": "arena.config",
    "RobotConfig": "arena.config",
    "GroundTruth": "arena.ground_truth",
    "Layout": "arena.layout",
    "make_layout": "arena.layout",
    "LAYOUT_NAMES": "arena.layout",
}

__all__ = ["Action", *_LAZY]
__version__ = "0.2.0"  # the diva-rl distribution's version (tests/test_packaging.py)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'arena' has no attribute {name!r}")
