"""stable-baselines3 agents (PPO, A2C, DQN) against DiVA on DiVAFollow-v0.

DiVA learns from 1,408 reward-free go-ahead frames. The SB3 agents get the env's
follow reward (1 when the leader is visible) with the Braitenberg leader, under two
observation pipelines:

* ``image``: the camera resized to 84 x 84 (``ResizeObservation``), a 4-frame stack
  (``VecFrameStack``), ``CnnPolicy``;
* ``features``: DiVA's own 4800 FAST counts (``diva.rl.wrappers.KeypointFeatures``),
  ``MlpPolicy``, so that both sides see the same state.

Every agent, SB3 or not, is evaluated by one code path: ``predict(obs, state,
episode_start, deterministic=True)`` on a one-env VecEnv of its pipeline, over the same
seeded episodes as DiVA's evaluation (seeds 10000.., at most 300 steps), reporting the
follow duration with a 95 % bootstrap interval and the share over 60 steps. DiVA,
NOISY-DiVA, REG-DiVA, GoAhead and Oracle go through ``SB3Adapter``. Across the seeds
of an SB3 configuration, the table and the plot give rliable's interquartile mean and
its stratified bootstrap interval (``diva.experiments.aggregate``, the rliable extra).

    python benchmarks/sb3_baselines.py --quick          # < 2 min: one small budget, one seed
    python benchmarks/sb3_baselines.py                  # budgets 1408 14080 140800, seeds 0 1 2

Every SB3 run is a Ray task (``--engine sequential`` without Ray, ``--address`` for an
existing cluster); its row is written to OUT/sweep/ as it finishes, and running the same
command again skips the finished runs (``benchmarks/_sweep.py``).

Models and large outputs go under benchmarks/results/models/ (ignored by git).
Install first: pip install torch==2.13.0 && pip install -e '.[bench]'
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _sweep, when run from elsewhere
from _provenance import Provenance  # noqa: E402
from _sweep import add_sweep_arguments, result_of, run_sweep  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
QUICK_OUT = Path("runs") / "sb3_quick"  # a smoke run never writes into the committed results
BUDGETS = (1408, 14080, 140800)
ALGOS = ("ppo", "a2c", "dqn")
PIPELINES = ("image", "features")
DQN_BUFFER = 20_000  # frames; the default 1e6 would need over 100 GB of images


def make_venv(
    pipeline: str,
    seed: int,
    max_steps: int | None = None,
    env_id: str = "DiVAFollow-v0",
    actions: str = "paper",
    wrap=None,
):
    """A one-env SB3 VecEnv of ``env_id`` (its ``actions`` set) with the pipeline's
    observation wrappers; ``wrap(env)``, when given, wraps the camera env before them."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    import diva_gym  # noqa: F401
    from diva.experiments.evaluation import TASK_ENV_KWARGS
    from diva.rl.wrappers import KeypointFeatures

    def factory():
        kwargs = {**TASK_ENV_KWARGS[env_id], "actions": actions}
        if max_steps is not None:
            kwargs["max_episode_steps"] = max_steps
        env = gym.make(env_id, **kwargs)
        if wrap is not None:
            env = wrap(env)
        if pipeline == "image":
            env = gym.wrappers.ResizeObservation(env, (84, 84))
        elif pipeline == "features":
            env = KeypointFeatures(env)
        return Monitor(env)

    venv = DummyVecEnv([factory])
    venv.seed(seed)
    if pipeline == "image":
        venv = VecFrameStack(venv, n_stack=4)
    return venv


def make_agent(algo: str, pipeline: str, venv, seed: int, budget: int):
    from stable_baselines3 import A2C, DQN, PPO

    policy = "CnnPolicy" if pipeline == "image" else "MlpPolicy"
    common = {"seed": seed, "verbose": 0, "device": "cpu"}
    if algo == "ppo":
        return PPO(policy, venv, n_steps=min(256, budget), batch_size=64, **common)
    if algo == "a2c":
        return A2C(policy, venv, **common)
    return DQN(
        policy,
        venv,
        buffer_size=min(DQN_BUFFER, budget),
        learning_starts=min(200, budget // 4),
        target_update_interval=500,
        exploration_fraction=0.3,
        **common,
    )


def evaluate_agent(
    agent,
    pipeline: str,
    episodes: int,
    seed: int,
    max_steps: int,
    adapter=None,
    env_id: str = "DiVAFollow-v0",
    actions: str = "paper",
) -> dict:
    """One path for every agent: seeded episodes, ``predict`` with deterministic actions;
    the follow summary, or for DiVADock-v0 the docking summary."""
    from diva.experiments.evaluation import EpisodeResult, summarise, summarise_docking

    venv = make_venv(pipeline, seed, max_steps, env_id, actions)
    results = []
    for i in range(episodes):
        venv.seed(seed + i)
        obs = venv.reset()
        infos = venv.reset_infos if hasattr(venv, "reset_infos") else venv.venv.reset_infos
        if adapter is not None:
            adapter.observe_info(infos[0])
        state, start, steps = None, np.array([True]), 0
        while True:
            action, state = agent.predict(obs, state=state, episode_start=start, deterministic=True)
            obs, _rewards, dones, infos = venv.step(np.asarray(action).reshape(1))
            steps += 1
            start = dones
            if adapter is not None:
                adapter.observe_info(infos[0])
            if dones[0]:
                info = infos[0]
                results.append(
                    EpisodeResult(
                        seed + i,
                        int(info.get("follow_steps", 0)),
                        steps,
                        bool(info.get("TimeLimit.truncated", False)),
                        bool(info.get("docked", False)),
                    )
                )
                break
    venv.close()
    return summarise_docking(results) if env_id == "DiVADock-v0" else summarise(results)


def diva_agents(quick: bool):
    """DiVA, NOISY-DiVA, REG-DiVA (trained on 11 x 128 go-ahead frames), GoAhead, Oracle."""
    from diva.experiments.policies import PolicySpec, SB3Adapter
    from diva.experiments.recording import irrelevant_views, record_go_ahead
    from diva.experiments.training import add_noise, train

    k, t = (4, 64) if quick else (11, 128)
    start = time.perf_counter()
    trajs = [record_go_ahead(i, t) for i in range(k)]
    record_time = time.perf_counter() - start  # each DiVA row: recording its logs, then its own fit
    rows = []
    for name, method in (("DiVA", "diva"), ("NOISY-DiVA", "diva"), ("REG-DiVA", "reg")):
        start = time.perf_counter()
        data = add_noise(trajs, irrelevant_views(10 * k, seed=777)) if name == "NOISY-DiVA" else trajs
        trained = train(data, method)
        fit_time = time.perf_counter() - start
        rows.append((name, PolicySpec.from_model(name, trained.model), k * t, record_time + fit_time))
    rows += [
        ("GoAhead", PolicySpec("GoAhead", "go_ahead"), 0, 0.0),
        ("Oracle", PolicySpec("Oracle", "oracle"), 0, 0.0),
    ]
    for name, spec, data_steps, seconds in rows:
        yield name, SB3Adapter(spec.build()), data_steps, seconds


def train_and_evaluate(run: dict) -> dict:
    """One SB3 run of a sweep: train, evaluate; returns its table row, with the trained
    agent as ``files`` (``models/NAME.zip`` -> its bytes, for the sweep's driver to write).

    ``run``: algo, pipeline, budget, seed, episodes, max_steps (evaluation); optionally
    env_id (DiVAFollow-v0 by default; DiVADock-v0 gives the docking summary, every episode
    kept) and train_max_steps (the training env's time limit)."""
    import torch

    from diva.experiments.protocol import EVAL_SEED

    torch.set_num_threads(1)
    algo, pipeline, budget, seed = run["algo"], run["pipeline"], run["budget"], run["seed"]
    env_id = run.get("env_id", "DiVAFollow-v0")
    venv = make_venv(pipeline, seed, run.get("train_max_steps"), env_id)
    agent = make_agent(algo, pipeline, venv, seed, budget)
    start = time.perf_counter()
    agent.learn(total_timesteps=budget)
    train_s = time.perf_counter() - start
    prefix = "" if env_id == "DiVAFollow-v0" else "dock_"
    saved_agent = io.BytesIO()
    agent.save(saved_agent)
    venv.close()
    s = evaluate_agent(agent, pipeline, run["episodes"], EVAL_SEED, run["max_steps"], env_id=env_id)
    return {
        "method": algo.upper(),
        "observation": pipeline,
        "env_steps": budget,
        "reward": True,
        "seed": seed,
        **(_brief(s) if env_id == "DiVAFollow-v0" else s),
        "train_s": train_s,
        "files": {f"models/{prefix}{algo}_{pipeline}_{budget}_{seed}.zip": saved_agent.getvalue()},
    }


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="one small budget, one seed, few episodes (< 2 min)"
    )
    parser.add_argument("--budgets", type=int, nargs="+", default=list(BUDGETS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--pipelines", nargs="+", choices=PIPELINES, default=list(PIPELINES))
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--max-steps", type=int, default=300)
    parser.add_argument(
        "--out",
        type=Path,
        help=f"results folder (default: {RESULTS.name}/; with --quick: {QUICK_OUT}/, untracked)",
    )
    parser.add_argument("--tag", default="", help="suffix of the result files")
    parser.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the DiVA / GoAhead / Oracle rows (when another run has them)",
    )
    parser.add_argument(
        "--merge", type=Path, nargs="+", help="combine earlier runs' JSON files into one table"
    )
    add_sweep_arguments(parser)
    return parser


def main() -> None:
    args = _parser().parse_args()
    if args.out is None:
        args.out = QUICK_OUT if args.quick else RESULTS
    if args.merge:
        reports = [json.loads(p.read_text()) for p in args.merge]
        merged = {**reports[0], "rows": [row for r in reports for row in r["rows"]]}
        merged["notes"] = coverage_notes(merged["rows"])
        write_report(merged, args.out, args.tag or "merged")
        return
    try:
        import stable_baselines3  # noqa: F401
        import torch
    except ImportError:
        sys.exit(
            "sb3_baselines: needs the bench extra: pip install torch==2.13.0 && pip install -e '.[bench]'"
        )
    torch.set_num_threads(1)
    if args.quick:
        args.budgets, args.seeds, args.episodes, args.max_steps = [256], [0], 2, 40
    from diva.experiments.protocol import EVAL_SEED

    args.out.mkdir(parents=True, exist_ok=True)
    run = Provenance.start()
    notes = []
    if len(args.seeds) < 3:
        notes.append(
            f"only {len(args.seeds)} seed(s) per SB3 configuration at budget(s) "
            f"{', '.join(map(str, args.budgets))} (asked: at least 3)"
        )
    tag = args.tag or ("quick" if args.quick else "full")
    report = {"episodes": args.episodes, "max_steps": args.max_steps, "eval_seed": EVAL_SEED}
    report.update(notes=notes, rows=[])
    if not args.no_reference:
        _reference_rows(args, report, tag)
    report["rows"] += _sweep_rows(args, tag)
    report["provenance"] = run.record()
    write_report(report, args.out, tag)
    for n in notes:
        print("note:", n)
    print(f"wrote {args.out / f'sb3_baselines_{tag}.md'} and the plot")


def _reference_rows(args, report: dict, tag: str) -> None:
    """The DiVA, GoAhead and Oracle rows, each saved in the report as it is measured."""
    from diva.experiments.protocol import EVAL_SEED

    for name, adapter, data_steps, train_time in diva_agents(args.quick):
        s = evaluate_agent(adapter, "camera", args.episodes, EVAL_SEED, args.max_steps, adapter=adapter)
        row = {
            "method": name,
            "observation": "camera (FAST counts)" if data_steps else "camera / ground truth",
            "env_steps": data_steps,
            "reward": False,
            "seed": None,
            **_brief(s),
            "train_s": train_time,
        }
        report["rows"].append(row)
        print(_line(row), flush=True)
        _save_rows(report, args.out, tag)


def _sweep_rows(args, tag: str) -> list[dict]:
    """The SB3 runs: each a Ray task (or one after the other), its row written as it
    finishes, so a sweep cut short keeps what it measured and running it again skips the
    finished runs."""
    runs = [
        {
            "id": f"{tag}_{algo}_{pipeline}_{budget}_s{seed}",
            "algo": algo,
            "pipeline": pipeline,
            "budget": budget,
            "seed": seed,
            "episodes": args.episodes,
            "max_steps": args.max_steps,
        }
        for budget in args.budgets
        for algo in args.algos
        for pipeline in args.pipelines
        for seed in args.seeds
    ]
    results = run_sweep(
        runs,
        train_and_evaluate,
        args.out,
        args.engine,
        args.address,
        args.num_cpus,
        lambda run, row, skipped: print(_line(row) + (" (finished before)" if skipped else ""), flush=True),
    )
    return [result_of(results[run["id"]]) for run in runs]


def coverage_notes(rows: list[dict]) -> list[str]:
    """What the rows cover, against the full plan (every algorithm and pipeline, 3 seeds)."""
    notes = []
    sb3 = [r for r in rows if r["reward"]]
    for budget in sorted({r["env_steps"] for r in sb3} | set(BUDGETS)):
        for algo in ALGOS:
            for pipeline in PIPELINES:
                seeds = {
                    r["seed"]
                    for r in sb3
                    if (r["method"], r["observation"], r["env_steps"]) == (algo.upper(), pipeline, budget)
                }
                if len(seeds) < 3:
                    notes.append(
                        f"{algo.upper()} {pipeline} at {budget:,} steps: "
                        f"{len(seeds) or 'no'} seed(s) (asked: at least 3; "
                        "the others were not run, for this machine's time)"
                    )
    return notes


def _save_rows(report: dict, out: Path, tag: str) -> None:
    _atomic_write(out / f"sb3_baselines_{tag}.json", json.dumps(report, indent=2))


def write_report(report: dict, out: Path, tag: str) -> None:
    """The JSON, the Markdown table and the plot of a run."""
    _atomic_write(out / f"sb3_baselines_{tag}.json", json.dumps(report, indent=2))
    _atomic_write(out / f"sb3_baselines_{tag}.md", markdown_table(report))
    plot(report, out / f"sb3_follow_vs_steps_{tag}.png")


def _brief(s: dict) -> dict:
    return {
        "mean": s["mean"],
        "mean_ci": s["mean_ci"],
        "share_over_60": s["share_over_60"],
        "episodes": s["episodes"],
    }


def _line(r: dict) -> str:
    lo, hi = r["mean_ci"]
    return (
        f"{r['method']:<11} {r['observation']:<22} steps {r['env_steps']:>7} reward {str(r['reward']):<5} "
        f"seed {str(r['seed']):<4} follow {r['mean']:6.1f} [{lo:.1f}, {hi:.1f}] "
        f">60 {100 * r['share_over_60']:3.0f}%  train {r['train_s']:.0f} s"
    )


def seed_aggregates(rows: list[dict]) -> dict[tuple, dict]:
    """rliable's IQM over seeds of each SB3 configuration's mean follow steps, with its 95 %
    stratified bootstrap interval: {(method, observation, env steps): aggregate}."""
    from diva.experiments.aggregate import aggregate_runs

    groups: dict[tuple, list[float]] = {}
    for r in rows:
        if r["seed"] is not None:
            groups.setdefault((r["method"], r["observation"], r["env_steps"]), []).append(r["mean"])
    return aggregate_runs({k: v for k, v in groups.items() if len(v) > 1})


def markdown_table(report: dict) -> str:
    """One row per method, observation and budget. A single run shows its 95 % bootstrap
    interval over episodes; several seeds show rliable's IQM over seeds of their means with
    its 95 % stratified bootstrap interval, and each seed's mean (their own intervals are
    in the JSON)."""
    lines = [
        "| method | observation | env steps of data | reward | follow steps | % over 60 | "
        "training time (s) | seeds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    groups: dict[tuple, list[dict]] = {}
    for r in report["rows"]:
        groups.setdefault((r["method"], r["observation"], r["env_steps"], r["reward"]), []).append(r)
    aggregates = seed_aggregates(report["rows"])
    for (method, obs, steps, reward), rs in sorted(groups.items(), key=lambda kv: (kv[0][3], kv[0][2])):
        if len(rs) == 1:
            lo, hi = rs[0]["mean_ci"]
            spread = f"mean {rs[0]['mean']:.1f} (95% CI {lo:.1f}-{hi:.1f})"
        else:
            a = aggregates[(method, obs, steps)]
            per_seed = " / ".join(f"{r['mean']:.1f}" for r in rs)
            spread = f"IQM {a['point']:.1f} (95% CI {a['low']:.1f}-{a['high']:.1f}; seeds: {per_seed})"
        over = 100 * np.mean([r["share_over_60"] for r in rs])
        t = np.mean([r["train_s"] for r in rs])
        seeds = len(rs) if rs[0]["seed"] is not None else "-"
        answer = "yes" if reward else "no"
        lines.append(
            f"| {method} | {obs} | {steps:,} | {answer} | {spread} | {over:.0f} | {t:.0f} | {seeds} |"
        )
    lines.append("")
    lines.append(
        f"{report['episodes']} seeded evaluation episodes per agent (seeds {report['eval_seed']}.., "
        f"at most {report['max_steps']} steps). DiVA's training time includes recording its 1,408 frames. "
        "Across seeds: rliable's interquartile mean of the seeds' mean follow steps and its stratified "
        "bootstrap interval (with 3 seeds the IQM is their mean, and the interval spans the seeds)."
    )
    lines += [f"Note: {n}." for n in report["notes"]]
    return "\n".join(lines) + "\n"


def plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    sb3 = [r for r in report["rows"] if r["reward"]]
    aggregates = seed_aggregates(sb3)
    for (algo, obs), marker in zip(
        sorted({(r["method"], r["observation"]) for r in sb3}), "osd^v<>", strict=False
    ):
        rs = [r for r in sb3 if (r["method"], r["observation"]) == (algo, obs)]
        budgets = sorted({r["env_steps"] for r in rs})
        points = [aggregates.get((algo, obs, b)) for b in budgets]
        iqm = [
            p["point"] if p else np.mean([r["mean"] for r in rs if r["env_steps"] == b])
            for p, b in zip(points, budgets, strict=True)
        ]
        low = [p["low"] if p else m for p, m in zip(points, iqm, strict=True)]
        high = [p["high"] if p else m for p, m in zip(points, iqm, strict=True)]
        yerr = [np.subtract(iqm, low), np.subtract(high, iqm)]
        ax.errorbar(budgets, iqm, yerr=yerr, marker=marker, capsize=3, label=f"{algo} ({obs})")
    references = {
        "DiVA": ("tab:blue", ":", "DiVA, the paper's pipeline (no reward)"),
        "GoAhead": ("tab:gray", "--", "GoAhead (no reward)"),
        "Oracle": ("tab:green", "--", "Oracle (privileged: reads the ground truth)"),
    }
    for r in report["rows"]:
        if r["method"] in references:
            colour, style, label = references[r["method"]]
            ax.axhline(r["mean"], color=colour, ls=style, lw=1, label=label)
    for actions, mean in shipped_diva().items():
        style = "-" if actions == "speed" else "-."
        ax.axhline(
            mean, color="tab:blue", ls=style, lw=1.5, label=f"DiVA, shipped ({actions} actions, no reward)"
        )
    ax.set_xscale("log")
    ax.set_xlabel("environment steps of training data")
    ax.set_ylabel("follow steps (IQM over seeds, rliable 95% CI)")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title("SB3 agents on DiVAFollow-v0 against DiVA")
    fig.tight_layout()
    from diva.fileio import atomic_write

    atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
    plt.close(fig)


def shipped_diva() -> dict[str, float]:
    """The shipped pipeline's mean follow steps on each action set, on the same evaluation
    episodes, from docs/results/results.json (``diva evaluate``); {} where it is absent."""
    path = Path(__file__).resolve().parents[1] / "docs" / "results" / "results.json"
    if not path.exists():
        return {}
    from diva.experiments.paper import SELECTED_LABELS

    evaluation = json.loads(path.read_text())["evaluation"]
    return {a: evaluation[name]["mean"] for a, name in SELECTED_LABELS.items() if name in evaluation}


def _atomic_write(path: Path, text: str) -> None:
    from diva.fileio import atomic_write

    atomic_write(path, lambda f: f.write(text.encode()))


if __name__ == "__main__":
    main()
