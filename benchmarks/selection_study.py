"""Does the log-only selection criterion predict closed-loop following?

Every candidate of the shipped selection grid (FAST threshold x C x wrap, and the
scale search for the paper's actions, for each action set) is scored by the two
log-only criteria, held-out displacement accuracy (what ``diva train`` uses) and
leave-one-out Kendall tau (the paper pipeline's), then fitted on all runs and run
online for seeded Braitenberg episodes. The script prints the table and, per action
set, the Spearman rank correlation of each criterion with the online follow steps,
and what the selection's choice and tau's choice follow against the best candidate
of the grid. The online numbers are for this study only: no choice of the shipped
pipeline reads them.

    python benchmarks/selection_study.py [--logs diva-demo/logs] [--episodes 100]
    python benchmarks/selection_study.py --quick     # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _provenance import Provenance
from scipy.stats import spearmanr
from tqdm import tqdm

from diva.experiments.evaluation import evaluate_policies, summarise
from diva.experiments.figures import save
from diva.experiments.policies import PolicySpec
from diva.experiments.protocol import EVAL_MAX_STEPS, EVAL_SEED
from diva.experiments.recording import record_logs
from diva.fileio import write_json
from diva.method.features import KeypointGrid
from diva.method.selection import SelectionGrid, fit_candidate, select_pipeline
from diva.method.training_data import training_set
from diva.sources.read import read_trajectories

RESULTS = Path(__file__).resolve().parent / "results"


def _online(trajs, selection, grid, episodes, workers, quiet) -> dict:
    """(action set, candidate key) -> summary of online episodes, for every candidate."""
    specs, keys = [], []
    for threshold in grid.thresholds:
        data = training_set(trajs, KeypointGrid(grid.detector, grid.block, threshold))
        for actions, candidates in selection.candidates.items():
            for c in candidates:
                if c.threshold != threshold:
                    continue
                model = fit_candidate(trajs, c, actions, grid, data)
                keys.append((actions, *c.key()))
                specs.append(PolicySpec.from_model(f"{keys[-1]}", model))
    with tqdm(total=len(specs) * episodes, desc="online episodes", unit="ep", disable=quiet) as bar:
        results = evaluate_policies(
            specs, episodes, EVAL_SEED, max_steps=EVAL_MAX_STEPS, workers=workers, progress=bar.update
        )
    return {key: summarise(results[spec.name]) for key, spec in zip(keys, specs, strict=True)}


def _report(selection, online) -> dict:
    out = {}
    for actions, candidates in selection.candidates.items():
        rows = [(c, online[(actions, *c.key())]) for c in candidates]
        follow = np.array([s["mean"] for _, s in rows])
        acc = np.array([c.accuracy for c, _ in rows])
        tau = np.array([c.tau for c, _ in rows])
        chosen = selection.best_of(actions)
        by_acc = next(r for r in rows if r[0] is chosen)
        by_tau = rows[int(np.argmax(tau))]
        print(f"\nactions={actions}: {len(rows)} candidates")
        print(
            f"{'threshold':>9} {'C':>7} {'wrap':>5} {'search':>6} {'disp. acc':>9} {'LOO tau':>8} "
            f"{'online mean [95% CI]':>22}"
        )
        for c, s in rows:
            lo, hi = s["mean_ci"]
            search = "yes" if c.scales != (1.0,) else "no"
            print(
                f"{c.threshold:>9} {c.C:>7.0e} {c.wrap!s:>5} {search:>6} {c.accuracy:>9.3f} {c.tau:>8.3f} "
                f"{s['mean']:>8.1f} [{lo:5.1f}, {hi:5.1f}]"
            )
        rho_acc = spearmanr(acc, follow).statistic if len(rows) > 2 else float("nan")
        rho_tau = spearmanr(tau, follow).statistic if len(rows) > 2 else float("nan")
        print(
            f"Spearman rank correlation with online follow steps: displacement accuracy {rho_acc:+.2f}, "
            f"leave-one-out tau {rho_tau:+.2f}"
        )
        print(
            f"chosen by the selection: {by_acc[1]['mean']:.1f} (threshold {chosen.threshold}, "
            f"C {chosen.C:g}, wrap {chosen.wrap}, scale search {chosen.scales != (1.0,)}); "
            f"by tau: {by_tau[1]['mean']:.1f}; "
            f"best of the grid: {follow.max():.1f}; grid median: {np.median(follow):.1f}"
        )
        out[actions] = {
            "rows": [{**c.as_dict(), "online": s} for c, s in rows],
            "spearman_accuracy": float(rho_acc),
            "spearman_tau": float(rho_tau),
            "chosen_by_accuracy": {**by_acc[0].as_dict(), "online_mean": by_acc[1]["mean"]},
            "chosen_by_tau": {**by_tau[0].as_dict(), "online_mean": by_tau[1]["mean"]},
            "best_online_mean": float(follow.max()),
            "median_online_mean": float(np.median(follow)),
        }
    return out


def plot(report: dict, path: Path) -> Path:
    """Online follow steps against each log-only criterion, one point a candidate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.6))
    for actions, rows in report.items():
        follow = [r["online"]["mean"] for r in rows["rows"]]
        for ax, key, label in (
            (axes[0], "accuracy", "held-out displacement accuracy"),
            (axes[1], "tau", "leave-one-out Kendall tau"),
        ):
            rho = rows["spearman_accuracy" if key == "accuracy" else "spearman_tau"]
            ax.scatter(
                [r[key] for r in rows["rows"]],
                follow,
                s=12,
                alpha=0.7,
                label=f"actions={actions} (Spearman {rho:+.2f})",
            )
            ax.set_xlabel(label)
        chosen = rows["chosen_by_accuracy"]
        axes[0].scatter(
            [chosen["accuracy"]],
            [chosen["online_mean"]],
            s=120,
            facecolors="none",
            edgecolors="tab:red",
            zorder=3,
        )
    axes[0].set_ylabel("online mean follow steps (100 episodes)")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.suptitle(
        "Every candidate of the selection grid: the log-only criteria against online following "
        "(red: the selection's choice)",
        fontsize=9,
    )
    fig.tight_layout()
    save(fig, path)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", help="naive logs (default: record 11 go-ahead + 11 speed-mismatch x 128)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--out",
        help="report path (default: results/selection_study.json; --quick: runs/selection_study_quick.json)",
    )
    parser.add_argument(
        "--quick", action="store_true", help="3 + 3 runs of 24 steps, a 2 x 2 grid, 2 episodes"
    )
    parser.add_argument("-q", "--quiet", action="store_true")
    parser.add_argument("--plot", metavar="JSON", help="only redraw the figure of an earlier run's JSON")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = str(
            Path("runs") / "selection_study_quick.json" if args.quick else RESULTS / "selection_study.json"
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    if args.plot:
        import json

        print(
            plot(
                json.loads(Path(args.plot).read_text())["by_action_set"], Path(args.plot).with_suffix(".png")
            )
        )
        return 0
    trajectories, steps = (3, 24) if args.quick else (11, 128)
    grid = SelectionGrid(thresholds=(20, 120), Cs=(1e-6,), folds=2) if args.quick else SelectionGrid()
    episodes = 2 if args.quick else args.episodes
    started = time.perf_counter()
    run = Provenance.start()
    with tempfile.TemporaryDirectory() as tmp:
        if args.logs is None:
            record_logs(tmp, trajectories, steps, seed=0, protocol="both")
        trajs = read_trajectories([args.logs or tmp])
    selection = select_pipeline(trajs, "auto", grid)
    online = _online(trajs, selection, grid, episodes, args.workers, args.quiet)
    report = _report(selection, online)
    print(
        f"\nthe selection's choice (all action sets): actions={selection.actions}, "
        f"threshold={selection.best.threshold}, C={selection.best.C:g}, wrap={selection.best.wrap}"
    )
    write_json(
        Path(args.out),
        {
            "runs": len(trajs),
            "episodes": episodes,
            "eval_seed": EVAL_SEED,
            "selection": selection.as_dict(),
            "by_action_set": report,
            "seconds": time.perf_counter() - started,
            "provenance": run.record(),
        },
    )
    figure = plot(report, Path(args.out).with_suffix(".png"))
    print(f"wrote {args.out} and {figure} ({time.perf_counter() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
