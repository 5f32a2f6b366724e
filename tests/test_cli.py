"""The diva command: every subcommand on a tiny configuration, and its errors."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from diva.cli import build_parser, main


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "logs"
    assert (
        main(["-q", "record", "--out", str(out), "--trajectories", "3", "--steps", "12", "--seed", "5"]) == 0
    )
    return out


@pytest.fixture(scope="module")
def model(logs):
    path = logs.parent / "model.npz"
    assert main(["-q", "train", str(logs), "--out", str(path)]) == 0
    return path


def test_record_writes_both_protocols(logs, tmp_path):
    runs = sorted(p.name for p in logs.iterdir())
    assert runs == ["speed_000", "speed_001", "speed_002", "traj_000", "traj_001", "traj_002"]
    meta = json.loads((logs / "traj_001" / "meta.json").read_text())
    assert meta["source"] == "sim" and meta["seed"] == 6 and meta["leader_policy"] == "go_ahead"
    assert meta["protocol"] == "go_ahead" and meta["leader_speed_factor"] == 1.0
    speed = [json.loads((logs / f"speed_00{k}" / "meta.json").read_text()) for k in range(3)]
    assert [m["seed"] for m in speed] == [8, 9, 10]  # after the go-ahead runs' seeds
    assert all(m["protocol"] == "speed_mismatch" for m in speed)
    factors = [m["leader_speed_factor"] for m in speed]
    assert factors[0] < 0.81 and factors[1] > 1.19 and factors[2] < 0.81  # slower, faster, slower
    assert len(list((logs / "traj_000" / "frames").glob("*.png"))) == 12
    only = tmp_path / "paper"
    assert (
        main(
            [
                "-q",
                "record",
                "--out",
                str(only),
                "--trajectories",
                "2",
                "--steps",
                "3",
                "--protocol",
                "go_ahead",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in only.iterdir()) == ["traj_000", "traj_001"]


def test_train_selects_every_setting_from_the_logs(model, capsys):
    meta = json.loads(model.with_suffix(".json").read_text())
    assert meta["version"] == 3 and meta["estimator"]["class"] == "RankSVM"
    selection = meta["notes"]["selection"]
    best = selection["best"]
    assert meta["controller"]["actions"] == selection["actions"] in ("paper", "speed", "spin")
    assert meta["features"]["threshold"] == best["threshold"]
    assert meta["estimator"]["params"]["C"] == best["C"]
    assert meta["controller"]["transition"]["wrap"] == best["wrap"]
    assert meta["controller"]["scales"] == best["scales"]
    assert meta["controller"]["margin"] == 0.0 and meta["controller"]["mode"] == "forward"
    # both sets scored: 9 thresholds x 4 C x 2 wraps, and 2 scale searches for the paper's actions
    assert len(selection["candidates"]["paper"]) == 144 and len(selection["candidates"]["speed"]) == 72
    every = [c["accuracy"] for cands in selection["candidates"].values() for c in cands]
    assert best["accuracy"] == max(every)  # auto: the best candidate of all is shipped


def test_train_paper_pipeline(logs, tmp_path, capsys):
    assert (
        main(
            [
                "-q",
                "train",
                str(logs / "traj_000"),
                str(logs / "traj_001"),
                "--out",
                str(tmp_path / "p"),
                "--paper",
            ]
        )
        == 0
    )
    meta = json.loads((tmp_path / "p.json").read_text())
    assert meta["features"]["threshold"] == 20 and meta["notes"]["pipeline"] == "paper"
    selection = meta["notes"]["selection"]  # C by leave-one-out tau: the candidate of the best mean
    assert meta["estimator"]["params"]["C"] == selection["values"][int(np.argmax(selection["mean_tau"]))]
    assert meta["controller"] == {
        "actions": "paper",
        "mode": "forward",
        "margin": 0.05,
        "transition": {"delta_px": 64, "wrap": True, "scale": 1.0, "turn_scale": True},
        "scales": [1.0],
    }
    assert main(["train", str(logs), "--out", str(tmp_path / "q"), "--paper", "--actions", "speed"]) == 2


def test_train_with_fixed_settings_selects_the_rest(logs, tmp_path, capsys):
    out = tmp_path / "fixed"
    assert (
        main(
            [
                "-q",
                "train",
                str(logs),
                "--out",
                str(out),
                "--threshold",
                "100",
                "--C",
                "1e-6",
                "--actions",
                "paper",
            ]
        )
        == 0
    )
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["features"]["threshold"] == 100 and meta["estimator"]["params"]["C"] == 1e-6
    assert meta["controller"]["actions"] == "paper"
    assert len(meta["notes"]["selection"]["candidates"]["paper"]) == 4  # the wraps x the scale searches
    assert "actions=paper, FAST threshold=100" in capsys.readouterr().out


def test_train_reg_noisy_and_given_C(logs, tmp_path, capsys):
    assert (
        main(["-q", "train", str(logs), "--out", str(tmp_path / "reg"), "--method", "reg", "--alpha", "10"])
        == 0
    )
    assert json.loads((tmp_path / "reg.json").read_text())["estimator"]["params"]["alpha"] == 10
    assert "trained REG-DiVA (the paper's pipeline)" in capsys.readouterr().out
    assert (
        main(
            [
                "-q",
                "train",
                str(logs),
                "--out",
                str(tmp_path / "noisy"),
                "--noisy",
                "2",
                "--C",
                "1e-4",
                "--block",
                "16",
            ]
        )
        == 0
    )
    meta = json.loads((tmp_path / "noisy.json").read_text())
    assert meta["notes"]["method"] == "noisy-diva" and meta["features"]["block"] == 16
    out = capsys.readouterr().out
    assert "trained NOISY-DiVA (the paper's pipeline)" in out and "C=0.0001 (given)" in out


def test_run_reports_follow_durations_and_writes_a_video(model, tmp_path, capsys):
    video = tmp_path / "episode.mp4"
    report = tmp_path / "run.json"
    assert (
        main(
            [
                "-q",
                "run",
                "--model",
                str(model),
                "--episodes",
                "2",
                "--max-steps",
                "15",
                "--workers",
                "1",
                "--video",
                str(video),
                "--json",
                str(report),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    actions = json.loads(model.with_suffix(".json").read_text())["controller"]["actions"]
    assert f"DiVA (actions={actions}): 2 episodes" in out and "follow steps" in out
    data = json.loads(report.read_text())
    from diva.experiments.evaluation import run_episode
    from diva.experiments.policies import PolicySpec
    from diva.experiments.protocol import EVAL_SEED
    from diva.method.model import ValueModel

    spec = PolicySpec.from_model("DiVA", ValueModel.load(model))  # the same episodes, in this process
    expected = [
        run_episode(spec, EVAL_SEED + k, {"leader": "braitenberg"}, 15).follow_steps for k in range(2)
    ]
    assert data["follow_steps"] == expected
    assert data["actions"] == actions
    capture = cv2.VideoCapture(str(video))
    ok, frame = capture.read()
    assert ok and frame.shape[1] > 2 * frame.shape[0]  # top-down and camera side by side
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(2.0)  # real time: render_fps, 0.5 s a step
    assert (
        main(
            [
                "-q",
                "run",
                "--controller",
                "go_ahead",
                "--episodes",
                "1",
                "--max-steps",
                "5",
                "--workers",
                "1",
                "--layout",
                "random",
            ]
        )
        == 0
    )
    for controller in ("go_ahead", "random", "oracle"):
        for actions in ("paper", "speed"):
            argv = [
                "-q",
                "run",
                "--controller",
                controller,
                "--episodes",
                "1",
                "--max-steps",
                "10",
                "--workers",
                "1",
                "--actions",
                actions,
                "--json",
                str(report),
            ]
            assert main(argv) == 0
            assert json.loads(report.read_text())["actions"] == actions
    made_for = json.loads(model.with_suffix(".json").read_text())["controller"]["actions"]
    other = "paper" if made_for == "speed" else "speed"
    assert main(["run", "--model", str(model), "--actions", other, "--episodes", "1"]) == 2
    assert "made for actions=" in capsys.readouterr().err


def test_replay_gives_actions_values_and_ground_truth(logs, model, tmp_path, capsys):
    from diva.method.controller import DivaController
    from diva.method.model import ValueModel
    from diva.sources.read import read_trajectory

    out = tmp_path / "replay.csv"
    assert main(["-q", "replay", str(logs / "traj_000"), "--model", str(model), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    loaded = ValueModel.load(model)
    names = [f"v_{a.name.lower()}" for a in DivaController(loaded).actions]
    assert list(rows[0]) == ["trajectory", "t", "action", *names, "blind", "gt_action", "visible"]
    # each row is what the controller decides on that frame, after a reset at the run's start
    log = read_trajectory(logs / "traj_000")
    controller = DivaController(loaded)
    assert len(rows) == len(log) == 12
    for t, (row, frame) in enumerate(zip(rows, log.frames, strict=True)):
        action = controller.act(frame)
        assert (int(row["t"]), int(row["action"])) == (t, int(action))
        assert [float(row[n]) for n in names] == pytest.approx(controller.last_values, rel=1e-5)
        assert (
            int(row["gt_action"]) == log.truth["gt_action"][t]
            and int(row["visible"]) == log.truth["visible"][t]
        )
    assert "agrees with the ground truth" in capsys.readouterr().err


@pytest.mark.parametrize("actions", ["paper", "speed", "spin"])
def test_replay_counts_agreement_with_the_ground_truth(logs, tmp_path, capsys, actions):
    model = tmp_path / "model.npz"
    assert main(["-q", "train", str(logs), "--out", str(model), "--actions", actions]) == 0
    out = tmp_path / "replay.csv"
    runs = [str(logs / name) for name in ("traj_000", "speed_001")]
    assert main(["-q", "replay", *runs, "--model", str(model), "--out", str(out)]) == 0
    seen = [r for r in csv.DictReader(out.open()) if r["visible"] == "1"]
    agree = sum(r["action"] == r["gt_action"] for r in seen)
    message = capsys.readouterr().err
    assert seen and f"agrees with the ground truth on {agree}/{len(seen)} visible frames" in message
    # the ground truth never says STOP nor spin: STOP is also counted as AHEAD, and a spin
    # (4: right, 5: left) as its turn (1, 2)
    heading = agree + sum((r["action"], r["gt_action"]) in (("3", "0"), ("4", "1"), ("5", "2")) for r in seen)
    kind = {"paper": None, "speed": "STOP as AHEAD", "spin": "STOP as AHEAD, a spin as its turn"}[actions]
    assert (f"counting {kind}: {heading}/{len(seen)}" in message) == (kind is not None)


def test_evaluate_writes_results_and_figures(logs, tmp_path, capsys):
    out = tmp_path / "eval"
    assert (
        main(
            [
                "-q",
                "evaluate",
                "--out",
                str(out),
                "--logs",
                str(logs),
                "--episodes",
                "2",
                "--sweep-episodes",
                "1",
                "--max-steps",
                "12",
                "--noisy",
                "1",
                "--workers",
                "1",
                "--episodes",
                "3",
                "--sweep-episodes",
                "2",
                "--held-out-episodes",
                "2",
                "--iterate-runs",
                "2",
            ]
        )
        == 0
    )
    results = json.loads((out / "results.json").read_text())
    assert {"DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Random", "Oracle"} <= set(results["evaluation"])
    assert {
        "DiVA-sel (paper actions)",
        "DiVA-sel (speed actions)",
        "Oracle (speed actions)",
        "Iterative DiVA-sel",
    } <= set(results["evaluation"])
    assert set(results["held_out"]["evaluation"]) == {
        "DiVA",
        "Oracle",
        "Oracle (speed actions)",
        "Oracle (spin actions)",
        "DiVA-sel (paper actions)",
        "DiVA-sel (speed actions)",
        "DiVA-sel (spin actions)",
    }
    assert all(s["episodes"] == 2 for s in results["held_out"]["evaluation"].values())
    assert results["selected"]["shipped_actions"] in ("paper", "speed", "spin")
    assert results["selected"]["training_runs"] == 6 and results["selected"]["iterative"]["own_runs"] == 2
    assert set(results["blocks"]) == {"1", "2", "4", "16"}
    for name in ("shipped", "selected_paper", "selected_speed", "diva", "noisy", "reg"):
        assert (out / "models" / f"{name}.npz").is_file()
    for fig in results["figures"].values():
        assert (out / fig).stat().st_size > 5000
    table = capsys.readouterr().out
    assert "Oracle" in table and "Kendall tau" in table
    # where it was measured: this checkout's commit (as git names it), the machine and the run
    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
    ).stdout.strip()
    made = results["provenance"]
    if head:  # a checkout (CI's clean clone is one); a copy without git records "unknown"
        assert made["commit"].removesuffix("-dirty") == head
    assert made["cores"] == os.cpu_count() and made["cpu"] and made["cpu_s"] > 0
    assert made["wall_s"] >= results["timings_s"]["total"] - 1


def test_demo_runs_everything_into_its_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert (
        main(
            [
                "-q",
                "demo",
                "--trajectories",
                "2",
                "--steps",
                "8",
                "--episodes",
                "1",
                "--sweep-episodes",
                "0",
                "--max-steps",
                "8",
                "--noisy",
                "1",
                "--workers",
                "1",
                "--held-out-episodes",
                "1",
                "--iterate-runs",
                "1",
            ]
        )
        == 0
    )
    assert (tmp_path / "diva-demo" / "results.json").is_file()
    assert len(list((tmp_path / "diva-demo" / "figures").glob("*.png"))) == 6
    assert len(list((tmp_path / "diva-demo" / "logs").iterdir())) == 4  # 2 go-ahead, 2 speed-mismatch


def test_errors_are_one_line_and_exit_2(tmp_path, logs, capsys):
    failing = [
        ["train", str(tmp_path / "missing"), "--out", str(tmp_path / "m")],
        ["run", "--controller", "diva"],
        ["run", "--controller", "diva", "--model", str(tmp_path / "nope.npz")],
        ["replay", str(logs), "--model", str(tmp_path / "nope.npz")],
        ["evaluate", "--logs", str(tmp_path / "missing")],
    ]
    for argv in failing:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        # the same prefix as argparse's own usage errors for that subcommand
        assert err.startswith(f"diva {argv[0]}: error:") and err.count("\n") == 1, (argv, err)
    bad_arguments = [
        ["run", "--episodes", "-2"],
        ["record"],
        ["frobnicate"],
        ["train", "x", "--block", "3"],
        ["run", "--layout", "moon"],
        ["run", "--seed", "-1"],  # a traceback from the env before
        ["run", "--episodes", str(10**12)],  # the task list filled memory before
        ["record", "--out", "x", "--seed", "-3"],
    ]
    for argv in bad_arguments:  # argparse's own errors: one line too, status 2
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert "error:" in err and err.count("\n") == 1 and "usage" not in err, (argv, err)
        prefix = "diva:" if argv[0] == "frobnicate" else f"diva {argv[0]}:"
        assert err.startswith(prefix), (argv, err)


def test_version_and_python_dash_m(capsys):
    import subprocess

    import diva

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"diva {diva.__version__}"
    done = subprocess.run(
        [sys.executable, "-m", "diva", "--version"], capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == f"diva {diva.__version__}"


def test_quiet_is_accepted_before_and_after_the_subcommand():
    parser = build_parser()
    assert parser.parse_args(["-q", "run"]).quiet
    assert parser.parse_args(["run", "-q"]).quiet
    assert parser.parse_args(["run", "--quiet"]).quiet
    assert not parser.parse_args(["run"]).quiet


def test_help_shows_the_defaults():
    parser = build_parser()
    run = parser._subparsers._group_actions[0].choices["run"]
    text = run.format_help()
    assert "default: 20" in text  # --episodes
    assert "default: braitenberg" in text  # --leader
    assert "(default: None)" not in text and "(default: False)" not in text
    demo = parser._subparsers._group_actions[0].choices["demo"].format_help()
    assert demo.count("default: diva-demo") == 1  # not twice where the help states it already


def test_corrupt_model_is_refused(tmp_path, model, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    (tmp_path / "bad.json").write_text(model.with_suffix(".json").read_text())
    assert main(["run", "--model", str(bad), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "bad.npz" in err and err.count("\n") == 1 and "Traceback" not in err


def test_outputs_are_checked_before_the_work_and_never_land_on_an_input(
    logs, model, tmp_path, capsys, monkeypatch
):
    import diva.experiments.evaluation as evaluation

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode ran before the output was checked")

    monkeypatch.setattr(evaluation, "evaluate_policies", no_episodes)
    steps = logs / "traj_000" / "steps.csv"
    before = steps.read_bytes()
    failing = [
        (["replay", str(logs / "traj_000"), "--model", str(model), "--out", str(steps)], "over the input"),
        (["replay", str(logs), "--model", str(model), "--out", str(logs / "r.csv")], "over the input"),
        (["replay", str(logs), "--model", str(model), "--out", str(model)], "over the input"),
        (["train", str(logs), "--out", str(logs / "m")], "over the input"),
        (["run", "--model", str(model), "--episodes", "1000", "--json", str(tmp_path)], "is a folder"),
        (["run", "--controller", "go_ahead", "--video", str(tmp_path)], "is a folder"),
    ]
    for argv, message in failing:
        assert main(["-q", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (argv, err)
    assert steps.read_bytes() == before and not (logs / "m.npz").exists()


def test_replay_writes_its_csv_atomically(logs, model, tmp_path, capsys):
    out = tmp_path / "sub" / "replay.csv"
    assert main(["-q", "replay", str(logs / "traj_000"), "--model", str(model), "--out", str(out)]) == 0
    assert out.read_text().startswith("trajectory,t,action") and not list(out.parent.glob(".*"))


def test_a_replay_that_fails_midway_leaves_the_old_csv(logs, model, tmp_path, monkeypatch):
    import diva.experiments.training as training

    out = tmp_path / "replay.csv"
    yesterday = "trajectory,t,action,AHEAD,RIGHT,LEFT,blind,gt_action,visible\n0,0,0,1,0,0,0,,\n"
    out.write_text(yesterday)
    calls = []
    real = training.replay

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C on the second trajectory
        return real(*args, **kwargs)

    monkeypatch.setattr(training, "replay", failing)
    assert main(["-q", "replay", str(logs), "--model", str(model), "--out", str(out)]) == 130
    assert out.read_text() == yesterday


def test_an_output_on_the_model_named_without_its_suffix_is_refused(model, capsys):
    stem = str(model.with_suffix(""))
    assert main(["-q", "run", "--model", stem, "--episodes", "1", "--json", str(model)]) == 2
    assert "would write over the input" in capsys.readouterr().err
    assert main(["-q", "train", str(model.parent), "--out", str(model.parent) + "/"]) == 2
    assert "is a folder" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# one run is enough; every setting has a flag
# --------------------------------------------------------------------------------------------
def test_one_video_trains_with_no_flags_and_says_what_it_did(logs, tmp_path, capsys):
    from diva.method.model import ValueModel

    assert main(["-q", "export", str(logs / "traj_000"), "--video", str(tmp_path / "run.mkv")]) == 0
    capsys.readouterr()
    assert main(["train", str(tmp_path / "run.mkv"), "--out", str(tmp_path / "m.npz")]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 2 and out.startswith("one run: nothing can be held out")
    assert "actions=spin, FAST threshold=120, C=1e-07, wrap=False" in out
    model = ValueModel.load(tmp_path / "m.npz")
    notes = json.loads((tmp_path / "m.json").read_text())["notes"]
    assert notes["selection"] is None and notes["not_selected"] == "one run: nothing could be held out"
    assert (model.controller.actions, model.features.threshold, model.estimator.C) == ("spin", 120, 1e-7)
    assert model.controller.transition.wrap is False
    assert main(["-q", "train", str(tmp_path / "run.mkv"), "--actions", "paper", "--C", "1e-5", "--out",
                 str(tmp_path / "p.npz")]) == 0  # fmt: skip
    paper = ValueModel.load(tmp_path / "p.npz")  # the paper set's own defaults for what was left open
    assert paper.controller.transition.wrap is True and paper.controller.scales == (1.0, 0.7, 0.5)
    assert paper.estimator.C == 1e-5 and paper.features.threshold == 120


def test_with_every_setting_given_no_selection_runs(logs, tmp_path, monkeypatch, capsys):
    import diva.method.selection as selection
    from diva.method.model import ValueModel

    def never(*args, **kwargs):
        raise AssertionError("the criterion ran")

    monkeypatch.setattr(selection, "displacement_accuracy", never)
    monkeypatch.setattr(selection, "select_pipeline", never)
    given = ["--actions", "paper", "--threshold", "60", "--C", "1e-6", "--no-wrap", "--scale-search"]
    assert main(["-q", "train", str(logs), *given, "--out", str(tmp_path / "g.npz")]) == 0
    assert "no selection (every setting was given)" in capsys.readouterr().out
    model = ValueModel.load(tmp_path / "g.npz")
    assert model.controller.scales == (1.0, 0.7, 0.5) and model.controller.transition.wrap is False
    # the same settings fitted by hand: RankSVM on all runs' FAST-60 counts
    from diva.method.features import KeypointGrid
    from diva.method.ranking import RankSVM
    from diva.method.training_data import training_set
    from diva.sources.read import read_trajectories

    X, y, groups = training_set(read_trajectories([logs]), KeypointGrid("fast", 4, 60))
    np.testing.assert_allclose(model.weights, RankSVM(C=1e-6).fit(X, y, groups).coef_, rtol=1e-9, atol=1e-15)
    with pytest.raises(AssertionError, match="the criterion ran"):  # one setting open: it runs
        main(["-q", "train", str(logs), *given[:-1], "--out", str(tmp_path / "h.npz")])


def test_train_warns_when_the_model_is_blind(tmp_path, capsys):
    folder = tmp_path / "grey"
    folder.mkdir()
    for i in range(6):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((240, 320), 128, np.uint8))
    with pytest.warns(UserWarning) as warned:
        assert main(["-q", "train", str(folder), "--out", str(tmp_path / "m.npz")]) == 0
    messages = [str(w.message) for w in warned]
    assert any("100% of the frames have no FAST keypoint at threshold 120" in m for m in messages)
    assert any("every weight of the model is zero" in m for m in messages)


def test_train_warns_when_the_value_peaks_past_the_start_of_the_runs(tmp_path, capsys):
    """Undocking runs begin at the goal, where FAST at threshold 120 finds few keypoints, so a
    linear value over their counts peaks later in the runs, and a model that can STOP stops
    there (the docking stall); following runs' values peak at their start: no warning."""
    from diva.method.model import ValueModel

    given = ["--actions", "speed", "--threshold", "120", "--C", "1e-6", "--no-wrap", "--no-scale-search"]
    dock, follow = tmp_path / "dock", tmp_path / "follow"
    record = ["-q", "record", "--trajectories", "6", "--steps", "96"]
    assert main([*record, "--task", "dock", "--out", str(dock)]) == 0
    assert main([*record, "--out", str(follow)]) == 0
    # a given C stands, also for a parked target: the value peaks late, and C is what to change
    late = "the value peaks at frame [1-9][0-9]* of the logged runs.*a larger --C"
    with pytest.warns(UserWarning, match=late):
        assert main(["-q", "train", str(dock), *given, "--out", str(tmp_path / "d.npz")]) == 0
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="the value peaks")
        assert main(["-q", "train", str(follow), *given, "--out", str(tmp_path / "f.npz")]) == 0
    # with C left open, docking logs give a parked target: C rises until the value peaks at
    # every run's start, STOP waits for the docked view's value, and nothing warns
    open_C = [a for a in given if a not in ("--C", "1e-6")]
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="the value peaks")
        assert main(["-q", "train", str(dock), *open_C, "--out", str(tmp_path / "p.npz")]) == 0
    parked = ValueModel.load(tmp_path / "p.npz")
    assert parked.controller.stop_from is not None and parked.estimator.C > 1e-4
    with pytest.warns(UserWarning, match="try --parked"):
        assert main(["-q", "train", str(dock), *open_C, "--no-parked", "--out", str(tmp_path / "n.npz")]) == 0
    assert ValueModel.load(tmp_path / "n.npz").controller.stop_from is None
    capsys.readouterr()
    paper = ["--actions", "paper", "--threshold", "120", "--no-wrap", "--no-scale-search", "--parked"]
    assert main(["train", str(dock), *paper, "--out", str(tmp_path / "a.npz")]) == 0
    assert "--parked changes nothing for the paper actions: they never STOP" in capsys.readouterr().err


def test_every_option_has_help_and_the_help_ends_with_examples():
    import argparse

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert {
        "record",
        "train",
        "run",
        "replay",
        "export",
        "live",
        "ros",
        "sim-ros",
        "evaluate",
        "demo",
    } <= set(sub.choices)
    bare = [
        (name, a.option_strings)
        for name, p in sub.choices.items()
        for a in p._actions
        if a.option_strings and (not a.help or a.help.startswith("default:"))
    ]
    assert bare == []
    examples = parser.format_help().split("examples:\n", 1)[1].splitlines()
    assert sum(line.startswith("  diva ") for line in examples) == 3


def test_the_help_loads_neither_scikit_learn_nor_the_simulator():
    """``diva --help`` and every subcommand's help build with no heavy import (they answer at once)."""
    import subprocess

    code = (
        "import sys; from diva.cli import build_parser; build_parser(); "
        "heavy = [m for m in ('sklearn', 'scipy', 'pymunk', 'numba', 'torch', 'gymnasium', "
        "'diva.experiments.recording') if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_run_looks_ahead_as_the_controller_does_and_only_for_diva(model, capsys, monkeypatch):
    import diva.experiments.evaluation as evaluation

    real, given = evaluation.evaluate_policies, []

    def watched(specs, *args, **kwargs):
        given.extend(specs)
        return real(specs, *args, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate_policies", watched)
    short = ["--episodes", "1", "--max-steps", "20"]
    assert main(["-q", "run", "--model", str(model), *short, "--lookahead", "2"]) == 0
    assert [spec.model().controller.lookahead for spec in given] == [2]  # the episodes' controller
    assert main(["-q", "run", "--model", str(model), *short]) == 0
    assert given[1].model().controller.lookahead == 1  # the model's own, greedy
    assert main(["-q", "run", "--controller", "oracle", "--lookahead", "2", "--episodes", "1"]) == 2
    assert "--lookahead is only for --controller diva" in capsys.readouterr().err
    for option in (["--mode", "forward"], ["--margin", "0.5"]):  # were silently ignored
        assert main(["-q", "run", "--controller", "go_ahead", *option, "--episodes", "1"]) == 2
        assert f"{option[0]} is only for --controller diva, not go_ahead" in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:  # argparse: 1 to 3
        main(["-q", "run", "--model", str(model), "--lookahead", "4"])
    assert refused.value.code == 2 and "must be in [1, 3], got 4" in capsys.readouterr().err


def test_a_scale_search_with_stop_is_refused_in_one_line(logs, tmp_path, capsys):
    out = str(tmp_path / "m.npz")
    assert main(["-q", "train", str(logs), "--actions", "speed", "--scale-search", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "diva train: error: --scale-search: the speed actions hold STOP, "
        "whose view a zoom would equal AHEAD's"
    )
    assert not (tmp_path / "m.npz").exists()


def test_replay_counts_a_spin_as_its_turn(tmp_path, capsys, monkeypatch):
    import diva.experiments.training as training

    logs, model = tmp_path / "logs", tmp_path / "spin.npz"
    assert main(["-q", "record", "--out", str(logs), "--trajectories", "1", "--steps", "60"]) == 0
    given = ["--actions", "spin", "--threshold", "120", "--C", "1e-6", "--no-wrap"]
    assert main(["-q", "train", str(logs), *given, "--out", str(model)]) == 0

    def spins_toward_the_ground_truth(model, trajectory, mode=None, margin=None):
        # STOP where the ground truth says AHEAD, the spin of its turn elsewhere
        actions = np.array([3, 4, 5])[trajectory.truth["gt_action"].astype(int)]
        return actions, np.zeros((len(actions), 6))

    monkeypatch.setattr(training, "replay", spins_toward_the_ground_truth)
    out = tmp_path / "replay.csv"
    assert main(["-q", "replay", str(logs), "--model", str(model), "--out", str(out)]) == 0
    seen = [r for r in csv.DictReader(out.open()) if r["visible"] == "1"]
    assert {"1", "2"} & {r["gt_action"] for r in seen}  # the ground truth turns too
    message = capsys.readouterr().err
    # by hand: no action is the ground truth's, and every heading is
    assert f"agrees with the ground truth on 0/{len(seen)} visible frames" in message
    assert f"counting STOP as AHEAD, a spin as its turn: {len(seen)}/{len(seen)}" in message


def test_the_default_sim_robot_takes_each_action_as_it_is_sent():
    from arena.actions import Action, action_set
    from diva.cli import build_parser
    from diva.robot.ros_node import Speeds

    robot = action_set(build_parser().parse_args(["sim-ros"]).actions)
    speeds = Speeds(0.12, 0.454)
    for action in Action:  # a model of any set: its Twist comes back as its own action
        assert speeds.action_of(*speeds.of(action), robot) == action


def test_train_uses_the_cores_this_process_may_run_on(monkeypatch):
    """A container or ``taskset`` that grants 3 of 64 cores: the selection starts 3 processes."""
    import os

    from diva.cli import common as train

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {1, 4, 7}, raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    assert train.usable_cores() == 3
    monkeypatch.delattr(os, "sched_getaffinity")
    assert train.usable_cores() == 64


def test_a_line_goes_out_in_one_write_even_unbuffered():
    """Lines of nodes sharing roslaunch's screen must not join: write_line writes the text
    and its newline at once, where print writes them apart on an unbuffered stream (as
    PYTHONUNBUFFERED=1 makes standard output)."""
    import io

    from diva.cli.common import write_line

    class Raw(io.RawIOBase):
        def __init__(self):
            self.writes = []

        def writable(self):
            return True

        def write(self, data):
            self.writes.append(bytes(data))
            return len(data)

    raw = Raw()
    unbuffered = io.TextIOWrapper(raw, encoding="utf-8", write_through=True)
    print("{}", file=unbuffered, flush=True)  # the reference: print's two writes
    assert raw.writes == [b"{}", b"\n"]
    raw.writes.clear()
    write_line('{"episode": 0}', unbuffered)
    assert raw.writes == [b'{"episode": 0}\n']
