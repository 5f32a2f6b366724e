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

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import default_recording, share_of_oracle  # noqa: E402
from _provenance import RESULTS, Provenance, write_report  # noqa: E402

from diva.experiments.evaluation import evaluate_policies, summarise  # noqa: E402
from diva.experiments.policies import PolicySpec  # noqa: E402
from diva.experiments.protocol import EVAL_MAX_STEPS, HELD_OUT_SEED  # noqa: E402
from diva.method.pipeline import TrainingRequest, train_pipeline  # noqa: E402

DEPTHS = (1, 2, 3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--quick", action="store_true", help="2 + 2 runs of 16 steps, threshold and C given, 2 episodes"
    )
    parser.add_argument("--out", help="report (default: results/lookahead.json; --quick: runs/...)")
    args = parser.parse_args()
    out = Path(
        args.out or (Path("runs") / "lookahead_quick.json" if args.quick else RESULTS / "lookahead.json")
    )
    runs, steps = (2, 16) if args.quick else (11, 128)
    request = TrainingRequest(threshold=120, C=1e-5) if args.quick else TrainingRequest()
    episodes = 2 if args.quick else args.episodes
    with Provenance() as run:
        with tempfile.TemporaryDirectory() as tmp:
            trained = train_pipeline(default_recording(Path(tmp) / "logs", runs, steps), request)
        specs = [PolicySpec.from_model(f"lookahead {d}", trained.model, lookahead=d) for d in DEPTHS]
        oracle = PolicySpec("Oracle", "oracle", actions=trained.settings.actions)
        results = evaluate_policies(
            [*specs, oracle], episodes, HELD_OUT_SEED, {"layout": "lab"}, EVAL_MAX_STEPS, args.workers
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
        "episodes": episodes,
        "seed": HELD_OUT_SEED,
        "settings": trained.settings.describe(),
        "rows": rows,
        "oracle": best,
    }
    write_report(out, report, run)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
