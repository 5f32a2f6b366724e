"""diva.method.ranking: RankSVM, RegressionValue, model selection."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
import sklearn
from scipy.stats import kendalltau
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.svm import LinearSVC

from diva.method.ranking import (
    PairStructure,
    RankSVM,
    RegressionValue,
    kendall_tau_by_group,
    pairwise_accuracy,
    rank_objective,
    select_regularization,
)


def drifting_data(groups=4, steps=15, features=6, seed=0, noise=1.0):
    """Trajectories whose features drift along t, as DiVA's do."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=features)
    t = np.tile(np.arange(steps), groups)
    X = rng.normal(scale=noise, size=(groups * steps, features)) - 0.3 * t[:, None] * direction
    return X, -t.astype(float), np.repeat(np.arange(groups), steps)


def materialised_pairs(X, y, groups):
    """Pair differences, every other one flipped with label -1 (the same loss terms)."""
    diffs = []
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        for i in idx:
            for j in idx:
                if y[i] > y[j]:
                    diffs.append(X[i] - X[j])
    Z = np.array(diffs)
    labels = np.ones(len(Z))
    Z[1::2] *= -1
    labels[1::2] = -1
    return Z, labels


@pytest.mark.parametrize("loss", ["squared_hinge", "hinge"])
@pytest.mark.parametrize("C", [1e-3, 0.1])
def test_matches_linearsvc_on_materialised_pairs(loss, C):
    X, y, groups = drifting_data()
    Z, labels = materialised_pairs(X, y, groups)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        svc = LinearSVC(
            C=C, loss=loss, fit_intercept=False, tol=1e-12, max_iter=1_000_000, random_state=0
        ).fit(Z, labels)
    ours = RankSVM(C=C, loss=loss, tol=1e-10, max_iter=500).fit(X, y, groups)
    ref_w = svc.coef_.ravel()
    pairs = PairStructure(y, groups)
    ref_obj = rank_objective(ref_w, X, pairs, C, loss)
    assert abs(ours.objective_ - ref_obj) <= 1e-4 * ref_obj
    assert np.linalg.norm(ours.coef_ - ref_w) <= 1e-4 * np.linalg.norm(ref_w)
    assert ours.objective(X, y, groups) == pytest.approx(ours.objective_, rel=1e-12)
    assert ours.n_pairs_ == len(Z)


def test_sparse_and_dense_agree():
    X, y, groups = drifting_data(features=20)
    X[np.abs(X) < 1.0] = 0
    dense = RankSVM(C=0.01).fit(X, y, groups).coef_
    sparse = RankSVM(C=0.01).fit(sp.csr_matrix(X), y, groups).coef_
    np.testing.assert_allclose(dense, sparse, rtol=1e-8, atol=1e-12)


def test_unequal_group_lengths_are_handled():
    X, y, groups = drifting_data(groups=3, steps=12)
    keep = ~((groups == 1) & (y < -7))  # group 1 is shorter
    Z, labels = materialised_pairs(X[keep], y[keep], groups[keep])
    ours = RankSVM(C=0.05, tol=1e-10).fit(X[keep], y[keep], groups[keep])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        ref = LinearSVC(C=0.05, fit_intercept=False, tol=1e-12, max_iter=1_000_000, random_state=0).fit(
            Z, labels
        )
    np.testing.assert_allclose(ours.coef_, ref.coef_.ravel(), rtol=1e-4, atol=1e-8)


def test_no_pair_crosses_trajectories():
    X, y, groups = drifting_data()
    shifted = X.copy()
    shifted[groups == 2] += 50.0  # one trajectory is far brighter: only across-group pairs would notice
    a = RankSVM(C=0.01, tol=1e-10).fit(X, y, groups).coef_
    b = RankSVM(C=0.01, tol=1e-10).fit(shifted, y, groups).coef_
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-10)
    # one big group would pair states across trajectories and change the answer
    c = RankSVM(C=0.01).fit(shifted, y, np.zeros(len(y))).coef_
    assert np.linalg.norm(c - a) > 1e-3 * np.linalg.norm(a)


def test_learns_the_time_order():
    X, y, groups = drifting_data(groups=6, steps=30, seed=3)
    model = RankSVM(C=0.01).fit(X[groups < 5], y[groups < 5], groups[groups < 5])
    held = groups == 5
    assert model.score(X[held], y[held], groups[held]) > 0.9
    assert kendall_tau_by_group(model.decision_function(X[held]), y[held], groups[held])[0] > 0.8


def test_sklearn_conventions():
    est = RankSVM(C=0.5, loss="hinge", tol=1e-3, max_iter=7)
    assert est.get_params() == {"C": 0.5, "loss": "hinge", "tol": 1e-3, "max_iter": 7, "warm_start": False}
    copy = clone(est)
    assert copy.get_params() == est.get_params() and not hasattr(copy, "coef_")
    X, y, groups = drifting_data()
    with pytest.warns(ConvergenceWarning, match="max_iter=7"):  # 7 cuts do not close the gap here
        assert est.fit(X, y, groups) is est
    assert est.coef_.shape == (X.shape[1],) and est.n_features_in_ == X.shape[1]
    reg = RegressionValue(alpha=2.0)
    assert reg.fit(X, y, groups) is reg and reg.get_params() == {"alpha": 2.0}
    assert reg.decision_function(X).shape == (len(X),)
    with pytest.raises(sklearn.exceptions.NotFittedError):
        RankSVM().decision_function(X)


def test_gridsearch_with_groupkfold_and_metadata_routing():
    X, y, groups = drifting_data(groups=6, steps=12)
    seen = []

    class Spy(RankSVM):
        def fit(self, X, y, groups=None):
            seen.append(("fit", np.unique(groups).tolist()))
            return super().fit(X, y, groups)

        def score(self, X, y, groups=None):
            seen.append(("score", np.unique(groups).tolist()))
            return super().score(X, y, groups)

    with sklearn.config_context(enable_metadata_routing=True):
        est = Spy().set_fit_request(groups=True).set_score_request(groups=True)
        search = GridSearchCV(est, {"C": [1e-3, 1e-1]}, cv=GroupKFold(n_splits=3), refit=False)
        search.fit(X, y, groups=groups)
    assert len(search.cv_results_["mean_test_score"]) == 2
    # each C's score recomputed by hand: the held-out folds' within-run pairwise accuracy
    expected = [
        np.mean(
            [
                pairwise_accuracy(
                    RankSVM(C=C).fit(X[tr], y[tr], groups[tr]).decision_function(X[te]), y[te], groups[te]
                )
                for tr, te in GroupKFold(n_splits=3).split(X, y, groups)
            ]
        )
        for C in (1e-3, 1e-1)
    ]
    np.testing.assert_allclose(search.cv_results_["mean_test_score"], expected)
    assert min(expected) > 0.5  # better than chance: the comparison is with a real ranking
    fits = [g for kind, g in seen if kind == "fit"]
    scores = [g for kind, g in seen if kind == "score"]
    assert len(fits) == 6 and len(scores) >= 6
    assert all(len(g) == 4 for g in fits) and all(len(g) == 2 for g in scores)


def test_score_is_within_group_pairwise_accuracy():
    y = np.array([0.0, -1, -2, 0, -1])
    groups = np.array([0, 0, 0, 1, 1])
    v = np.array([3.0, 2, 1, 0, 5])  # group 0 perfect, group 1 reversed
    assert pairwise_accuracy(v, y, groups) == pytest.approx(0.5)
    v2 = np.array([3.0, 3, 1, 1, 0])  # one tie in group 0: 2.5 / 3
    assert pairwise_accuracy(v2, y, groups) == pytest.approx((2.5 / 3 + 1) / 2)


def test_regression_value_is_ridge_on_minus_t():
    X, y, groups = drifting_data()
    reg = RegressionValue(alpha=1.0).fit(X, y, groups)
    ref = sklearn.linear_model.Ridge(alpha=1.0).fit(X, y)
    np.testing.assert_allclose(reg.decision_function(X), ref.predict(X))


def test_select_regularization_prefers_the_better_value():
    X, y, groups = drifting_data(groups=5, steps=20, noise=3.0, seed=4)
    sel = select_regularization(RankSVM(), X, y, groups, [1e-6, 1e-2, 1e2])
    assert sel.param == "C" and sel.best in sel.values
    assert sel.taus.shape == (3, 5)
    # each tau recomputed here: the held-out trajectory's Kendall tau between V and y (= -t),
    # which is positive when V orders the run in time
    expected = np.zeros((3, 5))
    for i, C in enumerate(sel.values):
        for j, held in enumerate(np.unique(groups)):
            train = groups != held
            model = RankSVM(C=C).fit(X[train], y[train], groups[train])
            expected[i, j] = kendalltau(model.decision_function(X[~train]), y[~train]).statistic
    np.testing.assert_allclose(sel.taus, expected)
    assert expected.mean(axis=1).min() > 0.3  # the data drift along t: every C orders the held-out runs
    assert sel.best == [1e-6, 1e-2, 1e2][int(np.argmax(expected.mean(axis=1)))]  # the best of the recomputed
    sel_r = select_regularization(RegressionValue(), X, y, groups, [0.1, 10.0])
    assert sel_r.param == "alpha"
    expected_r = np.zeros((2, 5))  # the same held-out taus, for ridge's alpha
    for i, alpha in enumerate((0.1, 10.0)):
        for j, held in enumerate(np.unique(groups)):
            train = groups != held
            model = RegressionValue(alpha=alpha).fit(X[train], y[train], groups[train])
            expected_r[i, j] = kendalltau(model.decision_function(X[~train]), y[~train]).statistic
    np.testing.assert_allclose(sel_r.taus, expected_r)
    assert sel_r.best == (0.1, 10.0)[int(np.argmax(expected_r.mean(axis=1)))]


@pytest.mark.parametrize("Est", [RankSVM, RegressionValue])
def test_bad_input(Est):
    X, y, groups = drifting_data()
    with pytest.raises(ValueError, match="single state"):
        g = groups.copy()
        g[0] = 99
        Est().fit(X, y, g)
    bad = X.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        Est().fit(bad, y, groups)
    bad[3, 2] = np.inf
    with pytest.raises(ValueError, match="infinity"):
        Est().fit(bad, y, groups)
    with pytest.raises(ValueError, match="y must be 1-D"):
        Est().fit(X, y[:-1], groups)
    with pytest.raises(ValueError, match="groups must be"):
        Est().fit(X, y, groups[:-1])
    with pytest.raises(ValueError):
        Est().fit(np.zeros((0, 6)), np.zeros(0), np.zeros(0))
    fitted = Est().fit(X, y, groups)
    with pytest.raises(ValueError, match="features"):
        fitted.decision_function(X[:, :-1])


def test_groups_are_required_and_params_checked():
    X, y, groups = drifting_data()
    with pytest.raises(ValueError, match="groups is required"):
        RankSVM().fit(X, y)
    with pytest.raises(ValueError, match="loss"):
        RankSVM(loss="logistic").fit(X, y, groups)
    with pytest.raises(ValueError, match="C must"):
        RankSVM(C=-1).fit(X, y, groups)
    with pytest.raises(ValueError, match="alpha"):
        RegressionValue(alpha=0).fit(X, y, groups)


def test_warm_start_reaches_the_same_solution_in_fewer_iterations():
    X, y, groups = drifting_data()
    cold = {C: RankSVM(C=C).fit(X, y, groups) for C in (1e-3, 1e-2, 1e-1)}
    warm = RankSVM(warm_start=True)
    for C in (1e-3, 1e-2, 1e-1):
        warm.set_params(C=C).fit(X, y, groups)
        assert warm.objective_ == pytest.approx(cold[C].objective_, rel=1e-8)
        np.testing.assert_allclose(warm.coef_, cold[C].coef_, rtol=1e-4, atol=1e-8)
    assert warm.n_iter_ < cold[1e-1].n_iter_  # started from the C = 1e-2 solution
    with pytest.raises(ValueError, match="warm_start"):
        RankSVM(warm_start="yes").fit(X, y, groups)


@pytest.mark.parametrize("C", [10**400, True, "1e-5", float("nan"), -1.0])
def test_bad_C_is_a_value_error_naming_it(C):
    X, y, groups = drifting_data()
    with pytest.raises(ValueError, match="C must be"):
        RankSVM(C=C).fit(X, y, groups)


@pytest.mark.parametrize(
    ("y", "groups", "pairs"),
    [
        ([0, 1, 1, 2], [0, 0, 1, 1], 2),  # y = 1 in both groups: not one tied block
        ([1, 1, 1], [0, 0, 0], 0),  # every state tied
        ([np.inf, np.inf, 1], [0, 0, 0], 2),  # two tied infinities: one block, as np.unique has it
        ([3, 2, 2, 1, 0], [5, 5, 5, 5, 5], 9),  # 10 pairs less the tied one
    ],
)
def test_the_pair_count_by_hand(y, groups, pairs):
    assert PairStructure(np.asarray(y, dtype=float), np.asarray(groups), require_pairs=False).n_pairs == pairs


def test_the_pair_sums_equal_a_loop_over_every_pair():
    from diva.method.pair_sums import active_laplacian, squared_hinge_sums

    rng = np.random.default_rng(11)
    for _ in range(4):
        n = 70
        groups = rng.integers(0, 5, n)  # groups of uneven sizes
        y = rng.integers(0, 9, n).astype(float)  # ties in y: no pair between them
        scores, u = rng.normal(0.0, 1.5, n), rng.normal(size=n)  # margins on both sides of 0
        loss, grad, lap = 0.0, np.zeros(n), np.zeros(n)
        for i in range(n):
            for j in range(n):
                d = 1.0 - (scores[i] - scores[j])
                if groups[i] == groups[j] and y[i] > y[j] and d > 0:
                    loss += d * d
                    grad[i] -= 2 * d
                    grad[j] += 2 * d
                    lap[i] += u[i] - u[j]
                    lap[j] += u[j] - u[i]
        pairs = PairStructure(y, groups)
        assert pairs.n_pairs == sum(
            int(groups[i] == groups[j] and y[i] > y[j]) for i in range(n) for j in range(n)
        )
        got_loss, got_grad = squared_hinge_sums(scores, pairs.y, pairs.order, pairs.starts)
        assert got_loss == pytest.approx(loss, rel=1e-12) and loss > 10
        np.testing.assert_allclose(got_grad, grad, rtol=0, atol=1e-12)
        got_lap = active_laplacian(scores, u, pairs.y, pairs.order, pairs.starts)
        np.testing.assert_allclose(got_lap, lap, rtol=0, atol=1e-12)


def test_kendall_tau_is_scipys_to_the_bit_with_ties_and_constants():
    from scipy.stats import kendalltau

    from diva.method.pair_sums import kendall_tau

    rng = np.random.default_rng(11)
    for n in (2, 3, 7, 33, 34, 128):
        for trial in range(12):
            x = rng.integers(0, 4, n).astype(float) if trial % 3 == 0 else rng.normal(size=n)
            y = -np.arange(n, dtype=float) if trial % 2 else rng.integers(0, 3, n).astype(float)
            expected = kendalltau(x, y).statistic
            got = kendall_tau(x, y)
            assert (np.isnan(expected) and np.isnan(got)) or got == expected, (n, trial)
    assert kendall_tau(np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0])) == -1.0  # by hand
    # by hand: pairs (0,1) +1, (0,2) -1, (1,2) -1 -> (1 - 2) / 3
    assert kendall_tau(np.array([1.0, 2.0, 0.0]), np.array([1.0, 2.0, 3.0])) == pytest.approx(-1 / 3)
    assert np.isnan(kendall_tau(np.ones(5), np.arange(5.0)))


def test_kendall_tau_of_long_runs_is_scipys_and_non_finite_input_is_refused():
    from scipy.stats import kendalltau

    from diva.method.pair_sums import KENDALL_DIRECT_MAX, kendall_tau

    rng = np.random.default_rng(5)
    x, y = rng.normal(size=KENDALL_DIRECT_MAX + 200), -np.arange(KENDALL_DIRECT_MAX + 200.0)
    for n in (KENDALL_DIRECT_MAX, KENDALL_DIRECT_MAX + 200):  # the n^2 count, then scipy's own
        assert kendall_tau(x[:n], y[:n]) == kendalltau(x[:n], y[:n]).statistic
    with pytest.raises(ValueError, match="finite"):
        kendall_tau(np.array([1.0, np.nan, 2.0]), np.arange(3.0))


@pytest.mark.parametrize("loss", ["squared_hinge", "hinge"])
def test_a_fit_cut_short_by_max_iter_warns_and_a_converged_one_does_not(loss):
    """scikit-learn's solvers warn when max_iter ends them early: the objective is then
    measurably above the converged one (computed by a fit with a large budget)."""
    X, y, groups = drifting_data(groups=4, steps=30, features=40, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        done = RankSVM(C=0.1, loss=loss, max_iter=2000).fit(X, y, groups)
    with pytest.warns(ConvergenceWarning, match=f"{loss}, C=0.1\\) stopped at max_iter=1"):
        short = RankSVM(C=0.1, loss=loss, max_iter=1).fit(X, y, groups)
    assert short.objective_ > done.objective_ * (1 + 1e-6)
    assert short.n_iter_ == 1 and done.n_iter_ < 2000


@pytest.mark.parametrize(
    ("groups", "message"),
    [
        (np.array([0.0] * 15 + [np.nan] * 45), "groups must be finite trajectory ids, got nan"),
        (
            np.array([0] * 30 + ["a"] * 30, dtype=object),
            "groups must be ids of one kind that sort, got int, str",
        ),
    ],
)
def test_groups_that_would_merge_or_not_sort_are_refused_by_name(groups, message):
    X, y, _ = drifting_data()
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        RankSVM().fit(X, y, groups)


def test_a_label_of_a_single_state_group_is_printed_as_python_prints_it():
    X, y, groups = drifting_data()
    groups = groups.copy()
    groups[0] = 99
    with pytest.raises(ValueError, match="^group 99 has a single state"):
        RankSVM().fit(X, y, groups)


def test_y_that_is_not_numbers_is_refused_naming_y():
    X, y, groups = drifting_data()
    with pytest.raises(ValueError, match="^y must hold numbers"):
        RankSVM().fit(X, np.array(["a"] * len(y)), groups)


def test_regression_value_scores_without_groups_as_one_trajectory():
    X, y, groups = drifting_data()
    reg = RegressionValue().fit(X, y)
    values = reg.decision_function(X)
    # by hand: every pair of rows with y_i > y_j, across trajectories, ranked V_i > V_j
    i, j = np.nonzero(y[:, None] > y[None, :])
    expected = np.mean((values[i] > values[j]) + 0.5 * (values[i] == values[j]))
    assert reg.score(X, y) == pytest.approx(expected, rel=1e-12)
    assert reg.score(X, y) != pytest.approx(reg.score(X, y, groups))  # groups still count when given


@pytest.mark.parametrize("C", [1e-8, 1e-7])
def test_at_a_small_C_every_pair_is_active_and_w_is_the_summed_pair_differences(C):
    """Worked by hand: with every pair's hinge active, the squared hinge's optimum solves
    w = 2 C sum_pairs (1 - <w, d>) d, d = s_t - s_t' (t earlier, so better), i.e.
    w = 2 C sum_i sum_t (T_i - 1 - 2 t) s_t to first order in C: a fixed weighting of the
    frames by their time (what docs/results.md says the paper's C makes of DiVA)."""
    rng = np.random.default_rng(11)
    lengths = (5, 4, 6)
    X = rng.poisson(2.0, size=(sum(lengths), 12)).astype(float)
    groups = np.repeat(np.arange(3), lengths)
    y = -np.concatenate([np.arange(n) for n in lengths]).astype(float)
    by_hand = np.zeros(12)
    for g, n in enumerate(lengths):
        rows = X[groups == g]
        for t in range(n):
            for later in range(t + 1, n):
                by_hand += rows[t] - rows[later]
    w = RankSVM(C=C, tol=1e-12).fit(X, y, groups).coef_
    expected = 2 * C * by_hand
    np.testing.assert_allclose(w, expected, rtol=1e-3, atol=1e-3 * np.abs(expected).max())
    for g in range(len(lengths)):  # and every margin is far below 1
        v = X[groups == g] @ w
        assert np.all(np.abs(v[:, None] - v[None, :]) < 1e-2)
