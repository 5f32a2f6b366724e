"""RankSVM fit time and peak memory against LinearSVC on materialised pairs.

Data: K = 11 go-ahead trajectories from the simulated lab, FAST counts at
d = 4 (4800 features). At T = 128 both solvers fit the same objective at the same
C; LinearSVC gets the pair differences (sparse, every other pair flipped), we get
the states. Peak memory is each fit's growth of the process's peak RSS, measured
in a fresh child process. Then our fit time as T grows to 1024 (about 5.8 million
pairs), where the pairs can no longer be materialised. Last, the selection's whole
C grid (and the weakly regularised C = 1e-3 beyond it) at T = 128 and T = 1024:
each C fitted from zero, beside the same grid fitted in increasing order with
``warm_start=True`` (what ``diva.method.selection`` does); and every C of it beside
LinearSVC at T = 128. Medians over repeats.

    python benchmarks/ranksvm_speed.py
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _data import go_ahead_features  # noqa: E402
from _provenance import Provenance, add_out_argument, write_report  # noqa: E402

from diva.method.ranking import PairStructure, RankSVM, rank_objective  # noqa: E402


def materialise(X, y, groups):
    X = sp.csr_matrix(X, dtype=np.float64)
    rows_i, rows_j = [], []
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        yy = y[idx]
        i, j = np.nonzero(yy[:, None] > yy[None, :])
        rows_i.append(idx[i])
        rows_j.append(idx[j])
    i, j = np.concatenate(rows_i), np.concatenate(rows_j)
    sign = np.where(np.arange(len(i)) % 2 == 0, 1.0, -1.0)
    Z = sp.diags(sign) @ (X[i] - X[j])
    return Z.tocsr(), sign


def _fit_child(kind, X, y, groups, C, tol, queue):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    start = time.perf_counter()
    if kind == "ranksvm":
        model = RankSVM(C=C, tol=tol).fit(sp.csr_matrix(X), y, groups)
        w = model.coef_
        solver_start = start
    else:
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.svm import LinearSVC

        Z, labels = materialise(X, y, groups)
        solver_start = time.perf_counter()  # the solver alone, once the pairs exist
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            w = LinearSVC(C=C, fit_intercept=False, tol=tol, max_iter=100_000).fit(Z, labels).coef_.ravel()
    end = time.perf_counter()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    queue.put((end - start, peak * 1024, w, end - solver_start))


def fit_in_child(kind, X, y, groups, C, tol):
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_fit_child, args=(kind, X, y, groups, C, tol, queue))
    proc.start()
    out = queue.get()
    proc.join()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--C", type=float, default=1e-5)
    parser.add_argument("--max-steps", type=int, default=1024)
    parser.add_argument(
        "--grid", type=float, nargs="+", default=[1e-7, 1e-6, 1e-5, 1e-4, 1e-3], help="the C grid to time"
    )
    add_out_argument(parser, "ranksvm_speed")
    args = parser.parse_args()
    K, T_max = 11, args.max_steps
    t0 = time.perf_counter()
    X_all, y_all, g_all = go_ahead_features(K, T_max, seed=0)
    print(
        f"data: {K} simulated go-ahead trajectories x {T_max} steps, {X_all.shape[1]} FAST counts "
        f"(density {np.mean(X_all > 0):.3f}), recorded in {time.perf_counter() - t0:.0f} s"
    )

    def subset(T):
        keep = -y_all < T
        return X_all[keep], y_all[keep], g_all[keep]

    with Provenance() as run:
        t_svc, t_us = pairs_report(*subset(128), args.C, args.repeats)
        t_max = growth_report(subset, K, args.C, args.repeats, T_max)
        grid_report(subset, sorted(args.grid), args.repeats, T_max)
        per_c = grid_beside_linearsvc(*subset(128), sorted(args.grid), args.repeats)
    rows = [
        {
            "what": f"RankSVM fit, T = 128, C = {args.C:g} (LinearSVC's time / RankSVM's)",
            "figure": f"{t_us:.3f} s",
            "baseline": f"LinearSVC on the pairs: {t_svc:.3f} s",
            "ratio": t_svc / t_us,
        },
        {
            "what": f"RankSVM fit, T = {T_max} (the 5 s target / its time)",
            "figure": f"{t_max:.2f} s",
            "baseline": "the target: 5 s",
            "ratio": 5.0 / t_max,
        },
    ]
    rows += [
        {
            "what": f"RankSVM fit, T = 128, C = {row['C']:g} (LinearSVC's time / RankSVM's)",
            "figure": f"{row['ranksvm_s']:.3f} s",
            "baseline": f"LinearSVC on the pairs: {row['linearsvc_s']:.3f} s",
            "ratio": row["linearsvc_s"] / row["ranksvm_s"],
            "objective_rel_diff": row["objective_rel_diff"],
        }
        for row in per_c
    ]
    write_report(args.out, {"repeats": args.repeats, "C": args.C, "rows": rows}, run)
    print(f"wrote {args.out}")


def pairs_report(X, y, groups, C: float, repeats: int) -> tuple[float, float]:
    """RankSVM beside LinearSVC on the materialised pairs, at T = 128: time, memory, objective."""
    pairs = PairStructure(y, groups)
    print(f"\nT = 128: {pairs.n_pairs} within-trajectory pairs, C = {C:g}, squared hinge")
    results = fits_beside_linearsvc(X, y, groups, pairs, C, repeats)
    (t_svc, m_svc, o_svc, solver_svc), (t_us, m_us, o_us, _) = results["linearsvc"], results["ranksvm"]
    print(f"{'':>28} {'fit s':>8} {'peak MB':>9} {'objective':>14}")
    print(f"{'LinearSVC on pairs':>28} {t_svc:8.3f} {m_svc / 1e6:9.1f} {o_svc:14.8f}")
    print(f"{'RankSVM (primal, no pairs)':>28} {t_us:8.3f} {m_us / 1e6:9.1f} {o_us:14.8f}")
    print(
        f"{'ratio LinearSVC / RankSVM':>28} {t_svc / t_us:7.1f}x {m_svc / max(m_us, 1):8.1f}x "
        f"{'objective rel. diff':>0} {(o_us - o_svc) / o_svc:+.1e}"
    )
    print(
        f"{'LinearSVC solver only':>28} {solver_svc:8.3f}   (pairs built beforehand: "
        f"{t_svc - solver_svc:.3f} s) ratio to RankSVM {solver_svc / t_us:.1f}x"
    )
    print(f"target >= 20x faster at equal objective: {t_svc / t_us >= 20 and o_us <= o_svc * (1 + 1e-4)}")
    return t_svc, t_us


def fits_beside_linearsvc(X, y, groups, pairs: PairStructure, C: float, repeats: int) -> dict:
    """Each solver's median fit time, peak memory growth, objective (by the dense reference
    :func:`rank_objective`) and solver-only time, each fit in a fresh child process."""
    RankSVM(C=C).fit(sp.csr_matrix(X), y, groups)  # the compiled kernels loaded before the children fork
    results = {}
    for kind, tol in (("linearsvc", 1e-6), ("ranksvm", 1e-6)):
        runs = [fit_in_child(kind, X, y, groups, C, tol) for _ in range(repeats)]
        w = runs[-1][2]
        results[kind] = (
            statistics.median(r[0] for r in runs),
            statistics.median(r[1] for r in runs),
            rank_objective(w, sp.csr_matrix(X, dtype=np.float64), pairs, C, "squared_hinge"),
            statistics.median(r[3] for r in runs),
        )
    return results


def grid_beside_linearsvc(X, y, groups, grid: list[float], repeats: int) -> list[dict]:
    """RankSVM beside LinearSVC at every C of the grid, T = 128: the time ratio and the
    objectives' relative difference, per C."""
    pairs = PairStructure(y, groups)
    print(f"\nevery C of the grid at T = 128, beside LinearSVC on the pairs (median of {repeats})")
    print(f"{'C':>8} {'LinearSVC s':>12} {'RankSVM s':>10} {'ratio':>7} {'objective rel. diff':>20}")
    rows = []
    for C in grid:
        r = fits_beside_linearsvc(X, y, groups, pairs, C, repeats)
        (t_svc, _, o_svc, _), (t_us, _, o_us, _) = r["linearsvc"], r["ranksvm"]
        print(f"{C:>8.0e} {t_svc:12.3f} {t_us:10.3f} {t_svc / t_us:6.1f}x {(o_us - o_svc) / o_svc:+20.1e}")
        rows.append(
            {"C": C, "linearsvc_s": t_svc, "ranksvm_s": t_us, "objective_rel_diff": (o_us - o_svc) / o_svc}
        )
    worst = min(row["linearsvc_s"] / row["ranksvm_s"] for row in rows)
    print(f"target >= 20x at every C: {worst >= 20} (the least: {worst:.1f}x)")
    return rows


def growth_report(subset, K: int, C: float, repeats: int, T_max: int) -> float:
    """RankSVM's fit time as the runs grow from T = 128 to ``T_max``."""
    print(f"\nRankSVM fit time as T grows (K = {K}, C = {C:g}, median of {repeats})")
    print(f"{'T':>6} {'pairs':>10} {'fit s':>8} {'iters':>6} {'vs T=128':>9}")
    base = None
    T = 128
    while T <= T_max:
        X, y, groups = subset(T)
        Xs = sp.csr_matrix(X, dtype=np.float64)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            model = RankSVM(C=C).fit(Xs, y, groups)
            times.append(time.perf_counter() - start)
        med = statistics.median(times)
        base = base or med
        print(f"{T:>6} {model.n_pairs_:>10} {med:8.2f} {model.n_iter_:>6} {med / base:8.1f}x")
        last = med
        T *= 2
    print(f"target T = 1024 under 5 s: {T_max >= 1024 and last < 5}")
    return last


def grid_report(subset, grid: list[float], repeats: int, T_max: int) -> None:
    """The selection's C grid: cold fits beside warm starts along the grid, per C."""
    for T in sorted({128, T_max}):
        X, y, groups = subset(T)
        Xs = sp.csr_matrix(X, dtype=np.float64)
        cold = {C: [] for C in grid}
        warm = {C: [] for C in grid}
        for _ in range(repeats):
            for C in grid:
                start = time.perf_counter()
                RankSVM(C=C).fit(Xs, y, groups)
                cold[C].append(time.perf_counter() - start)
            estimator = RankSVM(warm_start=True)
            for C in grid:
                start = time.perf_counter()
                estimator.set_params(C=C).fit(Xs, y, groups)
                warm[C].append(time.perf_counter() - start)
        print(
            f"\nthe C grid at T = {T} (K = 11, median of {repeats}): "
            "cold fits beside warm starts along the grid"
        )
        print(f"{'C':>8} {'cold s':>8} {'warm s':>8} {'cold / warm':>12}")
        for C in grid:
            c, w = statistics.median(cold[C]), statistics.median(warm[C])
            print(f"{C:>8.0e} {c:8.2f} {w:8.2f} {c / w:11.1f}x")
        total_c = sum(statistics.median(v) for v in cold.values())
        total_w = sum(statistics.median(v) for v in warm.values())
        print(f"{'grid':>8} {total_c:8.2f} {total_w:8.2f} {total_c / total_w:11.1f}x")


if __name__ == "__main__":
    main()
