"""DiVA primes reinforcement learning: PPO and DQN with the env reward, with DiVA's shaping
added, and with DiVA's value as the only reward (no env reward), on DiVAFollow-v0.

The value model is the shipped pipeline's (``diva train`` on 11 go-ahead and 11
speed-mismatch naive runs, no reward), for the sweep's action set; its scale comes from
the same logs (``diva.rl.wrappers.ValueScale``). Rewards (``diva.rl.wrappers.DivaReward``):

* ``env``: the env's follow reward (1 a step with the leader in view);
* ``shaping``: the env reward + γ·Φ(s') − Φ(s), Φ = normalised V / (1 − γ);
* ``replace``: normalised V(s') alone: reward-free RL on DiVA's learned reward.

Each configuration trains with 5 seeds; at each checkpoint the agent runs the same 100
seeded evaluation episodes as every other table (seeds 10000.., at most 300 steps, the
env's own reward never seen by the ``replace`` agents). Curves and the table aggregate
the seeds with rliable (IQM over seeds x episodes, stratified bootstrap 95 % CI). Every
run is a Ray task (``--engine sequential`` without Ray; ``--address`` for a cluster);
results are written as runs finish and a second call resumes, skipping them.

    python benchmarks/priming.py --budgets 14080 --pipelines features      # 30 runs, 40 min on 2 cores
    python benchmarks/priming.py --budgets 140800 --algos dqn --rewards env shaping   # 10 runs, 50 min
    python benchmarks/priming.py --budgets 140800 --pipelines features  # the other 20, 107 min
    python benchmarks/priming.py --pipelines image --algos dqn             # 15 runs, about 6 min each
    python benchmarks/priming.py --pipelines image --algos ppo             # 15 runs, about 5 min each
    python benchmarks/priming.py --actions speed                           # 30 runs, about 1.5 min each
    python benchmarks/priming.py --actions speed --budgets 140800          # 30 runs, about 8 min each
    python benchmarks/priming.py --budgets 140800 --pipelines image --algos ppo --rewards replace
                                                          # 5 runs, about 57 min each (2 of them run so far)
    python benchmarks/priming.py --quick                                   # CI: < 2 min, local Ray

Sweeps into the same folder add up: the table and figure hold every finished run there.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _provenance import Provenance  # noqa: E402
from _sweep import add_sweep_arguments, run_sweep, saved  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "priming"
REWARDS = ("env", "shaping", "replace")
ALGOS = ("ppo", "dqn")
PIPELINES = ("features", "image")
EVAL_MAX_STEPS = 300
CHECKPOINT_FRACTIONS = (0.25, 0.5, 1.0)


def prepare_model(out: Path, actions: str, quick: bool) -> dict:
    """Record the naive runs, train the shipped pipeline, save the model of ``actions`` and
    its value scale; returns where they are and DiVA's own follow steps."""
    from diva.experiments.evaluation import evaluate_policies, summarise
    from diva.experiments.policies import PolicySpec
    from diva.experiments.protocol import EVAL_SEED
    from diva.experiments.recording import record_logs
    from diva.experiments.shipped import select_models
    from diva.fileio import write_json
    from diva.method.selection import SelectionGrid
    from diva.rl.wrappers import ValueScale
    from diva.sources.read import read_trajectories

    path = out / f"diva_{actions}.npz"
    runs, steps = (2, 16) if quick else (11, 128)
    with tempfile.TemporaryDirectory() as tmp:
        record_logs(tmp, runs, steps, seed=0, protocol="both")
        trajs = read_trajectories([tmp])
    grid = SelectionGrid(thresholds=(120,), Cs=(1e-6,), folds=2) if quick else SelectionGrid()
    model = select_models(trajs, grid).models[actions]
    model.save(path)
    scale = ValueScale.from_trajectories(model, trajs)
    episodes, max_steps = (3, 60) if quick else (100, EVAL_MAX_STEPS)
    spec = PolicySpec.from_model("DiVA", model)
    own = summarise(evaluate_policies([spec], episodes, EVAL_SEED, max_steps=max_steps, workers=1)["DiVA"])
    info = {"model": path.name, "scale": {"first": scale.first, "last": scale.last}, "diva": own}
    write_json(out / f"diva_{actions}.info.json", info)
    return info


def run_one(run: dict, model_file: bytes | None = None) -> dict:
    """Train one agent with checkpoints; each checkpoint evaluated on the plain env.
    ``model_file``: the bytes of the DiVA model's ``.npz``, sent to every worker (None
    when the sweep has env-reward runs only)."""
    import torch
    from sb3_baselines import _brief, evaluate_agent, make_agent, make_venv

    from diva.experiments.protocol import EVAL_SEED
    from diva.method.model import ValueModel
    from diva.rl.wrappers import DivaReward, ValueScale

    torch.set_num_threads(1)
    wrap = None
    if run["reward"] != "env":
        model = ValueModel.from_bytes(model_file, run["model"])
        scale = ValueScale(**run["scale"])
        wrap = lambda env: DivaReward(env, model, scale, run["reward"])  # noqa: E731
    venv = make_venv(run["pipeline"], run["seed"], None, "DiVAFollow-v0", run["actions"], wrap)
    agent = make_agent(run["algo"], run["pipeline"], venv, run["seed"], run["budget"])
    curve, trained, started = [], 0, time.perf_counter()
    for checkpoint in run["checkpoints"]:
        agent.learn(total_timesteps=checkpoint - trained, reset_num_timesteps=trained == 0)
        trained = checkpoint
        s = evaluate_agent(
            agent, run["pipeline"], run["episodes"], EVAL_SEED, run["max_steps"], actions=run["actions"]
        )
        curve.append({"steps": checkpoint, **_brief(s), "follow_steps": s["follow_steps"]})
    venv.close()
    return {"curve": curve, "seconds": time.perf_counter() - started}


def plan(args, model_info: dict) -> list[dict]:
    runs = []
    for budget in args.budgets:
        checkpoints = sorted({max(1, round(budget * f)) for f in CHECKPOINT_FRACTIONS})
        for pipeline in args.pipelines:
            for algo in args.algos:
                for reward in args.rewards:
                    for seed in args.seeds:
                        runs.append(
                            {
                                "id": f"{args.actions}_{pipeline}_{algo}_{reward}_{budget}_s{seed}",
                                "actions": args.actions,
                                "pipeline": pipeline,
                                "algo": algo,
                                "reward": reward,
                                "budget": budget,
                                "seed": seed,
                                "checkpoints": checkpoints,
                                "episodes": args.episodes,
                                "max_steps": args.max_steps,
                                "model": Path(model_info["model"]).name,  # in the results folder
                                "scale": model_info["scale"],
                            }
                        )
    return runs


def summarise_sweep(results: dict[str, dict]) -> list[dict]:
    """Per configuration and checkpoint: rliable's IQM of follow steps over seeds x episodes."""
    from diva.experiments.aggregate import aggregate_runs

    groups: dict[tuple, list[dict]] = {}
    for result in results.values():
        run = result["run"]
        key = (run["pipeline"], run["algo"], run["reward"], run["budget"])
        groups.setdefault(key, []).append(result)
    rows = []
    for (pipeline, algo, reward, budget), group in sorted(groups.items()):
        for k, point in enumerate(group[0]["curve"]):
            scores = np.array([g["curve"][k]["follow_steps"] for g in group], dtype=float)
            a = aggregate_runs({"x": scores})["x"]
            rows.append(
                {
                    "pipeline": pipeline,
                    "algo": algo.upper(),
                    "reward": reward,
                    "budget": budget,
                    "steps": point["steps"],
                    "seeds": len(group),
                    "iqm": a["point"],
                    "iqm_ci": (a["low"], a["high"]),
                    "seed_means": [g["curve"][k]["mean"] for g in group],
                }
            )
    return rows


def controller_iqm(diva: dict) -> dict:
    """DiVA's own controller on the agents' scale: the IQM of its episodes' follow steps,
    with a stratified bootstrap CI over the episodes (it has one run: no seeds to resample)."""
    from diva.experiments.aggregate import aggregate_runs

    a = aggregate_runs({"x": np.asarray(diva["follow_steps"], dtype=float)[:, None]})["x"]
    return {"iqm": a["point"], "iqm_ci": (a["low"], a["high"]), "mean": diva["mean"]}


def line(row: dict) -> str:
    lo, hi = row["iqm_ci"]
    means = " / ".join(f"{m:.1f}" for m in row["seed_means"])
    return (
        f"{row['algo']:<4} {row['pipeline']:<9} {row['reward']:<8} {row['steps']:>7} "
        f"IQM {row['iqm']:6.1f} [{lo:6.1f}, {hi:6.1f}]  seeds {row['seeds']}: {means}"
    )


def plot(rows: list[dict], diva_iqm: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from diva.fileio import atomic_write

    panels = sorted({(r["pipeline"], r["algo"]) for r in rows})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    colours = {"env": "tab:gray", "shaping": "tab:blue", "replace": "tab:orange"}
    budgets = sorted({r["budget"] for r in rows}, reverse=True)
    styles = dict(zip(budgets, ("-", "--", ":", "-."), strict=False))
    for ax, (pipeline, algo) in zip(axes[0], panels, strict=True):
        for reward, budget in itertools.product(REWARDS, budgets):
            key = (pipeline, algo, reward, budget)
            rs = sorted(
                (r for r in rows if (r["pipeline"], r["algo"], r["reward"], r["budget"]) == key),
                key=lambda r: r["steps"],
            )
            if not rs:
                continue
            x = [r["steps"] for r in rs]
            label = reward if len(budgets) == 1 else f"{reward}, {budget:,} run"
            ax.plot(
                x,
                [r["iqm"] for r in rs],
                marker="o",
                ls=styles.get(budget, "-"),
                color=colours[reward],
                label=label,
            )
            ax.fill_between(
                x,
                [r["iqm_ci"][0] for r in rs],
                [r["iqm_ci"][1] for r in rs],
                color=colours[reward],
                alpha=0.2,
            )
        ax.axhline(diva_iqm["iqm"], color="tab:green", ls="--", lw=1, label="DiVA's own controller")
        ax.set_xscale("log")
        ax.set_title(f"{algo} on {pipeline}", fontsize=9)
        ax.set_xlabel("env steps")
    axes[0][0].set_ylabel("follow steps (IQM, rliable 95% CI)")
    axes[0][0].legend(fontsize=7, handlelength=3.5)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
    plt.close(fig)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budgets", type=int, nargs="+", default=[14080])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--rewards", nargs="+", choices=REWARDS, default=list(REWARDS))
    parser.add_argument("--pipelines", nargs="+", choices=PIPELINES, default=["features"])
    parser.add_argument("--actions", choices=("paper", "speed"), default="paper")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--max-steps", type=int, default=EVAL_MAX_STEPS)
    add_sweep_arguments(parser)
    parser.add_argument(
        "--out", type=Path, help="results folder (default: results/priming; --quick: runs/...)"
    )
    parser.add_argument("--quick", action="store_true", help="PPO, 2 seeds, 256 steps, 3 episodes (CI)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.quick:
        args.budgets, args.seeds, args.algos, args.pipelines = [256], [0, 1], ["ppo"], ["features"]
        args.episodes, args.max_steps = 3, 60
    out = args.out or (Path("runs") / "priming_quick" if args.quick else RESULTS)
    out.mkdir(parents=True, exist_ok=True)
    run = Provenance.start()
    from diva.fileio import write_json

    info_path = out / f"diva_{args.actions}.info.json"
    import json

    model_info = (
        json.loads(info_path.read_text())
        if info_path.exists()
        else prepare_model(out, args.actions, args.quick)
    )
    print(
        f"DiVA's own controller ({args.actions} actions): {model_info['diva']['mean']:.1f} follow steps",
        flush=True,
    )
    runs = plan(args, model_info)

    def progress(run, result, skipped):
        final = result["curve"][-1]
        state = "finished before; skipped" if skipped else f"{result['seconds']:.0f} s"
        print(f"{run['id']}: {final['mean']:.1f} follow steps at {final['steps']} ({state})", flush=True)

    # the model goes to the runs by value (any node), and only to sweeps with a DiVA reward
    model_runs = [run for run in runs if run["reward"] != "env"]
    model_file = (out / model_runs[0]["model"]).read_bytes() if model_runs else None
    run_sweep(runs, run_one, out, args.engine, args.address, args.num_cpus, progress, model_file)
    every = saved(out, f"{args.actions}_")  # this sweep's runs and earlier sweeps' into ``out``
    rows = summarise_sweep(every)
    for row in rows:
        print(line(row))
    tag = f"priming_{args.actions}"
    diva_iqm = controller_iqm(model_info["diva"])
    lo, hi = diva_iqm["iqm_ci"]
    print(f"DiVA's own controller: IQM {diva_iqm['iqm']:.1f} [{lo:.1f}, {hi:.1f}] over its episodes")
    summary = {"diva": model_info["diva"], "diva_iqm": diva_iqm, "rows": rows, "runs": len(every)}
    summary["provenance"] = run.record()  # this run's; each run's own record in sweep/ has its time
    write_json(out / f"{tag}.json", summary)
    plot(rows, diva_iqm, out / f"{tag}.png")
    print(f"wrote {out / tag}.json and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
