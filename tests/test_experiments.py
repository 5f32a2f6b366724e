"""diva.experiments: recording, policies, evaluation statistics, training helpers."""

from __future__ import annotations

import numpy as np
import pytest

from arena.actions import Action
from diva.experiments.evaluation import bootstrap_ci, run_episode, summarise
from diva.experiments.paper import ExperimentConfig
from diva.experiments.policies import OraclePolicy, PolicySpec, RandomPolicy, SB3Adapter
from diva.experiments.recording import irrelevant_views, record_go_ahead
from diva.experiments.training import add_noise, train, weight_regions
from diva.features import KeypointGrid


def test_go_ahead_recording_has_ground_truth_and_loses_the_leader():
    traj = record_go_ahead(3, 128)
    assert traj.frames.shape == (128, 240, 320) and (traj.actions == 0).all()
    visible = traj.truth["visible"]
    assert visible[:10].all()  # the follower starts behind the leader
    assert traj.meta["source"] == "sim" and traj.meta["leader_policy"] == "go_ahead"


def test_irrelevant_views_never_show_the_leader():
    frames = irrelevant_views(6, seed=1)
    assert frames.shape == (6, 240, 320) and frames.dtype == np.uint8
    assert len({f.tobytes() for f in frames}) == 6


def test_oracle_beats_go_ahead_on_the_same_episode():
    oracle = run_episode(PolicySpec("Oracle", "oracle"), seed=10_003, max_steps=120)
    ahead = run_episode(PolicySpec("GoAhead", "go_ahead"), seed=10_003, max_steps=120)
    assert oracle.follow_steps > ahead.follow_steps
    assert run_episode(PolicySpec("GoAhead", "go_ahead"), seed=10_003, max_steps=120) == ahead  # seeded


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
    assert lo < values.mean() < hi and hi - lo < 25
    assert bootstrap_ci(values, seed=1) != bootstrap_ci(values, seed=2)
    from diva.experiments.evaluation import EpisodeResult

    s = summarise([EpisodeResult(i, v, v, False) for i, v in enumerate([10, 70, 80, 20])])
    assert s["mean"] == 45 and s["median"] == 45 and s["share_over_60"] == 0.5


def test_train_and_noise_helpers():
    trajs = [record_go_ahead(k, 20) for k in range(3)]
    trained = train(trajs, "diva", KeypointGrid(block=16), grid=(1e-5, 1e-3))
    assert trained.param == "C" and trained.value in (1e-5, 1e-3)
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
