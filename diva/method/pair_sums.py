"""The squared hinge of every within-group pair in O(n log n), without visiting the pairs.

For the pairs (i, j) of a group with y_i > y_j, the margin is d_ij = 1 - (s_i - s_j) and
the pair is active when d_ij > 0, i.e. s_j > s_i - 1. For one i, the active pairs
in which it is preferred are the j of lower y whose score is above s_i - 1; their
count c, sum of s_j and sum of s_j^2 give sum d = c (1 - s_i) + sum s_j and sum d^2 =
c (1 - s_i)^2 + 2 (1 - s_i) sum s_j + sum s_j^2. Sweeping each group in the order of y
with Fenwick trees indexed by the rank of the score (Lee & Lin 2014, "Large-scale
linear RankSVM", order-statistic trees) gives these sums for every state in
O(T log T) per group of T states instead of the T^2 pairs. The same sweep gives
the Hessian's pair Laplacian L u = sum over active pairs (e_i - e_j)(u_i - u_j).

Groups are given as ``order`` (n,), the states of each group sorted by increasing y,
and ``starts`` (G + 1,), where each group's states begin in ``order``.
"""

from __future__ import annotations

import numpy as np

from arena.jit import compile_kernel


@compile_kernel
def _add(tree: np.ndarray, position: int, value: float) -> None:
    """Add ``value`` at ``position`` (0-based) of a Fenwick tree of length m + 1."""
    k = position + 1
    while k < len(tree):
        tree[k] += value
        k += k & (-k)


@compile_kernel
def _prefix(tree: np.ndarray, end: int) -> float:
    """The sum of positions [0, end) of a Fenwick tree."""
    total = 0.0
    k = end
    while k > 0:
        total += tree[k]
        k -= k & (-k)
    return total


@compile_kernel
def _group_ranks(scores: np.ndarray, members: np.ndarray):
    """The members' scores sorted, and each member's rank among them (ties: any order)."""
    s = scores[members]
    by_score = np.argsort(s, kind="mergesort")
    rank = np.empty(len(members), dtype=np.int64)
    for r in range(len(members)):
        rank[by_score[r]] = r
    return s[by_score], rank


@compile_kernel
def squared_hinge_sums(scores: np.ndarray, y: np.ndarray, order: np.ndarray, starts: np.ndarray):
    """The loss sum over active pairs of d^2, and its gradient with respect to the scores
    (n,): for each pair, -2 d on the preferred state and +2 d on the other."""
    grad = np.zeros(len(scores))
    loss = 0.0
    for g in range(len(starts) - 1):
        members = order[starts[g] : starts[g + 1]]
        m = len(members)
        sorted_s, rank = _group_ranks(scores, members)
        count, total, squares = np.zeros(m + 1), np.zeros(m + 1), np.zeros(m + 1)
        a = 0
        while a < m:  # upward in y: the tree holds the states of lower y
            b = a
            while b < m and y[members[b]] == y[members[a]]:
                b += 1
            for k in range(a, b):
                s_i = scores[members[k]]
                p = np.searchsorted(sorted_s, s_i - 1.0, side="right")  # s_j > s_i - 1
                c = _prefix(count, m) - _prefix(count, p)
                s1 = _prefix(total, m) - _prefix(total, p)
                s2 = _prefix(squares, m) - _prefix(squares, p)
                slack = 1.0 - s_i
                loss += c * slack * slack + 2.0 * slack * s1 + s2
                grad[members[k]] -= 2.0 * (c * slack + s1)
            for k in range(a, b):
                s_k = scores[members[k]]
                _add(count, rank[k], 1.0)
                _add(total, rank[k], s_k)
                _add(squares, rank[k], s_k * s_k)
            a = b
        count[:] = 0.0
        total[:] = 0.0
        b = m
        while b > 0:  # downward in y: the tree holds the states of higher y
            a = b - 1
            while a > 0 and y[members[a - 1]] == y[members[b - 1]]:
                a -= 1
            for k in range(a, b):
                s_j = scores[members[k]]
                q = np.searchsorted(sorted_s, s_j + 1.0, side="left")  # s_i < s_j + 1
                grad[members[k]] += 2.0 * (_prefix(count, q) * (1.0 + s_j) - _prefix(total, q))
            for k in range(a, b):
                _add(count, rank[k], 1.0)
                _add(total, rank[k], scores[members[k]])
            b = a
    return loss, grad


@compile_kernel
def laplacian_plan(scores: np.ndarray, y: np.ndarray, order: np.ndarray, starts: np.ndarray):
    """What the pair Laplacian at ``scores`` needs that does not depend on u, per position
    of ``order`` (n,): the state's rank by score in its group, and the numbers of its
    group's scores at most s - 1 and below s + 1. Newton's CG calls the Laplacian many
    times at one w: this is computed once for them."""
    n = len(order)
    rank, below, above = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n, np.int64)
    for g in range(len(starts) - 1):
        members = order[starts[g] : starts[g + 1]]
        sorted_s, group_rank = _group_ranks(scores, members)
        for k in range(len(members)):
            s_k = scores[members[k]]
            rank[starts[g] + k] = group_rank[k]
            below[starts[g] + k] = np.searchsorted(sorted_s, s_k - 1.0, side="right")  # s_j > s_i - 1
            above[starts[g] + k] = np.searchsorted(sorted_s, s_k + 1.0, side="left")  # s_i < s_j + 1
    return rank, below, above


@compile_kernel
def planned_laplacian(u, rank, below, above, y: np.ndarray, order: np.ndarray, starts: np.ndarray):
    """L u (n,) for the pairs active at the scores that :func:`laplacian_plan` planned."""
    out = np.zeros(len(u))
    for g in range(len(starts) - 1):
        first = starts[g]
        members = order[first : starts[g + 1]]
        m = len(members)
        count, total = np.zeros(m + 1), np.zeros(m + 1)
        a = 0
        while a < m:  # upward in y: each state as the preferred one of its pairs
            b = a
            while b < m and y[members[b]] == y[members[a]]:
                b += 1
            for k in range(a, b):
                p = below[first + k]
                c = _prefix(count, m) - _prefix(count, p)
                out[members[k]] += c * u[members[k]] - (_prefix(total, m) - _prefix(total, p))
            for k in range(a, b):
                _add(count, rank[first + k], 1.0)
                _add(total, rank[first + k], u[members[k]])
            a = b
        count[:] = 0.0
        total[:] = 0.0
        b = m
        while b > 0:  # downward in y: each state as the other one
            a = b - 1
            while a > 0 and y[members[a - 1]] == y[members[b - 1]]:
                a -= 1
            for k in range(a, b):
                q = above[first + k]
                out[members[k]] += _prefix(count, q) * u[members[k]] - _prefix(total, q)
            for k in range(a, b):
                _add(count, rank[first + k], 1.0)
                _add(total, rank[first + k], u[members[k]])
            b = a
    return out


def active_laplacian(scores: np.ndarray, u: np.ndarray, y: np.ndarray, order: np.ndarray, starts: np.ndarray):
    """L u (n,) for the pairs active at ``scores``: sum over them of (e_i - e_j)(u_i - u_j)."""
    return planned_laplacian(u, *laplacian_plan(scores, y, order, starts), y, order, starts)


KENDALL_DIRECT_MAX = 4096  # beyond, the n^2 pairs cost more than scipy's O(n log n) count


@compile_kernel
def _pair_signs(x: np.ndarray, y: np.ndarray):
    """Over the pairs i < j: the sum of sign(x_i - x_j) sign(y_i - y_j), and the pairs
    tied in x and in y."""
    agree, x_ties, y_ties = 0, 0, 0
    n = len(x)
    for i in range(n):
        for j in range(i + 1, n):
            dx = (x[i] > x[j]) - (x[i] < x[j])
            dy = (y[i] > y[j]) - (y[i] < y[j])
            agree += dx * dy
            x_ties += dx == 0
            y_ties += dy == 0
    return agree, x_ties, y_ties


def kendall_tau(x: np.ndarray, y: np.ndarray) -> float:
    """Kendall's tau-b of two sequences (n,) of finite numbers, NaN when either is constant:
    the same integers and the same float arithmetic as ``scipy.stats.kendalltau``, so the
    same value to the bit (tested), without its import or its per-call cost. O(n^2) time,
    O(1) memory, up to KENDALL_DIRECT_MAX states; scipy's own for longer runs."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of one length, got {x.shape} and {y.shape}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("kendall_tau needs finite numbers")
    if len(x) > KENDALL_DIRECT_MAX:  # long runs: scipy's O(n log n) count, the same value
        from scipy.stats import kendalltau

        return float(kendalltau(x, y).statistic)
    total = len(x) * (len(x) - 1) // 2
    agree, x_ties, y_ties = (int(v) for v in _pair_signs(x, y))
    if total == 0 or x_ties == total or y_ties == total:
        return float("nan")
    tau = agree / np.sqrt(total - x_ties) / np.sqrt(total - y_ties)
    return float(np.minimum(1.0, max(-1.0, tau)))
