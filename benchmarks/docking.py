"""DiVADock-v0, the paper's second task (§5): DiVA against Oracle, GoAhead, Random and SB3.

DiVA learns from 11 naive undocking runs of 128 steps (1,408 frames, no reward): the
robots start docked, the dock drives away, the robot holds still (``diva record --task
dock``). The shipped pipeline is the follow task's (FAST counts, RankSVM, the transition
model and every setting chosen from the logs alone), with the settings of a parked
target for the action sets with STOP (:mod:`diva.method.parked`: the static transition
model, C raised until the value ranks every run's first frame first, STOP only where the
view scores as a docked one). The SB3 agents (PPO, DQN) get the env's reward (1 for
docking) on DiVA's FAST counts (``features``) or on 84 x 84 frames, 4 stacked
(``image``), at 1,408 steps (DiVA's data) and 14,080. The models of the action sets with
STOP run four times more, none of them shipped: with a margin toward AHEAD set by
evaluation (``DIAGNOSTIC_MARGIN``, marked ``set_by_evaluation``), and three ablations of
the parked target's settings (marked ``ablation``): STOP anywhere, STOP never, and the
criterion's C.
Every controller runs the same 100 seeded episodes (seeds 10000.., or ``--eval-seed``; at
most 200 steps); the table gives the share docked with a 95 % bootstrap interval and the
steps it took.
The SB3 runs go through ``benchmarks/_sweep.py`` (Ray tasks, ``--engine sequential``
without Ray, ``--address`` for a cluster), resumed after a crash.

    python benchmarks/docking.py                  # about 40 min on 2 cores
    python benchmarks/docking.py --no-sb3         # DiVA and the baselines only (about 1 min)
    python benchmarks/docking.py --quick          # a smoke run (CI)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # sb3_baselines, when run from elsewhere

from _provenance import Provenance, uncommitted  # noqa: E402
from _sweep import add_sweep_arguments, result_of, run_sweep  # noqa: E402

from diva.experiments.evaluation import evaluate_policies, summarise_docking  # noqa: E402
from diva.experiments.figures import save  # noqa: E402
from diva.experiments.policies import PolicySpec  # noqa: E402
from diva.experiments.protocol import DOCK_ENV, EVAL_SEED  # noqa: E402
from diva.experiments.recording import record_logs  # noqa: E402
from diva.experiments.shipped import select_models  # noqa: E402
from diva.fileio import atomic_write, write_json  # noqa: E402
from diva.method.model import ValueModel  # noqa: E402
from diva.method.parked import fit_parked  # noqa: E402
from diva.method.selection import SelectionGrid  # noqa: E402
from diva.method.settings import holds_stop  # noqa: E402
from diva.sources.read import read_trajectories  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
MAX_STEPS = 200
# A diagnostic, not the shipped pipeline: before the parked target's settings the action
# sets with STOP stalled before the dock, STOP's predicted view scoring a little above
# AHEAD's, and a hysteresis toward AHEAD made them dock. These rows run the same models
# with that margin, set by evaluation on seeds 10000 on, not from the logs (the criterion
# on the logs prefers a margin near 0).
DIAGNOSTIC_MARGIN = 1.0
NAME_WIDTH = 42  # the table's first column: the longest row name, an ablation's, fits
# "STOP never a candidate": a stop_from no value reaches
NEVER = float(np.finfo(np.float64).max)


def ablation_specs(trajs: list, shipped, grid: SelectionGrid) -> dict[str, tuple[PolicySpec, object]]:
    """For each action set with STOP, its parked model with STOP allowed anywhere and with
    STOP never a candidate, and the parked settings fitted at the criterion's C: (spec,
    model) by name."""
    out = {}
    for actions, model in shipped.models.items():
        if not holds_stop(actions):
            continue
        anywhere = ValueModel(model.features, model.estimator, replace(model.controller, stop_from=None))
        never = ValueModel(model.features, model.estimator, replace(model.controller, stop_from=NEVER))
        best = shipped.selection.best_of(actions)
        criterion_C = fit_parked(trajs, best.settings(actions), grid, Cs=(best.C,))[0]
        for name, m in (
            ("STOP anywhere", anywhere),
            ("STOP never", never),
            ("the criterion's C", criterion_C),
        ):
            spec = PolicySpec.from_model(f"DiVA ({actions} actions), {name}", m)
            out[spec.name] = (spec, m)
    return out


def diagnostic_specs(models: dict) -> list[PolicySpec]:
    """Each model (by action set) with DIAGNOSTIC_MARGIN, named for it."""
    margin = DIAGNOSTIC_MARGIN
    return [
        PolicySpec.from_model(f"DiVA ({a} actions), margin {margin:g}", m, margin=margin)
        for a, m in models.items()
    ]


def diva_rows(
    runs: int, steps: int, grid: SelectionGrid, episodes: int, workers: int, eval_seed: int = EVAL_SEED
) -> tuple[list, dict]:
    """Record the naive runs, train the shipped pipeline, evaluate it beside the baselines on
    the episodes seeded from ``eval_seed`` on."""
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        record_logs(tmp, runs, steps, seed=0, protocol="undock")
        trajs = read_trajectories([tmp])
    shipped = select_models(trajs, grid)
    train_s = time.perf_counter() - started
    best = shipped.selection.best
    chosen = {"actions": shipped.shipped, "threshold": best.threshold, "C": best.C, "wrap": best.wrap}
    models = {f"DiVA ({a} actions)": m for a, m in shipped.models.items()}
    specs = [PolicySpec.from_model(name, m) for name, m in models.items()]
    specs += [
        PolicySpec("Oracle", "oracle"),
        PolicySpec("GoAhead", "go_ahead"),
        PolicySpec("Random", "random"),
    ]
    diagnostic = diagnostic_specs({a: m for a, m in shipped.models.items() if holds_stop(a)})
    models.update({d.name: shipped.models[d.actions] for d in diagnostic})
    ablations = ablation_specs(trajs, shipped, grid)
    models.update({name: m for name, (_, m) in ablations.items()})
    specs += diagnostic + [spec for spec, _ in ablations.values()]
    results = evaluate_policies(
        specs, episodes, eval_seed, max_steps=MAX_STEPS, workers=workers, env_id=DOCK_ENV
    )
    rows = []
    for spec in specs:
        row = {"method": spec.name, **summarise_docking(results[spec.name]), "train_s": 0.0}
        if spec.kind == "diva":
            row.update(_model_fields(spec, models[spec.name], runs * steps, train_s))
        row.update(
            {
                "set_by_evaluation": any(spec is d for d in diagnostic),
                "ablation": spec.name in ablations,
                "observation": {"diva": "camera (FAST counts)", "oracle": "ground truth"}.get(spec.kind, "-"),
                "reward": False,
                "seed": None,
            }
        )
        row.setdefault("margin", None)
        row.setdefault("env_steps", 0)
        if spec.name == f"DiVA ({shipped.shipped} actions)":
            row["method"] += " — shipped"
        rows.append(row)
    return rows, chosen


def _model_fields(spec: PolicySpec, model, env_steps: int, train_s: float) -> dict:
    """A DiVA row's fields of its model: margin, RankSVM's C, ``stop_from``, data and time."""
    return {
        "margin": spec.controller["margin"],
        "C": float(model.estimator.C),
        "stop_from": model.controller.stop_from,
        "env_steps": env_steps,
        "train_s": train_s,
    }


def sb3_runs(budgets, algos, pipelines, seeds, episodes) -> list[dict]:
    """The SB3 configurations, as runs of ``sb3_baselines.train_and_evaluate`` (each agent
    written to ``OUT/models/``)."""
    return [
        {
            "id": f"dock_{algo}_{pipeline}_{budget}_s{seed}",
            "env_id": DOCK_ENV,
            "algo": algo,
            "pipeline": pipeline,
            "budget": budget,
            "seed": seed,
            "episodes": episodes,
            "max_steps": MAX_STEPS,
            "train_max_steps": MAX_STEPS,
        }
        for budget in budgets
        for algo in algos
        for pipeline in pipelines
        for seed in seeds
    ]


def line(row: dict) -> str:
    lo, hi = row["docked_share_ci"]
    steps = row["steps_to_dock_mean"]
    seed = "" if row["seed"] is None else f" seed {row['seed']}"
    return (
        f"{row['method'] + seed:<{NAME_WIDTH}} {row['observation']:<22} {row['env_steps']:>7} "
        f"{100 * row['docked_share']:>6.0f}% [{100 * lo:3.0f}, {100 * hi:3.0f}] "
        f"{'-' if steps is None else f'{steps:.1f}':>7}"
    )


def aggregate(rows: list[dict]) -> list[dict]:
    """Each SB3 configuration over its seeds: rliable's mean (the share docked) over runs x
    episodes with its 95 % stratified bootstrap interval (runs resampled per episode)."""
    from diva.experiments.aggregate import aggregate_runs

    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if row["seed"] is not None:
            groups.setdefault((row["method"], row["observation"], row["env_steps"]), []).append(row)
    scores = {key: np.array([r["docked"] for r in group], dtype=float) for key, group in groups.items()}
    aggregates = aggregate_runs(scores, "mean")
    out = []
    for (method, observation, budget), group in groups.items():
        a = aggregates[(method, observation, budget)]
        steps = [s for r in group for s, d in zip(r["steps"], r["docked"], strict=True) if d]
        out.append(
            {
                "method": f"{method} ({len(group)} seeds)",
                "observation": observation,
                "env_steps": budget,
                "reward": True,
                "seed": None,
                "episodes": a["runs"] * a["tasks"],
                "docked_share": a["point"],
                "docked_share_ci": (a["low"], a["high"]),
                "steps_to_dock_mean": float(np.mean(steps)) if steps else None,
                "train_s": float(np.mean([r["train_s"] for r in group])),
            }
        )
    return out


def write_outputs(report: dict, out: Path, tag: str) -> None:
    """The JSON, the table (.txt) and the figure (.png), each written atomically."""
    write_json(out / f"{tag}.json", report)
    table = [r for r in report["rows"] if r["seed"] is None] + report.get("pooled", [])
    plot(table, out / f"{tag}.png")
    text = "\n".join(line(r) for r in table)
    atomic_write(out / f"{tag}.txt", lambda f: f.write((text + "\n").encode()))


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [r for r in rows if r["seed"] is None]
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(shown) + 1.2))
    y = np.arange(len(shown))[::-1]
    share = np.array([100 * r["docked_share"] for r in shown])
    ci = np.array([[100 * r["docked_share_ci"][0], 100 * r["docked_share_ci"][1]] for r in shown])
    colours = [
        "lightsteelblue"
        if r.get("set_by_evaluation")
        else "thistle"
        if r.get("ablation")
        else "tab:blue"
        if not r["reward"] and r["env_steps"]
        else "tab:orange"
        if r["reward"]
        else "grey"
        for r in shown
    ]
    ax.barh(y, share, xerr=np.abs(ci.T - share), color=colours, capsize=3)
    labels = [
        f"{r['method']}{' (set by evaluation)' if r.get('set_by_evaluation') else ''}, "
        f"{r['observation']}, {r['env_steps']:,} steps"
        if r["env_steps"]
        else r["method"]
        for r in shown
    ]
    ax.set_yticks(y, labels, fontsize=8)
    ax.set_xlim(0, 105)
    ax.set_xlabel("episodes docked (%), with 95 % CIs")
    title = (
        "DiVADock-v0 (blue: DiVA, no reward; light: a margin set by evaluation;\n"
        "mauve: ablations of the parked target's settings; orange: SB3)"
    )
    ax.set_title(title, fontsize=9, loc="right")
    fig.tight_layout()
    save(fig, path)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--budgets", type=int, nargs="+", default=[1408, 14080])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--algos", nargs="+", choices=("ppo", "dqn"), default=["ppo", "dqn"])
    parser.add_argument(
        "--pipelines", nargs="+", choices=("features", "image"), default=["features", "image"]
    )
    parser.add_argument("--no-sb3", action="store_true", help="DiVA and the baselines only")
    parser.add_argument(
        "--eval-seed",
        type=int,
        default=EVAL_SEED,
        help=f"the first episode's seed (default {EVAL_SEED}); another: docking_seed<N>, no SB3",
    )
    add_sweep_arguments(parser)
    parser.add_argument("--out", type=Path, help="results folder (default: results/; --quick: runs/)")
    parser.add_argument(
        "--quick", action="store_true", help="3 runs of 16 steps, 4 episodes, SB3 at 256 steps"
    )
    parser.add_argument(
        "--rewrite", type=Path, help="recompute the table and figure of a finished run's JSON"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.rewrite:
        return rewrite(args.rewrite)
    out = args.out or (Path("runs") if args.quick else RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    tag = "docking_quick" if args.quick else "docking"
    if args.eval_seed != EVAL_SEED:  # held-out episodes: a results file of their own, SB3 not run
        tag, args.no_sb3 = f"{tag}_seed{args.eval_seed}", True
    runs, steps = (3, 16) if args.quick else (11, 128)
    grid = SelectionGrid(thresholds=(120,), Cs=(1e-6,), folds=2) if args.quick else SelectionGrid()
    episodes = 4 if args.quick else args.episodes
    if args.quick:
        args.budgets, args.seeds, args.algos, args.pipelines = [256], [0], ["ppo"], ["features"]
    started = time.perf_counter()
    run = Provenance.start()
    rows, chosen = diva_rows(runs, steps, grid, episodes, args.workers, args.eval_seed)
    report = {
        "episodes": episodes,
        "eval_seed": args.eval_seed,
        "max_steps": MAX_STEPS,
        "chosen": chosen,
        "rows": rows,
    }
    header = f"{'controller':<{NAME_WIDTH}} {'observation':<22} {'steps':>7}"
    print(f"{header} {'docked [95% CI]':>17} {'to dock':>7}")
    for row in rows:
        print(line(row), flush=True)
    if not args.no_sb3:
        rows += _sb3_rows(args, out, episodes)
        report["pooled"] = aggregate(rows)
    else:  # keep the SB3 rows of the results file this run replaces
        report.update(earlier_sb3_rows(out / f"{tag}.json"))
        rows += report.pop("sb3", [])
    for row in report.get("pooled", []):
        print(line(row))
    report["seconds"] = time.perf_counter() - started
    report["provenance"] = run.record()
    write_outputs(report, out, tag)
    print(f"wrote {out / tag}.json, .txt and .png ({report['seconds']:.0f} s)")
    return 0


def earlier_sb3_rows(path: Path) -> dict:
    """What a ``--no-sb3`` run keeps of the results file at ``path``, which it replaces: its
    SB3 rows (``sb3``: the rows with a seed), their ``pooled`` rows as they were, and a note
    (``sb3_rows``) on where they came from; nothing when there is no such file or no rows."""
    if not path.exists():
        return {}
    earlier = json.loads(path.read_text())
    sb3 = [r for r in earlier["rows"] if r["seed"] is not None]
    if not sb3:
        return {}
    origin = earlier.get("sb3_rows") or f"measured with provenance {earlier.get('provenance')}"
    note = f"the SB3 rows and pooled are kept by a --no-sb3 run from the file it replaced; there: {origin}"
    if uncommitted(path):
        note += f" (read from {path.name} with uncommitted changes)"
    return {"sb3": sb3, "pooled": earlier.get("pooled", []), "sb3_rows": note}


def _sb3_rows(args, out: Path, episodes: int) -> list[dict]:
    """The SB3 runs, each a Ray task (or one after the other), its row written to OUT/sweep/
    as it finishes: the same command again skips the finished runs."""
    from sb3_baselines import train_and_evaluate

    runs = sb3_runs(args.budgets, args.algos, args.pipelines, args.seeds, episodes)
    results = run_sweep(
        runs,
        train_and_evaluate,
        out,
        args.engine,
        args.address,
        args.num_cpus,
        lambda run, row, skipped: print(line(row) + (" (finished before)" if skipped else ""), flush=True),
    )
    return [result_of(results[run["id"]]) for run in runs]


def rewrite(path: Path) -> int:
    """Recompute the pooled rows, the table and the figure of a finished run's JSON."""
    report = json.loads(path.read_text())
    if any(r["seed"] is not None for r in report["rows"]):
        report["pooled"] = aggregate(report["rows"])
    write_outputs(report, path.parent, path.stem)
    for row in [r for r in report["rows"] if r["seed"] is None] + report.get("pooled", []):
        print(line(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
