"""DiVAFollow-v0: follow a leader robot through a cluttered lab from camera images."""

from __future__ import annotations

from typing import Any

from arena.actions import DEFAULT_ACTION_SET
from arena.calibration import DEFAULT_LOST_AFTER
from arena.config import ArenaConfig, CameraConfig, DriftConfig, RobotConfig
from arena.ground_truth import FollowTracker
from arena.leader import LEADERS
from arena.sim import Arena
from diva_gym.arena_env import ArenaEnv, side_by_side

_RESET_OPTIONS = ("start_distance",)
__all__ = ["DiVAFollowEnv", "side_by_side"]


class DiVAFollowEnv(ArenaEnv):
    """
    ## Description

    The follower robot of DiVA (Meunier, Deguchi & Akrour) must keep a leader robot in
    sight in a simulated 8 x 6 m lab full of tables, chairs, boxes and walking people.
    It sees only its forward camera (320 x 240, 8-bit monochrome, 60 degrees field of
    view). Both robots are differential drives with mechanical drift (a wheel
    calibration mismatch per episode, slip noise on every step), so driving straight
    ahead loses the leader sooner or later. The leader drives by Braitenberg obstacle
    avoidance (it turns away from obstacles, sometimes abruptly) or straight ahead.
    One step is 0.5 s of simulated time (the paper's 2 frames/s).

    ## Action Space

    `Discrete(3)` with `actions="paper"` (the default, the paper's set), `Discrete(4)`
    with `actions="speed"`, `Discrete(6)` with `actions="spin"`; the numbers are the
    `arena.actions.Action` enum:

    | Num | Action     | Effect over the 0.5 s step                                   | sets               |
    |-----|------------|--------------------------------------------------------------|--------------------|
    | 0   | AHEAD      | both wheels at the nominal 0.12 m/s                          | paper, speed, spin |
    | 1   | RIGHT      | an arc: forward at 0.12 m/s while turning 13.0 deg clockwise | paper, speed, spin |
    | 2   | LEFT       | the same arc, counter-clockwise                              | paper, speed, spin |
    | 3   | STOP       | both wheels commanded to zero                                | speed, spin        |
    | 4   | SPIN_RIGHT | a turn in place: 13.0 deg clockwise, no forward motion       | spin               |
    | 5   | SPIN_LEFT  | the same turn in place, counter-clockwise                    | spin               |

    13.0 deg = atan(64 / f) for the focal length f = 277 px: one turn shifts the view
    by 64 px at its centre. The robot reaches a new command within the first of the step's
    five 0.1 s physics substeps, moving meanwhile as the last step left it: a fifth of each
    action carries into the next step (without drift, from rest AHEAD moves 0.048 m, not
    0.06; STOP after LEFT still moves 0.012 m and turns 2.6 deg). An action outside the
    space raises a `ValueError`.

    ## Observation Space

    `Box(0, 255, (240, 320, 1), uint8)`: the follower's camera frame (rows, columns,
    one channel), with lens blur and sensor noise. `diva.rl.wrappers.KeypointFeatures`
    turns it into DiVA's 4800 keypoint counts.

    ## Rewards

    1.0 for a step after which the leader is visible (inside the field of view,
    within 3 m, and not hidden behind an obstacle), else 0.0.

    ## Starting State

    The follower is placed at a free spot of the layout, aligned behind the leader
    at `start_distance` (0.8 m by default), both at rest, facing a free runway when
    one can be found. Poses, drift and walkers are drawn from the env's `np_random`.

    ## Episode End

    * Termination: the track is lost, i.e. the leader has not been visible for
      `lost_after` consecutive steps.
    * Truncation: `max_episode_steps` (default 1000), by Gymnasium's `TimeLimit`.

    `info` holds, on every step: `visible` (bool), `leader_bearing` (rad, left
    positive), `leader_distance` (m, from the camera), `gt_action` (int: AHEAD within
    half a turn step of the axis, else the turn toward the leader) and `follow_steps`
    (steps so far with the leader visible: at the end, the episode's score).

    ## Arguments

    ```python
    gymnasium.make("DiVAFollow-v0", render_mode=None, leader="braitenberg", layout="lab",
                   actions="paper", lost_after=3, max_episode_steps=1000, camera=None,
                   robot=None, drift=None, delta_px=64.0, start_distance=0.8)
    ```

    * `render_mode`: `None`, `"rgb_array"` (top-down view and camera frame side by side,
      (H, W, 3) uint8) or `"human"` (the same in a pygame window).
    * `leader`: `"braitenberg"` or `"go_ahead"`.
    * `layout`: `"lab"` (a fixed lab), `"empty"`, or `None` for a layout drawn from the
      reset seed.
    * `actions`: `"paper"` (AHEAD, RIGHT, LEFT), `"speed"` (the same and STOP) or
      `"spin"` (the speed set and the turns in place, SPIN_RIGHT and SPIN_LEFT).
    * `lost_after`: consecutive unseen steps that mean the track is lost (default 3,
      1.5 s; the drift calibration against the paper uses the same rule).
    * `camera`, `robot`, `drift`: overrides of `arena.config.CameraConfig`,
      `RobotConfig`, `DriftConfig`, as a dict of fields or a config instance.
    * `delta_px`, `start_distance`: the turn size (px at the image centre) and the
      default starting distance (m).

    `reset(seed=..., options={"start_distance": 1.2})` sets the starting distance for
    one episode. Unknown arguments or options, and invalid values, raise a
    `ValueError` that names them.
    """

    env_id = "DiVAFollow-v0"

    def __init__(
        self,
        render_mode: str | None = None,
        leader: str = "braitenberg",
        layout: str | None = "lab",
        actions: str = DEFAULT_ACTION_SET,
        lost_after: int = DEFAULT_LOST_AFTER,
        camera: CameraConfig | dict | None = None,
        robot: RobotConfig | dict | None = None,
        drift: DriftConfig | dict | None = None,
        delta_px: float = 64.0,
        start_distance: float = 0.8,
        **unknown: Any,
    ) -> None:
        config = ArenaConfig(layout=layout, delta_px=delta_px)
        overrides = {"camera": camera, "robot": robot, "drift": drift, "start_distance": start_distance}
        self._setup(render_mode, actions, unknown, config, overrides)
        if leader not in LEADERS:
            raise ValueError(f"leader must be one of {sorted(LEADERS)}, got {leader!r}")
        self.tracker = FollowTracker(lost_after)
        self.arena = Arena(self.config, leader=leader)

    def _info(self, truth) -> dict[str, Any]:
        return {
            "visible": bool(truth.visible),
            "leader_bearing": float(truth.bearing),
            "leader_distance": float(truth.distance),
            "gt_action": int(truth.gt_action),
            "follow_steps": int(self.tracker.follow_steps),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = self._check_options(options, _RESET_OPTIONS)
        frame, truth = self.arena.reset(start_distance=options.get("start_distance"), rng=self.np_random)
        self.tracker.reset()
        return self._show(frame), self._info(truth)

    def _outcome(self, truth) -> tuple[float, bool, bool, dict[str, Any]]:
        terminated = self.tracker.update(truth.visible)
        reward = 1.0 if truth.visible else 0.0
        return reward, terminated, False, self._info(truth)
