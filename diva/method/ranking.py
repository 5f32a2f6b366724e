"""Value learning from time order: RankSVM (DiVA) and ridge regression (REG-DiVA).

Both are scikit-learn estimators whose ``fit(X, y, groups)`` takes one group
per trajectory. A higher ``y`` is better, so DiVA passes ``y = -t``. Constraints
(pairs) exist only inside a group: every pair with ``y_i > y_j`` in the same
group asks for ``V(x_i) >= V(x_j) + 1`` (paper Eq. 2).

Solvers (no pair is ever materialised; groups of equal length are batched):

* ``loss="squared_hinge"`` (default): the primal objective
  ``1/2 |w|^2 + C sum_pairs max(0, 1 - (s_i - s_j))^2`` is minimised by
  Newton-CG (``scipy.optimize.minimize(method="trust-ncg")``) with the
  generalised Hessian (Chapelle & Keerthi 2010). Loss, gradient and
  Hessian-vector products use each group's T x T matrix of score differences:
  O(nnz(X) + sum_g T_g^2) per evaluation.
* ``loss="hinge"``: the paper's exact objective ``1/2 |w|^2 + C sum xi``, solved
  by the 1-slack cutting-plane method of SVM-rank (Joachims 2006): each cut is
  the most violated combination of pairs, found from the same T x T matrices,
  and the small dual QP over the cuts is solved on the simplex by SMO.
  It stops when the duality gap is below ``tol`` times the objective.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize
from sklearn.base import BaseEstimator
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.validation import check_array, check_is_fitted, validate_data

from diva.method.pair_sums import kendall_tau, laplacian_plan, planned_laplacian, squared_hinge_sums
from diva.method.validation import finite_number

LOSSES = ("squared_hinge", "hinge")


# --------------------------------------------------------------------------------------------
# input checks and the pair structure
# --------------------------------------------------------------------------------------------
def _check_X(estimator, X, reset: bool):
    """X as float64 (dense or CSR). With an estimator, ``reset`` records ``n_features_in_``
    (fit), otherwise X must have that many columns (scikit-learn's own check and message)."""
    kwargs = {"accept_sparse": "csr", "dtype": np.float64, "ensure_all_finite": True}
    if estimator is None:
        return check_array(X, input_name="X", **kwargs)
    return validate_data(estimator, X, reset=reset, **kwargs)


def _check_Xyg(estimator, X, y, groups, reset: bool):
    if y is None:  # scikit-learn's wording (check_requires_y_none)
        name = "this function" if estimator is None else type(estimator).__name__
        raise ValueError(f"{name} requires y to be passed, but the target y is None")
    X = _check_X(estimator, X, reset)
    try:
        y = check_array(y, ensure_2d=False, dtype=np.float64, input_name="y")
    except ValueError as exc:  # "could not convert string to float" does not name y
        if "could not convert" not in str(exc):
            raise
        raise ValueError(f"y must hold numbers (higher is better): {exc}") from None
    if y.ndim != 1 or len(y) != X.shape[0]:
        raise ValueError(f"y must be 1-D with one value per row of X ({X.shape[0]}), got shape {y.shape}")
    if groups is None:
        raise ValueError("groups is required: one trajectory id per row of X (pairs never cross groups)")
    return X, y, _check_groups(groups, X.shape[0])


def _check_groups(groups, n_rows: int) -> np.ndarray:
    """groups as a 1-D array of ``n_rows`` ids that sort: no NaN (NaN ids would merge into one
    group) and not a mix of kinds (numbers with strings)."""
    groups = np.asarray(groups)
    if groups.ndim != 1 or len(groups) != n_rows:
        raise ValueError(f"groups must be 1-D with one id per row of X ({n_rows}), got shape {groups.shape}")
    if groups.dtype.kind == "f" and not np.isfinite(groups).all():
        bad = groups[~np.isfinite(groups)][0].item()
        raise ValueError(f"groups must be finite trajectory ids, got {bad!r}")
    try:
        np.unique(groups)
    except TypeError:
        kinds = sorted({type(g).__name__ for g in groups.tolist()})
        raise ValueError(f"groups must be ids of one kind that sort, got {', '.join(kinds)}") from None
    return groups


@dataclass
class _Block:
    """Groups of one length T, batched: indices (G, T) into X, preference (G, T, T) float."""

    index: np.ndarray
    prefer: np.ndarray  # prefer[g, i, j] = 1 where y_i > y_j inside group g


class PairStructure:
    """The within-group preference pairs of (y, groups), kept per group, never materialised.

    The squared hinge's fit reads ``y``, ``order`` (the states by group, then by increasing
    y) and ``starts`` (where each group begins in ``order``) in O(n log n)
    (:mod:`diva.method.pair_sums`); :meth:`margins`, for the hinge and the dense reference
    objective, builds each group's (T, T) preferences when it is first called.
    """

    def __init__(self, y: np.ndarray, groups: np.ndarray, require_pairs: bool = True) -> None:
        labels, inverse = np.unique(groups, return_inverse=True)
        sizes = np.bincount(inverse, minlength=len(labels))
        if require_pairs and (sizes < 2).any():
            label = labels[int(np.argmax(sizes < 2))].item()
            raise ValueError(f"group {label!r} has a single state (1 sample): it gives no pair to rank")
        self.y = np.asarray(y, dtype=np.float64)
        self.order = np.lexsort((self.y, inverse)).astype(np.int64)
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        # pairs of a group of m states: (m^2 - sum over equal-y blocks of their size^2) / 2
        sorted_y, sorted_group = self.y[self.order], inverse[self.order]
        # the blocks of equal (group, y) are runs of ``order``, which sorts by both
        edges = np.flatnonzero((sorted_group[1:] != sorted_group[:-1]) | (sorted_y[1:] != sorted_y[:-1])) + 1
        ties = np.diff(np.concatenate([[0], edges, [len(sorted_y)]]))
        self.n_pairs = int(
            (int((sizes.astype(np.int64) ** 2).sum()) - int((ties.astype(np.int64) ** 2).sum())) // 2
        )
        if require_pairs and self.n_pairs == 0:
            raise ValueError("no group has two states with different y: there is nothing to rank")
        self.n_groups = len(labels)
        self.group_labels = labels
        self._inverse = inverse
        self._blocks: list[_Block] | None = None

    @property
    def blocks(self) -> list[_Block]:
        """The groups batched by length, with their dense (G, T, T) preferences."""
        if self._blocks is None:
            by_size: dict[int, list[np.ndarray]] = {}
            for g in range(self.n_groups):
                idx = np.flatnonzero(self._inverse == g)
                by_size.setdefault(len(idx), []).append(idx)
            self._blocks = []
            for _size, idxs in sorted(by_size.items()):
                index = np.stack(idxs)
                yy = self.y[index]
                self._blocks.append(_Block(index, (yy[:, :, None] > yy[:, None, :]).astype(np.float64)))
        return self._blocks

    def margins(self, scores: np.ndarray):
        """Yield (block, active, d) with d = 1 - (s_i - s_j) and active = prefer & (d > 0)."""
        for block in self.blocks:
            s = scores[block.index]
            d = 1.0 - (s[:, :, None] - s[:, None, :])
            active = block.prefer * (d > 0)
            yield block, active, d


def _scatter(block: _Block, values: np.ndarray, out: np.ndarray) -> None:
    """Add per-state values of a block (G, T) into ``out`` (n_samples,); indices are unique."""
    out[block.index.ravel()] += values.ravel()


# --------------------------------------------------------------------------------------------
# the estimators
# --------------------------------------------------------------------------------------------
class _ValueEstimator(BaseEstimator):
    """Shared parts: the value V, and ``score`` as within-group pairwise accuracy."""

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.sparse = True  # CSR X is used as it is
        tags.target_tags.required = True  # y orders the states (DiVA: y = -t)
        tags.target_tags.one_d_labels = True
        return tags

    def decision_function(self, X) -> np.ndarray:
        """The value V of each row of X, shape (n_samples,)."""
        check_is_fitted(self, "coef_")
        X = _check_X(self, X, reset=False)
        return np.asarray(X @ self.coef_).ravel() + getattr(self, "intercept_", 0.0)

    def score(self, X, y, groups=None) -> float:
        """Mean over groups of the share of within-group pairs (y_i > y_j) ranked V_i > V_j.

        Ties in V count one half.
        """
        check_is_fitted(self, "coef_")
        X, y, groups = _check_Xyg(self, X, y, groups, reset=False)
        return pairwise_accuracy(self.decision_function(X), y, groups)


class RankSVM(_ValueEstimator):
    """Linear RankSVM of paper Eq. (2), constraints only within groups.

    Parameters
    ----------
    C : float, default 1e-5
        Weight of the pair losses against ``1/2 |w|^2``.
    loss : {"squared_hinge", "hinge"}, default "squared_hinge"
    tol : float, default 1e-6
        Squared hinge: gradient-norm tolerance, relative to the first gradient; the fit
        also goes on until the objective is within ``OBJECTIVE_GAP`` (1e-10, relative) of
        its minimum, so a ``tol`` looser than that rule changes nothing, a tighter one
        goes further. Hinge: duality-gap tolerance, relative to the objective.
    max_iter : int, default 200
        Newton iterations, or cutting planes. A fit that uses them all before its
        stopping rule holds warns (``sklearn.exceptions.ConvergenceWarning``), as
        scikit-learn's solvers do.
    warm_start : bool, default False
        Squared hinge: start Newton from the previous ``coef_`` (when it has the right
        length) instead of zero, as scikit-learn's ``warm_start``; the stopping rule stays
        relative to the gradient at zero, so the solution's accuracy does not change.
        Useful along a grid of C. The hinge solver always starts afresh.

    Attributes
    ----------
    coef_ : ndarray (n_features,)   the weights w; V(x) = <w, x>
    objective_ : float              the objective reached
    n_iter_ : int
    n_pairs_ : int                  the within-group constraints
    n_features_in_ : int
    """

    def __init__(
        self,
        C: float = 1e-5,
        loss: str = "squared_hinge",
        tol: float = 1e-6,
        max_iter: int = 200,
        warm_start: bool = False,
    ):
        self.C = C
        self.loss = loss
        self.tol = tol
        self.max_iter = max_iter
        self.warm_start = warm_start

    def _validate_params(self) -> None:
        if not (finite_number(self.C) and self.C > 0):
            raise ValueError(f"C must be a positive finite number, got {self.C!r}")
        if not (isinstance(self.loss, str) and self.loss in LOSSES):
            raise ValueError(f"loss must be one of {LOSSES}, got {self.loss!r}")
        if not (finite_number(self.tol) and self.tol > 0):
            raise ValueError(f"tol must be a positive finite number, got {self.tol!r}")
        if not (
            isinstance(self.max_iter, (int, np.integer))
            and not isinstance(self.max_iter, bool)
            and self.max_iter >= 1
        ):
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise ValueError(f"warm_start must be a bool, got {self.warm_start!r}")

    def fit(self, X, y, groups=None) -> RankSVM:
        """Learn w from the within-group order of y. Returns self.

        X: (n_samples, n_features), dense or CSR; y: (n_samples,), higher is better
        (DiVA: y = -t); groups: (n_samples,), one trajectory id per row: pairs are
        only made inside a group.
        """
        self._validate_params()
        X, y, groups = _check_Xyg(self, X, y, groups, reset=True)
        pairs = PairStructure(y, groups)
        self.n_pairs_ = pairs.n_pairs
        if self.loss == "squared_hinge":
            previous = getattr(self, "coef_", None) if self.warm_start else None
            w0 = previous if previous is not None and previous.shape == (X.shape[1],) else None
            fit = _fit_squared_hinge(X, pairs, float(self.C), self.tol, self.max_iter, w0)
            w, obj, n_iter, converged = fit
        else:
            w, obj, n_iter, converged = _fit_hinge(X, pairs, float(self.C), self.tol, self.max_iter)
        self.coef_ = w
        self.objective_ = obj
        self.n_iter_ = n_iter
        if not converged:
            warnings.warn(
                f"RankSVM ({self.loss}, C={self.C}) stopped at max_iter={self.max_iter} before its "
                "stopping rule held; increase max_iter",
                ConvergenceWarning,
                stacklevel=2,
            )
        return self

    def objective(self, X, y, groups) -> float:
        """The objective of Eq. (2) (with this estimator's loss) at the fitted weights."""
        check_is_fitted(self, "coef_")
        X, y, groups = _check_Xyg(self, X, y, groups, reset=False)
        return rank_objective(self.coef_, X, PairStructure(y, groups), float(self.C), self.loss)


class RegressionValue(_ValueEstimator):
    """REG-DiVA (§4.4): ridge regression of V on y (DiVA passes y = -t).

    ``groups`` is accepted for a uniform API and ignored by ``fit``: regression
    compares values across trajectories, which is exactly its weakness. Without
    ``groups``, ``score`` takes all rows as one trajectory.

    Attributes: ``coef_`` (n_features,), ``intercept_``, ``n_features_in_``.
    """

    def __init__(self, alpha: float = 1.0):
        self.alpha = alpha

    def _validate_params(self) -> None:
        if not (finite_number(self.alpha) and self.alpha > 0):
            raise ValueError(f"alpha must be a positive finite number, got {self.alpha!r}")

    def fit(self, X, y, groups=None) -> RegressionValue:
        """Ridge regression of y on X. Returns self. X: (n_samples, n_features), dense or
        CSR; y: (n_samples,); groups: (n_samples,) or None, checked as RankSVM checks them,
        then ignored."""
        self._validate_params()
        groups = np.zeros(np.shape(y)[:1]) if groups is None else groups
        X, y, groups = _check_Xyg(self, X, y, groups, reset=True)
        PairStructure(y, groups)  # same bad-input rules as RankSVM
        from sklearn.linear_model import Ridge  # imported here: it alone needs sklearn.linear_model

        ridge = Ridge(alpha=self.alpha, fit_intercept=True).fit(X, y)
        self.coef_ = np.asarray(ridge.coef_, dtype=np.float64).ravel()
        self.intercept_ = float(ridge.intercept_)
        return self

    def score(self, X, y, groups=None) -> float:
        """As :meth:`RankSVM.score`; without ``groups``, all rows are one trajectory."""
        return super().score(X, y, np.zeros(np.shape(y)[:1]) if groups is None else groups)


# --------------------------------------------------------------------------------------------
# objective and solvers
# --------------------------------------------------------------------------------------------
def rank_objective(w: np.ndarray, X, pairs: PairStructure, C: float, loss: str) -> float:
    """1/2 |w|^2 + C * sum over within-group pairs of the (squared) hinge of s_i - s_j."""
    scores = np.asarray(X @ w).ravel()
    total = 0.0
    for _block, active, d in pairs.margins(scores):
        total += float((active * (d * d if loss == "squared_hinge" else d)).sum())
    return 0.5 * float(w @ w) + C * total


OBJECTIVE_GAP = 1e-10  # the squared hinge fit's objective: at most this far above its minimum, relative


def _fit_squared_hinge(X, pairs: PairStructure, C: float, tol: float, max_iter: int, w0=None):
    """Trust-region Newton-CG on the primal; the pairs' sums in O(n log n) per evaluation
    (:mod:`diva.method.pair_sums`), never the pairs themselves. It stops when the gradient
    is below ``tol`` times its norm at w = 0 and the objective is within OBJECTIVE_GAP
    (relative) of its minimum."""
    Xt = X.T.tocsr() if sp.issparse(X) else np.ascontiguousarray(X.T)
    state: dict[str, object] = {}

    def fun_grad(w):
        scores = np.asarray(X @ w, dtype=np.float64).ravel()
        loss, g_s = squared_hinge_sums(scores, pairs.y, pairs.order, pairs.starts)
        state["scores"], state["w"], state["plan"] = scores, w.copy(), None
        grad = w + C * np.asarray(Xt @ g_s).ravel()
        return 0.5 * float(w @ w) + C * loss, grad

    def hessp(w, v):
        if "w" not in state or not np.array_equal(state["w"], w):
            fun_grad(w)
        u = np.asarray(X @ v, dtype=np.float64).ravel()
        if state["plan"] is None:  # once per w: CG asks for many products at one w
            state["plan"] = laplacian_plan(state["scores"], pairs.y, pairs.order, pairs.starts)
        lu = planned_laplacian(u, *state["plan"], pairs.y, pairs.order, pairs.starts)
        return v + 2.0 * C * np.asarray(Xt @ lu).ravel()

    g0 = np.linalg.norm(fun_grad(np.zeros(X.shape[1]))[1])  # the stopping rule's scale
    start = np.zeros(X.shape[1]) if w0 is None else np.array(w0, dtype=np.float64)
    options = {"gtol": max(tol * g0, 1e-300), "maxiter": max_iter}
    result = minimize(fun_grad, start, jac=True, hessp=hessp, method="trust-ncg", options=options)
    iterations = int(result.nit)
    # The objective is 1-strongly convex (its 1/2 |w|^2), so f(w) - f* <= |grad f(w)|^2 / 2:
    # where the gradient rule leaves more than OBJECTIVE_GAP of f, Newton goes on until not.
    gap_gtol = math.sqrt(2.0 * OBJECTIVE_GAP * max(float(result.fun), 1e-300))
    if np.linalg.norm(result.jac) > gap_gtol and iterations < max_iter:
        options = {"gtol": gap_gtol, "maxiter": max_iter - iterations}
        result = minimize(fun_grad, result.x, jac=True, hessp=hessp, method="trust-ncg", options=options)
        iterations += int(result.nit)
    target = min(tol * g0, math.sqrt(2.0 * OBJECTIVE_GAP * max(float(result.fun), 1e-300)))
    converged = iterations < max_iter or np.linalg.norm(result.jac) <= target
    return result.x, float(result.fun), iterations, bool(converged)


def _fit_hinge(X, pairs: PairStructure, C: float, tol: float, max_iter: int):
    """1-slack cutting planes (Joachims 2006) with an SMO solver for the dual QP."""
    n, dim = X.shape
    Xt = X.T.tocsr() if sp.issparse(X) else np.ascontiguousarray(X.T)
    cuts_g: list[np.ndarray] = [np.zeros(dim)]  # cut 0 is (0, 0): it carries the slack of sum(alpha) <= C
    cuts_b: list[float] = [0.0]
    alpha = np.array([C])
    w = np.zeros(dim)
    best = (np.inf, w)
    n_cuts = 0
    converged = False
    for n_cuts in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        scores = np.asarray(X @ w).ravel()
        coeff = np.zeros(n)
        violated = 0.0
        hinge = 0.0
        for block, active, d in pairs.margins(scores):
            _scatter(block, active.sum(axis=2) - active.sum(axis=1), coeff)
            violated += float(active.sum())
            hinge += float((active * d).sum())
        primal = 0.5 * float(w @ w) + C * hinge
        if primal < best[0]:
            best = (primal, w.copy())
        cuts_g.append(np.asarray(Xt @ coeff).ravel())
        cuts_b.append(violated)
        G = np.array([[gi @ gj for gj in cuts_g] for gi in cuts_g])
        b = np.array(cuts_b)
        alpha = _simplex_qp(G, b, np.append(alpha, 0.0), C)
        w = np.sum(alpha[:, None] * np.array(cuts_g), axis=0)
        dual = float(alpha @ b - 0.5 * alpha @ G @ alpha)
        if best[0] - dual <= tol * max(abs(best[0]), 1e-12):
            converged = True
            break
    # the last QP solution is usually the best primal point; re-check it
    scores = np.asarray(X @ w).ravel()
    final = 0.5 * float(w @ w) + C * sum(float((a * d).sum()) for _b, a, d in pairs.margins(scores))
    if final < best[0]:
        best = (final, w)
    return best[1], float(best[0]), n_cuts, converged


def _simplex_qp(G: np.ndarray, b: np.ndarray, alpha: np.ndarray, C: float, max_iter: int = 200_000):
    """max b.a - 1/2 a'Ga  over  a >= 0, sum(a) = C, by SMO on pairs of coordinates."""
    alpha = alpha * (C / alpha.sum()) if alpha.sum() > 0 else np.full(len(b), C / len(b))
    grad = b - G @ alpha
    scale = max(float(np.abs(b).max()), 1.0)
    diag = np.diag(G)
    for _ in range(max_iter):
        up = int(np.argmax(grad))
        support = np.flatnonzero(alpha > 0)
        down = int(support[np.argmin(grad[support])])
        gap = grad[up] - grad[down]
        if gap <= 1e-13 * scale or up == down:
            break
        curvature = diag[up] + diag[down] - 2 * G[up, down]
        step = alpha[down] if curvature <= 0 else min(alpha[down], gap / curvature)
        alpha[up] += step
        alpha[down] -= step
        grad -= step * (G[:, up] - G[:, down])
    return alpha


# --------------------------------------------------------------------------------------------
# metrics and model selection without ground truth
# --------------------------------------------------------------------------------------------
def pairwise_accuracy(values: np.ndarray, y: np.ndarray, groups: np.ndarray) -> float:
    """Mean over groups of the share of pairs y_i > y_j with values_i > values_j (ties 1/2)."""
    values = np.asarray(values, dtype=np.float64)
    accs = []
    for label in np.unique(groups):
        idx = np.flatnonzero(groups == label)
        yy, vv = y[idx], values[idx]
        prefer = yy[:, None] > yy[None, :]
        if not prefer.any():
            continue
        diff = vv[:, None] - vv[None, :]
        right = (diff > 0) + 0.5 * (diff == 0)
        accs.append(float(right[prefer].mean()))
    if not accs:
        raise ValueError("no group has two states with different y")
    return float(np.mean(accs))


def kendall_tau_by_group(values: np.ndarray, y: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Kendall's tau between values and y inside each group, one per group (sorted ids)."""
    taus = []
    for label in np.unique(groups):
        idx = np.flatnonzero(groups == label)
        taus.append(kendall_tau(values[idx], y[idx]))
    return np.asarray(taus, dtype=np.float64)


@dataclass(frozen=True)
class Selection:
    """The outcome of :func:`select_regularization`.

    param: the parameter's name; best: its chosen value; values: the candidates;
    mean_tau: mean held-out Kendall tau per candidate; taus: (candidates, groups).
    """

    param: str
    best: float
    values: tuple[float, ...]
    mean_tau: tuple[float, ...]
    taus: np.ndarray


def select_regularization(estimator, X, y, groups, values, param: str | None = None) -> Selection:
    """Choose C (RankSVM) or alpha (RegressionValue) by leave-one-trajectory-out Kendall tau.

    For each candidate, each trajectory is held out in turn, the estimator is
    fitted on the others and scored by Kendall's tau between its V and y on the
    held-out one. The criterion needs no ground truth, so it works on real logs.
    """
    from sklearn.base import clone

    if param is None:
        param = "C" if isinstance(estimator, RankSVM) else "alpha"
    X, y, groups = _check_Xyg(None, X, y, groups, reset=True)
    labels = np.unique(groups)
    if len(labels) < 2:
        raise ValueError("leave-one-trajectory-out selection needs at least two trajectories")
    values = tuple(float(v) for v in values)
    if not values:
        raise ValueError("values must name at least one candidate")
    taus = np.empty((len(values), len(labels)))
    for i, value in enumerate(values):
        for j, label in enumerate(labels):
            train = groups != label
            model = clone(estimator).set_params(**{param: value})
            model.fit(X[train], y[train], groups[train])
            held = ~train
            taus[i, j] = kendall_tau(model.decision_function(X[held]), y[held])
    mean_tau = np.nanmean(taus, axis=1)
    best = values[int(np.nanargmax(mean_tau))]
    return Selection(param, best, values, tuple(float(t) for t in mean_tau), taus)
