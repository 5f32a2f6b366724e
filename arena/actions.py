"""The follower's discrete actions and action sets, shared by the arena, the env and DiVA's core.

This module imports nothing but the standard library, so that code which runs on
a real robot's logs can use it without the simulator.

Three action sets:

* ``"paper"``: AHEAD, RIGHT, LEFT, the paper's three actions in its order (§4.2);
  the default everywhere, so that every result recorded with it stands.
* ``"speed"``: the paper's three and STOP, so that a follower can wait for a
  leader that slows down instead of running into it.
* ``"spin"``: the speed set and SPIN_RIGHT, SPIN_LEFT, the turns made in place (the
  same turn rate, no forward motion), so that a follower close behind a leader that
  turns away can turn toward it without closing in (paper §5: a larger action set).
"""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """Every action a follower can take; an action set is a prefix of this order."""

    AHEAD = 0
    RIGHT = 1
    LEFT = 2
    STOP = 3
    SPIN_RIGHT = 4
    SPIN_LEFT = 5


ACTION_SETS: dict[str, tuple[Action, ...]] = {
    "paper": (Action.AHEAD, Action.RIGHT, Action.LEFT),
    "speed": (Action.AHEAD, Action.RIGHT, Action.LEFT, Action.STOP),
    "spin": tuple(Action),
}
DEFAULT_ACTION_SET = "paper"

# Each action as a velocity command, in units of the robot's forward speed and turn rate:
# (linear, angular), angular counter-clockwise (left) positive. A turn is an arc at the
# forward speed; STOP holds still; a spin turns in place at the turn rate. The simulated
# robot's units are ``arena.config.ArenaConfig``'s ``robot.speed`` (m/s) and ``turn_rate``
# (rad/s).
VELOCITY_UNITS: dict[Action, tuple[int, int]] = {
    Action.AHEAD: (1, 0),
    Action.RIGHT: (1, -1),
    Action.LEFT: (1, 1),
    Action.STOP: (0, 0),
    Action.SPIN_RIGHT: (0, -1),
    Action.SPIN_LEFT: (0, 1),
}


def action_set(name: str) -> tuple[Action, ...]:
    """The actions of the set called ``name`` ("paper", "speed" or "spin"), in Action order."""
    try:
        return ACTION_SETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"actions must be one of {sorted(ACTION_SETS)}, got {name!r}") from None
