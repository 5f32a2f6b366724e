"""diva_gym: the DiVAFollow-v0 environment."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import diva_gym
from arena.actions import Action
from diva_gym.follow_env import DiVAFollowEnv

INFO_KEYS = {"visible", "leader_bearing", "leader_distance", "gt_action", "follow_steps"}
# 40 steps of the paper's actions (seed 11, a random layout), hashed by the release before STOP
PAPER_SET_HASH = "894509411747641c520639f39dd6b05ddb9792d59a8ec7a4c7eb1e13f325db65"


def test_registration_is_idempotent_and_works_from_a_fresh_interpreter():
    diva_gym.register_envs()
    diva_gym.register_envs()
    assert "DiVAFollow-v0" in gym.registry
    code = (
        "import gymnasium as gym; env = gym.make('diva_gym:DiVAFollow-v0'); "
        "obs, info = env.reset(seed=0); print(obs.shape, env.spec.max_episode_steps)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(240, 320, 1) 1000"


def test_spaces_and_time_limit():
    env = gym.make("DiVAFollow-v0")
    assert env.action_space == gym.spaces.Discrete(3)
    assert env.observation_space == gym.spaces.Box(0, 255, (240, 320, 1), np.uint8)
    assert env.spec.max_episode_steps == 1000
    assert env.metadata["render_fps"] == 2  # one step is 0.5 s
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and set(info) == INFO_KEYS
    assert gym.make("DiVAFollow-v0", max_episode_steps=7).spec.max_episode_steps == 7


def test_gymnasium_checker_passes_without_warnings():
    import importlib.util

    from gymnasium.utils.env_checker import check_env

    # the checker renders every mode of metadata["render_modes"]; "human" needs the render
    # extra (pygame), so without it the render check is left to test_rgb_array_render
    skip_render = importlib.util.find_spec("pygame") is None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("DiVAFollow-v0").unwrapped, skip_render_check=skip_render)
        check_env(gym.make("DiVAFollow-v0", render_mode="rgb_array").unwrapped, skip_render_check=skip_render)
        check_env(gym.make("DiVAFollow-v0", actions="speed").unwrapped, skip_render_check=skip_render)
    assert [str(w.message) for w in caught] == []


def test_sb3_checker_passes_without_warnings():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("DiVAFollow-v0").unwrapped, warn=True)
        check_env(gym.make("DiVAFollow-v0", actions="speed").unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


_NO_DRIFT = {
    "id": "DiVAFollow-v0",
    "leader": "go_ahead",
    "layout": "empty",
    "drift": {"slip_std": 0.0, "calibration_std": 0.0},
}


def test_speed_action_set_adds_stop():
    env = gym.make("DiVAFollow-v0", actions="speed", leader="go_ahead", layout="empty")
    assert env.action_space == gym.spaces.Discrete(4)
    _, info = env.reset(seed=2)
    start = info["leader_distance"]
    for _ in range(6):
        _, _, _, _, info = env.step(Action.STOP)  # the go-ahead leader drives on: the gap grows
    assert info["leader_distance"] - start > 0.25  # 6 steps of 0.06 m, less the first substep
    # without drift, by hand: the leader from rest covers 4/5 of 0.12 m/s x 0.5 s in the first
    # step and 0.06 m in each of the 5 others, the follower none: 0.048 + 5 x 0.06 = 0.348 m
    still = gym.make(**_NO_DRIFT, actions="speed")
    _, info = still.reset(seed=2)
    start = info["leader_distance"]
    for _ in range(6):
        _, _, _, _, info = still.step(Action.STOP)
    assert info["leader_distance"] - start == pytest.approx(0.348, abs=1e-3)
    with pytest.raises(ValueError, match="STOP=3"):
        env.step(4)
    paper = gym.make("DiVAFollow-v0")
    paper.reset(seed=0)
    with pytest.raises(ValueError, match=r"Discrete\(3\)"):
        paper.step(Action.STOP)  # the paper's set has no STOP
    with pytest.raises(ValueError, match="actions"):
        gym.make("DiVAFollow-v0", actions="turbo")


def test_spin_action_set_turns_in_place():
    env = gym.make("DiVAFollow-v0", actions="spin", leader="go_ahead", layout="empty")
    assert env.action_space == gym.spaces.Discrete(6)
    _, info = env.reset(seed=2)
    start = info["leader_bearing"]
    for _ in range(2):
        _, _, _, _, info = env.step(Action.SPIN_LEFT)  # the camera turns left: the leader moves right
    assert info["leader_bearing"] < start - np.radians(15)  # about 13 deg a step, less the first substep
    # without drift, by hand: from rest a spin turns 4/5 of the 13.0-deg turn step in the first
    # step and all of it in the second, 1.8 x 13.0 = 23.4 deg, and the robot does not move
    still = gym.make(**_NO_DRIFT, actions="spin").unwrapped
    still.reset(seed=2)
    before = still.arena.world.follower.pose.copy()
    for _ in range(2):
        still.step(Action.SPIN_LEFT)
    after = still.arena.world.follower.pose
    turn = np.degrees(np.arctan(64 / (160 / np.tan(np.radians(30)))))  # 13.0 deg
    assert np.degrees(after[2] - before[2]) == pytest.approx(1.8 * turn, abs=0.02)
    assert np.hypot(*(after[:2] - before[:2])) == pytest.approx(0.0, abs=1e-6)  # m: in place
    with pytest.raises(ValueError, match="SPIN_LEFT=5"):
        env.step(6)
    speed = gym.make("DiVAFollow-v0", actions="speed")
    speed.reset(seed=0)
    with pytest.raises(ValueError, match=r"Discrete\(4\)"):
        speed.step(Action.SPIN_LEFT)  # the speed set has no spins


def test_a_fifth_of_each_action_carries_into_the_next_step():
    """Without drift, the robot reaches a new command within the first of the step's 5
    substeps and keeps the last step's motion meanwhile (as the docs say): from rest, AHEAD
    covers 4/5 of its 0.12 m/s x 0.5 s = 0.06 m; STOP after LEFT, 1/5 of LEFT's arc (0.012 m,
    13.0 / 5 = 2.6 deg); LEFT after AHEAD turns 4/5 of 13.0 deg."""
    env = gym.make(
        "DiVAFollow-v0",
        actions="speed",
        leader="go_ahead",
        layout="empty",
        drift={"slip_std": 0.0, "calibration_std": 0.0},
    ).unwrapped
    env.reset(seed=3)
    turn = np.degrees(np.arctan(64 / (160 / np.tan(np.radians(30)))))  # 13.0 deg
    moves = []
    for action in (Action.AHEAD, Action.LEFT, Action.STOP, Action.AHEAD):
        before = env.arena.world.follower.pose.copy()
        env.step(action)
        after = env.arena.world.follower.pose
        moves.append((np.hypot(*(after[:2] - before[:2])), np.degrees(after[2] - before[2])))
    expected = [(0.048, 0.0), (0.06, 0.8 * turn), (0.012, 0.2 * turn), (0.048, 0.0)]
    moves, expected = np.array(moves), np.array(expected)
    np.testing.assert_allclose(moves[:, 0], expected[:, 0], atol=5e-4)  # m
    np.testing.assert_allclose(moves[:, 1], expected[:, 1], atol=0.02)  # deg


def test_the_paper_action_set_keeps_its_episodes():
    """Adding STOP to the arena changes nothing for the paper's three actions (recorded hash)."""
    env = gym.make("DiVAFollow-v0", layout=None)
    h = hashlib.sha256()
    obs, info = env.reset(seed=11)
    for t in range(40):
        obs, r, term, trunc, info = env.step(t % 3)
        h.update(obs.tobytes())
        h.update(json.dumps([r, term, trunc, info], sort_keys=True).encode())
        if term or trunc:
            obs, info = env.reset()
    assert h.hexdigest() == PAPER_SET_HASH


def test_reward_info_and_termination():
    env = gym.make("DiVAFollow-v0", leader="go_ahead", layout="empty", lost_after=3)
    obs, info = env.reset(seed=2)
    assert info["visible"] and info["follow_steps"] == 0 and info["gt_action"] == Action.AHEAD
    rewards, infos = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(Action.LEFT)  # spin away from the leader
        rewards.append(reward)
        infos.append(info)
    assert terminated and not truncated
    assert rewards[-3:] == [0.0, 0.0, 0.0] and not any(i["visible"] for i in infos[-3:])
    assert info["follow_steps"] == sum(rewards) == sum(i["visible"] for i in infos)
    assert all(r == float(i["visible"]) for r, i in zip(rewards, infos, strict=True))
    assert infos[-1]["gt_action"] == Action.RIGHT  # the leader is now to the right


def test_truncation_at_the_time_limit():
    env = gym.make("DiVAFollow-v0", max_episode_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(Action.AHEAD)
    assert truncated and not terminated


def test_start_distance_option():
    env = gym.make("DiVAFollow-v0")
    _, info = env.reset(seed=0, options={"start_distance": 1.5})
    camera_offset = env.unwrapped.config.robot.size / 2
    assert info["leader_distance"] == pytest.approx(1.5 - camera_offset)


def test_same_seed_same_episode_in_two_processes():
    code = """
import hashlib, json, gymnasium as gym, diva_gym
env = gym.make("DiVAFollow-v0", layout=None)
h = hashlib.sha256()
obs, info = env.reset(seed=11)
h.update(obs.tobytes()); h.update(json.dumps(info, sort_keys=True).encode())
for t in range(40):
    obs, r, term, trunc, info = env.step(t % 3)
    h.update(obs.tobytes()); h.update(json.dumps([r, term, trunc, info], sort_keys=True).encode())
    if term or trunc:
        obs, info = env.reset()
        h.update(obs.tobytes())
print(h.hexdigest())
"""
    runs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
        for _ in range(2)
    ]
    assert runs[0] == runs[1] and len(runs[0].strip()) == 64
    other = code.replace("seed=11", "seed=12")
    assert subprocess.run([sys.executable, "-c", other], capture_output=True, text=True).stdout != runs[0]


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    envs = gym.make_vec("DiVAFollow-v0", num_envs=2, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=[1, 2])
        assert obs.shape == (2, 240, 320, 1) and obs.dtype == np.uint8
        for _ in range(3):
            obs, rewards, term, trunc, info = envs.step(np.array([0, 1]))
        assert rewards.shape == (2,) and set(INFO_KEYS) <= set(info)
        # each copy is the single env of its seed, stepped with its own action
        for i, (seed, action) in enumerate(((1, 0), (2, 1))):
            single = gym.make("DiVAFollow-v0")
            single.reset(seed=seed)
            for _ in range(3):
                alone, reward, _, _, alone_info = single.step(action)
            np.testing.assert_array_equal(obs[i], alone)
            assert rewards[i] == reward and info["follow_steps"][i] == alone_info["follow_steps"]
        assert not np.array_equal(obs[0], obs[1])
    finally:
        envs.close()


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.wrappers.RecordVideo(
        gym.make("DiVAFollow-v0", render_mode="rgb_array", max_episode_steps=6),
        video_folder=str(tmp_path / "videos"),
        episode_trigger=lambda e: True,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(Action.AHEAD)
        done = term or trunc
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 1000


def test_rgb_array_render():
    env = gym.make("DiVAFollow-v0", render_mode="rgb_array")
    env.reset(seed=0)
    picture = env.render()
    assert picture.dtype == np.uint8 and picture.ndim == 3 and picture.shape[2] == 3
    assert picture.shape[1] > picture.shape[0] * 2  # top-down and camera side by side


def test_ppo_cnn_trains_on_resized_observations():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = gym.wrappers.ResizeObservation(gym.make("DiVAFollow-v0", max_episode_steps=200), (84, 84))
    assert env.observation_space.shape == (84, 84, 1)
    model = PPO("CnnPolicy", env, n_steps=128, batch_size=64, n_epochs=1, seed=0, verbose=0, device="cpu")
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))


def test_bad_actions_are_refused_not_clipped():
    env = gym.make("DiVAFollow-v0")
    env.reset(seed=0)
    for bad in (3, -1, 1.5, "left", np.int64(3), np.int64(-1), np.int32(7), np.array(4)):
        with pytest.raises(ValueError, match="not in Discrete"):
            env.step(bad)
    for good in (np.int64(2), np.int32(1), np.array(0), True):  # numpy integers are fine, as in Discrete
        env.step(good)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"bogus": 1}, "bogus"),
        ({"leader": "teleport"}, "leader"),
        ({"layout": "moon"}, "layout"),
        ({"lost_after": 0}, "lost_after"),
        ({"lost_after": True}, "lost_after"),  # not 1 step
        ({"camera": {"fov": 1.0}}, "fov"),
        ({"drift": {"slip_std": -1.0}}, "slip_std"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"camera": {"width": 10**6}}, "width"),  # a 23 GB process before
        ({"camera": {"noise_std": float("nan")}}, "noise_std"),
        ({"robot": {"speed": 2.0}}, "speed"),  # robots tunnelled out of the room before
        ({"robot": {"speed": True}}, "speed"),
        ({"robot": {"mass": 0}}, "mass"),
        ({"drift": {"slip_std": 5}}, "slip_std"),
        ({"substeps": 0}, "substeps"),
        ({"step_seconds": 60}, "step_seconds"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DiVAFollowEnv(**kwargs)


def test_bad_reset_options():
    env = gym.make("DiVAFollow-v0")
    with pytest.raises(ValueError, match="speed"):
        env.reset(seed=0, options={"speed": 2})
    with pytest.raises(ValueError, match="start_distance"):
        env.reset(seed=0, options={"start_distance": -1.0})
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=[1, 2])
    # what the constructor's start_distance refuses, the option refuses too, naming itself
    # (float() had taken True as 1 m and "1.2" as 1.2 m, and raised TypeError for [1.0])
    for value in ("x", "1.2", True, [1.0], 1 + 0j, float("nan")):
        with pytest.raises(ValueError, match=r"start_distance must be within \[0\.3, 3\.0\] m, got"):
            env.reset(seed=0, options={"start_distance": value})
        with pytest.raises(ValueError, match="start_distance"):
            DiVAFollowEnv(start_distance=value)


def test_start_distance_is_checked_against_the_camera_it_is_given_with():
    # a camera that sees 5 m takes a start 4 m away (centre to centre): the leader is then
    # 3.9 m from the camera, which sits at the follower's front edge, 0.1 m ahead of its centre
    env = gym.make("DiVAFollow-v0", camera={"max_range": 5.0}, start_distance=4.0)
    _, info = env.reset(seed=0)
    assert info["leader_distance"] == pytest.approx(3.9, abs=1e-6)
    with pytest.raises(ValueError, match=r"start_distance must be a number in \[0\.3, 2\], got 2\.5"):
        gym.make("DiVAFollow-v0", camera={"max_range": 2.0}, start_distance=2.5)


def test_overrides_reach_the_arena():
    def ahead_metres(**overrides) -> float:
        env = DiVAFollowEnv(layout="empty", **overrides)
        info = env.reset(seed=0)[1]
        assert json.loads(json.dumps(info)) == info  # info is plain JSON
        start = env.arena.world.follower.pose[:2].copy()
        frames = [env.step(Action.AHEAD)[0] for _ in range(4)]
        return float(np.linalg.norm(env.arena.world.follower.pose[:2] - start)), frames

    env = DiVAFollowEnv(camera={"noise_std": 0.0}, drift={"calibration_std": 0.0}, robot={"speed": 0.1})
    assert env.config.camera.noise_std == 0.0 and env.config.drift.calibration_std == 0.0
    assert env.config.robot.speed == 0.1
    default, noisy = ahead_metres()
    slow, _ = ahead_metres(robot={"speed": 0.06})
    assert slow / default == pytest.approx(0.06 / env.config.robot.__class__().speed, rel=0.1)
    _, clean = ahead_metres(camera={"noise_std": 0.0})
    assert any(not np.array_equal(a, b) for a, b in zip(noisy, clean, strict=True))  # noise gone


def test_human_render_mode_with_a_dummy_display(monkeypatch):
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    env = gym.make("DiVAFollow-v0", render_mode="human")
    env.unwrapped.metadata = {**env.unwrapped.metadata, "render_fps": 1000}  # do not sleep in tests
    env.reset(seed=0)
    env.step(Action.AHEAD)
    surface = pygame.display.get_surface()
    assert surface is not None and surface.get_size()[0] > 2 * surface.get_size()[1]
    assert env.render() is None
    env.close()
    assert pygame.display.get_surface() is None


def test_human_render_mode_without_pygame_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)  # as if pygame were not installed
    env = gym.make("DiVAFollow-v0", render_mode="human")
    with pytest.raises(gym.error.DependencyNotInstalled, match="pygame"):
        env.reset(seed=0)
    env.close()


def test_sb3_subproc_vec_env_with_the_module_qualified_id():
    """SB3's SubprocVecEnv workers (forkserver) never ran ``import diva_gym``: the README's
    ``diva_gym:DiVAFollow-v0`` id imports it in each worker."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    envs = make_vec_env(
        "diva_gym:DiVAFollow-v0", n_envs=2, seed=3, vec_env_cls=SubprocVecEnv, env_kwargs={"layout": "empty"}
    )
    try:
        obs = envs.reset()
        assert obs.shape == (2, 240, 320, 1) and obs.dtype == np.uint8
        obs, rewards, dones, infos = envs.step(np.array([0, 1]))
        assert rewards.shape == (2,) and set(INFO_KEYS) <= set(infos[0])
        assert not np.array_equal(obs[0], obs[1])  # seeds 3 and 4
        for i, (seed, action) in enumerate(((3, 0), (4, 1))):  # each worker is its seed's env
            single = gym.make("DiVAFollow-v0", layout="empty")
            single.reset(seed=seed)
            alone, reward, _, _, alone_info = single.step(action)
            np.testing.assert_array_equal(obs[i], alone)
            assert rewards[i] == reward and infos[i]["follow_steps"] == alone_info["follow_steps"]
    finally:
        envs.close()


def test_closing_one_human_env_leaves_another_drawing(monkeypatch):
    """pygame has one display per process, and a closed env quits it: another env in human
    mode (Gymnasium's check_env makes and closes one beside the env it checks) opens it again
    on its next draw instead of failing on a dead surface."""
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    kept, reopening, closed = (gym.make("DiVAFollow-v0", render_mode="human") for _ in range(3))
    for env in (kept, reopening, closed):
        env.unwrapped.metadata = {**env.unwrapped.metadata, "render_fps": 1000}  # do not sleep in tests
        env.reset(seed=0)
    closed.close()
    assert pygame.display.get_surface() is None
    reopening.step(Action.AHEAD)  # was: pygame.error: display Surface quit
    kept.step(Action.AHEAD)  # the display another env opened since its own was quit
    assert pygame.display.get_surface() is not None
    kept.close()
    reopening.close()
