"""diva.wrappers: the keypoint-feature observation wrapper."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

from diva.features import KeypointGrid
from diva.wrappers import KeypointFeatures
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
