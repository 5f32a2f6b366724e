"""diva.experiments: recording, policies, evaluation statistics, training helpers."""

from __future__ import annotations

import numpy as np
import pytest

from arena.actions import Action
from diva.experiments.evaluation import bootstrap_ci, run_episode, summarise
from diva.experiments.paper import ExperimentConfig
from diva.experiments.policies import OraclePolicy, PolicySpec, RandomPolicy, SB3Adapter
from diva.experiments.recording import (
    irrelevant_views,
    protocol_of,
    record_closed_loop,
    record_go_ahead,
    record_logs,
    speed_factor,
)
from diva.experiments.training import add_noise, train, weight_regions
from diva.method.features import KeypointGrid


def test_go_ahead_recording_has_ground_truth_and_loses_the_leader():
    traj = record_go_ahead(3, 128)
    assert traj.frames.shape == (128, 240, 320) and (traj.actions == 0).all()
    visible = traj.truth["visible"]
    assert visible[:10].all()  # the follower starts behind the leader
    assert not visible[-10:].any()  # and drift makes it lose the leader (Murphy's law)
    assert traj.meta["source"] == "sim" and traj.meta["leader_policy"] == "go_ahead"


def test_irrelevant_views_never_show_the_leader(monkeypatch):
    from arena.sim import Arena

    seen = []  # the scene of every frame rendered: the camera's pose, the leader's, the legs
    render_frame = Arena.render_frame

    def recording(self, noise=True):
        seen.append((self, self.camera_pose(), self.world.leader.pose.copy(), self.walker_legs()))
        return render_frame(self, noise)

    monkeypatch.setattr(Arena, "render_frame", recording)
    frames = irrelevant_views(6, seed=1)
    assert frames.shape == (6, 240, 320) and frames.dtype == np.uint8
    assert len({f.tobytes() for f in frames}) == 6 and len(seen) == 6
    for arena, pose, leader, legs in seen:  # the same view with the leader removed: no pixel changes
        np.testing.assert_array_equal(
            arena.camera.render(pose, leader, legs, None), arena.camera.render(pose, None, legs, None)
        )


def test_oracle_beats_go_ahead_on_the_same_episode():
    oracle = run_episode(PolicySpec("Oracle", "oracle"), seed=10_003, max_steps=120)
    ahead = run_episode(PolicySpec("GoAhead", "go_ahead"), seed=10_003, max_steps=120)
    assert oracle.follow_steps > ahead.follow_steps
    assert run_episode(PolicySpec("GoAhead", "go_ahead"), seed=10_003, max_steps=120) == ahead  # seeded


def test_the_stop_oracle_waits_for_a_near_leader_straight_ahead():
    near = {"gt_action": 0, "visible": True, "leader_distance": 0.3}
    assert OraclePolicy("speed").act(None, near) == Action.STOP
    assert OraclePolicy("paper").act(None, near) == Action.AHEAD
    assert OraclePolicy("speed").act(None, {**near, "gt_action": 1}) == Action.RIGHT  # turn, even when near
    assert OraclePolicy("speed").act(None, {**near, "leader_distance": 0.6}) == Action.AHEAD
    assert OraclePolicy("speed").act(None, {**near, "visible": False}) == Action.AHEAD
    # the spin set's Oracle also turns in place toward a leader that close, off to one side
    spin = OraclePolicy("spin")
    assert spin.act(None, near) == Action.STOP
    assert spin.act(None, {**near, "gt_action": 1}) == Action.SPIN_RIGHT
    assert spin.act(None, {**near, "gt_action": 2}) == Action.SPIN_LEFT
    assert spin.act(None, {**near, "gt_action": 2, "leader_distance": 0.6}) == Action.LEFT  # far: an arc
    assert spin.act(None, {**near, "gt_action": 1, "visible": False}) == Action.RIGHT
    assert spin.act(None, {"gt_action": 1, "visible": True}) == Action.RIGHT  # docking: no distance
    speed = run_episode(PolicySpec("Oracle", "oracle", actions="speed"), seed=10_002, max_steps=150)
    paper = run_episode(PolicySpec("Oracle", "oracle"), seed=10_002, max_steps=150)
    assert speed.follow_steps >= paper.follow_steps


def test_random_policy_draws_from_its_action_set():
    policy = RandomPolicy(0, "speed")
    drawn = {policy.act(None, {}) for _ in range(60)}
    assert drawn == {Action.AHEAD, Action.RIGHT, Action.LEFT, Action.STOP}
    with pytest.raises(ValueError, match="actions"):
        PolicySpec("x", "random", actions="turbo")


def test_random_policy_draws_its_own_actions_in_every_episode():
    def actions(episode_seed: int) -> list[int]:
        policy = PolicySpec("Random", "random", seed=1).build()  # built anew for each episode
        policy.reset(seed=episode_seed)
        return [int(policy.act(None, {})) for _ in range(40)]

    assert actions(10_000) == actions(10_000)
    assert actions(10_000) != actions(10_001)
    runs = [run_episode(PolicySpec("Random", "random", seed=1), seed=s, max_steps=60) for s in (3, 4, 5)]
    assert len({r.steps for r in runs}) > 1 or len({r.follow_steps for r in runs}) > 1


def test_speed_mismatch_runs_make_the_distance_drift(tmp_path):
    assert [speed_factor(0, k) < 1 for k in range(4)] == [True, False, True, False]
    assert all(
        0.5 <= speed_factor(s, k) <= 0.8 or 1.2 <= speed_factor(s, k) <= 1.5
        for s in range(3)
        for k in range(4)
    )
    assert speed_factor(0, 1) == speed_factor(0, 1) != speed_factor(1, 1)  # seeded
    slow = record_go_ahead(0, 40, leader_speed_factor=speed_factor(0, 0))
    assert slow.meta["protocol"] == "speed_mismatch" and protocol_of(slow) == "speed_mismatch"
    assert slow.truth["distance"][-1] < slow.truth["distance"][0] - 0.3  # the follower catches up
    fast = record_go_ahead(1, 40, leader_speed_factor=speed_factor(0, 1))
    assert fast.truth["distance"][-1] > fast.truth["distance"][0] + 0.3  # the leader pulls away
    paths = record_logs(tmp_path, trajectories=2, steps=3, protocol="both")
    assert [p.name for p in paths] == ["traj_000", "traj_001", "speed_000", "speed_001"]
    with pytest.raises(ValueError, match="protocol"):
        record_logs(tmp_path, protocol="wander")


def test_closed_loop_runs_are_logs_cut_where_the_track_is_lost():
    run = record_closed_loop(PolicySpec("GoAhead", "go_ahead"), seed=10_003, max_steps=128)
    assert run.meta["protocol"] == "closed_loop" and len(run) == len(run.actions) == len(run.truth["visible"])
    assert len(run) < 128 and not run.truth["visible"][-2:].all()  # GoAhead loses the Braitenberg leader
    capped = record_closed_loop(PolicySpec("Oracle", "oracle", actions="speed"), seed=10_003, max_steps=20)
    assert len(capped) == 20 and set(np.unique(capped.actions)) <= {0, 1, 2, 3}


def test_policies_and_the_sb3_adapter():
    assert OraclePolicy().act(None, {"gt_action": 2}) == Action.LEFT
    a = [RandomPolicy(3).act(None, {}) for _ in range(5)]
    b = [RandomPolicy(3).act(None, {}) for _ in range(5)]
    assert a == b
    adapter = SB3Adapter(OraclePolicy())
    adapter.observe_info({"gt_action": 1})
    action, state = adapter.predict(np.zeros((240, 320, 1), np.uint8))
    assert action == 1 and state is None
    batch, _ = adapter.predict(np.zeros((2, 240, 320, 1), np.uint8), episode_start=np.array([True, False]))
    assert batch.tolist() == [1, 1]
    with pytest.raises(ValueError, match="kind"):
        PolicySpec("x", "teleport")
    with pytest.raises(ValueError, match="weights"):
        PolicySpec("x", "diva")


def test_bootstrap_and_summary():
    values = np.arange(100.0)
    lo, hi = bootstrap_ci(values)
    # the normal approximation by hand: 49.5 -/+ 1.96 x 28.866 / sqrt(100) = [43.84, 55.16]
    half = 1.96 * values.std() / np.sqrt(len(values))
    assert (lo, hi) == pytest.approx((49.5 - half, 49.5 + half), abs=0.3)
    assert bootstrap_ci(values, seed=0) == (lo, hi)  # seeded: the same interval again
    assert bootstrap_ci(values, seed=1) != bootstrap_ci(values, seed=2)
    from diva.experiments.evaluation import EpisodeResult

    s = summarise([EpisodeResult(i, v, v, False) for i, v in enumerate([10, 70, 80, 20])])
    assert s["mean"] == 45 and s["median"] == 45 and s["share_over_60"] == 0.5


def test_train_and_noise_helpers():
    trajs = [record_go_ahead(k, 20) for k in range(3)]
    trained = train(trajs, "diva", KeypointGrid(block=16), grid=(1e-5, 1e-3))
    selection = trained.selection  # C by leave-one-trajectory-out tau: the best mean of the two
    assert trained.param == "C" and selection.values == (1e-5, 1e-3)
    assert trained.value == selection.values[int(np.argmax(selection.mean_tau))]
    assert trained.model.estimator.C == trained.value
    assert trained.model.weights.shape == (300,)
    noisy = add_noise(trajs, irrelevant_views(6, seed=0))
    assert [len(t) for t in noisy] == [22, 22, 22]
    assert not noisy[0].truth["visible"][:2].any()


def test_weight_regions():
    w = np.zeros((60, 80))
    w[5:35, 30:50] = 1.0  # upper centre only
    r = weight_regions(w)
    assert r["upper_central_share"] == pytest.approx(1.0)
    assert r["lower_third_share"] == 0.0 and r["upper_central_density_ratio"] == np.inf
    assert np.isclose(sum(map(sum, r["grid_shares"])), 1.0)


def test_experiment_config_validates():
    with pytest.raises(ValueError, match="trajectories"):
        ExperimentConfig(trajectories=1)
    with pytest.raises(ValueError, match="variants"):
        ExperimentConfig(variants=(("sideways", 0.0),))
    with pytest.raises(ValueError, match="protocol"):
        ExperimentConfig(protocol="speed_mismatch")  # the paper's pipeline needs go-ahead runs
    with pytest.raises(ValueError, match="iterate_runs"):
        ExperimentConfig(iterate_runs=-1)
    with pytest.raises(ValueError, match="selection"):
        ExperimentConfig(selection={"thresholds": (20,)})


def test_shipped_models_and_iterative_diva(tmp_path):
    from diva.experiments.shipped import iterate, select_models
    from diva.method.selection import SelectionGrid
    from diva.sources.read import read_trajectories

    record_logs(tmp_path, trajectories=2, steps=16, protocol="both")
    trajs = read_trajectories([tmp_path])
    shipped = select_models(trajs, SelectionGrid(thresholds=(120,), Cs=(1e-6,), wraps=(False,), folds=2))
    assert set(shipped.models) == {"paper", "speed", "spin"}
    assert {a: m.controller.actions for a, m in shipped.models.items()} == {
        "paper": "paper",
        "speed": "speed",
        "spin": "spin",
    }
    assert shipped.models[shipped.shipped] is shipped.selection.model
    model, own = iterate(trajs, shipped, runs=2, steps=12)
    assert len(own) == 2 and all(t.meta["protocol"] == "closed_loop" and len(t) <= 12 for t in own)
    assert model.controller == shipped.selection.model.controller
    assert not np.array_equal(model.weights, shipped.selection.model.weights)  # refitted on more runs


def test_a_streamed_recording_equals_the_in_memory_one(tmp_path):
    """record_logs writes each run frame by frame (write_naive_run, never holding its frames);
    the files are the very bytes of write_trajectory(record_go_ahead(...))."""
    from diva.experiments.recording import write_naive_run
    from diva.sources.log_folder import write_trajectory

    streamed = write_naive_run(tmp_path / "streamed", 4, 9, "lab", 0.7)
    held = write_trajectory(record_go_ahead(4, 9, "lab", 0.7), tmp_path / "held")
    files = sorted(p.relative_to(streamed) for p in streamed.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(held) for p in held.rglob("*") if p.is_file()) and len(files) == 11
    assert all((streamed / f).read_bytes() == (held / f).read_bytes() for f in files)
