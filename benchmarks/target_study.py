"""The transition model's target: a leader that drives on (shipped) against a static world.

For each of three default recordings (record seeds 0, 1000, 2000), the shipped pipeline
selects its models from the logs alone (the criterion scores every candidate in a still
scene); each model with STOP (the speed and spin sets) then runs with its fitted transition
model, whose target drives on (``TransitionModel(target="moving")``), and with the same
weights and a static target (the paper's world: AHEAD looms, STOP keeps the view), on the
development seeds (10000 on) behind the Braitenberg leader. The paper's set does not loom,
so its two targets are the same model and it is not run. Each pair is compared on the same
episodes: the mean difference with a 95 % paired bootstrap interval, per recording and
pooled over them (the episode pairs of all three resampled together). Also recorded: the
criterion's in-sample displacement accuracy of the shipped model with each target, and its
"near x1.5" class, which a moving target fails.

    python benchmarks/target_study.py [--episodes 100]
    python benchmarks/target_study.py --quick      # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import default_recording  # noqa: E402
from _provenance import RESULTS, Provenance, write_report  # noqa: E402

from diva.experiments.evaluation import evaluate_policies, summarise  # noqa: E402
from diva.experiments.policies import PolicySpec  # noqa: E402
from diva.experiments.protocol import EVAL_MAX_STEPS, EVAL_SEED  # noqa: E402
from diva.experiments.shipped import select_models  # noqa: E402
from diva.method.controller import DivaController  # noqa: E402
from diva.method.model import ValueModel  # noqa: E402
from diva.method.selection import SelectionGrid, StackedViews, displaced_views, displacement_accuracy  # noqa: E402

RECORD_SEEDS = (0, 1000, 2000)
TARGETS = ("moving", "static")


def with_target(model: ValueModel, target: str) -> ValueModel:
    """The same value with its transition model's target replaced."""
    transition = replace(model.controller.transition, target=target)
    return ValueModel(model.features, model.estimator, replace(model.controller, transition=transition))


def paired_difference(a: list[int], b: list[int], seed: int = 0, resamples: int = 2000) -> dict:
    """mean(a) - mean(b) over the same episodes, with a 95 % paired bootstrap interval."""
    diff = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    picks = np.random.default_rng(seed).integers(0, len(diff), size=(resamples, len(diff)))
    lo, hi = np.percentile(diff[picks].mean(axis=1), [2.5, 97.5])
    return {"mean": float(diff.mean()), "ci": [float(lo), float(hi)]}


def criterion_by_target(model: ValueModel, runs: list, grid: SelectionGrid) -> dict:
    """The model's in-sample displacement accuracy (every run's start views) per target, and
    its "near x1.5" class."""
    per_run = [displaced_views(t.frames[: grid.start_frames], model.features, grid.delta_px) for t in runs]
    views = StackedViews.of_runs(per_run)
    out = {}
    for target in TARGETS:
        accuracy, classes = displacement_accuracy(DivaController(with_target(model, target)), views)
        out[target] = {"accuracy": accuracy, "near x1.5": classes["near x1.5"]}
    return out


def study_recording(seed: int, runs_n: int, frames: int, grid, episodes: int, workers: int) -> dict:
    """One recording: the selection's choice, the criterion by target, and each STOP set's
    follow steps with either target on the same episodes."""
    with tempfile.TemporaryDirectory() as tmp:
        runs = default_recording(Path(tmp) / "logs", runs_n, frames, seed=seed)
    shipped = select_models(runs, grid)
    specs, pairs = [], {}
    for actions in ("speed", "spin"):
        for target in TARGETS:
            name = f"{actions} {target}"
            specs.append(PolicySpec.from_model(name, with_target(shipped.models[actions], target)))
            pairs.setdefault(actions, []).append(name)
    results = evaluate_policies(specs, episodes, EVAL_SEED, {"layout": "lab"}, EVAL_MAX_STEPS, workers)
    sets = {}
    for actions, (moving, static) in pairs.items():
        a, b = (summarise(results[n]) for n in (moving, static))
        sets[actions] = {
            "moving": a,
            "static": b,
            "moving_less_static": paired_difference(a["follow_steps"], b["follow_steps"]),
        }
    best = shipped.selection.best
    return {
        "record_seed": seed,
        "shipped": shipped.shipped,
        "chosen": {"threshold": best.threshold, "C": best.C, "wrap": best.wrap},
        "criterion": criterion_by_target(shipped.models[shipped.shipped], runs, grid),
        "sets": sets,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="2 + 2 runs of 16 frames, 2 episodes")
    parser.add_argument("--out", type=Path, help="report (default: results/target_study.json)")
    args = parser.parse_args()
    out = args.out or (
        Path("runs") / "target_study_quick.json" if args.quick else RESULTS / "target_study.json"
    )
    runs_n, frames = (2, 16) if args.quick else (11, 128)
    grid = SelectionGrid(thresholds=(120,), Cs=(1e-5,), folds=2) if args.quick else SelectionGrid()
    episodes = 2 if args.quick else args.episodes
    seeds = RECORD_SEEDS[:1] if args.quick else RECORD_SEEDS
    with Provenance() as run:
        recordings = [study_recording(s, runs_n, frames, grid, episodes, args.workers) for s in seeds]
    for r in recordings:
        crit = ", ".join(
            f"{t} {c['accuracy']:.3f} (near x1.5 {c['near x1.5']:.2f})" for t, c in r["criterion"].items()
        )
        print(f"recording seed {r['record_seed']}: shipped {r['shipped']}; criterion in-sample {crit}")
        for actions, s in r["sets"].items():
            d = s["moving_less_static"]
            print(
                f"  {actions}: moving {s['moving']['mean']:.1f}, static {s['static']['mean']:.1f}, "
                f"difference {d['mean']:+.1f} [{d['ci'][0]:+.1f}, {d['ci'][1]:+.1f}]"
            )
    pooled = {
        actions: paired_difference(
            [n for r in recordings for n in r["sets"][actions]["moving"]["follow_steps"]],
            [n for r in recordings for n in r["sets"][actions]["static"]["follow_steps"]],
        )
        for actions in ("speed", "spin")
    }
    for actions, d in pooled.items():
        print(
            f"pooled over the recordings, {actions}: {d['mean']:+.1f} [{d['ci'][0]:+.1f}, {d['ci'][1]:+.1f}]"
        )
    report = {"episodes": episodes, "seed": EVAL_SEED, "recordings": recordings, "pooled": pooled}
    write_report(out, report, run)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
