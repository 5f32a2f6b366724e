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
def active_laplacian(scores: np.ndarray, u: np.ndarray, y: np.ndarray, order: np.ndarray, starts: np.ndarray):
    """L u (n,) for the pairs active at ``scores``: sum over them of (e_i - e_j)(u_i - u_j)."""
    out = np.zeros(len(scores))
    for g in range(len(starts) - 1):
        members = order[starts[g] : starts[g + 1]]
        m = len(members)
        sorted_s, rank = _group_ranks(scores, members)
        count, total = np.zeros(m + 1), np.zeros(m + 1)
        a = 0
        while a < m:  # upward in y: each state as the preferred one of its pairs
            b = a
            while b < m and y[members[b]] == y[members[a]]:
                b += 1
            for k in range(a, b):
                p = np.searchsorted(sorted_s, scores[members[k]] - 1.0, side="right")  # s_j > s_i - 1
                c = _prefix(count, m) - _prefix(count, p)
                out[members[k]] += c * u[members[k]] - (_prefix(total, m) - _prefix(total, p))
            for k in range(a, b):
                _add(count, rank[k], 1.0)
                _add(total, rank[k], u[members[k]])
            a = b
        count[:] = 0.0
        total[:] = 0.0
        b = m
        while b > 0:  # downward in y: each state as the other one
            a = b - 1
            while a > 0 and y[members[a - 1]] == y[members[b - 1]]:
                a -= 1
            for k in range(a, b):
                q = np.searchsorted(sorted_s, scores[members[k]] + 1.0, side="left")  # s_i < s_j + 1
                out[members[k]] += _prefix(count, q) * u[members[k]] - _prefix(total, q)
            for k in range(a, b):
                _add(count, rank[k], 1.0)
                _add(total, rank[k], u[members[k]])
            b = a
    return out
