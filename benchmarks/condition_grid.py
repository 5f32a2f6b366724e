"""The shipped model across conditions: every layout x leader, against the Oracle of its actions.

One model, trained as `diva train` trains it (every setting chosen from the logs alone)
on the default recording (`diva record`: 11 go-ahead + 11 speed-mismatch runs of 128
frames, in the lab layout behind a go-ahead leader), then run on held-out seeds (20000
on) in every cell of layout (lab, empty, random: drawn from the seed) x leader
(braitenberg, go_ahead), beside the Oracle of the model's action set on the same
episodes. A cell's share is mean follow steps over the Oracle's, with a paired
bootstrap 95 % interval.

    python benchmarks/condition_grid.py [--episodes 100]
    python benchmarks/condition_grid.py --quick     # a smoke run (CI)
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import evaluation_plan, share_of_oracle, shipped_model  # noqa: E402
from _provenance import Provenance, write_report  # noqa: E402

from diva.experiments.evaluation import evaluate_policies, summarise  # noqa: E402
from diva.experiments.policies import PolicySpec  # noqa: E402
from diva.experiments.protocol import EVAL_MAX_STEPS, HELD_OUT_SEED  # noqa: E402

LAYOUTS = ("lab", "empty", "random")
LEADERS = ("braitenberg", "go_ahead")


def main() -> None:
    plan = evaluation_plan(
        __doc__, "condition_grid", "2 + 2 runs of 16 steps, threshold and C given, 2 episodes"
    )
    with Provenance() as run:
        trained = shipped_model(plan)
        spec = PolicySpec.from_model("DiVA", trained.model)
        oracle = PolicySpec("Oracle", "oracle", actions=spec.actions)
        cells = [
            evaluate_cell(spec, oracle, layout, leader, plan.episodes, plan.workers)
            for layout in LAYOUTS
            for leader in LEADERS
        ]
    report = {
        "episodes": plan.episodes,
        "seed": HELD_OUT_SEED,
        "max_steps": EVAL_MAX_STEPS,
        "settings": trained.settings.describe(),
        "actions": spec.actions,
        "cells": cells,
    }
    print_grid(report)
    write_report(plan.out, report, run)
    print(f"wrote {plan.out}")


def evaluate_cell(
    spec: PolicySpec, oracle: PolicySpec, layout: str, leader: str, episodes: int, workers: int
) -> dict:
    """The model and the Oracle on the same held-out episodes of one layout x leader."""
    env_kwargs = {"layout": None if layout == "random" else layout, "leader": leader}
    results = evaluate_policies([spec, oracle], episodes, HELD_OUT_SEED, env_kwargs, EVAL_MAX_STEPS, workers)
    diva, best = summarise(results[spec.name]), summarise(results[oracle.name])
    share = share_of_oracle(diva["follow_steps"], best["follow_steps"])
    print(
        f"{layout:>7} x {leader:<12} DiVA {diva['mean']:6.1f}  Oracle {best['mean']:6.1f}  "
        f"{100 * share['share']:5.1f} %",
        flush=True,
    )
    return {"layout": layout, "leader": leader, "diva": diva, "oracle": best, **share}


def print_grid(report: dict) -> None:
    print(f"the shipped model ({report['settings']}) on {report['episodes']} held-out episodes per cell")
    print(f"{'layout':>7} {'leader':<12} {'DiVA':>7} {'Oracle':>7} {'share [95% CI]':>22}")
    for c in report["cells"]:
        lo, hi = c["share_ci"]
        print(
            f"{c['layout']:>7} {c['leader']:<12} {c['diva']['mean']:7.1f} {c['oracle']['mean']:7.1f} "
            f"{100 * c['share']:7.1f} % [{100 * lo:5.1f}, {100 * hi:5.1f}]"
        )


if __name__ == "__main__":
    main()
