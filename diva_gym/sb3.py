"""The native vector env as a Stable-Baselines3 ``VecEnv`` (needs ``diva-rl[bench]``: SB3 and torch).

    from stable_baselines3 import PPO
    from diva_gym.sb3 import make_sb3_vec_env

    env = make_sb3_vec_env("DiVAFollow-v0", n_envs=8, seed=0)
    PPO("CnnPolicy", env).learn(10_000)

What the adapter gives is what SB3's ``DummyVecEnv`` gives for the same single envs,
seed for seed: the observations, float32 rewards, ``dones``, and per-env ``infos``
with ``"TimeLimit.truncated"`` and, at an episode's end, ``"terminal_observation"``
(tested). Wrap it in ``VecMonitor`` for SB3's episode statistics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from diva_gym.vector_env import ArenaVectorEnv


class SB3VecEnv(VecEnv):
    """An :class:`~diva_gym.vector_env.ArenaVectorEnv` made in ``"SameStep"`` autoreset mode,
    seen through SB3's ``VecEnv`` API."""

    def __init__(self, venv: ArenaVectorEnv) -> None:
        if not isinstance(venv, ArenaVectorEnv):
            raise TypeError(f"SB3VecEnv wraps a diva_gym vector env, got {type(venv).__name__}")
        if venv.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                "SB3VecEnv needs a vector env made with autoreset_mode='SameStep', "
                f"got {venv.autoreset_mode.value!r}"
            )
        if not venv.copy:  # SB3 keeps the last observations while the next step is taken
            raise ValueError("SB3VecEnv needs a vector env made with copy=True, got copy=False")
        self.venv = venv
        self.render_mode = venv.render_mode
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.metadata = {**self.metadata, "render_fps": venv.metadata["render_fps"]}  # as DummyVecEnv's
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        options = self._options[0]
        if any(o != options for o in self._options):
            raise ValueError("SB3VecEnv resets every env with the same options; got different ones")
        obs, info = self.venv.reset(seed=list(self._seeds), options=options or None)
        self.reset_infos = [_unbatch(info, i) for i in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        infos: list[dict[str, Any]] = []
        finals = info.get("_final_obs", np.zeros(self.num_envs, dtype=bool))
        for i in range(self.num_envs):
            if finals[i]:  # the episode's last step; the env has been reset since
                last = _unbatch(info["final_info"], i)
                last["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                last["terminal_observation"] = info["final_obs"][i]
                self.reset_infos[i] = _unbatch(info, i, skip=("final_obs", "final_info"))
                infos.append(last)
            else:
                step_info = _unbatch(info, i, skip=("final_obs", "final_info"))
                step_info["TimeLimit.truncated"] = False
                infos.append(step_info)
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        pictures = self.venv.render()
        return [None] * self.num_envs if pictures is None else list(pictures)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute itself, as ``DummyVecEnv`` gives it (a method is not called)."""
        chosen = list(self._get_indices(indices))
        arenas = sorted(set(chosen))
        values = dict(zip(arenas, self.venv.call_at(arenas, "__getattribute__", attr_name), strict=True))
        return [values[i] for i in chosen]

    def has_attr(self, attr_name: str) -> bool:
        """Whether every arena's env has ``attr_name``, asked of their names (a method or an
        attribute that cannot travel from a worker process is still found)."""
        return all(attr_name in names for names in self.venv.call("__dir__"))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self.venv.call_at(sorted(set(self._get_indices(indices))), "__setattr__", attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """One call per index given, in that order, as ``DummyVecEnv`` makes them."""
        chosen = list(self._get_indices(indices))
        if len(set(chosen)) == len(chosen) and chosen == sorted(chosen):  # one round for them all
            return list(self.venv.call_at(chosen, method_name, *method_args, **method_kwargs))
        return [self.venv.call_at([i], method_name, *method_args, **method_kwargs)[0] for i in chosen]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """The arenas are bare envs, but the vector env keeps their time limit: for
        ``TimeLimit`` (or a class it derives from) the answer is whether there is one, as
        ``DummyVecEnv`` answers for ``gymnasium.make``'s envs; for any other wrapper, False
        (``Monitor``: use ``VecMonitor``; DummyVecEnv would also say True for
        ``gymnasium.make``'s ``OrderEnforcing`` and ``PassiveEnvChecker``, which these
        arenas do not have)."""
        limited = self.venv.max_episode_steps is not None and issubclass(
            gym.wrappers.TimeLimit, wrapper_class
        )
        return [limited for _ in self._get_indices(indices)]


def make_sb3_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None, **kwargs: Any) -> SB3VecEnv:
    """``gymnasium.make_vec(env_id, n_envs, "vector_entry_point", autoreset_mode="SameStep",
    **kwargs)`` as an SB3 ``VecEnv``; ``seed`` seeds env i with ``seed + i`` at the first reset."""
    import diva_gym  # noqa: F401  (registers the ids)

    venv = gym.make_vec(
        env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", autoreset_mode="SameStep", **kwargs
    )
    env = SB3VecEnv(venv)
    if seed is not None:
        env.seed(seed)
    return env


def _unbatch(info: dict[str, Any], i: int, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """Env i's own info out of a batched vector info (keys whose mask ``_key`` holds for i)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_") or key in skip or not info.get(f"_{key}", np.zeros(i + 1, bool))[i]:
            continue
        if isinstance(value, dict):
            out[key] = _unbatch(value, i)
        else:
            item = value[i]
            out[key] = item.item() if isinstance(item, np.generic) else item
    return out


__all__ = ["SB3VecEnv", "make_sb3_vec_env"]
