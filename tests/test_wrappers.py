"""diva.rl.wrappers: the keypoint-feature observation wrapper."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

from diva.method.features import KeypointGrid
from diva.rl.wrappers import KeypointFeatures
from tests.test_features import textured_blob


class CameraEnv(gym.Env):
    observation_space = gym.spaces.Box(0, 255, (240, 320, 1), np.uint8)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return textured_blob(160)[:, :, None], {}

    def step(self, action):
        return textured_blob(100)[:, :, None], 1.0, False, False, {}


def test_wrapper_gives_flat_features():
    env = KeypointFeatures(CameraEnv())
    assert env.observation_space.shape == (4800,) and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4800,) and obs.dtype == np.float32 and obs.sum() > 0
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, KeypointGrid()(textured_blob(160)).ravel())
    obs, *_ = env.step(0)
    np.testing.assert_array_equal(obs, KeypointGrid()(textured_blob(100)).ravel())


def test_wrapper_block_size_and_bad_space():
    env = KeypointFeatures(CameraEnv(), KeypointGrid(block=16))
    assert env.observation_space.shape == (300,)

    class Vector(CameraEnv):
        observation_space = gym.spaces.Box(0, 1, (4,), np.float32)

    with pytest.raises(ValueError, match="uint8"):
        KeypointFeatures(Vector())


def test_keypoint_grid_pickles_and_copies_with_its_settings():
    frame = textured_blob(160)
    features = KeypointGrid("fast", 16, 40)
    for clone in (pickle.loads(pickle.dumps(features)), copy.deepcopy(features)):
        assert clone == features and clone.params() == features.params()
        assert clone(frame).sum() > 0
        np.testing.assert_array_equal(clone(frame), features(frame))
        assert clone._impl is not features._impl


def test_wrapped_env_pickles_and_rebuilds_from_its_spec():
    features = KeypointGrid("fast", 16, 120)
    env = KeypointFeatures(gym.make("diva_gym:DiVAFollow-v0", layout="empty"), features)
    first = env.reset(seed=5)[0]
    rebuilt = gym.make(env.spec)  # the wrapper recorded its arguments
    assert isinstance(rebuilt, KeypointFeatures) and rebuilt.features == features
    assert rebuilt.observation_space == env.observation_space
    np.testing.assert_array_equal(rebuilt.reset(seed=5)[0], first)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.features == features
    np.testing.assert_array_equal(clone.reset(seed=5)[0], first)
    np.testing.assert_array_equal(clone.step(0)[0], env.step(0)[0])


# --------------------------------------------------------------------------------------------
# DivaReward: DiVA's value as a reward
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def value_model():
    import tempfile

    from diva.experiments.recording import record_logs
    from diva.experiments.training import train
    from diva.sources.read import read_trajectories

    with tempfile.TemporaryDirectory() as tmp:
        record_logs(tmp, 3, 24, seed=1, protocol="go_ahead")
        trajs = read_trajectories([tmp])
    return train(trajs, "diva", value=1e-5).model, trajs


def _rollout(env, actions, seed=10000):
    obs, info = env.reset(seed=seed)
    out = [(obs, None, False, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, info))
        if terminated or truncated:
            break
    return out


def test_value_scale_comes_from_the_runs_starts_and_ends(value_model):
    from diva.rl.wrappers import ValueScale

    model, trajs = value_model
    scale = ValueScale.from_trajectories(model, trajs)
    values = [model.values(t.frames) for t in trajs]
    assert scale.first == pytest.approx(np.mean([v[0] for v in values]))
    assert scale.last == pytest.approx(np.mean([v[-1] for v in values]))
    assert scale.normalised(scale.first) == pytest.approx(1.0) and scale.normalised(scale.last) == 0.0
    by_hand = ValueScale(first=3.0, last=1.0)  # V from 3 at the start to 1 at the end
    assert [by_hand.normalised(v) for v in (3.0, 2.0, 1.0, 0.0)] == [1.0, 0.5, 0.0, -0.5]
    with pytest.raises(ValueError, match="differ"):
        ValueScale(1.0, 1.0)
    with pytest.raises(ValueError, match="first"):
        ValueScale(float("nan"), 0.0)


def test_shaping_adds_the_potential_difference_and_telescopes(value_model):
    from diva.rl.wrappers import DivaReward, ValueScale

    model, trajs = value_model
    scale = ValueScale.from_trajectories(model, trajs)
    gamma = 0.9
    env = DivaReward(gym.make("DiVAFollow-v0", leader="go_ahead"), model, scale, "shaping", gamma)
    steps = _rollout(env, [1] * 40)  # circling right: the leader is lost, the episode terminates
    assert steps[-1][2]  # terminated

    def potential(obs, terminal=False):  # (V - last) / (first - last) / (1 - gamma), written out
        value = model.values(obs[None, :, :, 0])[0]
        return 0.0 if terminal else (value - scale.last) / (scale.first - scale.last) / (1 - gamma)

    shaping_total = 0.0
    for t in range(1, len(steps)):
        obs, reward, terminated, info = steps[t]
        expected = info["env_reward"] + gamma * potential(obs, terminated) - potential(steps[t - 1][0])
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-9)
        assert info["diva_value"] == pytest.approx(model.values(obs[None, :, :, 0])[0])
        shaping_total += gamma ** (t - 1) * (reward - info["env_reward"])
    # Ng et al.: along an episode ending in a terminal state, the shaping sums to -Phi(s0)
    assert shaping_total == pytest.approx(-potential(steps[0][0]), rel=1e-6)


def test_replace_gives_the_normalised_value_and_no_env_reward(value_model):
    from diva.rl.wrappers import DivaReward, ValueScale

    model, trajs = value_model
    scale = ValueScale.from_trajectories(model, trajs)
    env = DivaReward(gym.make("DiVAFollow-v0"), model, scale, "replace")
    steps = _rollout(env, [0, 1, 2, 0, 0, 2])
    for obs, reward, _, _info in steps[1:]:
        value = model.values(obs[None, :, :, 0])[0]
        assert reward == pytest.approx((value - scale.last) / (scale.first - scale.last))
    plain = [s[3]["env_reward"] for s in steps[1:]]
    assert [s[1] for s in steps[1:]] != plain  # the env reward is not in it
    # under KeypointFeatures (the features pipeline) the reward still comes from the camera frame
    wrapped = KeypointFeatures(DivaReward(gym.make("DiVAFollow-v0"), model, scale, "replace"))
    features = _rollout(wrapped, [0, 1, 2, 0, 0, 2])
    assert features[0][0].shape == (4800,)
    assert [s[1] for s in features[1:]] == pytest.approx([s[1] for s in steps[1:]])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "bonus"}, "mode"),
        ({"gamma": 1.0}, "gamma"),
        ({"gamma": True}, "gamma"),
        ({"scale": 1.0}, "scale"),
    ],
)
def test_diva_reward_refuses_bad_settings(value_model, kwargs, field):
    from diva.rl.wrappers import DivaReward, ValueScale

    model, trajs = value_model
    settings = {
        "scale": ValueScale.from_trajectories(model, trajs),
        "mode": "shaping",
        "gamma": 0.99,
        **kwargs,
    }
    with pytest.raises(ValueError, match=field):
        DivaReward(gym.make("DiVAFollow-v0"), model, **settings)
