"""Why DiVA, NOISY-DiVA and REG-DiVA learn nearly the same value here: the ranking margins.

The paper's pipeline (FAST threshold 20, blocks of 4 px) on its 11 x 128 go-ahead runs,
each model's C (or ridge alpha) chosen by leave-one-run-out Kendall tau, as
:mod:`diva.experiments.paper` chooses them. For each RankSVM model: the share of the
within-run pairs (t < t', run i) whose value margin ``V(s_t) - V(s_t')`` falls short of 1, so
that their hinge is active. When every pair is active, the squared hinge's optimum is, to
first order in C, ``w = 2 C sum_i sum_t (T_i - 1 - 2 t) s_t`` (each pair's difference summed:
the frame at t is the earlier one of T_i - 1 - t pairs and the later one of t), a fixed
weighting of the frames by their time, which ridge regression on -t tends to as alpha grows.
Printed: each model's cosine with that direction and with the others, and DiVA's cosine
with the paper's exact hinge at the same C.

    python benchmarks/paper_margins.py            # writes results/paper_margins.json
    python benchmarks/paper_margins.py --quick    # 3 runs of 16 frames (CI), under runs/
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from sklearn.exceptions import ConvergenceWarning

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _provenance import RESULTS, Provenance, write_report  # noqa: E402

from diva.experiments.paper import ExperimentConfig  # noqa: E402
from diva.experiments.recording import irrelevant_views, protocol_of, record_logs  # noqa: E402
from diva.experiments.training import add_noise, train  # noqa: E402
from diva.method.features import KeypointGrid  # noqa: E402
from diva.method.ranking import RankSVM  # noqa: E402
from diva.method.training_data import training_set  # noqa: E402
from diva.sources.read import read_trajectories  # noqa: E402


def time_weighting(X: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """sum over runs of sum_t (T - 1 - 2 t) s_t: the summed differences of every within-run
    pair, earlier minus later (rows of X in time order within each group)."""
    total = np.zeros(X.shape[1])
    for g in np.unique(groups):
        rows = X[groups == g]
        total += (len(rows) - 1 - 2 * np.arange(len(rows))) @ rows
    return total


def active_share(weights: np.ndarray, X: np.ndarray, groups: np.ndarray) -> float:
    """The share of within-run pairs t < t' with V(s_t) - V(s_t') < 1."""
    active = pairs = 0
    for g in np.unique(groups):
        v = X[groups == g] @ weights
        margins = (v[:, None] - v[None, :])[np.triu_indices(len(v), 1)]
        active += int((margins < 1).sum())
        pairs += len(margins)
    return active / pairs


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def measure(trajs: list, config: ExperimentConfig) -> dict:
    """Each model's chosen value, active share and cosines, on the go-ahead runs ``trajs``
    (NOISY-DiVA's irrelevant frames as the paper experiment of ``config`` draws them)."""
    features = KeypointGrid("fast", 4, 20)
    noisy_seed, per_run = config.noisy_seed, config.noisy_frames
    X, y, groups = training_set(trajs, features)
    limit = time_weighting(X.astype(np.float64), groups)
    diva, reg = train(trajs, "diva", features), train(trajs, "reg", features)
    noisy_runs = add_noise(
        trajs, irrelevant_views(per_run * len(trajs), seed=noisy_seed, layout=config.layout)
    )
    noisy = train(noisy_runs, "diva", features)
    Xn, _, gn = training_set(noisy_runs, features)
    with warnings.catch_warnings(record=True) as caught:  # the plain hinge's fit, to its end or not
        warnings.simplefilter("always", ConvergenceWarning)
        hinge = RankSVM(C=diva.value, loss="hinge", max_iter=300).fit(
            sp.csr_matrix(X, dtype=float), y, groups
        )
    converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
    w = {"DiVA": diva.model.weights, "NOISY-DiVA": noisy.model.weights, "REG-DiVA": reg.model.weights}
    return {
        "runs": len(trajs),
        "frames": int(len(X)),
        "chosen": {"DiVA C": diva.value, "NOISY-DiVA C": noisy.value, "REG-DiVA alpha": reg.value},
        "active_share": {
            "DiVA": active_share(w["DiVA"], X, groups),
            "NOISY-DiVA": active_share(w["NOISY-DiVA"], Xn, gn),
        },
        "cosine_with_time_weighting": {name: cosine(v, limit) for name, v in w.items()},
        "cosine_with_DiVA": {name: cosine(v, w["DiVA"]) for name, v in w.items() if name != "DiVA"},
        "cosine_DiVA_hinge": cosine(w["DiVA"], hinge.coef_),
        "hinge_converged": converged,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 runs of 16 frames, under runs/")
    parser.add_argument("--out", type=Path, help="report (default: results/paper_margins.json)")
    args = parser.parse_args()
    config = ExperimentConfig()
    runs, frames = (3, 16) if args.quick else (config.trajectories, config.steps)
    out = args.out or (
        Path("runs") / "paper_margins_quick.json" if args.quick else RESULTS / "paper_margins.json"
    )
    with Provenance() as run:
        with tempfile.TemporaryDirectory() as tmp:
            record_logs(tmp, runs, frames, config.record_seed, config.layout, None, "go_ahead")
            trajs = [t for t in read_trajectories([tmp]) if protocol_of(t) == "go_ahead"]  # the paper's
        report = measure(trajs, config)
    print(f"{report['runs']} go-ahead runs, {report['frames']} frames; chosen: {report['chosen']}")
    for name, share in report["active_share"].items():
        print(f"{name}: {100 * share:.2f} % of the within-run pairs inside the margin (hinge active)")
    for name, c in report["cosine_with_time_weighting"].items():
        print(f"cos({name}, the all-pairs time weighting) = {c:.3f}")
    for name, c in report["cosine_with_DiVA"].items():
        print(f"cos({name}, DiVA) = {c:.3f}")
    ended = "converged" if report["hinge_converged"] else "stopped by max_iter"
    print(f"cos(DiVA, the paper's exact hinge at the same C) = {report['cosine_DiVA_hinge']:.3f} ({ended})")
    write_report(out, report, run)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
