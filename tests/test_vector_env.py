"""The native vector envs: episodes equal to single envs, seed for seed, and SB3 on top."""

from __future__ import annotations

import hashlib
import sys
import time

import gymnasium as gym
import numpy as np
import pytest

import diva_gym
from diva_gym import vector_workers
from diva_gym.vector_env import DiVADockVectorEnv, DiVAFollowVectorEnv

LIMIT = 9  # a short time limit: truncations, and so autoresets, within a few steps


def digest(frame: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(frame).tobytes()).hexdigest()


def single_env_reference(env_id: str, seeds: list[int], moves: np.ndarray, **kwargs):
    """What N single envs from ``gymnasium.make`` give under NEXT_STEP autoreset, written out
    by hand: after an episode's end, the next step resets that env (its action unused, reward
    0, not done). Returns per step and env: (obs digest, reward, terminated, truncated, info
    or None)."""
    rows = []
    envs = [gym.make(env_id, max_episode_steps=LIMIT, **kwargs) for _ in seeds]
    first = [env.reset(seed=s) for env, s in zip(envs, seeds, strict=True)]
    rows.append([(digest(o), 0.0, False, False, info) for o, info in first])
    done = [False] * len(envs)
    for step_actions in moves:
        row = []
        for i, env in enumerate(envs):
            if done[i]:
                obs, info = env.reset()
                row.append((digest(obs), 0.0, False, False, info))
                done[i] = False
            else:
                obs, reward, terminated, truncated, info = env.step(int(step_actions[i]))
                row.append((digest(obs), reward, terminated, truncated, info))
                done[i] = terminated or truncated
        rows.append(row)
    return rows


def vector_rows(venv, seed: int, actions: np.ndarray):
    obs, info = venv.reset(seed=seed)
    n = venv.num_envs
    rows = [[(digest(obs[i]), 0.0, False, False, info) for i in range(n)]]
    for step_actions in actions:
        obs, rewards, terminated, truncated, info = venv.step(step_actions)
        rows.append([(digest(obs[i]), rewards[i], terminated[i], truncated[i], info) for i in range(n)])
    return rows


@pytest.mark.parametrize(
    ("env_id", "vector_class", "kwargs"),
    [
        ("DiVAFollow-v0", DiVAFollowVectorEnv, {"actions": "speed"}),
        ("DiVADock-v0", DiVADockVectorEnv, {}),
    ],
)
def test_four_vector_episodes_equal_four_single_envs_across_autoresets(env_id, vector_class, kwargs):
    seed, n, steps = 40, 4, 24
    venv = gym.make_vec(env_id, num_envs=n, max_episode_steps=LIMIT, workers=2, **kwargs)
    assert type(venv) is vector_class  # make_vec's default for an id with a vector entry point
    actions = np.random.default_rng(5).integers(0, venv.single_action_space.n, size=(steps, n))
    got = vector_rows(venv, seed, actions)
    expected = single_env_reference(env_id, [seed + i for i in range(n)], moves=actions, **kwargs)
    venv.close()
    resets = 0
    for t, (got_row, expected_row) in enumerate(zip(got, expected, strict=True)):
        for i, (g, e) in enumerate(zip(got_row, expected_row, strict=True)):
            assert g[:4] == e[:4], f"step {t}, env {i}"
            g_info = g[4]
            for key, value in e[4].items():
                assert g_info[f"_{key}"][i] and g_info[key][i] == value, (t, i, key)
        resets += sum(1 for row in expected_row if row[2] or row[3])
    assert resets >= n  # every env ended an episode at least once: the autoresets were exercised


def test_workers_change_nothing_and_same_step_mode_keeps_the_last_step(monkeypatch):
    n, steps = 3, 14
    actions = np.random.default_rng(1).integers(0, 3, size=(steps, n))
    runs = {}
    # a channel of 2 KB: the answers that carry a final_obs (76.8 KB) go through the pipe
    monkeypatch.setattr(vector_workers, "MESSAGE_BYTES", 2048)
    for workers in (0, 3):
        venv = DiVAFollowVectorEnv(n, max_episode_steps=5, workers=workers, autoreset_mode="SameStep")
        assert venv.workers == min(workers, n - 1)
        obs, _ = venv.reset(seed=[3, 9, 11])
        trace = [digest(obs)]
        finals = []
        for a in actions:
            obs, rewards, terminated, truncated, info = venv.step(a)
            trace.append((digest(obs), rewards.tolist(), terminated.tolist(), truncated.tolist()))
            for i in np.flatnonzero(info.get("_final_obs", np.zeros(n, bool))):
                finals.append(
                    (len(trace), int(i), digest(info["final_obs"][i]), info["final_info"]["follow_steps"][i])
                )
        runs[workers] = (trace, finals)
        venv.close()
    assert runs[0] == runs[3]
    # By hand: env 0 with seed 3 alone; at its 5th step (the time limit) the vector env
    # reports that step in final_obs and returns the next episode's first frame.
    env = gym.make("DiVAFollow-v0", max_episode_steps=5)
    env.reset(seed=3)
    for t in range(steps):
        obs, _, terminated, truncated, info = env.step(int(actions[t, 0]))
        if terminated or truncated:
            break
    final = next(f for f in runs[0][1] if f[1] == 0)
    assert final[0] == t + 2 and final[2] == digest(obs) and final[3] == info["follow_steps"]
    next_obs, _ = env.reset()
    assert runs[0][0][t + 1][0] != digest(obs)  # the vector env's obs there is the reset frame
    venv = DiVAFollowVectorEnv(1, max_episode_steps=5, autoreset_mode="SameStep")
    first, _ = venv.reset(seed=3)
    for a in actions[: t + 1, :1]:
        after, *_ = venv.step(a)
    assert digest(after[0]) == digest(next_obs)
    venv.close()


@pytest.mark.parametrize("workers", [0, 1])
def test_disabled_autoreset_refuses_a_finished_env_and_resets_by_mask(workers):
    """With a worker, arena 1 is the worker's: its error reaches the vector env, numbered as
    the vector env numbers it."""
    venv = DiVAFollowVectorEnv(2, max_episode_steps=2, autoreset_mode="Disabled", workers=workers)
    venv.reset(seed=0)
    venv.step(np.array([0, 0]))
    obs, _, _, truncated, _ = venv.step(np.array([0, 0]))
    assert truncated.tolist() == [True, True]
    with pytest.raises(RuntimeError, match="arena 0's episode has ended"):
        venv.step(np.array([0, 0]))
    kept = obs[1].copy()
    obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
    assert np.array_equal(obs[1], kept) and info["_follow_steps"].tolist() == [True, False]
    with pytest.raises(RuntimeError, match="arena 1"):
        venv.step(np.array([0, 0]))
    venv.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs must be an integer from 1 to 4096, got 0"),
        ({"num_envs": 2, "workers": -1}, "workers must be an integer from 0 to 1024, got -1"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode='rgb_array' or None, got 'human'"),
        ({"num_envs": 2, "autoreset_mode": "Later"}, "'Later' is not a valid AutoresetMode"),
        ({"num_envs": 2, "colour": 1}, "unknown argument"),
        ({"num_envs": 2, "resize": (84,)}, r"resize must be \(height, width\)"),
        ({"num_envs": 2, "resize": (0, 84)}, "two integers in"),
    ],
)
def test_bad_arguments_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DiVAFollowVectorEnv(**kwargs)


def test_wrong_actions_and_seeds_are_named():
    venv = DiVAFollowVectorEnv(2)
    with pytest.raises(ValueError, match="reset got 3 seeds for 2 envs"):
        venv.reset(seed=[1, 2, 3])
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2,\), got \(3,\)"):
        venv.step(np.array([0, 0, 0]))
    with pytest.raises(ValueError, match="arena 1: action 7 is not in Discrete"):
        venv.step(np.array([0, 7]))
    with pytest.raises(ValueError, match=r"arena 0: action 1\.0 is not in Discrete"):
        venv.step(np.array([1.0, 0.0]))
    venv.close()


@pytest.mark.skipif(sys.version_info < (3, 11), reason="exception notes are Python 3.11's")
@pytest.mark.parametrize("workers", [0, 1])
def test_an_error_in_an_arena_is_numbered_as_the_vector_env_numbers_it(workers):
    # with workers=1, arenas 2 and 3 are the worker's (its own arenas 0 and 1)
    venv = DiVAFollowVectorEnv(4, workers=workers)
    venv.reset(seed=0)
    with pytest.raises(AttributeError) as caught:
        venv.call_at([3], "no_such_attr")
    assert "in arena 3 of DiVAFollowVectorEnv" in caught.value.__notes__
    only_3 = np.array([False, False, False, True])
    with pytest.raises(ValueError, match="start_distance") as caught:
        venv.reset(options={"reset_mask": only_3, "start_distance": 99.0})
    assert "in arena 3 of DiVAFollowVectorEnv" in caught.value.__notes__
    venv.close()


def test_a_seed_of_the_wrong_kind_and_copy_not_a_bool_are_named():
    venv = DiVAFollowVectorEnv(2)
    for seed in ("a", [0, "b"], 1.5, [True, 0]):
        with pytest.raises(ValueError, match="seed must be an int, a list of ints"):
            venv.reset(seed=seed)
    venv.close()
    with pytest.raises(ValueError, match="copy must be True or False, got 'no'"):
        DiVAFollowVectorEnv(2, copy="no")


@pytest.mark.parametrize("workers", [0, 1])
def test_a_bad_action_leaves_every_arena_as_it_was(workers):
    # arena 0's action is good, arena 1's is not: neither arena steps, so the next good step
    # gives what a fresh vector env gives for its first step (no arena stepped twice)
    venv = DiVAFollowVectorEnv(2, workers=workers)
    fresh = DiVAFollowVectorEnv(2)
    venv.reset(seed=5)
    fresh.reset(seed=5)
    with pytest.raises(ValueError, match="arena 1: action 7"):
        venv.step(np.array([1, 7]))
    got, expected = venv.step(np.array([1, 1])), fresh.step(np.array([1, 1]))
    np.testing.assert_array_equal(got[0], expected[0])
    np.testing.assert_array_equal(got[4]["follow_steps"], expected[4]["follow_steps"])
    # an arena about to be reset (NextStep) ignores its action, but a bad one is still refused
    ended = DiVAFollowVectorEnv(2, max_episode_steps=1)
    ended.reset(seed=0)
    ended.step(np.array([0, 0]))  # both episodes end here
    with pytest.raises(ValueError, match="arena 1: action 99"):
        ended.step(np.array([0, 99]))
    for env in (venv, fresh, ended):
        env.close()


@pytest.mark.parametrize("workers", [0, 2])
def test_the_sb3_adapter_gives_what_dummy_vec_env_gives(workers):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from diva_gym.sb3 import make_sb3_vec_env

    n, steps = 3, 16
    ours = make_sb3_vec_env(
        diva_gym.ENV_ID, n_envs=n, seed=21, max_episode_steps=6, actions="speed", workers=workers
    )
    theirs = DummyVecEnv(
        [lambda: gym.make(diva_gym.ENV_ID, max_episode_steps=6, actions="speed") for _ in range(n)]
    )
    theirs.seed(21)
    assert np.array_equal(ours.reset(), theirs.reset())
    assert ours.reset_infos == theirs.reset_infos
    actions = np.random.default_rng(2).integers(0, 4, size=(steps, n))
    ends = 0
    for a in actions:
        got, expected = ours.step(a), theirs.step(a)
        assert np.array_equal(got[0], expected[0])
        assert got[1].dtype == expected[1].dtype and np.array_equal(got[1], expected[1])
        assert np.array_equal(got[2], expected[2])
        for g, e in zip(got[3], expected[3], strict=True):
            assert g.keys() == e.keys()
            for key in e:
                assert np.array_equal(g[key], e[key]), key
        assert ours.reset_infos == theirs.reset_infos
        ends += int(expected[2].sum())
    assert ends >= n
    # attributes and methods reach the arena named, in whichever process it is
    for env in (ours, theirs):
        env.set_attr("tag", 0)
        env.set_attr("tag", 5, indices=[1])
    assert ours.get_attr("tag") == theirs.get_attr("tag") == [0, 5, 0]
    assert ours.get_attr("tag", indices=[2, 1]) == [0, 5]
    assert ours.get_attr("tag", indices=[1, 1, 0]) == theirs.get_attr("tag", indices=[1, 1, 0]) == [5, 5, 0]
    assert ours.env_method("__getattribute__", "tag", indices=[1]) == [5]
    twice = ours.env_method("__getattribute__", "tag", indices=[2, 1, 1])
    assert twice == theirs.env_method("__getattribute__", "tag", indices=[2, 1, 1]) == [0, 5, 5]
    # a method is found, not called: the next step is the one the episodes were at
    assert ours.has_attr("reset") and theirs.has_attr("reset") and not ours.has_attr("no_such_thing")
    if workers == 0:
        assert all(callable(method) for method in ours.get_attr("reset"))
        theirs.get_attr("reset")
    still = np.zeros(n, dtype=int)
    assert np.array_equal(ours.step(still)[0], theirs.step(still)[0])
    assert [type(s).__name__ for s in ours.get_attr("np_random")] == ["Generator"] * n
    ours.close()
    theirs.close()


@pytest.mark.parametrize(("env_id", "workers"), [(diva_gym.ENV_ID, 0), (diva_gym.DOCK_ENV_ID, 1)])
def test_metadata_and_seeds_are_what_sync_vector_env_and_dummy_vec_env_give(env_id, workers):
    """The frame rate (videos, HumanRendering) and the arenas' seeds, as Gymnasium's and SB3's
    own vector envs give them for the same single envs."""
    pytest.importorskip("stable_baselines3")
    from gymnasium.wrappers import TimeLimit
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecVideoRecorder

    from diva_gym.sb3 import make_sb3_vec_env

    ours = gym.make_vec(env_id, num_envs=2, render_mode="rgb_array", workers=workers)
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", render_mode="rgb_array")
    assert ours.metadata["render_fps"] == sync.metadata["render_fps"] == 2
    shown = gym.make_vec(env_id, num_envs=1, render_mode="rgb_array")
    gym.wrappers.vector.HumanRendering(shown).close()  # refused without a render_fps
    ours.reset(seed=40)
    sync.reset(seed=40)
    assert ours.np_random_seed == sync.np_random_seed == (40, 41)
    assert [g.bit_generator.state for g in ours.np_random] == [g.bit_generator.state for g in sync.np_random]
    sync.close()
    adapter = make_sb3_vec_env(env_id, n_envs=2, render_mode="rgb_array", workers=workers)
    dummy = DummyVecEnv([lambda: gym.make(env_id, render_mode="rgb_array") for _ in range(2)])
    for wrapper in (TimeLimit, gym.Wrapper, Monitor):
        assert adapter.env_is_wrapped(wrapper) == dummy.env_is_wrapped(wrapper), wrapper
    recorders = [VecVideoRecorder(env, "/nonexistent", lambda step: False) for env in (adapter, dummy)]
    assert recorders[0].frames_per_sec == recorders[1].frames_per_sec == 2
    for env in (ours, adapter, dummy):
        env.close()


def test_object_arrays_of_actions_step_as_in_sync_vector_env():
    """An object array of ints (Python's or NumPy's, or a bool, which is one) is a valid batch
    of actions, as SyncVectorEnv takes it; a number out of the space is refused by name."""
    ours = gym.make_vec(diva_gym.ENV_ID, num_envs=2, max_episode_steps=LIMIT)
    sync = gym.make_vec(diva_gym.ENV_ID, num_envs=2, vectorization_mode="sync", max_episode_steps=LIMIT)
    ours.reset(seed=3)
    sync.reset(seed=3)
    for actions in (
        np.array([0, 1], dtype=object),
        np.array([np.int64(2), np.int64(0)], dtype=object),
        np.array([0, True], dtype=object),
    ):
        got, expected = ours.step(actions), sync.step(actions)
        assert np.array_equal(got[0], expected[0]) and np.array_equal(got[1], expected[1])
    for bad, named in ((np.array([0, 3], dtype=object), "3"), (np.array([0, 0.5], dtype=object), "0.5")):
        with pytest.raises(ValueError, match=rf"arena 1: action {named} is not in Discrete\(3\)"):
            ours.step(bad)
    ours.close()
    sync.close()


def test_ppo_trains_on_the_vector_env_through_the_adapter():
    pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from diva_gym.sb3 import make_sb3_vec_env

    env = make_sb3_vec_env(diva_gym.ENV_ID, n_envs=2, seed=0)
    model = PPO("CnnPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=32)
    after = list(model.policy.parameters())
    assert model.num_timesteps == 32
    assert any(not np.array_equal(b.numpy(), a.detach().numpy()) for b, a in zip(before, after, strict=True))
    env.close()


def test_workers_started_by_spawn_step_as_forked_ones_do():
    """Windows' and macOS's start method: the workers build their arenas from the pickled
    arguments, and the episodes do not change."""
    runs = []
    for kwargs in ({}, {"workers": 1, "context": "spawn"}):
        venv = DiVAFollowVectorEnv(2, max_episode_steps=4, actions="speed", **kwargs)
        obs, _ = venv.reset(seed=12)
        trace = [digest(obs)]
        for a in np.random.default_rng(3).integers(0, 4, size=(7, 2)):
            obs, rewards, terminated, truncated, info = venv.step(a)
            trace.append((digest(obs), rewards.tolist(), truncated.tolist(), info["follow_steps"].tolist()))
        venv.close()
        runs.append(trace)
    assert runs[0] == runs[1]


def test_pictures_and_a_forgotten_close_with_workers():
    """render() gives every arena's picture in arena order from whichever process holds it;
    a vector env dropped without close() stops its workers when it is collected."""
    import gc

    pictures = []
    for workers in (0, 1):
        venv = DiVAFollowVectorEnv(3, render_mode="rgb_array", workers=workers)
        venv.reset(seed=[4, 8, 15])
        venv.step(np.array([0, 1, 2]))
        pictures.append([digest(p) for p in venv.render()])
        processes = [] if workers == 0 else list(venv._shards._processes)
        del venv
        gc.collect()
        for process in processes:
            process.join(10)
            assert not process.is_alive()
    assert pictures[0] == pictures[1] and len(set(pictures[0])) == 3


def test_a_worker_that_dies_is_named_and_close_stops_the_others():
    venv = DiVAFollowVectorEnv(3, workers=2)
    venv.reset(seed=0)
    processes = list(venv._shards._processes)
    processes[1].kill()
    processes[1].join()
    with pytest.raises(RuntimeError, match="DiVAFollowVectorEnv-worker-2 exited"):
        venv.step(np.zeros(3, dtype=int))
    venv.close()
    assert not any(p.is_alive() for p in processes)


def test_a_message_longer_than_the_channel_goes_through_the_pipe(monkeypatch):
    import multiprocessing
    import threading

    from diva_gym.vector_workers import decode, encode

    monkeypatch.setattr(vector_workers, "MESSAGE_BYTES", 64)
    channel = vector_workers.Channel(multiprocessing.get_context())
    long = np.arange(100_000, dtype=np.int64)  # 800 KB: more than a pipe holds
    writer = threading.Thread(target=channel.put, args=(encode(7, "ok", {"long": long}),), daemon=True)
    writer.start()
    deadline = time.monotonic() + 20  # a writer blocked on the full pipe would never announce it
    number, status, got = decode(channel.get(alive=lambda: time.monotonic() < deadline))
    writer.join()
    channel.put(encode(8, "ok", "short"))
    assert (number, status) == (7, "ok") and np.array_equal(got["long"], long)
    assert decode(channel.get()) == (8, "ok", "short")
    channel.close()


@pytest.mark.parametrize("paused", [False, True])
def test_an_answer_left_unread_by_an_interrupt_is_dropped(monkeypatch, paused):
    """Ctrl-C while the vector env waits for its workers: the step happened (or, with the
    workers paused, is still to happen), its answers were not read. The next steps must
    return their own results, as in one process given the same steps; with the workers
    paused, the next request must not overwrite the one they have not read yet."""
    import os
    import signal
    import threading

    if paused and not hasattr(signal, "SIGSTOP"):
        pytest.skip("no SIGSTOP to pause a worker on this platform")
    actions = np.random.default_rng(4).integers(0, 3, size=(8, 3))
    runs = []
    for workers in (0, 2):
        venv = DiVAFollowVectorEnv(3, max_episode_steps=5, workers=workers)
        venv.reset(seed=30)
        trace = []
        for t, a in enumerate(actions):
            if t == 3 and workers:
                pids = [p.pid for p in venv._shards._processes]
                if paused:
                    for pid in pids:
                        os.kill(pid, signal.SIGSTOP)
                gather = venv._shards._gather

                def interrupted(*args, **kwargs):
                    raise KeyboardInterrupt

                monkeypatch.setattr(venv._shards, "_gather", interrupted)
                with pytest.raises(KeyboardInterrupt):
                    venv.step(a)
                monkeypatch.setattr(venv._shards, "_gather", gather)
                if paused:  # the workers go on while the vector env already sends the next step
                    threading.Timer(
                        0.3, lambda pids=pids: [os.kill(pid, signal.SIGCONT) for pid in pids]
                    ).start()
                continue
            obs, rewards, terminated, truncated, info = venv.step(a)
            if t != 3:
                trace.append(
                    (digest(obs), rewards.tolist(), truncated.tolist(), info["follow_steps"].tolist())
                )
        venv.close()
        runs.append(trace)
    assert runs[0] == runs[1]


def test_an_error_in_one_worker_leaves_the_channels_in_step():
    venv = DiVAFollowVectorEnv(3, workers=2)
    venv.reset(seed=0)
    with pytest.raises(AttributeError, match="no_such_method") as raised:
        venv.call_at([2], "no_such_method")  # arena 2 is the second worker's
    if sys.version_info >= (3, 11):  # which arena, then where in the worker: its own frames
        arena, note = raised.value.__notes__
        assert arena == "in arena 2 of DiVAFollowVectorEnv"
        assert note.startswith("raised in ") and "-worker-2:" in note.splitlines()[0]
        assert "_answer_requests" in note and "call_at" in note
    with pytest.raises(AttributeError, match="no_such_method") as raised:
        venv.call_at([0], "no_such_method")  # the vector env's own share: its traceback is real
    if sys.version_info >= (3, 11):  # so its only note is the arena's
        assert raised.value.__notes__ == ["in arena 0 of DiVAFollowVectorEnv"]
    obs, *_ = venv.step(np.zeros(3, dtype=int))
    reference = DiVAFollowVectorEnv(3)
    reference.reset(seed=0)
    assert digest(obs) == digest(reference.step(np.zeros(3, dtype=int))[0])
    venv.close()
    reference.close()


class TwoArgumentError(Exception):
    """Pickled with one argument (its message), so it cannot be made again from its pickle."""

    def __init__(self, what, where):
        super().__init__(f"{what} at {where}")


def test_an_answer_that_cannot_be_read_back_becomes_a_named_error():
    from diva_gym.vector_workers import decode, encode

    number, status, value = decode(encode(5, "error", TwoArgumentError("bad", "arena 2")))
    assert (number, status) == (5, "error") and isinstance(value, RuntimeError)
    assert "could not be read" in str(value) and "TwoArgumentError" in str(value)
    number, status, value = decode(encode(6, "ok", lambda: 1))  # a lambda cannot be pickled
    assert (number, status) == (6, "error") and "cannot be sent" in str(value)


def test_resized_observations_are_gymnasiums_resize_of_the_single_envs():
    """resize=(84, 84): each arena's observation equals ResizeObservation over the single env,
    across an autoreset in the SameStep mode's final_obs too."""
    from gymnasium.wrappers import ResizeObservation

    venv = DiVAFollowVectorEnv(2, max_episode_steps=4, resize=(84, 84), autoreset_mode="SameStep")
    assert venv.single_observation_space.shape == (84, 84, 1) and venv.observation_space.shape == (
        2,
        84,
        84,
        1,
    )
    singles = [ResizeObservation(gym.make("DiVAFollow-v0", max_episode_steps=4), (84, 84)) for _ in range(2)]
    obs, _ = venv.reset(seed=7)
    for i, env in enumerate(singles):
        np.testing.assert_array_equal(obs[i], env.reset(seed=7 + i)[0])
    for step in range(6):
        obs, _, terminated, truncated, info = venv.step(np.array([step % 3, (step + 1) % 3]))
        for i, env in enumerate(singles):
            single, _, term, trunc, _ = env.step((step + i) % 3)
            if term or trunc:  # the vector env reset this arena at once: its last view is final_obs
                np.testing.assert_array_equal(info["final_obs"][i], single)
                single = env.reset()[0]
            np.testing.assert_array_equal(obs[i], single)
    assert venv.observation_space.contains(obs)


@pytest.mark.parametrize(
    ("env_id", "vector_class", "limit"),
    [
        ("DiVAFollow-v0", DiVAFollowVectorEnv, 1000),
        ("DiVADock-v0", DiVADockVectorEnv, 200),
    ],
)
def test_no_time_limit_given_is_the_registered_one_as_in_gymnasium_make(env_id, vector_class, limit):
    """gymnasium.make(id, max_episode_steps=None) keeps the registered limit (1000 and 200 steps,
    diva_gym's registration table); so do make_vec and the class itself."""
    assert gym.make(env_id, max_episode_steps=None)._max_episode_steps == limit
    for venv in (gym.make_vec(env_id, num_envs=1, max_episode_steps=None), vector_class(1)):
        assert venv.max_episode_steps == limit
        venv.close()


def test_the_sb3_adapter_refuses_a_vector_env_that_returns_its_own_buffer():
    """SB3 keeps the last observations while it takes the next step: a buffer that the step
    overwrites would pair each action with the next view."""
    pytest.importorskip("stable_baselines3")
    from diva_gym.sb3 import SB3VecEnv, make_sb3_vec_env

    with pytest.raises(ValueError, match="copy=True, got copy=False"):
        make_sb3_vec_env("DiVAFollow-v0", n_envs=1, copy=False)
    venv = DiVAFollowVectorEnv(1, autoreset_mode="SameStep")
    env = SB3VecEnv(venv)  # copy=True, the default: observations are the caller's
    first = env.reset()
    kept = first.copy()
    env.step(np.array([1]))
    np.testing.assert_array_equal(first, kept)
    env.close()


@pytest.mark.parametrize("workers", [0, 1])
def test_calling_reset_restarts_the_time_limit_as_in_sync_vector_env(workers):
    """SyncVectorEnv.call("reset") reaches each env through its TimeLimit, which restarts its
    count: the step after it is not truncated."""
    sync = gym.make_vec("DiVAFollow-v0", num_envs=2, vectorization_mode="sync", max_episode_steps=3)
    venv = DiVAFollowVectorEnv(2, max_episode_steps=3, workers=workers)
    truncations = []
    for env in (sync, venv):
        env.reset(seed=0)
        env.step(np.array([0, 0]))
        env.step(np.array([0, 0]))
        env.call("reset", seed=5)
        truncations.append(env.step(np.array([0, 0]))[3].tolist())
        env.close()
    assert truncations == [[False, False], [False, False]]


def test_a_request_that_cannot_be_sent_changes_no_arena():
    """A value for the worker's arena that cannot be pickled is refused before this process's
    share is touched, with the request named."""
    venv = DiVAFollowVectorEnv(2, workers=1)
    venv.reset(seed=0)
    with pytest.raises(TypeError, match="'set_attr' request cannot be sent"):
        venv.set_attr("hook", [1, lambda: 1])  # arena 0 is this process's, arena 1 the worker's
    assert not hasattr(venv._shards.local.envs[0], "hook")
    venv.set_attr("hook", [1, 2])
    assert venv.get_attr("hook") == (1, 2)
    venv.step(np.array([0, 0]))  # the channels are still in step
    venv.close()


@pytest.mark.parametrize("workers", [0, 1])
def test_a_closed_vector_env_says_so(workers):
    from gymnasium.error import ClosedEnvironmentError

    venv = DiVAFollowVectorEnv(2, workers=workers)
    venv.reset(seed=0)
    venv.close()
    for call in (lambda: venv.step(np.array([0, 0])), lambda: venv.reset(seed=0), lambda: venv.call("steps")):
        with pytest.raises(ClosedEnvironmentError, match="after close"):
            call()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ([1], "reset options must be a dict, got list"),
        ([("start_distance", 1.2)], "reset options must be a dict, got list"),
        ({"reset_mask": [True, False]}, "reset_mask must be a numpy bool array"),
        ({"reset_mask": np.array([False, False])}, "with a True"),
        ({"reset_mask": np.array([1, 0])}, "reset_mask must be a numpy bool array"),
    ],
)
def test_reset_options_are_checked_as_sync_vector_env_checks_them(options, message):
    venv = DiVAFollowVectorEnv(2)
    with pytest.raises(ValueError, match=message):
        venv.reset(seed=0, options=options)
    venv.close()


@pytest.mark.parametrize("env_id", ["DiVAFollow-v0", "DiVADock-v0"])
def test_each_arena_has_the_spec_gymnasium_make_gives_its_env(env_id):
    """get_attr("spec") gives, per arena and from whichever process holds it, the spec of
    gymnasium.make with the same arguments (what SyncVectorEnv's get_attr gives), so that
    ``gymnasium.make(spec)`` rebuilds the arena's env."""
    kwargs = {"max_episode_steps": 50, "render_mode": "rgb_array", "layout": "empty"}
    single = gym.make(env_id, **kwargs)
    for workers in (0, 1):
        venv = gym.make_vec(
            env_id, num_envs=2, vectorization_mode="vector_entry_point", workers=workers, **kwargs
        )
        try:
            first, second = venv.get_attr("spec")
            assert (first, second) == (single.spec, single.spec)
            assert first is not second  # one each, as gymnasium.make gives: no arena shares it
        finally:
            venv.close()
    venv = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point")
    (spec,) = venv.get_attr("spec")
    venv.close()
    assert spec == gym.make(env_id).spec and spec.max_episode_steps == gym.spec(env_id).max_episode_steps
    assert spec.kwargs == gym.spec(env_id).kwargs  # no arguments given: the registered ones


def test_render_without_a_render_mode_warns_as_a_single_env_does():
    venv = DiVAFollowVectorEnv(2)
    venv.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert venv.render() is None
    venv.close()


def _gymnasiums_batching(entries, num_envs):
    """The vector info Gymnasium's own ``VectorEnv._add_info`` builds, arena after arena."""
    env = gym.vector.VectorEnv()
    env.num_envs = num_envs
    batched = {}
    for i, info in entries:
        batched = env._add_info(batched, info, i)
    return batched


def test_scalar_infos_are_batched_as_gymnasium_batches_them():
    """The fast batching gives Gymnasium's dict, key order, dtypes and masks included, on
    seeded random infos: every arena or some, and Python bools, ints and floats; and it
    hands back (None) what it does not batch the same way."""
    from diva_gym.vector_env import batched_scalar_infos

    rng = np.random.default_rng(3)
    makers = (lambda: bool(rng.integers(2)), lambda: int(rng.integers(-5, 5)), lambda: float(rng.normal()))
    for _ in range(200):
        num_envs = int(rng.integers(1, 9))
        kinds = rng.integers(0, 3, size=int(rng.integers(1, 6)))
        keys = [f"k{j}" for j in rng.permutation(len(kinds))]
        arenas = sorted(rng.choice(num_envs, size=int(rng.integers(1, num_envs + 1)), replace=False).tolist())
        entries = [(i, {key: makers[kind]() for key, kind in zip(keys, kinds, strict=True)}) for i in arenas]
        expected = _gymnasiums_batching(entries, num_envs)
        got = batched_scalar_infos(entries, num_envs)
        assert list(got) == list(expected)
        for key, array in expected.items():
            assert got[key].dtype == array.dtype and got[key].shape == array.shape, key
            np.testing.assert_array_equal(got[key], array)
    refused = [
        [(0, {"a": 1}), (0, {"a": 2})],  # an arena twice (SameStep's final info, then its reset's)
        [(0, {"a": 1}), (1, {"a": 1.5})],  # an int, then a float
        [(0, {"a": 1, "b": 2}), (1, {"b": 2, "a": 1})],  # the keys in another order
        [(0, {"a": 1}), (1, {"a": 1, "b": 2})],  # a key more
        [(0, {"a": np.float64(1.0)})],  # a NumPy scalar
        [(0, {"final_obs": 1.0})],
        [(0, {"a": {"b": 1}})],
        [(0, {"a": 1, "_a": 0.5})],  # a key of the mask's name: Gymnasium overwrites one
        [(0, {"_a": 0.5, "a": 1})],
    ]
    for entries in refused:
        assert batched_scalar_infos(entries, 2) is None, entries
    assert batched_scalar_infos([], 3) == _gymnasiums_batching([], 3) == {}


def _spins_for(waits: list[float], monkeypatch) -> list[float]:
    """How long a worker polls for each request when each arrives after the wait given
    (the last is "close"): fake channels and a fake clock."""
    now = [0.0]
    monkeypatch.setattr(vector_workers.time, "perf_counter", lambda: now[0])
    spins: list[float] = []

    class Requests:
        def get(self, alive, spin):
            spins.append(spin)
            now[0] += waits[len(spins) - 1]
            if len(spins) == len(waits):
                return vector_workers.encode(0, "close", None)
            return vector_workers.encode_request(len(spins), "render", None)

    class Answers:
        put = staticmethod(lambda message: answered.append(vector_workers.decode(message)))

    class Venv:
        render = staticmethod(lambda: ("picture",))

    answered: list = []
    vector_workers._answer_requests(Venv(), Requests(), Answers())
    assert answered == [(n, "ok", ("picture",)) for n in range(1, len(waits))]
    return spins


def test_a_worker_sleeps_at_once_after_a_request_that_came_later_than_its_spin(monkeypatch):
    """A worker polls SPIN_SECONDS for a request only while requests come within them: after
    one that came later (a policy ran between the steps), it sleeps at once, and it polls
    again after one that came soon, or after RETRY_EVERY late ones in a row (its own
    wake-up is in the wait: a slow one must not stop its polling for good)."""
    spin, retry = vector_workers.SPIN_SECONDS, vector_workers.RETRY_EVERY
    assert _spins_for([0.0001, 0.002, 0.0003, 0.01, 0.0], monkeypatch) == [spin, spin, 0.0, spin, 0.0]
    late = _spins_for([0.01] * (retry + 2), monkeypatch)
    assert late == [spin] + [0.0] * (retry - 1) + [spin, 0.0]
    assert (
        vector_workers.request_spin(spin, 0) == spin and vector_workers.request_spin(spin * 1.001, 1) == 0.0
    )
    assert vector_workers.request_spin(spin * 1.001, retry) == spin
