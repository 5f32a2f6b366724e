"""Looking further than one step: the shipped model's follow steps at lookahead 1, 2 and 3.

The model `diva train` ships (the default recording, every setting from the logs alone)
runs behind the Braitenberg leader on 100 held-out episodes (seeds 20000 on) with its
controller looking 1 (greedy, the paper's), 2 and 3 steps ahead: each action valued by
the best view predicted after it and every sequence of further actions. The decisions'
cost per depth is benchmarks/controller_speed.py's.

    python benchmarks/lookahead.py [--episodes 100]
    python benchmarks/lookahead.py --quick     # a smoke run (CI)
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

DEPTHS = (1, 2, 3)


def main() -> None:
    plan = evaluation_plan(__doc__, "lookahead", "2 + 2 runs of 16 steps, threshold and C given, 2 episodes")
    with Provenance() as run:
        trained = shipped_model(plan)
        specs = [PolicySpec.from_model(f"lookahead {d}", trained.model, lookahead=d) for d in DEPTHS]
        oracle = PolicySpec("Oracle", "oracle", actions=trained.settings.actions)
        results = evaluate_policies(
            [*specs, oracle], plan.episodes, HELD_OUT_SEED, {"layout": "lab"}, EVAL_MAX_STEPS, plan.workers
        )
    best = summarise(results["Oracle"])
    rows = []
    for depth, spec in zip(DEPTHS, specs, strict=True):
        s = summarise(results[spec.name])
        rows.append(
            {"lookahead": depth, "follow": s, **share_of_oracle(s["follow_steps"], best["follow_steps"])}
        )
        lo, hi = rows[-1]["share_ci"]
        share = 100 * rows[-1]["share"]
        print(
            f"lookahead {depth}: {s['mean']:6.1f} follow steps, {share:.1f} % of the Oracle "
            f"[{100 * lo:.1f}, {100 * hi:.1f}]"
        )
    print(f"Oracle ({trained.settings.actions}): {best['mean']:.1f}")
    report = {
        "episodes": plan.episodes,
        "seed": HELD_OUT_SEED,
        "settings": trained.settings.describe(),
        "rows": rows,
        "oracle": best,
    }
    write_report(plan.out, report, run)
    print(f"wrote {plan.out}")


if __name__ == "__main__":
    main()
