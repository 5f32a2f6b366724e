"""DiVADock-v0: drive up to a parked robot and dock to its back, from camera images."""

from __future__ import annotations

import math
from typing import Any

from arena.actions import DEFAULT_ACTION_SET
from arena.calibration import DEFAULT_LOST_AFTER
from arena.config import MIN_START_DISTANCE, ArenaConfig, CameraConfig, DriftConfig, RobotConfig
from arena.docking import (
    DOCK_BEARING,
    DOCK_DISTANCE,
    START_BEARING,
    START_DISTANCES,
    Parked,
    is_docked,
    place_for_docking,
)
from arena.ground_truth import FollowTracker
from arena.sim import Arena
from diva_gym.arena_env import ArenaEnv


class DiVADockEnv(ArenaEnv):
    """
    ## Description

    The docking task that the DiVA paper (Meunier, Deguchi & Akrour, §5) proposes for
    swarm robots: the robot must drive up to a second, parked robot (the dock) and dock
    to its back, straight on, in the simulated 8 x 6 m lab of `DiVAFollow-v0`. It sees
    only its forward camera (320 x 240, 8-bit monochrome, 60 degrees field of view);
    the dock looks like the follow task's leader. The robot is a differential drive
    with mechanical drift (a wheel calibration mismatch per episode, slip noise on every
    step). One step is 0.5 s of simulated time.

    ## Action Space

    `Discrete(3)` with `actions="paper"` (the default), `Discrete(4)` with
    `actions="speed"`, `Discrete(6)` with `actions="spin"`, as `DiVAFollow-v0`:

    | Num | Action     | Effect over the 0.5 s step                                   | sets               |
    |-----|------------|--------------------------------------------------------------|--------------------|
    | 0   | AHEAD      | both wheels at the nominal 0.12 m/s                          | paper, speed, spin |
    | 1   | RIGHT      | an arc: forward at 0.12 m/s while turning 13.0 deg clockwise | paper, speed, spin |
    | 2   | LEFT       | the same arc, counter-clockwise                              | paper, speed, spin |
    | 3   | STOP       | both wheels commanded to zero                                | speed, spin        |
    | 4   | SPIN_RIGHT | a turn in place: 13.0 deg clockwise, no forward motion       | spin               |
    | 5   | SPIN_LEFT  | the same turn in place, counter-clockwise                    | spin               |

    An action outside the space raises a `ValueError`.

    ## Observation Space

    `Box(0, 255, (240, 320, 1), uint8)`: the robot's camera frame, with lens blur and
    sensor noise.

    ## Rewards

    1.0 for the step that docks, else 0.0. Docked: the camera within 0.25 m of the
    dock's centre (a gap of 0.15 m to its back) with the dock in view, within 15 degrees
    of the camera axis.

    ## Starting State

    The dock is parked at a free spot of the layout, 1 to 2 m ahead of the robot
    (centre to centre, uniform), facing away from it; the robot is then turned in place,
    about its centre, by an angle uniform in [-20, 20] degrees. The camera sits ahead of
    that centre, so the bearing it measures (`info["dock_bearing"]`) reaches a little
    more: up to about 22 degrees at 1 m. Both at rest. Poses and drift are drawn from the
    env's `np_random`.

    ## Episode End

    * Termination: docked (reward 1), or the dock lost: not visible for `lost_after`
      consecutive steps.
    * Truncation: `max_episode_steps` (default 200), by Gymnasium's `TimeLimit`.

    `info` holds, on every step: `visible` (bool), `dock_bearing` (rad, left positive),
    `dock_distance` (m, from the camera to the dock's centre), `docked` (bool) and
    `gt_action` (int: AHEAD within half a turn step of the axis, else the turn toward
    the dock).

    ## Arguments

    ```python
    gymnasium.make("DiVADock-v0", render_mode=None, layout="lab", actions="paper",
                   lost_after=3, max_episode_steps=200, camera=None, robot=None,
                   drift=None, delta_px=64.0, start_distances=(1.0, 2.0),
                   start_bearing=0.349)
    ```

    * `render_mode`: `None`, `"rgb_array"` (top-down view and camera frame side by side)
      or `"human"` (the same in a pygame window).
    * `layout`: `"lab"`, `"empty"`, or `None` for a layout drawn from the reset seed.
    * `actions`: `"paper"` (AHEAD, RIGHT, LEFT), `"speed"` (the same and STOP) or
      `"spin"` (the speed set and the turns in place, SPIN_RIGHT and SPIN_LEFT).
    * `lost_after`: consecutive unseen steps that lose the dock (default 3, 1.5 s).
    * `camera`, `robot`, `drift`: overrides of `arena.config`'s configs, as a dict of
      fields or a config instance.
    * `delta_px`: the turn size (px at the image centre).
    * `start_distances`: (low, high) metres, centre to centre, within [0.5, 3].
    * `start_bearing`: the largest turn of the robot off the dock's direction at the start
      (rad, about the robot's centre), within [0, 0.5].

    Unknown arguments or options, and invalid values, raise a `ValueError` that names
    them. The task lives in `arena.docking`.
    """

    env_id = "DiVADock-v0"

    def __init__(
        self,
        render_mode: str | None = None,
        layout: str | None = "lab",
        actions: str = DEFAULT_ACTION_SET,
        lost_after: int = DEFAULT_LOST_AFTER,
        camera: CameraConfig | dict | None = None,
        robot: RobotConfig | dict | None = None,
        drift: DriftConfig | dict | None = None,
        delta_px: float = 64.0,
        start_distances: tuple[float, float] = START_DISTANCES,
        start_bearing: float = START_BEARING,
        **unknown: Any,
    ) -> None:
        # the follow task's start distance is not docking's (start_distances are): set to the
        # nearest, so that any camera range from there on can be given
        config = ArenaConfig(layout=layout, delta_px=delta_px, start_distance=MIN_START_DISTANCE)
        overrides = {"camera": camera, "robot": robot, "drift": drift}
        self._setup(render_mode, actions, unknown, config, overrides)
        low, high = _distances(start_distances)
        if high > self.config.camera.max_range:  # a reset would place the dock out of range
            raise ValueError(
                f"start_distances {start_distances!r}: {high:g} m is beyond the camera's max_range "
                f"({self.config.camera.max_range:g} m)"
            )
        self.start_distances = (low, high)
        if not (isinstance(start_bearing, (int, float)) and 0.0 <= start_bearing <= 0.5):
            raise ValueError(f"start_bearing must be a number in [0, 0.5] rad, got {start_bearing!r}")
        self.start_bearing = float(start_bearing)
        self.tracker = FollowTracker(lost_after)
        self.arena = Arena(self.config, leader=Parked())
        self.docked = False

    def _info(self, truth) -> dict[str, Any]:
        return {
            "visible": bool(truth.visible),
            "dock_bearing": float(truth.bearing),
            "dock_distance": float(truth.distance),
            "docked": self.docked,
            "gt_action": int(truth.gt_action),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._check_options(options, ())
        frame, truth = place_for_docking(self.arena, self.np_random, self.start_distances, self.start_bearing)
        self.tracker.reset()
        self.docked = False
        return self._show(frame), self._info(truth)

    def _outcome(self, truth) -> tuple[float, bool, bool, dict[str, Any]]:
        lost = self.tracker.update(truth.visible)
        self.docked = is_docked(truth)
        reward = 1.0 if self.docked else 0.0
        return reward, self.docked or lost, False, self._info(truth)


def _distances(value) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"start_distances must be two numbers (low, high) in m, got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and 0.5 <= low <= high <= 3.0):
        raise ValueError(f"start_distances must satisfy 0.5 <= low <= high <= 3 (m), got {value!r}")
    return low, high


__all__ = ["DOCK_BEARING", "DOCK_DISTANCE", "DiVADockEnv"]
