"""The benchmarks keep working: their quick modes run in CI."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import trim_mean

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def committed_results() -> dict[str, int]:
    """The committed results' files and their modification times (a --quick run must not touch them)."""
    return {str(p): p.stat().st_mtime_ns for p in (BENCH / "results").rglob("*") if p.is_file()}


def quick_run(script: str, folder: Path, *args: str) -> str:
    """Run ``script --quick`` in ``folder`` with no --out (a quick run writes under its runs/):
    it must succeed and leave the committed results untouched. Returns its stdout."""
    before = committed_results()
    out = subprocess.run(
        [sys.executable, str(BENCH / script), "--quick", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=folder,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert committed_results() == before
    return out.stdout


def test_sb3_baselines_quick(tmp_path):
    pytest.importorskip("stable_baselines3")
    quick_run("sb3_baselines.py", tmp_path)
    tmp_path = tmp_path / "runs" / "sb3_quick"
    report = json.loads((tmp_path / "sb3_baselines_quick.json").read_text())
    methods = {(r["method"], r["observation"]) for r in report["rows"]}
    for name in ("DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Oracle"):
        assert any(m == name for m, _ in methods)
    for algo in ("PPO", "A2C", "DQN"):
        assert (algo, "image") in methods and (algo, "features") in methods
    for r in report["rows"]:
        assert 0 <= r["mean"] <= report["max_steps"] and r["episodes"] == report["episodes"]
        assert r["reward"] == (r["method"] in ("PPO", "A2C", "DQN"))
    assert "only 1 seed" in report["notes"][0]
    table = (tmp_path / "sb3_baselines_quick.md").read_text()
    assert table.startswith("| method | observation | env steps of data | reward |")
    assert (tmp_path / "sb3_follow_vs_steps_quick.png").stat().st_size > 10_000
    zips = sorted(p.relative_to(tmp_path).as_posix() for p in (tmp_path / "models").glob("*.zip"))
    assert zips  # models stay under the ignored folder, written by the sweep's driver
    records = [json.loads(p.read_text()) for p in (tmp_path / "sweep").glob("*.json")]
    assert sorted(name for r in records for name in r["files"]) == zips


def provenance_of(path: Path) -> dict:
    """A speed benchmark's report: its rows and where it was measured."""
    report = json.loads(path.read_text())
    p = report["provenance"]
    assert p["cores"] >= 1 and p["cpu"] and p["cpu_s"] > 0 and len(p["commit"]) >= 7
    assert p["steal_s"] is None or p["steal_s"] >= 0
    return report


def test_drift_calibration_prints_the_paper_beside_the_simulation(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(BENCH / "drift_calibration.py"),
            "--episodes",
            "20",
            "--out",
            str(tmp_path / "d.json"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    from arena.calibration import PAPER_MEAN, go_ahead_follow_steps

    rows = {line.split()[0]: [float(v) for v in line.split()[1:]] for line in out.splitlines()[3:6]}
    steps = go_ahead_follow_steps(20, seed=0)  # the statistic, computed here on the same seeds
    assert rows["simulated"][:2] == pytest.approx([steps.mean(), steps.std()], abs=0.05)
    assert rows["paper"][0] == PAPER_MEAN
    assert rows["ratio"][0] == pytest.approx(steps.mean() / PAPER_MEAN, abs=0.005)
    report = provenance_of(tmp_path / "d.json")
    assert report["rows"][0]["ratio"] == pytest.approx(steps.mean() / PAPER_MEAN)


def test_step_breakdown_shares_one_step(tmp_path):
    import gymnasium as gym

    import diva_gym  # noqa: F401

    out = subprocess.run(
        [sys.executable, str(BENCH / "step_breakdown.py"), "--steps", "60", "--repeats", "1"]
        + ["--out", str(tmp_path / "b.json")],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    report = provenance_of(tmp_path / "b.json")
    shares = {row["part"]: row["share"] for row in report["rows"]}
    assert sum(shares.values()) == pytest.approx(1.0)
    assert shares["frame kernel"] > 0 and shares["physics, leader, ground truth"] > 0  # both timed
    for part, share in shares.items():
        assert f"{part}" in out and f"{100 * share:5.1f} %" in out
    # the resets counted: the same seeded actions, replayed here
    env = gym.make("DiVAFollow-v0")
    env.reset(seed=0)
    env.step(0)
    actions = np.random.default_rng(0).integers(0, 3, size=60).tolist()
    ends = 0
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
            ends += 1
    assert report["resets_per_step"] == ends / 60


def test_env_speed_prints_paired_ratios(tmp_path):
    pytest.importorskip("Box2D")  # CarRacing-v3, the baseline
    out = subprocess.run(
        [
            sys.executable,
            str(BENCH / "env_speed.py"),
            "--steps",
            "60",
            "--repeats",
            "1",
            "--out",
            str(tmp_path / "e.json"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()[2:5]}
    assert set(rows) == {"DiVAFollow-v0", "CarRacing-v3", "ratio"}
    assert all(float(v) > 0 for v in rows["DiVAFollow-v0"] + rows["CarRacing-v3"])
    assert rows["ratio"][0].endswith("x") and "target >= 25x" in out
    # one repeat: the median of the per-repeat ratios is the ratio of the two printed rates
    single_ratio = float(rows["DiVAFollow-v0"][0]) / float(rows["CarRacing-v3"][0])
    assert float(rows["ratio"][0].rstrip("x")) == pytest.approx(single_ratio, rel=0.02)
    report = provenance_of(tmp_path / "e.json")
    assert report["rows"][0]["ratio"] == pytest.approx(single_ratio, rel=0.02)
    for label in ("one process", f"workers={report['workers']}"):
        native = re.search(
            rf"native vector env x8, {label}: (\d+) env steps/s, ([\d.]+)x SyncVectorEnv x8 \((\d+)\)", out
        )
        assert float(native[2]) == pytest.approx(float(native[1]) / float(native[3]), rel=0.02)
    assert f"workers={report['workers']}" in report["rows"][3]["what"]  # the row names what ran
    for row in report["rows"][2:4]:
        assert row["what"].startswith("DiVAFollow-v0, native vector x8") and row["baseline"].startswith(
            "SyncVectorEnv x8"
        )
        assert row["ratio"] == pytest.approx(row["value"] / row["baseline_value"])
    # the row against CarRacing-v3 names the faster native configuration of the two above
    faster = max(report["rows"][2:4], key=lambda row: row["value"])
    assert report["rows"][4]["what"] == faster["what"] and report["rows"][4]["baseline"].startswith(
        "CarRacing"
    )
    # the host's own scaling: k single envs in k processes against one, and the ceiling it
    # puts on the native vector env with workers, their product with the one-process ratio
    processes = report["workers"] + 1
    host = re.search(
        rf"this host: {processes} single envs in {processes} processes at once step ([\d.]+)x one "
        r"\((\d+) against (\d+)\).* reaches here is ([\d.]+)x Sync \(([\d.]+) x its ([\d.]+)x",
        out,
    )
    assert host, out
    assert float(host[1]) == pytest.approx(float(host[2]) / float(host[3]), rel=0.02)
    assert float(host[4]) == pytest.approx(float(host[5]) * float(host[6]), abs=0.02)  # of rounded factors
    assert float(host[6]) == pytest.approx(report["rows"][2]["ratio"], abs=0.006)
    row = report["rows"][-1]
    assert row["what"] == f"DiVAFollow-v0, {processes} single envs in {processes} processes"
    assert row["ratio"] == pytest.approx(float(host[1]), abs=0.006) and row["baseline"].startswith(
        "one single env"
    )
    for row in report["rows"]:  # each row keeps its repeats' ratios, the median their median
        assert len(row["repeat_ratios"]) == 1 and row["ratio"] == row["repeat_ratios"][0]
        assert row["ratio_quartiles"] == [row["ratio"], row["ratio"]]
    learning = report["rows"][5]  # stable-baselines3 comes with the bench extra, as Box2D does
    assert learning["what"].startswith("SB3 PPO") and learning["baseline"].startswith("the same, workers=0")
    assert learning["ratio"] == pytest.approx(learning["value"] / learning["baseline_value"])


def test_ranksvm_speed_reports_the_c_grid(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(BENCH / "ranksvm_speed.py"),
            "--out",
            str(tmp_path / "r.json"),
            "--repeats",
            "1",
            "--max-steps",
            "128",
            "--grid",
            "1e-6",
            "1e-4",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    ).stdout
    assert "ratio LinearSVC / RankSVM" in out and "the C grid at T = 128" in out
    assert "LinearSVC solver only" in out
    cold_warm, beside = out.split("every C of the grid at T = 128, beside LinearSVC")
    grid = [
        line.split() for line in cold_warm.splitlines() if line.strip().startswith(("1e-06", "1e-04", "grid"))
    ]
    assert len(grid) == 3 and all(row[-1].endswith("x") for row in grid)
    rows = provenance_of(tmp_path / "r.json")["rows"]
    assert len(rows) == 4 and [r["what"].split(", ")[2].split(" (")[0] for r in rows[2:]] == [
        "C = 1e-06",
        "C = 0.0001",
    ]
    for row in rows[2:]:  # the same objective as LinearSVC's, each C; the ratio of the two times
        assert abs(row["objective_rel_diff"]) < 1e-6
        svc, ours = float(row["baseline"].split(": ")[1].split()[0]), float(row["figure"].split()[0])
        assert row["ratio"] == pytest.approx(svc / ours, rel=0.02)
    least = min(r["ratio"] for r in rows[2:])
    assert f"(the least: {least:.1f}x)" in beside


def test_selection_study_quick(tmp_path):
    stdout = quick_run("selection_study.py", tmp_path, "-q")
    report = tmp_path / "runs" / "selection_study_quick.json"  # the default of a quick run
    assert "Spearman rank correlation with online follow steps" in stdout
    data = json.loads(report.read_text())
    for actions, candidates in (("paper", 8), ("speed", 4)):  # 2 thresholds x 2 wraps (x 2 scale searches)
        rows = data["by_action_set"][actions]["rows"]
        assert len(rows) == candidates and all(r["online"]["episodes"] == 2 for r in rows)
        from scipy.stats import spearmanr

        expected = spearmanr([r["accuracy"] for r in rows], [r["online"]["mean"] for r in rows]).statistic
        reported = data["by_action_set"][actions]["spearman_accuracy"]
        assert reported == pytest.approx(expected) or (np.isnan(expected) and np.isnan(reported))


def test_naive_protocols_quick(tmp_path):
    stdout = quick_run("naive_protocols.py", tmp_path)
    report = tmp_path / "runs" / "naive_protocols_quick.json"  # the default of a quick run
    data = json.loads(report.read_text())
    assert [row["frames"] for row in data["chosen"].values()] == [32, 64, 64]
    assert len(data["evaluation"]) == 3 * 3 + 3  # three log sets x three action sets, and each Oracle
    assert "of Oracle" in stdout


def test_detectors_quick(tmp_path):
    pytest.importorskip("skimage")
    stdout = quick_run("detectors.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "detectors_quick.json").read_text())
    assert list(data["detectors"]) == ["fast", "hessian"]
    for detector, threshold in (("fast", 20), ("hessian", 100)):
        row = data["detectors"][detector]
        assert row["threshold"] == threshold and -1 <= row["tau"] <= 1 and 0 <= row["accuracy"] <= 1
        assert row["keypoints_per_frame"] > 0 and row["follow"]["episodes"] == 2
    assert data["detectors"]["fast"]["time_vs_fast"] == 1.0  # each repeat's ratio to itself
    ratio = data["detectors"]["hessian"]["time_vs_fast"]
    assert ratio > 1 and f"{ratio:>12.0f}x " in stdout.splitlines()[3]  # the printed ratio


def test_docking_quick(tmp_path):
    pytest.importorskip("stable_baselines3")
    stdout = quick_run("docking.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "docking_quick.json").read_text())
    methods = [row["method"] for row in data["rows"]]
    shipped = data["chosen"]["actions"]
    assert methods[:6] == [
        *(f"DiVA ({a} actions){' — shipped' if shipped == a else ''}" for a in ("paper", "speed", "spin")),
        "Oracle",
        "GoAhead",
        "Random",
    ]
    assert methods[6:8] == ["DiVA (speed actions), margin 1", "DiVA (spin actions), margin 1"]
    assert [r["set_by_evaluation"] for r in data["rows"][:8]] == [False] * 6 + [True] * 2
    assert [r["margin"] for r in data["rows"][:8]] == [0.0, 0.0, 0.0, None, None, None, 1.0, 1.0]
    oracle = data["rows"][3]
    assert oracle["docked_share"] == 1.0 and oracle["episodes"] == 4 and len(oracle["docked"]) == 4
    # the sets with STOP are parked (docking logs), and the two ablations of that are marked
    rows = {row["method"].removesuffix(" — shipped"): row for row in data["rows"] if row["seed"] is None}
    ablations = ("STOP anywhere", "STOP never", "the criterion's C")
    assert methods[8:14] == [f"DiVA ({a} actions), {what}" for a in ("speed", "spin") for what in ablations]
    assert [r["ablation"] for r in data["rows"][:14]] == [False] * 8 + [True] * 6
    assert rows["DiVA (paper actions)"]["stop_from"] is None
    for a in ("speed", "spin"):
        parked, anywhere = rows[f"DiVA ({a} actions)"], rows[f"DiVA ({a} actions), STOP anywhere"]
        assert parked["stop_from"] is not None and anywhere["stop_from"] is None
        assert anywhere["C"] == parked["C"] >= 1e-6
        never = rows[f"DiVA ({a} actions), STOP never"]
        assert never["C"] == parked["C"] and never["stop_from"] == np.finfo(np.float64).max
        assert rows[f"DiVA ({a} actions), the criterion's C"]["C"] == 1e-6  # the quick grid's only C
    again = subprocess.run(  # --no-sb3 measures DiVA again and keeps the SB3 rows it replaces
        [sys.executable, str(BENCH / "docking.py"), "--quick", "--no-sb3"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert again.returncode == 0, again.stderr[-2000:]
    kept = json.loads((tmp_path / "runs" / "docking_quick.json").read_text())
    sb3 = [r for r in data["rows"] if r["seed"] is not None]
    assert sb3 and [r for r in kept["rows"] if r["seed"] is not None] == sb3
    assert kept["pooled"] == data["pooled"] and "kept by a --no-sb3 run" in kept["sb3_rows"]
    assert [r["method"] for r in kept["rows"][:8]] == methods[:8]
    assert data["pooled"][0]["method"] == "PPO (1 seeds)" and "docked [95% CI]" in stdout
    assert (tmp_path / "runs" / "docking_quick.png").stat().st_size > 0


def test_docking_stall_quick(tmp_path):
    stdout = quick_run("docking_stall.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "docking_stall_quick.json").read_text())
    assert data["settings"]["actions"] == "speed" and data["stalls"]
    for stall in data["stalls"]:  # (AHEAD, RIGHT, LEFT, STOP): STOP was chosen, so it scored best
        gaps = stall["candidates_less_ahead"]
        assert len(gaps) == 4 and gaps[3] == max(gaps) and gaps[3] > 0
    raised = sum(s["value_after_ahead"] > s["value"] for s in data["stalls"])
    assert f"raised the value in {raised} of {len(data['stalls'])}" in stdout
    assert [r["margin"] for r in data["criterion_by_margin"]] == [0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0]
    assert data["far_nearer_scores_higher"] in (0.0, 1 / 3, 2 / 3, 1.0)  # a share of the 3 runs
    assert all(s["dock_distance_m"] > 0.25 for s in data["stalls"])  # stalled before docking
    assert all(s["value_after_ahead"] != s["value"] for s in data["stalls"])  # a new view, a new value
    held = data["margin_held_out"]
    assert [r["method"] for r in held] == ["DiVA (speed actions), margin 1", "DiVA (spin actions), margin 1"]
    for row in held:  # the held-out seeds, and the share the episodes give
        assert row["seed"] == 20_000 and len(row["docked"]) == row["episodes"] == 4
        assert row["docked_share"] == sum(row["docked"]) / 4
        assert f"docked in {sum(row['docked'])} of 4" in stdout


def test_priming_quick_runs_through_a_local_ray(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("ray")
    pytest.importorskip("rliable")
    stdout = quick_run("priming.py", tmp_path)
    out = tmp_path / "runs" / "priming_quick"
    data = json.loads((out / "priming_paper.json").read_text())
    assert data["runs"] == 6 and len(list((out / "sweep").glob("*.json"))) == 6  # PPO x 3 rewards x 2 seeds
    records = [json.loads(p.read_text())["run"] for p in (out / "sweep").glob("*.json")]
    assert {r["model"] for r in records} == {"diva_paper.npz"}  # sent by value, named in the results folder
    rows = data["rows"]
    assert {r["reward"] for r in rows} == {"env", "shaping", "replace"}
    assert {r["steps"] for r in rows} == {64, 128, 256} and all(r["seeds"] == 2 for r in rows)
    assert all(r["iqm_ci"][0] <= r["iqm"] <= r["iqm_ci"][1] for r in rows)
    own = data["diva_iqm"]  # DiVA's controller on the agents' scale: the IQM of its episodes
    assert own["iqm"] == pytest.approx(trim_mean(data["diva"]["follow_steps"], 0.25))
    assert own["iqm_ci"][0] <= own["iqm"] <= own["iqm_ci"][1] and own["mean"] == data["diva"]["mean"]
    assert "DiVA's own controller (paper actions)" in stdout and (out / "priming_paper.png").stat().st_size
    again = subprocess.run(  # a second call resumes: every run is on disk, none is trained again
        [sys.executable, str(BENCH / "priming.py"), "--quick"], capture_output=True, text=True, cwd=tmp_path
    )
    assert again.returncode == 0 and again.stdout.count("finished before; skipped") == 6


def test_priming_puts_divas_own_controller_on_the_agents_iqm_scale():
    pytest.importorskip("rliable")
    sys.path.insert(0, str(BENCH))
    from priming import controller_iqm

    episodes = [1, 2, 3, 4, 100, 200, 300, 400]  # the IQM drops the two shortest and the two longest
    own = controller_iqm({"follow_steps": episodes, "mean": float(np.mean(episodes))})
    assert own["iqm"] == pytest.approx(76.75) and own["mean"] == pytest.approx(126.25)
    assert own["iqm_ci"][0] < own["iqm"] < own["iqm_ci"][1]  # resampled over the episodes


def test_train_speed_quick(tmp_path):
    stdout = quick_run("train_speed.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "train_speed_quick.json").read_text())
    assert [row["frames"] for row in data["rows"]] == [48, 96]  # 6 runs of 8 and of 16 frames
    assert all(
        row["settings"].startswith("actions=") and "FAST threshold=120" in row["settings"]
        for row in data["rows"]
    )
    by_hand = np.polyfit(np.log([48, 96]), np.log([r["train_s"] for r in data["rows"]]), 1)[0]
    assert data["growth_exponent"] == pytest.approx(by_hand)
    assert data["speed"][1]["ratio"] == pytest.approx(data["rows"][1]["train_s"] / data["rows"][0]["train_s"])
    assert "growth: train time ~ frames^" in stdout and data["provenance"]["cores"] >= 1
    command = data["whole_command_1x"]  # one fresh-process run in a quick run
    assert len(command["wall_s_all"]) == 1 and command["wall_s"] == command["wall_s_all"][0]
    # the child's CPU: a fresh diva train is busy most of its wall time (the parent only waits)
    assert command["cpu_s"] > 0.25 * command["wall_s"]
    assert f"{command['wall_s']:.1f} s wall, the median of 1" in stdout
    one, rows = data["one_process_1x"], data["rows"]
    assert one["workers"] == 1 and rows[0]["workers"] == data["provenance"]["cores"]
    assert one["settings"] == rows[0]["settings"]  # the same model, whatever the processes
    assert data["speed"][-1]["ratio"] == pytest.approx(rows[0]["train_s"] / one["train_s"])


def test_condition_grid_quick(tmp_path):
    stdout = quick_run("condition_grid.py", tmp_path, "--workers", "1")
    data = json.loads((tmp_path / "runs" / "condition_grid_quick.json").read_text())
    cells = [(c["layout"], c["leader"]) for c in data["cells"]]
    assert cells == [(la, le) for la in ("lab", "empty", "random") for le in ("braitenberg", "go_ahead")]
    for c in data["cells"]:
        steps, oracle = c["diva"]["follow_steps"], c["oracle"]["follow_steps"]
        assert len(steps) == len(oracle) == 2
        assert c["share"] == pytest.approx(sum(steps) / sum(oracle))  # the same episodes' means
    assert data["seed"] == 20_000 and "share [95% CI]" in stdout


def test_runs_recorded_quick(tmp_path):
    stdout = quick_run("runs_recorded.py", tmp_path, "--workers", "1")
    data = json.loads((tmp_path / "runs" / "runs_recorded_quick.json").read_text())
    assert [r["runs"] for r in data["rows"]] == [2, 4]  # 1 and 2 runs of each protocol
    shares = [r["share"] for r in data["rows"]]
    for r in data["rows"]:
        assert r["share"] == pytest.approx(r["diva"]["mean"] / r["oracle_mean"])
    knee = min(r["runs_per_protocol"] for r in data["rows"] if r["share"] >= max(shares) - 0.05)
    assert data["knee_runs_per_protocol"] == knee and "knee:" in stdout


def test_share_of_oracle_by_hand():
    sys.path.insert(0, str(BENCH))
    from _data import share_of_oracle

    got = share_of_oracle([10, 20, 30], [20, 20, 20])
    assert got["share"] == pytest.approx(1.0)  # 60 / 60
    assert (
        got["share_ci"][0] <= 1.0 <= got["share_ci"][1] and got["share_ci"][0] >= 0.5
    )  # resampled: >= 10/20
    same = share_of_oracle([5, 5], [10, 10])
    assert same["share"] == 0.5 and same["share_ci"] == [0.5, 0.5]  # nothing varies
    with pytest.raises(ValueError, match="same"):
        share_of_oracle([1, 2], [1])


def test_lookahead_quick(tmp_path):
    stdout = quick_run("lookahead.py", tmp_path, "--workers", "1")
    data = json.loads((tmp_path / "runs" / "lookahead_quick.json").read_text())
    assert [r["lookahead"] for r in data["rows"]] == [1, 2, 3]
    for r in data["rows"]:
        assert r["share"] == pytest.approx(r["follow"]["mean"] / data["oracle"]["mean"])
        assert f"lookahead {r['lookahead']}: {r['follow']['mean']:6.1f} follow steps" in stdout


def test_failure_modes_bins_and_counts_a_hand_worked_case():
    sys.path.insert(0, str(BENCH))
    from failure_modes import band_of, summary

    from arena.actions import Action

    assert [band_of(d) for d in (0.0, 0.4499, 0.45, 0.9999, 1.0, 3.0)] == [
        "near", "near", "mid", "mid", "far", "far",
    ]  # fmt: skip
    A, R, L, S = (int(a) for a in (Action.AHEAD, Action.RIGHT, Action.LEFT, Action.STOP))
    seen = [  # (band, Oracle's action, model's action, the gap of its two best values)
        *[("mid", A, A, 0.02)] * 6,
        *[("mid", A, S, 0.01)] * 3,
        *[("mid", L, A, 0.03)] * 2,
        ("mid", L, L, 0.05),
        *[("far", A, S, 0.1)] * 4,
        ("far", R, R, 0.2),
        ("near", S, S, 0.001),
        ("near", R, S, 0.003),
        ("near", L, R, 0.002),  # the other way
    ]
    ends = [
        (300, False, None, None),
        (120, True, "far", 1.5),
        (80, True, "far", 1.1),
        (40, True, "near", 0.2),
        (0, True, None, None),
    ]
    report = summary(seen, ends, [A, R, L, S])
    assert report["confusion"]["mid"] == [[6, 0, 0, 3], [0, 0, 0, 0], [2, 0, 1, 0], [0, 0, 0, 0]]
    assert report["confusion"]["far"] == [[0, 0, 0, 4], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
    assert report["bands"]["mid"] == {
        "steps": 12, "agree": 7 / 12,
        "oracle_turns": 3, "turned_the_other_way": 0.0, "value_gap_median": 0.02,
    }  # fmt: skip
    assert report["bands"]["far"] == {
        "steps": 5, "agree": 1 / 5,
        "oracle_turns": 1, "turned_the_other_way": 0.0, "value_gap_median": 0.1,
    }  # fmt: skip
    assert report["bands"]["near"] == {
        "steps": 3, "agree": 1 / 3,
        "oracle_turns": 2, "turned_the_other_way": 1 / 2, "value_gap_median": 0.002,
    }  # fmt: skip
    top = [(w["band"], w["oracle"], w["model"], w["steps"]) for w in report["top_disagreements"]]
    assert top == [
        ("far", "AHEAD", "STOP", 4),
        ("mid", "AHEAD", "STOP", 3),
        ("mid", "LEFT", "AHEAD", 2),
        ("near", "LEFT", "RIGHT", 1),
        ("near", "RIGHT", "STOP", 1),
    ]
    assert report["top_disagreements"][1]["of_oracle_row"] == 3 / 9
    turns = report["turns_answered_without_turning"]
    assert turns["LEFT"] == {"steps": 4, "share": 2 / 4}  # two AHEAD of four
    assert turns["RIGHT"] == {"steps": 2, "share": 1 / 2}  # one STOP (near) of two
    assert report["lost"] == {
        "episodes": 4, "near": 1, "mid": 0, "far": 2, "never_seen": 1,
        "last_seen_m": {"min": 0.2, "median": 1.1, "max": 1.5},
    }  # fmt: skip
    assert report["follow_steps_mean"] == 108.0 and report["episodes"] == 5


def test_failure_modes_quick(tmp_path):
    stdout = quick_run("failure_modes.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "failure_modes_quick.json").read_text())
    assert set(data["sets"]) == {"paper", "speed", "spin"} and data["shipped"] in data["sets"]
    assert data["sets"]["spin"]["actions"] == ["AHEAD", "RIGHT", "LEFT", "STOP", "SPIN_RIGHT", "SPIN_LEFT"]
    for name, report in data["sets"].items():
        n = len(report["actions"])
        steps = 0
        for band, counts in report["confusion"].items():
            assert np.shape(counts) == (n, n)
            total = int(np.sum(counts))
            assert report["bands"][band]["steps"] == total
            if total:
                assert report["bands"][band]["agree"] == pytest.approx(np.trace(counts) / total)
            steps += total
        assert steps > 0 and report["episodes"] == 2
        assert f"{name}{' (shipped)' if name == data['shipped'] else ''}: " in stdout


def test_failure_modes_decision_map_cells_by_hand():
    sys.path.insert(0, str(BENCH))
    from failure_modes import _cell

    pairs = [("AHEAD", "STOP"), ("AHEAD", "AHEAD"), ("LEFT", "AHEAD"), ("AHEAD", "STOP")]
    assert _cell(pairs) == {
        "oracle": {"AHEAD": 3, "LEFT": 1},
        "model": {"AHEAD": 2, "STOP": 2},
        "agree": 0.25,
    }


def test_failure_modes_quick_decision_map_puts_the_leader_where_it_says(tmp_path):
    """The map's poses, read through the ground truth: turned by -0.2 rad the follower sees
    the leader on its left, by +0.2 on its right, and straight ahead it is centred; at 0.3 m
    (under the Oracle's 0.45 m) the Oracles with STOP wait."""
    quick_run("failure_modes.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "failure_modes_quick.json").read_text())
    grid = data["decision_map"]
    assert grid["distances_m"][0] == 0.3 and grid["offsets_rad"] == [-0.2, -0.1, 0.0, 0.1, 0.2]
    poses = grid["poses"]
    for name, left, right, wait in (
        ("paper", "LEFT", "RIGHT", "AHEAD"),
        ("speed", "LEFT", "RIGHT", "STOP"),
        ("spin", "SPIN_LEFT", "SPIN_RIGHT", "STOP"),
    ):
        rows = data["sets"][name]["decision_map"]
        assert np.shape(rows) == (len(grid["distances_m"]), 5)
        assert all(sum(c["model"].values()) == sum(c["oracle"].values()) == poses for r in rows for c in r)
        assert rows[0][0]["oracle"] == {left: poses} and rows[0][4]["oracle"] == {right: poses}
        assert rows[0][2]["oracle"] == {wait: poses}
        for row in rows[1:]:  # 0.6 m and farther: the forward turns, and AHEAD when centred
            assert row[0]["oracle"] == {"LEFT": poses} and row[4]["oracle"] == {"RIGHT": poses}
            assert row[2]["oracle"] == {"AHEAD": poses}


def test_target_study_pairs_by_hand():
    sys.path.insert(0, str(BENCH))
    from target_study import paired_difference, with_target

    from tests.test_controller import centre_loving_model

    d = paired_difference([10, 20, 30, 40], [10, 10, 10, 10])
    assert d["mean"] == 15.0 and 0.0 <= d["ci"][0] < 15.0 < d["ci"][1] <= 30.0  # resampled diffs 0..30
    assert paired_difference([5, 5], [5, 5]) == {"mean": 0.0, "ci": [0.0, 0.0]}
    model = centre_loving_model()
    static = with_target(model, "static")
    assert static.controller.transition.target == "static" and static.weights is model.weights
    assert with_target(static, "moving").controller.transition.target == "moving"


def test_target_study_quick(tmp_path):
    stdout = quick_run("target_study.py", tmp_path, "--workers", "1")
    data = json.loads((tmp_path / "runs" / "target_study_quick.json").read_text())
    (recording,) = data["recordings"]
    assert recording["record_seed"] == 0 and set(recording["sets"]) == {"speed", "spin"}
    for actions, s in recording["sets"].items():
        moving, static = s["moving"]["follow_steps"], s["static"]["follow_steps"]
        assert len(moving) == len(static) == 2
        assert s["moving_less_static"]["mean"] == pytest.approx(np.mean(moving) - np.mean(static))
        assert f"  {actions}: moving {s['moving']['mean']:.1f}, static {s['static']['mean']:.1f}" in stdout
    assert set(recording["criterion"]) == {"moving", "static"}
    spin = recording["sets"]["spin"]  # one recording: the pooled difference is its own
    assert data["pooled"]["spin"]["mean"] == pytest.approx(spin["moving_less_static"]["mean"])


def test_failure_modes_reads_the_distance_and_the_oracle_of_the_state_decided_on():
    """episode_steps against a loop written out here: the same episode, each step's leader
    distance and Oracle action taken from the info of the frame the model decides on."""
    sys.path.insert(0, str(BENCH))
    import gymnasium as gym
    from failure_modes import band_of, episode_steps

    import diva_gym  # noqa: F401
    from diva.experiments.policies import OraclePolicy
    from diva.method.controller import DivaController
    from tests.test_controller import centre_loving_model

    model = centre_loving_model()
    seen, ends, distances = episode_steps(model, 1, 12, seed=7)
    env, controller = gym.make("DiVAFollow-v0", actions="paper", max_episode_steps=12), DivaController(model)
    obs, info = env.reset(seed=7)
    expected = []
    for _ in range(12):
        action = controller.act(obs[:, :, 0])
        if info["visible"]:
            values = sorted(controller.last_values.tolist(), reverse=True)  # the best two apart
            oracle = int(OraclePolicy("paper").act(obs, info))
            expected.append((info["leader_distance"], oracle, int(action), values[0] - values[1]))
        obs, _, terminated, truncated, info = env.step(int(action))
        if terminated or truncated:
            break
    assert distances == [d for d, *_ in expected] and len(expected) > 0
    assert seen == [(band_of(d), o, a, g) for d, o, a, g in expected]
    last = expected[-1][0]
    assert ends == [
        (
            info["follow_steps"],
            terminated,
            band_of(last) if terminated else None,
            last if terminated else None,
        )
    ]


def _committed_repo(root) -> str:
    """Make ``root`` a git repository with everything in it committed; its short commit."""
    for args in (
        ("init", "-q"),
        ("add", "."),
        ("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one"),
    ):
        subprocess.run(["git", *args], cwd=root, check=True, capture_output=True)
    return subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
    ).stdout.strip()


def test_provenance_marks_code_changes_dirty_but_not_other_reports(tmp_path):
    """A run made while another benchmark's report awaits its commit ran the committed code:
    its commit is clean; a changed source file makes it ``-dirty``."""
    sys.path.insert(0, str(BENCH))
    try:
        from _provenance import commit
    finally:
        sys.path.remove(str(BENCH))

    (tmp_path / "benchmarks" / "results").mkdir(parents=True)
    (tmp_path / "docs" / "_generated").mkdir(parents=True)
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "benchmarks" / "results" / "other.json").write_text("{}\n")
    (tmp_path / "docs" / "_generated" / "table.md").write_text("|a|\n")
    head = _committed_repo(tmp_path)
    assert commit(tmp_path) == head
    (tmp_path / "benchmarks" / "results" / "other.json").write_text('{"new": 1}\n')
    (tmp_path / "docs" / "_generated" / "table.md").write_text("|b|\n")
    assert commit(tmp_path) == head
    (tmp_path / "code.py").write_text("x = 2\n")
    assert commit(tmp_path) == head + "-dirty"


def test_provenance_names_no_commit_for_code_inside_another_repository(tmp_path):
    """A package installed into a venv that lies in somebody's repository is not that
    repository's code: its commit is "unknown", the checkout's own top level gets its own."""
    from diva.experiments.provenance import commit

    (tmp_path / "venv" / "lib").mkdir(parents=True)
    (tmp_path / "code.py").write_text("x = 1\n")
    head = _committed_repo(tmp_path)
    assert commit(tmp_path / "venv" / "lib") == "unknown"
    assert commit(tmp_path) == head
    assert commit(tmp_path / "missing") == "unknown"


def test_a_report_read_as_input_says_when_it_was_edited(tmp_path):
    """docking.py --no-sb3 keeps the SB3 rows of the file it replaces; -dirty ignores the
    results folder, so the kept rows' note says when that file differs from its commit."""
    sys.path.insert(0, str(BENCH))
    try:
        from docking import earlier_sb3_rows
    finally:
        sys.path.remove(str(BENCH))

    rows = {"rows": [{"seed": 0, "docked": 0.5}, {"seed": None}], "pooled": [], "provenance": {"c": 1}}
    report = tmp_path / "docking.json"
    report.write_text(json.dumps(rows))
    _committed_repo(tmp_path)
    kept = earlier_sb3_rows(report)
    assert kept["sb3"] == [{"seed": 0, "docked": 0.5}] and "uncommitted" not in kept["sb3_rows"]
    rows["rows"][0]["docked"] = 0.9  # an edit by hand
    report.write_text(json.dumps(rows))
    kept = earlier_sb3_rows(report)
    assert kept["sb3"] == [{"seed": 0, "docked": 0.9}]
    assert kept["sb3_rows"].endswith("(read from docking.json with uncommitted changes)")


def test_env_speed_keeps_each_repeats_ratio_and_their_quartiles():
    """Hand-worked: rates 10, 20, 30, 40 against 5, 5, 10, 8 give the ratios 2, 4, 3, 5 in
    the order measured, their median 3.5, and quartiles 2.75 and 4.25 (linear)."""
    sys.path.insert(0, str(BENCH))
    try:
        from env_speed import paired_rates, result_rows, steps_together
    finally:
        sys.path.remove(str(BENCH))
    ours, baseline = iter([1.0, 10, 20, 30, 40]), iter([1.0, 5, 5, 10, 8])  # warm-ups first
    rate = paired_rates(lambda n: next(ours), lambda n: next(baseline), 100, 20, 4)
    assert rate == (25.0, 6.5, 3.5, [2.0, 4.0, 3.0, 5.0])
    # hand-worked: processes of 10 steps each within 0-2 s and 1-4 s: 20 steps in 4 s
    assert steps_together([(0.0, 2.0), (1.0, 4.0)], 10) == 5.0
    rows = result_rows((rate,) * 5 + (None, rate), 0)
    assert len(rows) == 6
    for row in rows:
        assert row["ratio"] == 3.5 and row["repeat_ratios"] == [2.0, 4.0, 3.0, 5.0]
        assert row["ratio_quartiles"] == pytest.approx([2.75, 4.25])


def test_contact_agreement_by_hand():
    sys.path.insert(0, str(BENCH))
    from contact import agreement

    from arena.actions import Action

    A, R, L = int(Action.AHEAD), int(Action.RIGHT), int(Action.LEFT)
    # (Oracle, model, distance m): the model agrees on 2 of the Oracle's 3 AHEADs, on its
    # RIGHT, and on neither LEFT: 3 of 6; always AHEAD would agree on 3 of 6 too
    near = [(A, A, 0.1), (A, R, 0.2), (A, A, 0.3), (R, R, 0.15), (L, A, 0.12), (L, R, 0.3)]
    got = agreement(near, (Action.AHEAD, Action.RIGHT, Action.LEFT))
    assert got["frames"] == 6 and got["agree"] == pytest.approx(0.5)
    assert got["always_ahead_agrees"] == pytest.approx(0.5)
    assert got["agree_by_oracle_action"] == pytest.approx({"AHEAD": 2 / 3, "RIGHT": 1.0, "LEFT": 0.0})
    assert got["oracle_actions"] == {"AHEAD": 3, "RIGHT": 1, "LEFT": 2}
    assert got["distance_m"]["median"] == pytest.approx(0.175)  # the middle two: 0.15 and 0.2
    assert agreement([], (Action.AHEAD,)) == {"frames": 0}


def test_contact_value_against_bearing_by_hand():
    sys.path.insert(0, str(BENCH))
    from contact import value_against_bearing

    # (distance m, V, |bearing| rad). Nearer than 0.35 m, V falls as |bearing| grows: every
    # pair concordant, tau 1. At or beyond it (0.35 is "far"), every pair is discordant:
    # (1.0, 0.1) -> (2.0, 0.3) V up, |bearing| up; (1.0, 0.1) -> (0.5, 0.05) and
    # (2.0, 0.3) -> (0.5, 0.05) V down, |bearing| down: tau -1
    seen = [(0.1, 3.0, 0.1), (0.2, 2.0, 0.2), (0.3, 1.0, 0.3)]
    seen += [(0.5, 1.0, 0.1), (0.6, 2.0, 0.3), (0.35, 0.5, 0.05)]
    got = value_against_bearing(seen, near_m=0.35)
    assert got["near"] == {"frames": 3, "tau": pytest.approx(1.0)}
    assert got["far"] == {"frames": 3, "tau": pytest.approx(-1.0)}
    assert value_against_bearing([(0.1, 1.0, 0.2)]) == {
        "near": {"frames": 1, "tau": None},
        "far": {"frames": 0, "tau": None},
    }


def test_contact_hand_over_at_0_m_is_the_model_and_everywhere_the_oracle(tmp_path):
    # the two ends checked against the evaluation's own episode runner on the same seeds
    sys.path.insert(0, str(BENCH))
    import gymnasium as gym
    from contact import ORACLE_ALONE, handed_over

    import diva_gym  # noqa: F401  (registers DiVAFollow-v0)
    from diva.experiments.evaluation import evaluate_policies
    from diva.experiments.policies import PolicySpec
    from diva.experiments.protocol import FOLLOW_ENV
    from diva.experiments.recording import record_logs
    from diva.method.selection import SelectionGrid, select_pipeline
    from diva.sources.read import read_trajectories

    record_logs(tmp_path / "logs", 2, 16, 0, protocol="both")
    grid = SelectionGrid(thresholds=(120,), Cs=(1e-5,))
    model = select_pipeline(read_trajectories([tmp_path / "logs"]), "paper", grid).model
    specs = [PolicySpec.from_model("DiVA", model), PolicySpec("Oracle", "oracle", actions="paper")]
    # five whole episodes: in the fifth (seed 10004) the Oracle loses sight of the leader
    # for a while, where the Oracle's own episode has it decide all the same
    expected = evaluate_policies(specs, 5, max_steps=300, workers=1)
    alone, near, seen = handed_over(model, 0.0, 5, 300)
    assert alone == [r.follow_steps for r in expected["DiVA"]] and near == []
    # V of each frame in sight: the model's own value of it
    obs, info = gym.make(FOLLOW_ENV, actions="paper").reset(seed=10000)
    assert info["visible"] and seen[0][1] == pytest.approx(float(model.values(obs[None, :, :, 0])[0]))
    assert seen[0][2] == pytest.approx(abs(info["leader_bearing"]))
    oracle, near, _ = handed_over(model, ORACLE_ALONE, 5, 300)
    assert oracle == [r.follow_steps for r in expected["Oracle"]]
    assert len(near) >= sum(oracle)  # every step in sight was the Oracle's
    assert len(set(alone) | set(oracle)) > 1  # the episodes differ: the comparison can fail


def test_contact_quick(tmp_path):
    stdout = quick_run("contact.py", tmp_path)
    data = json.loads((tmp_path / "runs" / "contact_quick.json").read_text())
    rows = [(r["decider"], r["handover_m"]) for r in data["rows"]]
    assert rows == [("Oracle", 0.0), ("Oracle", 0.2), ("Oracle", 0.35), ("Oracle", 0.45), ("AHEAD", 0.35)]
    oracle = np.mean(data["oracle"]["follow_steps"])
    for row in data["rows"]:
        assert len(row["follow_steps"]) == data["episodes"] == 2
        assert row["share"] == pytest.approx(np.mean(row["follow_steps"]) / oracle)
    tau = data["value_vs_bearing"]
    assert tau["handover_m"] == 0.35 and tau["near"]["frames"] + tau["far"]["frames"] > 0
    assert "Kendall tau of V against -|bearing|" in stdout
    assert "provenance" in data and "wrote runs/contact_quick.json" in stdout


def test_paper_margins_counts_pairs_and_weights_frames_as_a_loop_over_pairs_does(tmp_path):
    """The margins benchmark's two measures against a loop over every within-run pair: the
    share of pairs whose value margin falls short of 1, and the summed pair differences."""
    sys.path.insert(0, str(BENCH))
    import paper_margins

    rng = np.random.default_rng(8)
    lengths = (6, 3, 5)
    X = rng.poisson(1.5, size=(sum(lengths), 7)).astype(float)
    groups = np.repeat([4, 1, 9], lengths)  # group ids in no order
    w = rng.normal(0.0, 0.3, 7)
    short = pairs = 0
    summed = np.zeros(7)
    for g in (4, 1, 9):
        rows = X[groups == g]
        for t in range(len(rows)):
            for later in range(t + 1, len(rows)):
                pairs += 1
                short += (rows[t] - rows[later]) @ w < 1
                summed += rows[t] - rows[later]
    assert paper_margins.active_share(w, X, groups) == short / pairs
    np.testing.assert_allclose(paper_margins.time_weighting(X, groups), summed)
    stdout = quick_run("paper_margins.py", tmp_path)
    report = json.loads((tmp_path / "runs" / "paper_margins_quick.json").read_text())
    assert report["runs"] == 3 and report["frames"] == 48 and "provenance" in report
    assert f"DiVA: {100 * report['active_share']['DiVA']:.2f} % of the within-run pairs" in stdout
