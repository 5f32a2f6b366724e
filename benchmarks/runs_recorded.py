"""How many naive runs a user must record: follow steps against the runs the model is trained on.

44 runs of each naive protocol (go-ahead and speed-mismatch, 128 frames, the lab behind
a go-ahead leader) are recorded once; the shipped pipeline (every setting chosen from
the logs alone, as `diva train`) is trained on the first n of each for n in 2, 4, 8,
11, 22, 44 (11 is `diva record`'s default), and each model follows the Braitenberg
leader on the same 100 held-out episodes (seeds 20000 on), beside the Oracle of its
action set. The share of the Oracle gets a paired bootstrap 95 % interval. The knee is
the fewest runs whose share is within 5 points of the best share measured.

    python benchmarks/runs_recorded.py [--episodes 100]
    python benchmarks/runs_recorded.py --quick     # a smoke run (CI)
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import evaluation_plan, share_of_oracle  # noqa: E402
from _provenance import Provenance, write_report  # noqa: E402

from arena.actions import ACTION_SETS  # noqa: E402
from diva.experiments.evaluation import evaluate_policies, summarise  # noqa: E402
from diva.experiments.policies import PolicySpec  # noqa: E402
from diva.experiments.protocol import EVAL_MAX_STEPS, HELD_OUT_SEED  # noqa: E402
from diva.experiments.recording import record_logs  # noqa: E402
from diva.method.pipeline import TrainingRequest, train_pipeline  # noqa: E402
from diva.sources.read import read_trajectories  # noqa: E402

COUNTS = (2, 4, 8, 11, 22, 44)  # runs of each protocol
KNEE_POINTS = 0.05  # the knee: within this share of the best


def main() -> None:
    plan = evaluation_plan(
        __doc__, "runs_recorded", "1 and 2 runs of 16 steps, threshold and C given, 2 episodes"
    )
    counts, steps = ((1, 2), 16) if plan.quick else (COUNTS, 128)
    with Provenance() as run:
        specs, trained = train_each(counts, steps, plan.request)
        oracles = [PolicySpec(f"Oracle | {a}", "oracle", actions=a) for a in ACTION_SETS]
        results = evaluate_policies(
            specs + oracles, plan.episodes, HELD_OUT_SEED, {"layout": "lab"}, EVAL_MAX_STEPS, plan.workers
        )
    rows = [row(n, t, results) for n, t in zip(counts, trained, strict=True)]
    knee = min(
        r["runs_per_protocol"] for r in rows if r["share"] >= max(x["share"] for x in rows) - KNEE_POINTS
    )
    report = {
        "episodes": plan.episodes,
        "seed": HELD_OUT_SEED,
        "frames_per_run": steps,
        "rows": rows,
        "knee_runs_per_protocol": knee,
    }
    print_curve(report)
    write_report(plan.out, report, run)
    print(f"wrote {plan.out}")


def train_each(counts: tuple[int, ...], steps: int, request: TrainingRequest):
    """The shipped model trained on the first n runs of each protocol, for each n."""
    with tempfile.TemporaryDirectory() as tmp:
        record_logs(Path(tmp) / "go_ahead", max(counts), steps, seed=0, protocol="go_ahead")
        record_logs(Path(tmp) / "speed", max(counts), steps, seed=max(counts), protocol="speed_mismatch")
        go_ahead = read_trajectories([Path(tmp) / "go_ahead"])
        speed = read_trajectories([Path(tmp) / "speed"])
    specs, trained = [], []
    for n in counts:
        model = train_pipeline(go_ahead[:n] + speed[:n], request)
        print(f"{n:3d} runs of each protocol: {model.settings.describe()}", flush=True)
        specs.append(PolicySpec.from_model(f"DiVA | {n}", model.model))
        trained.append(model)
    return specs, trained


def row(n: int, trained, results: dict) -> dict:
    diva = summarise(results[f"DiVA | {n}"])
    oracle = summarise(results[f"Oracle | {trained.settings.actions}"])
    return {
        "runs_per_protocol": n,
        "runs": 2 * n,
        "settings": trained.settings.describe(),
        "actions": trained.settings.actions,
        "diva": diva,
        "oracle_mean": oracle["mean"],
        **share_of_oracle(diva["follow_steps"], oracle["follow_steps"]),
    }


def print_curve(report: dict) -> None:
    print(f"{'runs/protocol':>13} {'actions':>7} {'follow steps':>12} {'share of its Oracle [95% CI]':>30}")
    for r in report["rows"]:
        lo, hi = r["share_ci"]
        print(
            f"{r['runs_per_protocol']:>13} {r['actions']:>7} {r['diva']['mean']:12.1f} "
            f"{100 * r['share']:16.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]"
        )
    print(
        f"knee: {report['knee_runs_per_protocol']} runs of each protocol "
        f"(within {100 * KNEE_POINTS:.0f} points of the best)"
    )


if __name__ == "__main__":
    main()
