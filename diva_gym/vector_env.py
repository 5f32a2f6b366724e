"""Native vector envs of DiVAFollow-v0 and DiVADock-v0: N arenas stepped side by side.

``gymnasium.make_vec("DiVAFollow-v0", num_envs=8)`` (or with
``vectorization_mode="vector_entry_point"``) builds a :class:`DiVAFollowVectorEnv`.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np
from gymnasium.spaces import Box
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from diva_gym.dock_env import DiVADockEnv
from diva_gym.follow_env import DiVAFollowEnv

MAX_NUM_ENVS = 4096  # each arena holds its own world and camera buffers (about 1 MB)


class ArenaVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` arenas of one task stepped together. Each arena is the same env as
    ``gymnasium.make(env_id)`` gives (the same class, arguments and ``TimeLimit``), so
    its episodes are equal, seed for seed, to those of a single env: the vector env
    only removes the wrapper layers, and can render the arenas' views in a pool of
    ``workers`` threads. The camera's compiled kernels, OpenCV and Chipmunk release Python's
    lock, so the views of different arenas render on different cores; each arena
    draws from its own ``np_random``, so the thread that steps it changes nothing.

    ## Action Space

    ``MultiDiscrete([n] * num_envs)``: one action of the single env per arena.

    ## Observation Space

    ``Box(0, 255, (num_envs, 240, 320, 1), uint8)``: the arenas' camera frames
    (``(num_envs, height, width, 1)`` with ``resize``).

    ## Rewards, Starting State, Episode End

    Those of the single env, per arena. Finished arenas are reset as Gymnasium's
    ``autoreset_mode`` says: ``"NextStep"`` (the default, as ``SyncVectorEnv``: the
    step after an episode's end resets that arena and ignores its action),
    ``"SameStep"`` (reset at once; ``info["final_obs"]`` and ``info["final_info"]``
    hold the last step) or ``"Disabled"`` (reset with ``options={"reset_mask": m}``).
    ``info`` is batched as ``SyncVectorEnv`` batches it: an array per key and a
    boolean mask ``"_key"``.

    ## Arguments

    ```python
    gymnasium.make_vec("DiVAFollow-v0", num_envs=8, vectorization_mode="vector_entry_point",
                       autoreset_mode="NextStep", workers=None, copy=True, resize=None,
                       **env_kwargs)
    ```

    * ``num_envs``: arenas, 1 to 4096.
    * ``autoreset_mode``: a ``gymnasium.vector.AutoresetMode`` or its value.
    * ``workers``: threads that render the views while this thread runs the physics
      (default 0: this thread renders them too). On a 2-core machine two threads measured
      slower than none (``benchmarks/env_speed.py``, ``results/env_speed.json``): the
      arenas' Python holds the interpreter's lock most of a step.
    * ``copy``: return a copy of the observation buffer (default) or the buffer itself,
      which the next step overwrites.
    * ``resize``: ``(height, width)`` of the observations, each frame resized by area as
      Gymnasium's ``ResizeObservation`` resizes it (``(84, 84)`` for SB3's CnnPolicy);
      default the camera's 240 x 320.
    * ``max_episode_steps``: the time limit (default the registered one).
    * every other argument goes to each arena's env: ``leader``, ``layout``, ``actions``, ...

    ``reset(seed=s)`` seeds arena i with ``s + i``; ``seed=[s0, s1, ...]`` one each.
    """

    env_class: type = DiVAFollowEnv
    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        workers: int | None = None,
        copy: bool = True,
        resize: tuple[int, int] | None = None,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        self.num_envs = _count("num_envs", num_envs, MAX_NUM_ENVS)
        self.max_episode_steps = (
            None if max_episode_steps is None else _count("max_episode_steps", max_episode_steps, 10**9)
        )
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"a vector env renders with render_mode='rgb_array' or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.envs = [self.env_class(render_mode=render_mode, **env_kwargs) for _ in range(self.num_envs)]
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.copy = bool(copy)
        self.resize = _shape("resize", resize)
        self._set_spaces()
        self.workers = 0 if workers is None else _count("workers", workers, 1024, 0)
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 0 else None
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminations = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncations = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)

    def _set_spaces(self) -> None:
        first = self.envs[0]
        self.single_observation_space: Box = first.observation_space
        if self.resize is not None:
            self.single_observation_space = Box(0, 255, (*self.resize, 1), np.uint8)
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._observations = np.zeros(self.observation_space.shape, dtype=np.uint8)

    # -- stepping ------------------------------------------------------------------------------
    def _reset_one(self, i: int, seed: int | None, options: dict | None):
        frame, info = self.envs[i].reset(seed=seed, options=options)
        self._observations[i] = self._view(frame[:, :, 0])
        self._elapsed[i] = 0
        return info

    def _advance(self, i: int, action) -> dict | None:
        """Arena i's physics, ground truth and outcome for ``action`` (its frame is rendered
        later, in the pool); its info, or ``None`` when the autoreset mode resets it instead."""
        env = self.envs[i]
        if self._autoreset[i]:
            if self.autoreset_mode == AutoresetMode.DISABLED:
                raise RuntimeError(f"arena {i}'s episode has ended: reset it (options={{'reset_mask': ...}})")
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._rewards[i], self._terminations[i], self._truncations[i] = 0.0, False, False
                return None
        _, truth = env.arena.step(env._check_action(action), render=False)
        reward, terminated, truncated, info = env._outcome(truth)
        self._elapsed[i] += 1
        if self.max_episode_steps is not None and self._elapsed[i] >= self.max_episode_steps:
            truncated = True
        self._rewards[i], self._terminations[i], self._truncations[i] = reward, terminated, truncated
        return info

    def _view(self, frame: np.ndarray) -> np.ndarray:
        """A camera frame (240, 320) as an observation (h, w, 1): resized by area, as
        Gymnasium's ``ResizeObservation`` resizes, when ``resize`` is given."""
        if self.resize is None:
            return frame[:, :, None]
        return cv2.resize(frame, self.resize[::-1], interpolation=cv2.INTER_AREA)[:, :, None]

    def _render(self, i: int) -> np.ndarray:
        return self.envs[i].arena.render_frame()

    # -- the Gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        seeds = _seeds(seed, self.num_envs)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=np.bool_)
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},), got {mask!r}")
        env_options = options or None
        infos = [
            self._reset_one(i, seed, env_options) if wanted else None
            for i, (seed, wanted) in enumerate(zip(seeds, mask.tolist(), strict=True))
        ]
        self._autoreset[mask] = False
        self._rewards[mask], self._terminations[mask], self._truncations[mask] = 0.0, False, False
        vector_info: dict[str, Any] = {}
        for i, info in enumerate(infos):
            if info is not None:
                vector_info = self._add_info(vector_info, info, i)
        return self._output(), vector_info

    def step(self, actions):
        """Step every arena: the physics one arena after the other in this thread, each
        arena's view rendered in the pool as soon as its physics is done (the compiled
        renderer runs without Python's lock, beside the next arena's physics)."""
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {actions.shape}")
        infos: list[dict | None] = []
        frames: list = []
        for i, action in enumerate(actions.tolist()):
            info = self._advance(i, action)
            infos.append(info)
            if info is None:  # a NEXT_STEP autoreset, in this thread: reset() renders
                frames.append(None)
            else:
                frames.append(self._render(i) if self._pool is None else self._pool.submit(self._render, i))
        batched: dict[str, Any] = {}
        for i, (info, frame) in enumerate(zip(infos, frames, strict=True)):
            if info is None:
                info = self._reset_one(i, None, None)
            else:
                frame = frame if self._pool is None else frame.result()
                self.envs[i]._frame = frame  # what the single env keeps for render()
                if self.autoreset_mode == AutoresetMode.SAME_STEP and (
                    self._terminations[i] or self._truncations[i]
                ):
                    final = {"final_obs": self._view(frame), "final_info": info}
                    batched = self._add_info(batched, final, i)
                    info = self._reset_one(i, None, None)
                else:
                    self._observations[i] = self._view(frame)
            batched = self._add_info(batched, info, i)
        self._autoreset = self._terminations | self._truncations
        return (
            self._output(),
            self._rewards.copy(),
            self._terminations.copy(),
            self._truncations.copy(),
            batched,
        )

    def _output(self) -> np.ndarray:
        return self._observations.copy() if self.copy else self._observations

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each arena's rgb_array picture, in arena order (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            return None
        return tuple(env.render() for env in self.envs)

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        for env in self.envs:
            env.close()


class DiVAFollowVectorEnv(ArenaVectorEnv):
    __doc__ = ArenaVectorEnv.__doc__
    env_class = DiVAFollowEnv


class DiVADockVectorEnv(ArenaVectorEnv):
    __doc__ = ArenaVectorEnv.__doc__
    env_class = DiVADockEnv


def _shape(name: str, value) -> tuple[int, int] | None:
    """A (height, width) of two integers in [1, 4096], or None."""
    if value is None:
        return None
    if not (
        isinstance(value, (tuple, list))
        and len(value) == 2
        and all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 1 <= v <= 4096 for v in value
        )
    ):
        raise ValueError(f"{name} must be (height, width), two integers in [1, 4096], got {value!r}")
    return int(value[0]), int(value[1])


def _count(name: str, value: Any, most: int, least: int = 1) -> int:
    integer = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not (integer and least <= value <= most):
        raise ValueError(f"{name} must be an integer from {least} to {most}, got {value!r}")
    return int(value)


def _seeds(seed: int | list[int | None] | None, n: int) -> list[int | None]:
    """One seed per arena: ``seed + i``, the list as given, or ``None`` for all."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"reset got {len(seeds)} seeds for {n} envs")
    return seeds


__all__ = ["ArenaVectorEnv", "DiVADockVectorEnv", "DiVAFollowVectorEnv", "MAX_NUM_ENVS"]
