"""Why the action sets with STOP do not dock: what the speed model sees where it stalls.

Records the docking benchmark's naive undocking runs (``diva record --task dock``), trains
the speed set on them (every other setting selected from the logs), then measures:

- **the stall**: in each episode (seeds 10000 on), the first state where the model has
  chosen STOP three times running; there, each candidate's value less AHEAD's, the value
  of the current view, and the value after one real step AHEAD (the env is stepped);
- **the criterion against a margin**: the displacement accuracy of the final model's
  controller (in-sample, the views of every run) at margins from 0 to 1, and its lowest
  classes: a margin toward AHEAD docks (``benchmarks/docking.py``'s diagnostic rows) but
  breaks the "near" classes, where STOP is right;
- **the far classes**: the value of each run's start view shrunk by 1/1.5 (the criterion's
  "far x1.5") against shrunk by 1/1.36 (about one step nearer): the share of runs in which
  the nearer one scores higher;
- **the margin, held out**: the speed and spin models with ``docking.py``'s diagnostic
  margin on 100 episodes of the held-out seeds (20000 on), the share docked (a margin set
  by evaluation on seeds 10000 on: a diagnostic, not a shipped setting).

    python benchmarks/docking_stall.py            # about 1 min
    python benchmarks/docking_stall.py --quick    # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _provenance import RESULTS, Provenance, write_report  # noqa: E402
from docking import MAX_STEPS, diagnostic_specs  # noqa: E402

import diva_gym  # noqa: E402, F401  (registers DiVADock-v0)
from arena.actions import Action  # noqa: E402
from diva.experiments.evaluation import evaluate_policies, summarise_docking  # noqa: E402
from diva.experiments.protocol import DOCK_ENV, EVAL_SEED, HELD_OUT_SEED  # noqa: E402
from diva.experiments.recording import record_logs  # noqa: E402
from diva.method.controller import DivaController  # noqa: E402
from diva.method.pipeline import TrainingRequest, train_pipeline  # noqa: E402
from diva.method.selection import StackedViews, displaced_views, displacement_accuracy  # noqa: E402
from diva.sources.read import read_trajectories  # noqa: E402

MARGINS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0)
STALL = 3  # STOPs running that make a stall
FAR, NEARER = 1 / 1.5, 1 / 1.36  # the criterion's "far x1.5", and about one step nearer


def stalls(model, episodes: int, max_steps: int) -> list[dict]:
    """Each episode's first stall (or none): the candidates' values less AHEAD's (the action
    set's order), V of the view and V after one real step AHEAD."""
    controller = DivaController(model)
    env = gym.make(DOCK_ENV, actions=controller.settings.actions)
    found = []
    for episode in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED + episode)
        controller.reset()
        stops = 0
        for _ in range(max_steps):
            frame = obs[:, :, 0]
            action = controller.act(frame)
            stops = stops + 1 if action == Action.STOP else 0
            if stops == STALL:
                values = controller.last_values
                after, *_ = env.step(int(Action.AHEAD))
                found.append(
                    {
                        "seed": EVAL_SEED + episode,
                        "dock_distance_m": float(info["dock_distance"]),
                        "candidates_less_ahead": (values - values[0]).tolist(),
                        "value": float(model.values(frame[None])[0]),
                        "value_after_ahead": float(model.values(after[None, :, :, 0])[0]),
                    }
                )
                break
            obs, _, terminated, truncated, info = env.step(int(action))
            if terminated or truncated:
                break
    return found


def criterion_by_margin(model, runs) -> list[dict]:
    """The in-sample displacement accuracy of the model's controller at each margin."""
    views = StackedViews.of_runs([displaced_views(t.frames[:3], model.features, 64) for t in runs])
    rows = []
    for margin in MARGINS:
        accuracy, classes = displacement_accuracy(DivaController(model, margin=margin), views)
        lowest = sorted(classes.items(), key=lambda kv: kv[1])[:3]
        rows.append({"margin": margin, "accuracy": accuracy, "lowest": dict(lowest)})
    return rows


def far_order(model, runs) -> float:
    """The share of runs whose start view scores higher shrunk by NEARER than by FAR."""
    features, weights = model.features, model.weight_grid
    higher = [
        float((weights * features.farther(t.frames[0], NEARER)).sum())
        > float((weights * features.farther(t.frames[0], FAR)).sum())
        for t in runs
    ]
    return float(np.mean(higher))


def margin_held_out(models: dict, episodes: int) -> list[dict]:
    """Each model with DIAGNOSTIC_MARGIN on ``episodes`` held-out docking episodes."""
    specs = diagnostic_specs(models)
    results = evaluate_policies(specs, episodes, HELD_OUT_SEED, max_steps=MAX_STEPS, env_id=DOCK_ENV)
    return [{"method": s.name, "seed": HELD_OUT_SEED, **summarise_docking(results[s.name])} for s in specs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 runs of 16 frames, 2 and 4 episodes")
    parser.add_argument("--episodes", type=int, default=12)
    args = parser.parse_args()
    out = Path("runs") / "docking_stall_quick.json" if args.quick else RESULTS / "docking_stall.json"
    runs_n, steps, episodes = (3, 16, 2) if args.quick else (11, 128, args.episodes)
    with Provenance() as run, tempfile.TemporaryDirectory() as tmp:
        record_logs(tmp, runs_n, steps, seed=0, protocol="undock")
        runs = read_trajectories([tmp])
        given = {"threshold": 120, "C": 1e-6} if args.quick else {}
        models = {
            a: train_pipeline(runs, TrainingRequest(a, **given, parked=False)).model
            for a in ("speed", "spin")
        }  # the stall of a controller that may STOP anywhere, as before diva.method.parked
        model = models["speed"]
        found = stalls(model, episodes, 120)
        report = {
            "settings": model.controller.params(),
            "stalls": found,
            "ahead_raised_value": sum(s["value_after_ahead"] > s["value"] for s in found),
            "criterion_by_margin": criterion_by_margin(model, runs),
            "far_nearer_scores_higher": far_order(model, runs),
            "margin_held_out": margin_held_out(models, 4 if args.quick else 100),
        }
    print_report(report, episodes)
    write_report(out, report, run)
    print(f"wrote {out}")


def print_report(report: dict, episodes: int) -> None:
    found = report["stalls"]
    gaps = [max(s["candidates_less_ahead"]) for s in found]
    print(f"{len(found)} of {episodes} episodes stall (STOP {STALL} times running)")
    if found:
        print(
            f"  the best candidate beats AHEAD by {min(gaps):.4f} to {max(gaps):.4f} "
            f"(values near {np.median([s['value'] for s in found]):.3f}); "
            f"a real step AHEAD raised the value in {report['ahead_raised_value']} of {len(found)}"
        )
    for row in report["criterion_by_margin"]:
        lowest = ", ".join(f"{k} {v:.2f}" for k, v in row["lowest"].items())
        print(f"  margin {row['margin']:<4g} criterion {row['accuracy']:.3f} (lowest: {lowest})")
    share = report["far_nearer_scores_higher"]
    print(f"runs whose start view scores higher shrunk by 1.36 than by 1.5: {share:.0%}")
    for row in report["margin_held_out"]:
        lo, hi = row["docked_share_ci"]
        print(
            f"{row['method']}, seeds {row['seed']} on: docked in {sum(row['docked'])} of {row['episodes']} "
            f"({100 * row['docked_share']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}])"
        )


if __name__ == "__main__":
    main()
