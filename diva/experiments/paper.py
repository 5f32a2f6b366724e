"""The whole paper experiment (§4.4-4.5) in the simulated lab.

record 11 go-ahead logs -> train DiVA, NOISY-DiVA, REG-DiVA (regularisation chosen by
leave-one-trajectory-out Kendall tau) -> leave-one-out value curves and policies ->
weight maps -> seeded Braitenberg episodes for every controller, the controller
modes and margins, and the block sizes -> results.json, figures, a summary table.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from diva.controller import DEFAULT_MARGIN, DEFAULT_MODE
from diva.experiments import figures
from diva.experiments.evaluation import EVAL_MAX_STEPS, EVAL_SEED, evaluate_policies, summarise
from diva.experiments.policies import PolicySpec
from diva.experiments.recording import irrelevant_views, record_logs
from diva.experiments.training import add_noise, leave_one_out, train, weight_regions
from diva.features import KeypointGrid
from diva.fileio import write_json
from diva.logs import read_trajectories


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of the paper experiment; the defaults are the paper's (§4.4) where it gives them.

    trajectories, steps: go-ahead training logs (11 x 128).
    noisy_frames: irrelevant frames put before each trajectory for NOISY-DiVA.
    episodes: seeded Braitenberg evaluation episodes per controller (seeds from eval_seed).
    max_steps: an evaluation episode's cap (the paper's leader ran "a couple of hundred steps").
    variants: (mode, margin) pairs of DiVA to compare; the paper's is ("delayed", 0.0).
    blocks: block sizes d of the sweep, with sweep_episodes each.
    """

    trajectories: int = 11
    steps: int = 128
    record_seed: int = 0
    layout: str = "lab"
    noisy_frames: int = 10
    episodes: int = 100
    eval_seed: int = EVAL_SEED
    max_steps: int = EVAL_MAX_STEPS
    variants: tuple[tuple[str, float], ...] = (
        ("delayed", 0.0),
        ("forward", 0.0),
        ("forward", 0.05),
        ("forward", 0.1),
    )
    blocks: tuple[int, ...] = (1, 2, 4, 16)
    sweep_episodes: int = 50
    workers: int = 2
    detector: str = "fast"

    def __post_init__(self) -> None:
        for name in ("trajectories", "steps", "episodes", "max_steps", "workers"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"ExperimentConfig.{name} must be an integer >= 1, got {value!r}")
        if self.trajectories < 2:
            raise ValueError("ExperimentConfig.trajectories must be >= 2 (leave-one-out needs two)")
        if self.steps < 2:
            raise ValueError("ExperimentConfig.steps must be >= 2")
        for name in ("noisy_frames", "sweep_episodes"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"ExperimentConfig.{name} must be an integer >= 0")
        for mode, margin in self.variants:
            if mode not in ("delayed", "forward") or not margin >= 0:
                raise ValueError(f"ExperimentConfig.variants: bad (mode, margin) {(mode, margin)!r}")


def _bar(total: int, desc: str, quiet: bool):
    return tqdm(total=total, desc=desc, unit="ep" if "episode" in desc else "it", disable=quiet, leave=False)


def run_experiment(
    out_dir: str | Path,
    config: ExperimentConfig | None = None,
    logs: str | Path | None = None,
    quiet: bool = False,
) -> dict:
    """Run everything and write ``out_dir/results.json`` and ``out_dir/figures/*.png``."""
    config = config or ExperimentConfig()
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    timings: dict[str, float] = {}

    # 1. the go-ahead logs
    t0 = time.perf_counter()
    if logs is None:
        logs = out / "logs"
        with _bar(config.trajectories, "recording go-ahead logs", quiet) as bar:
            record_logs(
                logs, config.trajectories, config.steps, config.record_seed, config.layout, bar.update
            )
    trajs = read_trajectories([logs])
    irrelevant = (
        irrelevant_views(
            config.noisy_frames * len(trajs), seed=config.record_seed + 777, layout=config.layout
        )
        if config.noisy_frames
        else None
    )
    timings["record"] = time.perf_counter() - t0

    # 2. the three value models
    t0 = time.perf_counter()
    features = KeypointGrid(detector=config.detector, block=4)
    noisy_trajs = add_noise(trajs, irrelevant) if irrelevant is not None else trajs
    runs = (("diva", "diva", trajs), ("noisy", "diva", noisy_trajs), ("reg", "reg", trajs))
    trained = {}
    with _bar(3, "training DiVA, NOISY-DiVA, REG-DiVA", quiet) as bar:
        for name, method, data in runs:
            trained[name] = train(data, method, features)
            trained[name].model.save(
                out / "models" / f"{name}.npz",
                notes={"method": name, "source": trajs[0].meta.get("source", "real")},
            )
            bar.update(1)
    timings["train"] = time.perf_counter() - t0

    # 3. leave-one-out analysis (Fig. 4, 5)
    t0 = time.perf_counter()
    loo = {}
    with _bar(3, "leave-one-out analysis", quiet) as bar:
        for name, method, data in runs:
            loo[name] = leave_one_out(data, method, trained[name].value, features, eval_trajectories=trajs)
            bar.update(1)
    timings["leave_one_out"] = time.perf_counter() - t0

    # 4. online evaluation
    t0 = time.perf_counter()
    labels = {"diva": "DiVA", "noisy": "NOISY-DiVA", "reg": "REG-DiVA"}
    specs = [PolicySpec.from_model(labels[n], trained[n].model, DEFAULT_MODE, DEFAULT_MARGIN) for n in labels]
    specs += [
        PolicySpec("GoAhead", "go_ahead"),
        PolicySpec("Random", "random", seed=1),
        PolicySpec("Oracle", "oracle"),
    ]
    variant_names = {}
    for mode, margin in config.variants:
        name = f"DiVA {mode} margin={margin:g}"
        variant_names[name] = (mode, margin)
        if (mode, margin) != (DEFAULT_MODE, DEFAULT_MARGIN):
            specs.append(PolicySpec.from_model(name, trained["diva"].model, mode, margin))
    sweep_models = {}
    for block in config.blocks:
        if block == 4:
            continue
        sweep_models[block] = train(trajs, "diva", KeypointGrid(detector=config.detector, block=block))
    block_specs = [
        PolicySpec.from_model(f"DiVA d={b}", sweep_models[b].model, DEFAULT_MODE, DEFAULT_MARGIN)
        for b in sweep_models
    ]
    if not config.sweep_episodes:
        block_specs = []
    counts = [config.episodes] * len(specs) + [config.sweep_episodes] * len(block_specs)
    with _bar(sum(counts), "evaluation episodes", quiet) as bar:
        results = evaluate_policies(
            specs + block_specs,
            counts,
            config.eval_seed,
            max_steps=config.max_steps,
            workers=config.workers,
            progress=bar.update,
        )
    summary = {name: summarise(res) for name, res in results.items()}
    for name, (mode, margin) in variant_names.items():
        if (mode, margin) == (DEFAULT_MODE, DEFAULT_MARGIN):
            summary[name] = summary["DiVA"]
    timings["evaluate"] = time.perf_counter() - t0

    # 5. block-size sweep, offline part
    t0 = time.perf_counter()
    block_rows = {}
    for block in config.blocks:
        model = trained["diva"] if block == 4 else sweep_models[block]
        res = (
            loo["diva"]
            if block == 4
            else leave_one_out(trajs, "diva", model.value, model.model.features, modes=(DEFAULT_MODE,))
        )
        online = summary["DiVA"] if block == 4 else summary.get(f"DiVA d={block}")
        block_rows[str(block)] = {
            "C": model.value,
            "mean_tau": float(np.mean(res["tau"])),
            "accuracy": _mean(res["accuracy"][DEFAULT_MODE]),
            "mean_follow": online["mean"] if online else None,
            "mean_follow_ci": online["mean_ci"] if online else None,
            "episodes": online["episodes"] if online else 0,
        }
    timings["block_sweep"] = time.perf_counter() - t0

    # 6. figures
    follow = {
        name: summary[name]["follow_steps"]
        for name in ("DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Oracle")
    }
    fig_paths = {
        "fig3": figures.fig3_histogram(
            follow, out / "figures" / "fig3_follow_histogram.png", config.max_steps
        ),
        "fig4": figures.fig4_values(loo, out / "figures" / "fig4_loo_values.png"),
        "fig5": figures.fig5_policy(loo, out / "figures" / "fig5_loo_policy.png", DEFAULT_MODE),
        "fig6": figures.fig6_weights(
            {n: trained[n].model.weight_grid for n in trained}, out / "figures" / "fig6_weights.png"
        ),
    }

    oracle_mean = summary["Oracle"]["mean"]
    results_json = {
        "config": asdict(config),
        "shipped_controller": {"mode": DEFAULT_MODE, "margin": DEFAULT_MARGIN},
        "models": {
            n: {
                "param": t.param,
                "value": t.value,
                "selection": None
                if t.selection is None
                else {"values": list(t.selection.values), "mean_tau": list(t.selection.mean_tau)},
            }
            for n, t in trained.items()
        },
        "evaluation": summary,
        "diva_share_of_oracle": summary["DiVA"]["mean"] / oracle_mean if oracle_mean else None,
        "variants": {name: _brief(summary[name]) for name in variant_names},
        "leave_one_out": {
            n: {
                "tau": r["tau"],
                "mean_tau": float(np.mean(r["tau"])),
                "accuracy": {m: _mean(a) for m, a in r["accuracy"].items()},
                "always_ahead_accuracy": _mean(r["ahead_accuracy"]),
            }
            for n, r in loo.items()
        },
        "weights": {n: weight_regions(t.model.weight_grid) for n, t in trained.items()},
        "blocks": block_rows,
        "figures": {k: str(v.relative_to(out)) for k, v in fig_paths.items()},
        "timings_s": {**timings, "total": time.perf_counter() - started},
    }
    write_json(out / "results.json", results_json)
    return results_json


def _mean(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _brief(s: dict) -> dict:
    return {k: s[k] for k in ("mean", "mean_ci", "median", "median_ci", "share_over_60", "episodes")}


def summary_table(results: dict) -> str:
    """A plain-text table of the evaluation, with the paper's claims beside it."""
    ev = results["evaluation"]
    lines = [f"{'controller':<28} {'mean':>6} {'95% CI':>15} {'median':>7} {'>60':>6} {'episodes':>8}"]
    order = ["DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Random", "Oracle"]
    order += [n for n in results["variants"] if n not in order]
    order += [n for n in ev if n.startswith("DiVA d=")]
    for name in order:
        s = ev.get(name) or results["variants"].get(name)
        if s is None:
            continue
        lo, hi = s["mean_ci"]
        lines.append(
            f"{name:<28} {s['mean']:6.1f} {f'[{lo:.1f}, {hi:.1f}]':>15} {s['median']:7.1f} "
            f"{100 * s['share_over_60']:5.0f}% {s['episodes']:>8}"
        )
    share = results["diva_share_of_oracle"]
    loo = results["leave_one_out"]
    lines.append("")
    lines.append(f"DiVA mean follow = {100 * share:.0f}% of the Oracle's" if share else "")
    lines.append("leave-one-out (held-out Kendall tau of V vs -t; policy accuracy on visible frames):")
    for n, label in (("diva", "DiVA"), ("noisy", "NOISY-DiVA"), ("reg", "REG-DiVA")):
        acc = ", ".join(f"{m} {a:.2f}" for m, a in loo[n]["accuracy"].items() if a is not None)
        lines.append(
            f"  {label:<11} tau {loo[n]['mean_tau']:.2f}; accuracy {acc}; "
            f"always-AHEAD {loo[n]['always_ahead_accuracy']:.2f}"
        )
    w = results["weights"]["diva"]
    lines.append(
        f"DiVA |w| in the upper-central region: {100 * w['upper_central_share']:.0f}% of the mass on "
        f"{100 * w['upper_central_area']:.0f}% of the image "
        f"(density x{w['upper_central_density_ratio']:.1f}); "
        f"lower third {100 * w['lower_third_share']:.0f}%"
    )
    lines.append(
        "block size d: "
        + "; ".join(
            f"d={d}: tau {r['mean_tau']:.2f}, acc {r['accuracy']:.2f}"
            + (f", mean follow {r['mean_follow']:.1f}" if r["mean_follow"] is not None else "")
            for d, r in results["blocks"].items()
        )
    )
    return "\n".join(lines)
