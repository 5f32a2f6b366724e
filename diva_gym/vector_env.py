"""Native vector envs of DiVAFollow-v0 and DiVADock-v0: N arenas stepped side by side.

``gymnasium.make_vec("DiVAFollow-v0", num_envs=8)`` (or with
``vectorization_mode="vector_entry_point"``) builds a :class:`DiVAFollowVectorEnv`.
"""

from __future__ import annotations

import dataclasses
from copy import deepcopy
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium.error import ClosedEnvironmentError
from gymnasium.spaces import Box
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from diva_gym import DOCK_ENV_ID, ENV_ID
from diva_gym.dock_env import DiVADockEnv
from diva_gym.follow_env import DiVAFollowEnv
from diva_gym.vector_workers import WorkerShards

MAX_NUM_ENVS = 4096  # each arena holds its own world and camera buffers (about 1 MB)


class ArenaVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` arenas of one task stepped together. Each arena is the same env as
    ``gymnasium.make(env_id)`` gives (the same class, arguments and ``TimeLimit``), so
    its episodes are equal, seed for seed, to those of a single env: the vector env
    only removes the wrapper layers, and can share the arenas between this process and
    ``workers`` worker processes, which step them on other cores
    (:mod:`diva_gym.vector_workers`). Each arena draws from its own ``np_random``, so the
    process that steps it changes nothing.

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
                       autoreset_mode="NextStep", workers=0, context=None, copy=True,
                       resize=None, **env_kwargs)
    ```

    * ``num_envs``: arenas, 1 to 4096.
    * ``autoreset_mode``: a ``gymnasium.vector.AutoresetMode`` or its value.
    * ``workers``: worker processes, 0 to 1024 (at most ``num_envs - 1`` are started). The
      arenas are split into ``workers + 1`` contiguous shares: this process steps the first,
      each worker another. Default 0: every arena in this process. On 2 cores,
      ``workers=1`` stepped 1.26 to 1.72 times as fast as ``SyncVectorEnv`` in the committed
      runs of ``benchmarks/env_speed.py``, about what the host gave a second process (more
      cores were not measured); a worker waiting for the next step polls for 0.5 ms before
      it sleeps (at once when steps come slower), so more workers than cores slow each
      other down.
    * ``context``: the :mod:`multiprocessing` start method of the workers ("fork",
      "forkserver", "spawn"; default the platform's), as ``AsyncVectorEnv``'s.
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
    env_id: str = ENV_ID  # whose registered time limit applies
    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        workers: int = 0,
        context: str | None = None,
        copy: bool = True,
        resize: tuple[int, int] | None = None,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        self.num_envs = _count("num_envs", num_envs, MAX_NUM_ENVS)
        if max_episode_steps is None:  # as gymnasium.make: the registered time limit
            max_episode_steps = registered_time_limit(self.env_id)
        self.max_episode_steps = (
            None if max_episode_steps is None else _count("max_episode_steps", max_episode_steps, 10**9)
        )
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"a vector env renders with render_mode='rgb_array' or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.workers = min(_count("workers", workers, 1024, 0), self.num_envs - 1)
        # the single env's frame rate, as SyncVectorEnv copies it (videos and HumanRendering read it)
        fps = self.env_class.metadata["render_fps"]
        self.metadata = {**self.metadata, "render_fps": fps, "autoreset_mode": self.autoreset_mode}
        if not isinstance(copy, (bool, np.bool_)):
            raise ValueError(f"copy must be True or False, got {copy!r}")
        self.copy = bool(copy)
        self.resize = _shape("resize", resize)
        count = 1 if self.workers else self.num_envs  # with workers, one env here shows the spaces
        self.envs = [self.env_class(render_mode=render_mode, **env_kwargs) for _ in range(count)]
        spec = arena_spec(self.env_id, self.max_episode_steps, render_mode, env_kwargs)
        for env in self.envs:  # what get_attr("spec") gives, as gymnasium.make's env has it
            env.spec = deepcopy(spec)  # one each, as gymnasium.make gives
        self._set_spaces()
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._rewards = np.zeros(self.num_envs, dtype=np.float64)
        self._terminations = np.zeros(self.num_envs, dtype=np.bool_)
        self._truncations = np.zeros(self.num_envs, dtype=np.bool_)
        self._autoreset = np.zeros(self.num_envs, dtype=np.bool_)
        self._shards = None
        self._first_arena = 0  # the number of this env's first arena in the whole vector env
        if self.workers:
            self._start_workers(context, {"render_mode": render_mode, **env_kwargs})

    def _start_workers(self, context: str | None, env_kwargs: dict[str, Any]) -> None:
        """Share the arenas between this process and ``self.workers`` worker processes."""
        for env in self.envs:  # the one env that showed the spaces
            env.close()
        self.envs = []
        self._shards = WorkerShards(
            type(self),
            self.num_envs,
            self.workers,
            {
                "max_episode_steps": self.max_episode_steps,
                "autoreset_mode": self.autoreset_mode.value,
                "resize": self.resize,
                **env_kwargs,
            },
            self.observation_space.shape,
            context,
        )
        self._observations = self._shards.observations
        self._rewards, self._terminations, self._truncations = self._shards.outcomes

    def _set_spaces(self) -> None:
        first = self.envs[0]
        self.single_observation_space: Box = first.observation_space
        if self.resize is not None:
            self.single_observation_space = Box(0, 255, (*self.resize, 1), np.uint8)
        self.single_action_space = first.action_space
        self._action_names = first.action_names()  # for errors, also when the arenas are the workers'
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._observations = np.zeros(self.observation_space.shape, dtype=np.uint8)

    # -- stepping ------------------------------------------------------------------------------
    def _note_arena(self, exc: Exception, i: int) -> None:
        """Give an error in arena i's work the arena's number in the whole vector env, as a
        note (Python 3.11 on), here and from a worker alike."""
        if hasattr(exc, "add_note"):
            exc.add_note(f"in arena {self._first_arena + i} of {type(self).__name__}")

    def _reset_one(self, i: int, seed: int | None, options: dict | None):
        frame, info = self.envs[i].reset(seed=seed, options=options)
        self._observations[i] = self._view(frame[:, :, 0])
        self._elapsed[i] = 0
        return info

    def _advance(self, i: int, action) -> dict | None:
        """Arena i's physics, ground truth and outcome for ``action`` (its frame is rendered
        after); its info, or ``None`` when the autoreset mode resets it instead."""
        env = self.envs[i]
        if self._autoreset[i]:
            if self.autoreset_mode == AutoresetMode.DISABLED:
                arena = self._first_arena + i
                raise RuntimeError(
                    f"arena {arena}'s episode has ended: reset it (options={{'reset_mask': ...}})"
                )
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

    def _attach(self, observations: np.ndarray, outcomes: tuple[np.ndarray, ...], first_arena: int) -> None:
        """Make this env a share of a larger vector env's arenas, from its arena
        ``first_arena`` on: it writes its observations into ``observations``, and its
        rewards, terminations and truncations into ``outcomes``, its parts of the shared
        buffers, where the whole vector env reads them."""
        if observations.shape != self._observations.shape or observations.dtype != np.uint8:
            raise ValueError(f"an observation buffer of {self._observations.shape} uint8 is needed")
        own = (self._rewards, self._terminations, self._truncations)
        if [(a.shape, a.dtype) for a in outcomes] != [(a.shape, a.dtype) for a in own]:
            raise ValueError(f"outcome buffers of {[(a.shape, str(a.dtype)) for a in own]} are needed")
        self._observations = observations
        self._rewards, self._terminations, self._truncations = outcomes
        self._first_arena = first_arena

    # -- the Gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        self._check_open("reset")
        seeds = _seeds(seed, self.num_envs)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict, got {type(options).__name__}: {options!r}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=np.bool_)
        elif (
            not (isinstance(mask, np.ndarray) and mask.shape == (self.num_envs,) and mask.dtype == np.bool_)
            or not mask.any()
        ):  # as SyncVectorEnv checks it
            raise ValueError(
                f"reset_mask must be a numpy bool array of shape ({self.num_envs},) with a True, got {mask!r}"
            )
        if self._shards is None:
            entries = self._reset_entries(seeds, mask, options or None)
        else:
            entries = self._shards.reset(seeds, mask, options or None)  # each share keeps its own state
        return self._output(), self._batched(entries)

    def _reset_entries(self, seeds: list, mask: np.ndarray, options: dict | None) -> list[tuple[int, dict]]:
        """Reset the arenas of ``mask``; their infos as (arena, info) pairs, in arena order."""
        entries, i = [], 0
        try:
            for i, (seed, wanted) in enumerate(zip(seeds, mask.tolist(), strict=True)):
                if wanted:
                    entries.append((i, self._reset_one(i, seed, options)))
        except Exception as exc:
            self._note_arena(exc, i)
            raise
        self._autoreset[mask] = False
        self._rewards[mask], self._terminations[mask], self._truncations[mask] = 0.0, False, False
        return entries

    def step(self, actions):
        """Step every arena (in the worker processes, with ``workers``)."""
        self._check_open("step")
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {actions.shape}")
        actions = self._check_actions(actions)
        if self._shards is None:
            entries = self._step_entries(actions)
        else:
            entries = self._shards.step(actions)  # the shares write the rewards and ends here
        return (
            self._output(),
            self._rewards.copy(),
            self._terminations.copy(),
            self._truncations.copy(),
            self._batched(entries),
        )

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        """Every arena's action, checked before any arena steps: a bad one leaves them all
        as they were (and one for an arena about to be reset is refused too). Returns them
        as int64; any array the single env's ``Discrete`` space contains element by element
        is taken, as ``SyncVectorEnv`` and the single env take it (an object array of ints,
        NumPy's or Python's, a bool as the int it is)."""
        space = self.single_action_space
        if actions.dtype.kind in "iu" and (0 <= actions).all() and (actions < space.n).all():
            return actions.astype(np.int64, copy=False)
        listed = actions.tolist()
        for i, action in enumerate(listed):
            if not space.contains(action):
                raise ValueError(f"arena {i}: action {action!r} is not in {space} ({self._action_names})")
        return np.array([int(a) for a in listed], dtype=np.int64)

    def _step_entries(self, actions: np.ndarray) -> list[tuple[int, dict]]:
        """Step every arena of this process; the infos to batch as (arena, info) pairs, in
        arena order (with ``SameStep``, an ended arena's final step comes before its reset)."""
        entries: list[tuple[int, dict]] = []
        i = 0
        try:  # free when nothing is raised: this is the hot loop
            for i, action in enumerate(actions.tolist()):
                entries.extend(self._step_one(i, action))
        except Exception as exc:
            self._note_arena(exc, i)
            raise
        self._autoreset = self._terminations | self._truncations
        return entries

    def _step_one(self, i: int, action) -> list[tuple[int, dict]]:
        """Arena i's step: its info (after its final one, with ``SameStep``, if it ended)."""
        info = self._advance(i, action)
        if info is None:  # a NEXT_STEP autoreset: the action is unused
            return [(i, self._reset_one(i, None, None))]
        frame = self._render(i)
        self.envs[i]._frame = frame  # what the single env keeps for render()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and (self._terminations[i] or self._truncations[i]):
            final = (i, {"final_obs": self._view(frame), "final_info": info})
            return [final, (i, self._reset_one(i, None, None))]
        self._observations[i] = self._view(frame)
        return [(i, info)]

    def _batched(self, entries: list[tuple[int, dict]]) -> dict[str, Any]:
        """The vector info, batched as ``SyncVectorEnv`` batches it (Gymnasium's
        ``_add_info``, arena after arena), or by :func:`batched_scalar_infos` where that
        gives the same dict faster."""
        batched = batched_scalar_infos(entries, self.num_envs)
        if batched is not None:
            return batched
        batched = {}
        for i, info in entries:
            batched = self._add_info(batched, info, i)
        return batched

    def _check_open(self, what: str) -> None:
        if self.closed:
            raise ClosedEnvironmentError(f"{type(self).__name__}.{what}() after close()")

    def _output(self) -> np.ndarray:
        return self._observations.copy() if self.copy else self._observations

    def render(self) -> tuple[np.ndarray, ...] | None:
        """Each arena's rgb_array picture, in arena order (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode= to gymnasium.make_vec", stacklevel=2
            )
            return None
        self._check_open("render")
        if self._shards is not None:
            return self._shards.render()
        return tuple(env.render() for env in self.envs)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Each arena env's method ``name`` called with the arguments, or its attribute
        ``name``, in arena order (as ``SyncVectorEnv.call``)."""
        return self.call_at(range(self.num_envs), name, *args, **kwargs)

    def call_at(self, arenas, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """:meth:`call` on the arenas numbered in ``arenas`` only (ascending), in that order."""
        arenas = [int(i) for i in arenas]
        if any(not 0 <= i < self.num_envs for i in arenas) or arenas != sorted(set(arenas)):
            raise ValueError(f"arenas must be ascending numbers from 0 to {self.num_envs - 1}, got {arenas}")
        self._check_open("call")
        if self._shards is not None:
            return self._shards.call(arenas, name, args, kwargs)
        results = []
        for i in arenas:
            try:
                value = getattr(self.envs[i], name)
                results.append(value(*args, **kwargs) if callable(value) else value)
            except Exception as exc:
                self._note_arena(exc, i)
                raise
            if name == "reset":  # as in SyncVectorEnv, whose TimeLimit wrapper restarts its count
                self._elapsed[i] = 0
        return tuple(results)

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """Each arena env's ``np_random_seed`` (the seed of its last seeded reset), as
        ``SyncVectorEnv`` gives them."""
        return self.get_attr("np_random_seed")

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """Each arena env's ``np_random``, the Generator its episodes draw from (a copy, from a
        worker process), as ``SyncVectorEnv`` gives them."""
        return self.get_attr("np_random")

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Each arena env's attribute ``name``, in arena order; a method is called, as
        ``SyncVectorEnv.get_attr`` calls it (SB3's adapter returns it uncalled)."""
        return self.call(name)

    def set_attr(self, name: str, values: Any) -> None:
        """Set each arena env's attribute ``name``: ``values`` one per arena (a list or a
        tuple), or one value for all."""
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(f"set_attr got {len(values)} values for {self.num_envs} envs")
        self._check_open("set_attr")
        if self._shards is not None:
            self._shards.set_attr(name, list(values))
            return
        for env, value in zip(self.envs, values, strict=True):
            setattr(env, name, value)

    def close_extras(self, **kwargs: Any) -> None:
        if self._shards is not None:
            self._shards.close()
            self._shards = None
        for env in self.envs:
            env.close()

    def __del__(self) -> None:
        if not getattr(self, "closed", True) and getattr(self, "_shards", None) is not None:
            self.close()


class DiVAFollowVectorEnv(ArenaVectorEnv):
    __doc__ = ArenaVectorEnv.__doc__
    env_class = DiVAFollowEnv
    env_id = ENV_ID


class DiVADockVectorEnv(ArenaVectorEnv):
    __doc__ = ArenaVectorEnv.__doc__
    env_class = DiVADockEnv
    env_id = DOCK_ENV_ID


_SCALAR_TYPES = (bool, int, float)


def batched_scalar_infos(entries: list[tuple[int, dict]], num_envs: int) -> dict[str, Any] | None:
    """The vector info Gymnasium's ``VectorEnv._add_info`` builds from ``entries``, (arena,
    info) pairs, when every info has the same keys in the same order, each value a plain
    ``bool``, ``int`` or ``float`` of the same type in every info, and no arena comes twice:
    then each key's array has that type, holds the values at their arenas and zeros
    elsewhere, and its mask ``"_key"`` is True where an arena gave it. ``None`` otherwise
    (nested dicts, ``final_obs``, a key of a mask's name, arrays, mixed types), for
    ``_add_info`` to batch.

    One NumPy array per key instead of a Python loop over arenas and keys: half the time
    for the follow env's five keys over 8 arenas."""
    if not entries:
        return {}
    first = entries[0][1]
    keys = tuple(first)
    types = tuple(type(value) for value in first.values())
    if "final_obs" in first or any(key.startswith("_") for key in keys):
        return None  # Gymnasium keeps final_obs in an object array; "_a" beside "a" is a's mask
    if not all(kind in _SCALAR_TYPES for kind in types):
        return None
    arenas = [i for i, _ in entries]
    if len(set(arenas)) != len(arenas):
        return None
    columns: list[list] = [[] for _ in keys]
    for _, info in entries:
        if tuple(info) != keys:
            return None
        for column, kind, value in zip(columns, types, info.values(), strict=True):
            if type(value) is not kind:
                return None
            column.append(value)
    batched: dict[str, Any] = {}
    every = arenas == list(range(num_envs))  # a step's infos: every arena, in order
    mask = np.zeros(num_envs, dtype=np.bool_)
    mask[arenas] = True
    for key, kind, column in zip(keys, types, columns, strict=True):
        if every:
            array = np.array(column, dtype=kind)
        else:
            array = np.zeros(num_envs, dtype=kind)
            array[arenas] = column
        batched[key], batched[f"_{key}"] = array, mask.copy()
    return batched


def arena_spec(
    env_id: str, max_episode_steps: int | None, render_mode: str | None, env_kwargs: dict[str, Any]
) -> gym.envs.registration.EnvSpec | None:
    """The spec ``gymnasium.make(env_id, max_episode_steps=..., render_mode=..., **env_kwargs)``
    gives its env: the registered one with these arguments (None if ``env_id`` is not
    registered)."""
    registered = gym.registry.get(env_id)
    if registered is None:
        return None
    kwargs = {**registered.kwargs, **env_kwargs}
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    return dataclasses.replace(registered, kwargs=kwargs, max_episode_steps=max_episode_steps)


def registered_time_limit(env_id: str) -> int | None:
    """``env_id``'s registered ``max_episode_steps`` (None if it has none or is not registered)."""
    spec = gym.registry.get(env_id)
    return None if spec is None else spec.max_episode_steps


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
    one = lambda s: s is None or (isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)))  # noqa: E731
    if isinstance(seed, (str, bytes)) or not hasattr(seed, "__iter__") or not all(one(s) for s in seed):
        raise ValueError(f"seed must be an int, a list of ints (or None) one per env, or None; got {seed!r}")
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"reset got {len(seeds)} seeds for {n} envs")
    return seeds


__all__ = [
    "ArenaVectorEnv",
    "DiVADockVectorEnv",
    "DiVAFollowVectorEnv",
    "MAX_NUM_ENVS",
    "registered_time_limit",
]
