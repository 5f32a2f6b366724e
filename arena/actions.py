"""The follower's discrete actions, shared by the arena, the env and DiVA's core.

This module imports nothing but the standard library, so that code which runs on
a real robot's logs can use it without the simulator.
"""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """The paper's three actions, in its order (§4.2)."""

    AHEAD = 0
    RIGHT = 1
    LEFT = 2
