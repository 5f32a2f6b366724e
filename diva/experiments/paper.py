"""The whole experiment in the simulated lab: the paper (§4.4-4.5) and the shipped pipeline.

record 11 go-ahead and 11 speed-mismatch logs ->
the paper's pipeline on the go-ahead logs: train DiVA, NOISY-DiVA, REG-DiVA (regularisation
chosen by leave-one-trajectory-out Kendall tau), leave-one-out value curves and policies,
weight maps ->
the shipped pipeline on all logs: every setting chosen by held-out displacement accuracy,
the best model of each action set, iterative DiVA (§5) ->
seeded Braitenberg episodes for every controller and both Oracles, the controller modes
and margins, the block sizes; the headline controllers again on held-out seeds ->
results.json, models, figures, a summary table.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from arena.actions import ACTION_SETS, DEFAULT_ACTION_SET
from diva.experiments import figures
from diva.experiments.evaluation import EpisodeRunner, bootstrap_ci, summarise
from diva.experiments.policies import PolicySpec
from diva.experiments.protocol import EVAL_MAX_STEPS, EVAL_SEED, HELD_OUT_SEED
from diva.experiments.provenance import Provenance
from diva.experiments.recording import irrelevant_views, protocol_of, record_logs
from diva.experiments.shipped import ShippedModels, iterate, select_models
from diva.experiments.training import add_noise, leave_one_out, train, weight_regions
from diva.fileio import write_json
from diva.method.features import KeypointGrid
from diva.method.selection import SelectionGrid
from diva.method.settings import DEFAULT_MARGIN, DEFAULT_MODE
from diva.sources.read import read_trajectories
from diva.sources.trajectory import LogError


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of the whole experiment; the defaults are the paper's (§4.4) where it gives them.

    trajectories, steps: naive training runs per protocol (11 x 128).
    protocol: the naive runs recorded: "both" (go-ahead and speed-mismatch), "go_ahead".
        The paper's pipeline trains on the go-ahead runs only; the shipped one on all.
    noisy_frames: irrelevant frames put before each trajectory for NOISY-DiVA.
    episodes: seeded Braitenberg evaluation episodes per controller (seeds from eval_seed).
    held_out_episodes: the headline controllers again on seeds from held_out_seed, on which
        no choice was made (0: skip).
    max_steps: an evaluation episode's cap (the paper's leader ran "a couple of hundred steps").
    variants: (mode, margin) pairs of the paper's DiVA to compare; the paper's is ("delayed", 0.0).
    blocks: block sizes d of the paper pipeline's sweep, with sweep_episodes each.
    iterate_runs: closed-loop runs of the shipped model added for iterative DiVA (0: skip).
    selection: the shipped pipeline's selection grid.
    """

    trajectories: int = 11
    steps: int = 128
    record_seed: int = 0
    layout: str = "lab"
    protocol: str = "both"
    noisy_frames: int = 10
    episodes: int = 100
    eval_seed: int = EVAL_SEED
    held_out_episodes: int = 100
    held_out_seed: int = HELD_OUT_SEED
    max_steps: int = EVAL_MAX_STEPS
    variants: tuple[tuple[str, float], ...] = (
        ("delayed", 0.0),
        ("forward", 0.0),
        ("forward", 0.05),
        ("forward", 0.1),
    )
    blocks: tuple[int, ...] = (1, 2, 4, 16)
    sweep_episodes: int = 50
    iterate_runs: int = 11
    workers: int = 2
    detector: str = "fast"
    selection: SelectionGrid = field(default_factory=SelectionGrid)

    def __post_init__(self) -> None:
        for name in ("trajectories", "steps", "episodes", "max_steps", "workers"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"ExperimentConfig.{name} must be an integer >= 1, got {value!r}")
        if self.trajectories < 2:
            raise ValueError("ExperimentConfig.trajectories must be >= 2 (leave-one-out needs two)")
        if self.steps < 2:
            raise ValueError("ExperimentConfig.steps must be >= 2")
        for name in ("noisy_frames", "sweep_episodes", "held_out_episodes", "iterate_runs"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"ExperimentConfig.{name} must be an integer >= 0")
        for mode, margin in self.variants:
            if mode not in ("delayed", "forward") or not margin >= 0:
                raise ValueError(f"ExperimentConfig.variants: bad (mode, margin) {(mode, margin)!r}")
        if self.protocol not in ("both", "go_ahead"):
            raise ValueError(f"ExperimentConfig.protocol must be 'both' or 'go_ahead', got {self.protocol!r}")
        if not isinstance(self.selection, SelectionGrid):
            raise ValueError("ExperimentConfig.selection must be a SelectionGrid")

    @property
    def noisy_seed(self) -> int:
        """The seed of NOISY-DiVA's irrelevant frames: ``record_seed`` + 777, apart from the
        naive runs' own seeds (``benchmarks/paper_margins.py`` draws the same frames)."""
        return self.record_seed + 777


PAPER_LABELS = {"diva": "DiVA", "noisy": "NOISY-DiVA", "reg": "REG-DiVA"}
SELECTED_LABELS = {a: f"DiVA-sel ({a} actions)" for a in ACTION_SETS}
ORACLE_LABELS = {a: "Oracle" if a == DEFAULT_ACTION_SET else f"Oracle ({a} actions)" for a in ACTION_SETS}
ITERATIVE_LABEL = "Iterative DiVA-sel"


def _bar(total: int, desc: str, quiet: bool):
    return tqdm(total=total, desc=desc, unit="ep" if "episode" in desc else "it", disable=quiet, leave=False)


class _Timer:
    """``with timer("name"):`` adds the block's wall time to ``timer.seconds["name"]``."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.started = time.perf_counter()

    @contextmanager
    def __call__(self, name: str):
        t0 = time.perf_counter()
        yield
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


def run_experiment(
    out_dir: str | Path,
    config: ExperimentConfig | None = None,
    logs: str | Path | None = None,
    quiet: bool = False,
) -> dict:
    """Run everything and write ``out_dir/results.json``, ``out_dir/models`` and
    ``out_dir/figures/*.png``; returns the results."""
    config = config or ExperimentConfig()
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "models").mkdir(parents=True, exist_ok=True)
    timer = _Timer()
    run = Provenance.start()
    with EpisodeRunner(config.workers) as runner:
        # the baselines need no training: they run in the pool while this process trains
        baselines = _submit(runner, config, _baseline_specs())
        learned = _learn(out, config, logs, quiet, timer)
        with timer("evaluate"):  # what the baselines did not finish during training is waited for here
            specs, counts, variant_names, sweep_models = _learned_specs(config, learned)
            submitted = _submit(runner, config, list(zip(specs, counts, strict=True)))
            summary, held_out = _collect(runner, [baselines, submitted], quiet)
            for name, setting in variant_names.items():
                if setting == (DEFAULT_MODE, DEFAULT_MARGIN):
                    summary[name] = summary["DiVA"]
    trained, shipped, iterative, loo = learned.trained, learned.shipped, learned.iterative, learned.loo
    with timer("block_sweep"):
        block_rows = _block_rows(config, trained, sweep_models, loo, summary, learned.paper_trajs)
    fig_paths = _figures(out, config, summary, loo, trained, shipped)
    results = {
        "config": asdict(config),
        "shipped_controller": {"mode": DEFAULT_MODE, "margin": DEFAULT_MARGIN},
        "models": _model_rows(trained),
        "evaluation": summary,
        "diva_share_of_oracle": _share(summary, "DiVA", ORACLE_LABELS["paper"]),
        "variants": {name: _brief(summary[name]) for name in variant_names},
        "leave_one_out": _loo_rows(loo),
        "weights": {n: weight_regions(t.model.weight_grid) for n, t in trained.items()},
        "blocks": block_rows,
        "selected": _selected_rows(shipped, iterative, summary, held_out, learned.trajs),
        "held_out": {"seed": config.held_out_seed, "evaluation": held_out},
        "figures": {k: str(v.relative_to(out)) for k, v in fig_paths.items()},
        "timings_s": {**timer.seconds, "total": time.perf_counter() - timer.started},
        "provenance": run.record(),
    }
    write_json(out / "results.json", results)
    return results


@dataclass(frozen=True)
class _Learned:
    """What the experiment learns from the naive logs, before it evaluates."""

    trajs: list
    paper_trajs: list
    trained: dict
    loo: dict
    shipped: ShippedModels
    iterative: tuple | None


def _learn(out: Path, config: ExperimentConfig, logs, quiet: bool, timer: _Timer) -> _Learned:
    """Record (or read) the naive logs, train the paper's models and their leave-one-out,
    select the shipped models and, if asked, iterate on their closed-loop runs."""
    with timer("record"):
        trajs = _naive_logs(out, config, logs, quiet)
        paper_trajs = [t for t in trajs if protocol_of(t) == "go_ahead"]
        if len(paper_trajs) < 2:
            raise LogError(f"{logs or out / 'logs'}: the paper's pipeline needs two go-ahead runs or more")
    with timer("train"):
        trained, runs = _paper_models(paper_trajs, config, out, quiet)
    with timer("leave_one_out"):
        loo = _paper_leave_one_out(runs, trained, paper_trajs, quiet)
    with timer("select"):
        with _bar(len(config.selection.thresholds), "selection from the logs", quiet) as bar:
            shipped = select_models(trajs, config.selection, bar.update)
        _save_selected(shipped, out, trajs)
    with timer("iterate"):
        iterative = (
            iterate(trajs, shipped, config.iterate_runs, config.steps, config.layout)
            if config.iterate_runs
            else None
        )
    return _Learned(trajs, paper_trajs, trained, loo, shipped, iterative)


# the controllers run again on the held-out seeds
_HEADLINE = ("DiVA", *SELECTED_LABELS.values(), *ORACLE_LABELS.values())


def _naive_logs(out: Path, config: ExperimentConfig, logs, quiet: bool) -> list:
    """The naive runs: recorded into out/logs, or read from ``logs``."""
    if logs is None:
        logs = out / "logs"
        total = config.trajectories * (2 if config.protocol == "both" else 1)
        with _bar(total, "recording naive logs", quiet) as bar:
            record_logs(
                logs,
                config.trajectories,
                config.steps,
                config.record_seed,
                config.layout,
                bar.update,
                config.protocol,
                mode="overwrite",  # the experiment's own output folder: a rerun replaces it
            )
    return read_trajectories([logs])


def _paper_models(trajs: list, config: ExperimentConfig, out: Path, quiet: bool):
    """DiVA, NOISY-DiVA and REG-DiVA by the paper's pipeline (C or alpha by leave-one-out tau)."""
    irrelevant = (
        irrelevant_views(config.noisy_frames * len(trajs), seed=config.noisy_seed, layout=config.layout)
        if config.noisy_frames
        else None
    )
    features = KeypointGrid(detector=config.detector, block=4)
    noisy_trajs = add_noise(trajs, irrelevant) if irrelevant is not None else trajs
    runs = (("diva", "diva", trajs), ("noisy", "diva", noisy_trajs), ("reg", "reg", trajs))
    trained = {}
    with _bar(3, "training DiVA, NOISY-DiVA, REG-DiVA", quiet) as bar:
        for name, method, data in runs:
            trained[name] = train(data, method, features)
            trained[name].model.save(
                out / "models" / f"{name}.npz",
                notes={"method": name, "pipeline": "paper", "source": trajs[0].meta.get("source", "real")},
            )
            bar.update(1)
    return trained, runs


def _paper_leave_one_out(runs, trained, trajs, quiet: bool) -> dict:
    """Fig. 4 and 5: leave-one-out value curves and policies of the paper's three models."""
    loo = {}
    with _bar(3, "leave-one-out analysis", quiet) as bar:
        for name, method, data in runs:
            loo[name] = leave_one_out(
                data, method, trained[name].value, trained[name].model.features, eval_trajectories=trajs
            )
            bar.update(1)
    return loo


def _save_selected(shipped: ShippedModels, out: Path, trajs: list) -> None:
    notes = {"method": "diva", "pipeline": "selected", "trajectories": len(trajs)}
    for actions, model in shipped.models.items():
        model.save(out / "models" / f"selected_{actions}.npz", notes={**notes, "actions": actions})
    shipped.models[shipped.shipped].save(
        out / "models" / "shipped.npz", notes={**notes, "selection": shipped.selection.as_dict()}
    )


def _baseline_specs() -> list[tuple[PolicySpec, int | None]]:
    """The controllers that learn nothing: (spec, episodes; None for the config's count)."""
    specs = [
        PolicySpec("GoAhead", "go_ahead"),
        PolicySpec("Random", "random", seed=1),
        *(PolicySpec(label, "oracle", actions=a) for a, label in ORACLE_LABELS.items()),
    ]
    return [(spec, None) for spec in specs]


def _learned_specs(config: ExperimentConfig, learned: _Learned):
    """The learned controllers of the evaluation, how many episodes each gets (None: the
    config's count), the paper model's (mode, margin) variants and the block-size models."""
    trained, shipped, iterative, trajs = learned.trained, learned.shipped, learned.iterative, learned.trajs
    specs = [
        PolicySpec.from_model(PAPER_LABELS[n], trained[n].model, DEFAULT_MODE, DEFAULT_MARGIN)
        for n in PAPER_LABELS
    ]
    specs += [PolicySpec.from_model(SELECTED_LABELS[a], m) for a, m in shipped.models.items()]
    if iterative is not None:
        specs.append(PolicySpec.from_model(ITERATIVE_LABEL, iterative[0]))
    variant_names = {}
    for mode, margin in config.variants:
        name = f"DiVA {mode} margin={margin:g}"
        variant_names[name] = (mode, margin)
        if (mode, margin) != (DEFAULT_MODE, DEFAULT_MARGIN):
            specs.append(PolicySpec.from_model(name, trained["diva"].model, mode, margin))
    counts: list[int | None] = [None] * len(specs)
    sweep_models = {}
    if config.sweep_episodes:
        paper_trajs = [t for t in trajs if protocol_of(t) == "go_ahead"]
        for block in config.blocks:
            if block != 4:
                features = KeypointGrid(detector=config.detector, block=block)
                sweep_models[block] = train(paper_trajs, "diva", features)
                specs.append(
                    PolicySpec.from_model(
                        f"DiVA d={block}", sweep_models[block].model, DEFAULT_MODE, DEFAULT_MARGIN
                    )
                )
                counts.append(config.sweep_episodes)
    return specs, counts, variant_names, sweep_models


def _submit(runner: EpisodeRunner, config: ExperimentConfig, specs) -> tuple:
    """Submit (spec, episodes) pairs on the evaluation seeds, and the headline ones again on
    the held-out seeds; returns the two batches (the second None when there is none)."""
    counts = [config.episodes if n is None else n for _, n in specs]
    batch = runner.submit([s for s, _ in specs], counts, config.eval_seed, max_steps=config.max_steps)
    headline = [s for s, _ in specs if s.name in _HEADLINE]
    held = None
    if headline and config.held_out_episodes:
        held = runner.submit(
            headline, config.held_out_episodes, config.held_out_seed, max_steps=config.max_steps
        )
    return batch, held


def _collect(runner: EpisodeRunner, submitted: list[tuple], quiet: bool) -> tuple[dict, dict]:
    """Wait for the submitted batches: summaries on the evaluation seeds and on the held-out ones."""
    total = sum(len(b.tasks) for pair in submitted for b in pair if b is not None)
    summary: dict = {}
    held_out: dict = {}
    with _bar(total, "evaluation episodes", quiet) as bar:
        for batch, held in submitted:
            summary.update({n: summarise(r) for n, r in runner.results(batch, bar.update).items()})
            if held is not None:
                held_out.update({n: summarise(r) for n, r in runner.results(held, bar.update).items()})
    return summary, held_out


def _block_rows(config, trained, sweep_models, loo, summary, trajs) -> dict:
    """The block-size sweep: offline leave-one-out tau and accuracy beside the online mean."""
    rows = {}
    for block in config.blocks:
        if block != 4 and block not in sweep_models:
            continue
        model = trained["diva"] if block == 4 else sweep_models[block]
        res = (
            loo["diva"]
            if block == 4
            else leave_one_out(trajs, "diva", model.value, model.model.features, modes=(DEFAULT_MODE,))
        )
        online = summary.get(f"DiVA d={block}")
        if block == 4 and config.sweep_episodes:  # DiVA on the sweep's seeds: the same episodes
            online = _first_episodes(summary["DiVA"], config.sweep_episodes)
        rows[str(block)] = {
            "C": model.value,
            "mean_tau": float(np.mean(res["tau"])),
            "accuracy": _mean(res["accuracy"][DEFAULT_MODE]),
            "mean_follow": online["mean"] if online else None,
            "mean_follow_ci": online["mean_ci"] if online else None,
            "episodes": online["episodes"] if online else 0,
        }
    return rows


def _first_episodes(row: dict, episodes: int) -> dict:
    """A summary's statistics over its first ``episodes`` episodes (seed order)."""
    steps = np.asarray(row["follow_steps"][:episodes], dtype=np.float64)
    return {"episodes": len(steps), "mean": float(steps.mean()), "mean_ci": bootstrap_ci(steps, np.mean)}


def _figures(out: Path, config, summary, loo, trained, shipped: ShippedModels) -> dict:
    fig_dir = out / "figures"
    paper = {
        name: summary[name]["follow_steps"]
        for name in ("DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Oracle")
    }
    selected = {
        name: summary[name]["follow_steps"]
        for name in ("DiVA", *SELECTED_LABELS.values(), *ORACLE_LABELS.values())
        if name in summary
    }
    return {
        "fig3": figures.fig3_histogram(paper, fig_dir / "fig3_follow_histogram.png", config.max_steps),
        "fig4": figures.fig4_values(loo, fig_dir / "fig4_loo_values.png"),
        "fig5": figures.fig5_policy(loo, fig_dir / "fig5_loo_policy.png", DEFAULT_MODE),
        "fig6": figures.fig6_weights(
            {n: trained[n].model.weight_grid for n in trained}, fig_dir / "fig6_weights.png"
        ),
        "selected_follow": figures.fig3_histogram(
            selected,
            fig_dir / "selected_follow_histogram.png",
            config.max_steps,
            title="DiVA with every choice from the logs alone, beside the paper's DiVA and the Oracles",
        ),
        "selection": figures.selection_curves(
            shipped.selection.as_dict(), fig_dir / "selection_criterion.png"
        ),
    }


def _model_rows(trained) -> dict:
    return {
        n: {
            "param": t.param,
            "value": t.value,
            "selection": None
            if t.selection is None
            else {"values": list(t.selection.values), "mean_tau": list(t.selection.mean_tau)},
        }
        for n, t in trained.items()
    }


def _loo_rows(loo) -> dict:
    return {
        n: {
            "tau": r["tau"],
            "mean_tau": float(np.mean(r["tau"])),
            "accuracy": {m: _mean(a) for m, a in r["accuracy"].items()},
            "always_ahead_accuracy": _mean(r["ahead_accuracy"]),
        }
        for n, r in loo.items()
    }


def _selected_rows(shipped: ShippedModels, iterative, summary, held_out, trajs) -> dict:
    """The shipped pipeline: what the selection chose, and each model beside its Oracle."""
    rows = {}
    for actions, model in shipped.models.items():
        label, oracle = SELECTED_LABELS[actions], ORACLE_LABELS[actions]
        rows[actions] = {
            "label": label,
            "settings": {
                **model.features.params(),
                "C": float(model.estimator.C),
                **model.controller.params(),
            },
            "share_of_oracle": _share(summary, label, oracle),
            "held_out_share_of_oracle": _share(held_out, label, oracle),
        }
    return {
        "shipped_actions": shipped.shipped,
        "training_runs": len(trajs),
        "selection": shipped.selection.as_dict(),
        "by_action_set": rows,
        "iterative": None
        if iterative is None
        else {
            "label": ITERATIVE_LABEL,
            "actions": shipped.shipped,
            "own_runs": len(iterative[1]),
            "own_frames": int(sum(len(t) for t in iterative[1])),
        },
    }


def _share(summary: dict, name: str, oracle: str) -> float | None:
    if name not in summary or oracle not in summary or not summary[oracle]["mean"]:
        return None
    return summary[name]["mean"] / summary[oracle]["mean"]


def _mean(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _brief(s: dict) -> dict:
    return {k: s[k] for k in ("mean", "mean_ci", "median", "median_ci", "share_over_60", "episodes")}


def summary_table(results: dict) -> str:
    """A plain-text table of the evaluation, with the paper's claims beside it."""
    ev = results["evaluation"]
    order = ["DiVA", "NOISY-DiVA", "REG-DiVA", "GoAhead", "Random", "Oracle"]
    order += [*SELECTED_LABELS.values(), ITERATIVE_LABEL, ORACLE_LABELS["speed"], ORACLE_LABELS["spin"]]
    order += [n for n in results["variants"] if n not in order]
    order += [n for n in ev if n.startswith("DiVA d=")]
    lines = _rows(ev, order, results["variants"])
    share = results["diva_share_of_oracle"]
    loo = results["leave_one_out"]
    lines.append("")
    lines.append(f"the paper's DiVA mean follow = {100 * share:.0f}% of the Oracle's" if share else "")
    for row in results["selected"]["by_action_set"].values():
        st = row["settings"]
        held = row["held_out_share_of_oracle"]
        lines.append(
            f"{row['label']}: FAST threshold {st['threshold']}, C {st['C']:g}, "
            f"wrap {st['transition']['wrap']} -> {100 * (row['share_of_oracle'] or 0):.0f}% of its Oracle"
            + (f" ({100 * held:.0f}% on the held-out seeds)" if held is not None else "")
        )
    lines.append(
        f"the shipped model (diva train's choice): actions={results['selected']['shipped_actions']}; "
        f"chosen by held-out displacement accuracy on the logs alone"
    )
    held = results["held_out"]["evaluation"]
    if held:
        lines.append("")
        lines.append(f"held-out seeds {results['held_out']['seed']}.. (no choice was made on them):")
        lines += _rows(held, [n for n in _HEADLINE if n in held], {})
    lines.append("")
    lines.append("leave-one-out (held-out Kendall tau of V vs -t; policy accuracy on visible frames):")
    for n, label in PAPER_LABELS.items():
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


def _rows(evaluation: dict, order: list[str], variants: dict) -> list[str]:
    lines = [f"{'controller':<30} {'mean':>6} {'95% CI':>15} {'median':>7} {'>60':>6} {'episodes':>8}"]
    for name in order:
        s = evaluation.get(name) or variants.get(name)
        if s is None:
            continue
        lo, hi = s["mean_ci"]
        lines.append(
            f"{name:<30} {s['mean']:6.1f} {f'[{lo:.1f}, {hi:.1f}]':>15} {s['median']:7.1f} "
            f"{100 * s['share_over_60']:5.0f}% {s['episodes']:>8}"
        )
    return lines
