"""What every arena task's env shares: arguments, the config, actions, rendering."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from arena.actions import action_set
from arena.config import ArenaConfig, CameraConfig, DriftConfig, RobotConfig

_OVERRIDES = {"camera": CameraConfig, "robot": RobotConfig, "drift": DriftConfig}


class ArenaEnv(gym.Env):
    """The base of DiVAFollow-v0 and DiVADock-v0 (not an env of its own): the camera
    observation space, the action set, the arena config with its overrides, and the
    top-down + camera rendering. A subclass sets ``env_id`` and builds its ``arena``."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2}
    env_id = "arena"

    def _setup(
        self,
        render_mode: str | None,
        actions: str,
        unknown: dict[str, Any],
        config: ArenaConfig,
        overrides: dict[str, Any],
    ) -> None:
        """Check the common arguments and set the spaces; ``overrides``: camera, robot and
        drift as given (None, a dict of fields or a config instance)."""
        if unknown:
            raise ValueError(f"{self.env_id} got unknown argument(s): {', '.join(sorted(unknown))}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.actions = action_set(actions)
        self.action_set_name = actions
        self.render_mode = render_mode
        changes: dict[str, Any] = {}
        for name, value in overrides.items():
            if value is None:
                continue
            if name not in _OVERRIDES or isinstance(value, dict):  # a plain field (start_distance) or a dict
                changes[name] = value
            elif isinstance(value, _OVERRIDES[name]):
                changes[name] = {f.name: getattr(value, f.name) for f in fields(value)}
            else:
                raise ValueError(f"{name} must be a dict or a {_OVERRIDES[name].__name__}, got {value!r}")
        # all at once: a field is checked against the others' new values (start_distance
        # against the camera's new max_range), not against their defaults
        self.config = config = config.with_overrides(changes)
        cam = config.camera
        self.observation_space = spaces.Box(0, 255, (cam.height, cam.width, 1), dtype=np.uint8)
        self.action_space = spaces.Discrete(len(self.actions))
        self._frame: np.ndarray | None = None
        self._window = None
        self._clock = None

    def _show(self, frame: np.ndarray) -> np.ndarray:
        """Keep the new camera frame (for render) and draw it in "human" mode; returns the
        observation, (240, 320, 1)."""
        self._frame = frame
        if self.render_mode == "human":
            self.render()
        return frame[:, :, None]

    def step(self, action):
        frame, truth = self.arena.step(self._check_action(action))
        return self._show(frame), *self._outcome(truth)

    def _outcome(self, truth) -> tuple[float, bool, bool, dict[str, Any]]:
        """The step's reward, terminated, truncated and info, from the arena's ground truth
        after the step (the task's rules; a subclass's)."""
        raise NotImplementedError

    def _check_options(self, options: dict[str, Any] | None, known: tuple[str, ...]) -> dict[str, Any]:
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict, got {type(options).__name__}: {options!r}")
        options = dict(options or {})
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise ValueError(f"unknown reset option(s): {', '.join(unknown)}; known: {known}")
        return options

    def action_names(self) -> str:
        """The action set as errors name it: "AHEAD=0, RIGHT=1, LEFT=2"."""
        return ", ".join(f"{a.name}={a.value}" for a in self.actions)

    def _check_action(self, action) -> int:
        if self._frame is None:
            raise RuntimeError("call reset() before step()")
        plain = type(action) in (int, np.int64)  # the common case, checked without the space's overhead
        if not (0 <= action < self.action_space.n if plain else self.action_space.contains(action)):
            raise ValueError(f"action {action!r} is not in {self.action_space} ({self.action_names()})")
        return int(action)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to gymnasium.make")
            return None
        if self._frame is None:
            raise RuntimeError("call reset() before render()")
        picture = side_by_side(self.arena.top_down(), self._frame)
        if self.render_mode == "rgb_array":
            return picture
        return self._draw(picture)

    def _draw(self, picture: np.ndarray) -> None:
        try:
            import pygame  # only for render_mode="human"
        except ImportError as exc:
            raise gym.error.DependencyNotInstalled(
                'render_mode="human" needs pygame, which is not installed: pip install "diva-rl[render]"'
            ) from exc

        # pygame has one display a process: another env's close() quits it, and a third env may
        # have opened a new one since, so this env draws on the display there is now
        if self._window is None or pygame.display.get_surface() is not self._window:
            pygame.init()
            pygame.display.set_caption(self.env_id)
            self._window = pygame.display.set_mode((picture.shape[1], picture.shape[0]))
            self._clock = pygame.time.Clock()
        surface = pygame.surfarray.make_surface(np.transpose(picture, (1, 0, 2)))
        self._window.blit(surface, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.metadata["render_fps"])

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None


def side_by_side(top_down: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """The top-down RGB view and the grey camera frame, scaled to the same height."""
    import cv2

    h = top_down.shape[0]
    scale = h / frame.shape[0]
    camera = cv2.resize(frame, (int(round(frame.shape[1] * scale)), h), interpolation=cv2.INTER_NEAREST)
    camera = np.repeat(camera[:, :, None], 3, axis=2)
    gap = np.full((h, 6, 3), 255, dtype=np.uint8)
    return np.ascontiguousarray(np.concatenate([top_down, gap, camera], axis=1))
