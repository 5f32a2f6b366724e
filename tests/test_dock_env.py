"""DiVADock-v0, its task module (arena.docking), its naive runs, and DiVA on it."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import diva_gym
from arena.actions import Action
from arena.docking import DOCK_BEARING, DOCK_DISTANCE, is_docked, undock_curvature
from arena.ground_truth import GroundTruth
from diva.cli import main
from diva.experiments.evaluation import evaluate_policies, summarise_docking
from diva.experiments.policies import PolicySpec
from diva.experiments.protocol import DOCK_ENV, EVAL_SEED
from diva.experiments.recording import record_logs
from diva.sources.read import read_trajectories
from diva_gym.dock_env import DiVADockEnv

INFO_KEYS = {"visible", "dock_bearing", "dock_distance", "docked", "gt_action"}


def test_registered_with_its_time_limit_and_spaces():
    diva_gym.register_envs()
    env = gym.make("DiVADock-v0")
    assert env.spec.max_episode_steps == 200 and env.action_space == gym.spaces.Discrete(3)
    assert gym.make("DiVADock-v0", actions="speed").action_space == gym.spaces.Discrete(4)
    assert env.observation_space == gym.spaces.Box(0, 255, (240, 320, 1), np.uint8)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and set(info) == INFO_KEYS
    code = "import gymnasium as gym; print(gym.make('diva_gym:DiVADock-v0').reset(seed=1)[0].shape)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(240, 320, 1)"


def test_gymnasium_and_sb3_checkers_pass_without_warnings():
    from gymnasium.utils.env_checker import check_env

    skip_render = importlib.util.find_spec("pygame") is None  # "human" needs the render extra
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("DiVADock-v0").unwrapped, skip_render_check=skip_render)
        check_env(gym.make("DiVADock-v0", render_mode="rgb_array").unwrapped, skip_render_check=skip_render)
        check_env(gym.make("DiVADock-v0", actions="speed").unwrapped, skip_render_check=skip_render)
        if importlib.util.find_spec("stable_baselines3") is not None:
            from stable_baselines3.common.env_checker import check_env as sb3_check_env

            sb3_check_env(gym.make("DiVADock-v0").unwrapped, warn=True)
            sb3_check_env(gym.make("DiVADock-v0", actions="speed").unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def test_docstring_has_the_gymnasium_sections():
    doc = DiVADockEnv.__doc__
    sections = [
        "## Description",
        "## Action Space",
        "## Observation Space",
        "## Rewards",
        "## Starting State",
        "## Episode End",
        "## Arguments",
    ]
    assert all(s in doc for s in sections) and [doc.index(s) for s in sections] == sorted(
        doc.index(s) for s in sections
    )


def test_same_seed_same_episode_in_two_processes():
    code = """
import hashlib, json, gymnasium as gym, diva_gym
env = gym.make("DiVADock-v0", actions="speed")
h = hashlib.sha256()
obs, info = env.reset(seed=11)
h.update(obs.tobytes()); h.update(json.dumps(info, sort_keys=True).encode())
for t in range(40):
    obs, r, term, trunc, info = env.step((t // 3) % 4)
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


def test_episodes_start_with_the_dock_ahead_within_range():
    env = gym.make("DiVADock-v0")
    offset = env.unwrapped.config.robot.size / 2  # the camera sits at the robot's front edge
    distances, bearings = [], []
    for seed in range(20):
        _, info = env.reset(seed=seed)
        assert info["visible"] and not info["docked"]
        distances.append(info["dock_distance"])
        bearings.append(info["dock_bearing"])
        # the geometry by hand from the two poses: the dock U(1, 2) m away centre to centre,
        # the follower turned at most 20 deg off it; the info measured from the camera
        (x, y, heading), (dx, dy, _) = (
            env.unwrapped.arena.world.follower.pose,
            env.unwrapped.arena.world.leader.pose,
        )
        assert 1.0 <= math.hypot(dx - x, dy - y) <= 2.0
        off = (math.atan2(dy - y, dx - x) - heading + math.pi) % (2 * math.pi) - math.pi
        assert abs(off) <= math.radians(20)
        cx, cy = x + offset * math.cos(heading), y + offset * math.sin(heading)
        assert info["dock_distance"] == pytest.approx(math.hypot(dx - cx, dy - cy), abs=1e-9)
        bearing = (math.atan2(dy - cy, dx - cx) - heading + math.pi) % (2 * math.pi) - math.pi
        assert info["dock_bearing"] == pytest.approx(bearing, abs=1e-9)
    assert 1.0 - offset - 0.01 <= min(distances) and max(distances) <= 2.0 + 0.01
    assert max(np.abs(bearings)) <= math.radians(20) + 0.1 and np.std(bearings) > 0.1
    assert np.std(distances) > 0.15  # drawn, not fixed


def test_the_oracle_docks_with_reward_one_and_turning_away_loses_the_dock():
    env = gym.make("DiVADock-v0")
    _, info = env.reset(seed=3)
    total, steps = 0.0, 0
    while True:
        _, reward, terminated, truncated, info = env.step(info["gt_action"])
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert terminated and info["docked"] and total == 1.0 and reward == 1.0
    assert info["dock_distance"] <= DOCK_DISTANCE and abs(info["dock_bearing"]) <= DOCK_BEARING
    _, info = env.reset(seed=3)
    turns = 0
    while True:  # circling to the right: the dock leaves the view, three steps unseen
        _, reward, terminated, truncated, info = env.step(int(Action.RIGHT))
        turns += 1
        if terminated or turns == 30:
            break
    assert terminated and not info["docked"] and not info["visible"] and reward == 0.0 and turns < 10


def test_docked_within_15_degrees_of_the_axis_and_not_beyond():
    """The bounds written out: docked at 0.2 m within 15 degrees of the camera axis, either side."""
    for degrees, docked in ((0, True), (14.5, True), (-14.5, True), (15.5, False), (-20, False), (60, False)):
        truth = GroundTruth(math.radians(degrees), 0.2, True, Action.AHEAD)
        assert is_docked(truth) is docked, degrees
    assert not is_docked(GroundTruth(0.0, 0.26, True, Action.AHEAD))  # 0.25 m at the most


def test_docked_needs_close_centred_and_visible():
    near = GroundTruth(bearing=0.0, distance=DOCK_DISTANCE - 0.01, visible=True, gt_action=Action.AHEAD)
    assert is_docked(near)
    assert not is_docked(GroundTruth(0.0, DOCK_DISTANCE + 0.01, True, Action.AHEAD))
    assert not is_docked(GroundTruth(DOCK_BEARING + 0.01, 0.2, True, Action.LEFT))
    assert not is_docked(GroundTruth(0.0, 0.2, False, Action.AHEAD))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"start_distances": (2.0, 1.0)}, "start_distances"),
        ({"start_distances": (0.1, 1.0)}, "start_distances"),
        ({"start_distances": "far"}, "start_distances"),
        # beyond a camera that sees 2 m: refused when made, not at the first reset
        (
            {"start_distances": (2.8, 3.0), "camera": {"max_range": 2.0}},
            r"start_distances \(2\.8, 3\.0\): 3 m",
        ),
        ({"start_bearing": 0.9}, "start_bearing"),
        ({"leader": "go_ahead"}, "unknown argument"),
        ({"actions": "fast"}, "actions"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        gym.make("DiVADock-v0", **kwargs)


def test_undock_runs_start_docked_and_every_view_is_farther(tmp_path):
    record_logs(tmp_path / "dock", 2, 40, seed=5, protocol="undock")
    trajs = read_trajectories([tmp_path / "dock"])
    assert [t.meta["protocol"] for t in trajs] == ["undock", "undock"]
    assert [t.meta["leader_curvature"] for t in trajs] == [undock_curvature(5, 0), undock_curvature(5, 1)]
    assert undock_curvature(5, 0) > 0 > undock_curvature(5, 1)  # arcs to both sides
    for t in trajs:
        assert (t.actions == int(Action.STOP)).all()
        d = t.truth["distance"]
        assert d[0] <= DOCK_DISTANCE and np.all(np.diff(d) > 0)  # docked, then farther every step
        assert is_docked(GroundTruth(t.truth["bearing"][0], d[0], bool(t.truth["visible"][0]), Action.AHEAD))
    assert np.sign(trajs[0].truth["bearing"][-1]) != np.sign(trajs[1].truth["bearing"][-1])


def test_record_task_dock_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "dock"
    assert (
        main(["-q", "record", "--task", "dock", "--out", str(out), "--trajectories", "1", "--steps", "3"])
        == 0
    )
    assert "1 undocking trajectories" in capsys.readouterr().out
    assert [p.name for p in out.iterdir() if not p.name.startswith(".")] == ["undock_000"]
    bad = ["-q", "record", "--task", "dock", "--protocol", "go_ahead", "--out", str(tmp_path / "x")]
    assert main(bad) == 2 and "--task dock records undock runs" in capsys.readouterr().err


def test_diva_docks_from_naive_undocking_runs_alone(tmp_path):
    from diva.experiments.shipped import select_models
    from diva.method.selection import SelectionGrid

    record_logs(tmp_path / "dock", 4, 64, seed=0, protocol="undock")  # a small recording
    trajs = read_trajectories([tmp_path / "dock"])
    shipped = select_models(trajs, SelectionGrid(thresholds=(120,), Cs=(1e-6,), folds=2))
    specs = [
        PolicySpec.from_model("DiVA", shipped.models[shipped.shipped]),
        PolicySpec("GoAhead", "go_ahead"),
        PolicySpec("Oracle", "oracle", actions="speed"),  # never waits in front of a dock
    ]
    results = evaluate_policies(specs, 8, EVAL_SEED, max_steps=80, workers=1, env_id=DOCK_ENV)
    shares = {name: summarise_docking(r)["docked_share"] for name, r in results.items()}
    assert shares["Oracle"] == 1.0
    assert shares["DiVA"] >= 0.75 > 0.25 >= shares["GoAhead"]  # 11 x 128 runs: 100 of 100 (README)
    summary = summarise_docking(results["DiVA"])
    assert summary["episodes"] == 8 and 0 <= summary["docked_share_ci"][0] <= summary["docked_share"]
    assert summary["steps_to_dock_mean"] < 80


def test_evaluation_refuses_an_unknown_env():
    with pytest.raises(ValueError, match="env_id"):
        evaluate_policies([PolicySpec("GoAhead", "go_ahead")], 1, env_id="CartPole-v1", workers=1)


def test_run_task_dock_reports_the_share_docked(tmp_path, capsys):
    report = tmp_path / "dock.json"
    args = ["-q", "run", "--task", "dock", "--controller", "oracle", "--episodes", "3", "--workers", "1"]
    assert main([*args, "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "in DiVADock-v0: docked in 3 of 3 episodes (seeds 10000..10002), 100%" in out
    import json

    data = json.loads(report.read_text())
    assert data["task"] == "dock" and data["docked"] == [True, True, True]
    ahead = ["-q", "run", "--task", "dock", "--controller", "go_ahead", "--episodes", "3", "--workers", "1"]
    assert main(ahead) == 0
    assert "docked in 3 of 3" not in capsys.readouterr().out  # GoAhead misses some


def test_a_camera_that_sees_less_than_the_follow_start_still_docks_within_its_range():
    """The follow task's start distance (0.8 m) is not docking's: a dock env with a 0.7 m
    camera and starts within it is made, resets at those distances and can dock."""
    env = gym.make("DiVADock-v0", camera={"max_range": 0.7}, start_distances=(0.5, 0.6), start_bearing=0.0)
    distances = []
    for seed in range(5):
        _, info = env.reset(seed=seed)
        distances.append(info["dock_distance"])
    # placed 0.5 to 0.6 m centre to centre, dead ahead: the camera, at the front edge (0.1 m
    # ahead of the robot's centre), is 0.4 to 0.5 m from the dock's centre
    assert all(0.4 - 1e-6 <= d <= 0.5 + 1e-6 for d in distances), distances
    terminated = False
    for _ in range(20):  # 0.06 m a step straight at a dock dead ahead
        _, reward, terminated, truncated, info = env.step(0)
        if terminated or truncated:
            break
    assert terminated and info["docked"] and reward == 1.0
