"""The arena's direct Chipmunk calls (:mod:`arena.chipmunk`) against pymunk's API, and the
episodes of every layout, leader and action set against hashes recorded before the
arena's overhead was cut (at 543ace5), so that the speed-ups changed no episode."""

from __future__ import annotations

import hashlib
import json
import math

import gymnasium as gym
import numpy as np
import pymunk
import pytest

import arena.chipmunk as chipmunk
import diva_gym  # noqa: F401  (registers the envs)
from arena.config import ArenaConfig
from arena.layout import make_layout
from arena.world import OBSTACLES_ONLY, World

# (env id, layout, action set, leader, the first 16 hex digits of the episode's sha256)
RECORDED = [
    ("DiVAFollow-v0", "lab", "paper", "braitenberg", "753bf0eeb266d866"),
    ("DiVAFollow-v0", "lab", "paper", "go_ahead", "e517bc0392c68c54"),
    ("DiVADock-v0", "lab", "paper", None, "c4542f36c514e5df"),
    ("DiVAFollow-v0", "lab", "speed", "braitenberg", "3a8d8a48b1e3227d"),
    ("DiVAFollow-v0", "lab", "speed", "go_ahead", "3a8d8a48b1e3227d"),
    ("DiVADock-v0", "lab", "speed", None, "582178b96830223e"),
    ("DiVAFollow-v0", "lab", "spin", "braitenberg", "02125a9e7b140cba"),
    ("DiVAFollow-v0", "lab", "spin", "go_ahead", "f981684669537d3e"),
    ("DiVADock-v0", "lab", "spin", None, "3ca8622440abc88f"),
    ("DiVAFollow-v0", "empty", "paper", "braitenberg", "a6e3d5f241503478"),
    ("DiVAFollow-v0", "empty", "paper", "go_ahead", "a6e3d5f241503478"),
    ("DiVADock-v0", "empty", "paper", None, "3e0f39249c5a1906"),
    ("DiVAFollow-v0", "empty", "speed", "braitenberg", "60db7635578665a1"),
    ("DiVAFollow-v0", "empty", "speed", "go_ahead", "60db7635578665a1"),
    ("DiVADock-v0", "empty", "speed", None, "c5607e31777c87a0"),
    ("DiVAFollow-v0", "empty", "spin", "braitenberg", "bf6988743013afaf"),
    ("DiVAFollow-v0", "empty", "spin", "go_ahead", "bf6988743013afaf"),
    ("DiVADock-v0", "empty", "spin", None, "fd06d17390e8eba1"),
    ("DiVAFollow-v0", None, "paper", "braitenberg", "d94902b386c39fb1"),
    ("DiVAFollow-v0", None, "paper", "go_ahead", "26ebceaad563189a"),
    ("DiVADock-v0", None, "paper", None, "9b087f476f8bd796"),
    ("DiVAFollow-v0", None, "speed", "braitenberg", "f90aa13a01faec65"),
    ("DiVAFollow-v0", None, "speed", "go_ahead", "f7f333abfb9fc2c6"),
    ("DiVADock-v0", None, "speed", None, "e7ed9bd78d6f5593"),
    ("DiVAFollow-v0", None, "spin", "braitenberg", "388f9e77a0658cdd"),
    ("DiVAFollow-v0", None, "spin", "go_ahead", "dca9924d80377c0d"),
    ("DiVADock-v0", None, "spin", None, "874aaab1b9bd3c3c"),
]


def episode_hash(env_id: str, steps: int = 60, **kwargs) -> str:
    """The sha256 of 60 seeded random steps' observations, rewards, ends and infos."""
    env = gym.make(env_id, **kwargs)
    rng = np.random.default_rng(7)
    h = hashlib.sha256()
    obs, info = env.reset(seed=5)
    h.update(obs.tobytes())
    h.update(json.dumps(info, sort_keys=True).encode())
    for _ in range(steps):
        obs, r, terminated, truncated, info = env.step(int(rng.integers(env.action_space.n)))
        h.update(obs.tobytes())
        h.update(json.dumps([r, terminated, truncated, info], sort_keys=True).encode())
        if terminated or truncated:
            obs, info = env.reset()
            h.update(obs.tobytes())
            h.update(json.dumps(info, sort_keys=True).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize(("env_id", "layout", "actions", "leader", "expected"), RECORDED)
def test_episodes_equal_their_recorded_hashes(env_id, layout, actions, leader, expected):
    kwargs = {"layout": layout, "actions": actions}
    if leader is not None:
        kwargs["leader"] = leader
    assert episode_hash(env_id, **kwargs) == expected


def test_episodes_are_the_same_through_pymunks_api(monkeypatch):
    """Without the direct calls (as with a pymunk whose bindings lack them), the same episodes."""
    if not chipmunk.DIRECT:
        pytest.skip("this pymunk's bindings lack the direct calls: only the fallback runs")
    direct = episode_hash("DiVAFollow-v0", layout="lab", actions="spin")
    monkeypatch.setattr(chipmunk, "DIRECT", False)
    assert episode_hash("DiVAFollow-v0", layout="lab", actions="spin") == direct


def test_segment_queries_equal_pymunks():
    world = World(make_layout("lab", np.random.default_rng(0)), ArenaConfig(), np.random.default_rng(1))
    world.leader.place(2.0, 2.0, 0.3)
    world.follower.place(3.0, 2.5, -1.0)
    world.step()
    rng = np.random.default_rng(2)
    hits = 0
    for _ in range(400):
        a, b = rng.uniform((0, 0), (8, 6), size=(2, 2)).tolist()
        radius = float(rng.choice([0.0, 0.05, 0.2]))
        for shape_filter in (OBSTACLES_ONLY, world.leader.sensor_filter):
            expected = world.space.segment_query_first(tuple(a), tuple(b), radius, shape_filter)
            got = world.queries.first_hit(tuple(a), tuple(b), radius, shape_filter)
            assert got == (None if expected is None else expected.alpha)
            hits += expected is not None
    assert 100 < hits < 700  # both outcomes are exercised


def test_point_queries_equal_pymunks():
    """``any_within`` is ``bool(space.point_query(...))``: on random points and radii, and at
    each point's exact distance to its nearest shape, where the test is strict (< radius)."""
    world = World(make_layout("lab", np.random.default_rng(0)), ArenaConfig(), np.random.default_rng(1))
    world.leader.place(2.0, 2.0, 0.3)
    world.step()
    rng = np.random.default_rng(3)
    outcomes = []
    for _ in range(300):
        point = tuple(rng.uniform((0, 0), (8, 6)).tolist())
        nearest = world.space.point_query_nearest(point, 10.0, OBSTACLES_ONLY)
        radii = [float(rng.choice([0.0, 0.1, 0.3, 0.6]))]
        if nearest is not None and nearest.distance > 0:  # at the boundary, and one ulp past it
            radii += [nearest.distance, float(np.nextafter(nearest.distance, np.inf))]
        for radius in radii:
            for shape_filter in (OBSTACLES_ONLY, world.follower.sensor_filter):
                expected = bool(world.space.point_query(point, radius, shape_filter))
                assert world.queries.any_within(point, radius, shape_filter) is expected
                outcomes.append(expected)
    assert 200 < sum(outcomes) < len(outcomes) - 200  # both outcomes are exercised


@pytest.mark.skipif(not chipmunk.DIRECT, reason="this pymunk lacks the direct calls")
def test_pymunks_step_is_needed_exactly_when_it_has_bookkeeping_to_do():
    """Chipmunk's bare step may replace pymunk's only when pymunk's would do nothing more:
    after bodies are added (pymunk checks their mass), shapes removed (pymunk keeps them
    until its step), or with a collision handler (whose callbacks need pymunk's lock)."""
    space = pymunk.Space()
    assert not chipmunk.needs_pymunk_step(space)
    body = pymunk.Body(1.0, 1.0)
    shape = pymunk.Circle(body, 0.1)
    space.add(body, shape)
    assert chipmunk.needs_pymunk_step(space)
    space.step(0.01)
    assert not chipmunk.needs_pymunk_step(space)
    space.remove(shape)
    assert chipmunk.needs_pymunk_step(space)
    space.step(0.01)
    assert not chipmunk.needs_pymunk_step(space)
    space.on_collision(1, 2, begin=lambda arbiter, space, data: None)
    assert chipmunk.needs_pymunk_step(space)


@pytest.mark.parametrize("direct", [True, False])
def test_place_body_puts_a_diverged_body_where_it_is_told(monkeypatch, direct):
    """A body whose velocity went NaN has a NaN pose and rotation after a step; placing it
    must give exactly the pose asked for (Chipmunk places a body through its rotation, so
    the angle is set first), as a rejoining robot needs before its shape goes back into the
    space's tree."""
    monkeypatch.setattr(chipmunk, "DIRECT", direct and chipmunk.DIRECT)
    space = pymunk.Space()
    body = pymunk.Body(1.0, 1.0)
    space.add(body, pymunk.Circle(body, 0.1))
    chipmunk.set_body_velocity(body, math.nan, math.nan, math.nan)
    space.step(0.1)
    assert math.isnan(body.angle) and math.isnan(body.position.x)
    chipmunk.place_body(body, 1.5, -0.25, 0.5)
    assert chipmunk.body_pose(body) == (1.5, -0.25, 0.5)
    assert (*body.velocity, body.angular_velocity) == (0.0, 0.0, 0.0)


def test_body_pose_and_velocity_equal_pymunks():
    world = World(make_layout("empty", np.random.default_rng(0)), ArenaConfig(), np.random.default_rng(1))
    body = world.follower.body
    world.follower.place(1.5, 2.5, 0.7)
    chipmunk.set_body_velocity(body, 0.25, -0.5, 1.5)
    assert (body.velocity.x, body.velocity.y, body.angular_velocity) == (0.25, -0.5, 1.5)
    world.step()
    assert chipmunk.body_pose(body) == (body.position.x, body.position.y, body.angle)
    assert chipmunk.body_angle(body) == body.angle
    assert world.follower.pose.tolist() == [body.position.x, body.position.y, body.angle]
