"""scikit-learn's own estimator checks, run against RankSVM and RegressionValue.

The checks call ``fit(X, y)`` and ``score(X, y)`` without ``groups``. RegressionValue reads
that as one trajectory (ridge compares across trajectories anyway). RankSVM refuses it
by design: its pairs must never cross trajectories, and ``groups`` says which rows are one
trajectory (the paper's Eq. 2). So the checks run twice: on the estimators as shipped, where
the failures that come only from the missing ``groups`` are declared below (strict: a
declared failure that starts passing fails the test), and on thin adapters that read
``groups=None`` as one trajectory, where every check passes, so that the solver, the input
validation, pickling, sparse input and the fitted-attribute conventions are checked for real.
"""

from __future__ import annotations

import numpy as np
from sklearn.utils.estimator_checks import parametrize_with_checks

from diva.method.ranking import RankSVM, RegressionValue

NEEDS_GROUPS = "fits or scores without groups, which pairs need (pairs never cross trajectories)"

# every check that fits RankSVM: each one calls fit(X, y) without groups
RANKSVM_FITS = (
    "check_fit_score_takes_y",
    "check_estimators_overwrite_params",
    "check_dont_overwrite_parameters",
    "check_estimators_fit_returns_self",
    "check_readonly_memmap_input",
    "check_n_features_in_after_fitting",
    "check_positive_only_tag_during_fit",
    "check_estimators_dtypes",
    "check_dtype_object",
    "check_pipeline_consistency",
    "check_estimators_nan_inf",
    "check_estimator_sparse_tag",
    "check_estimator_sparse_array",
    "check_estimator_sparse_matrix",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
    "check_methods_sample_order_invariance",
    "check_methods_subset_invariance",
    "check_fit2d_1sample",
    "check_fit2d_1feature",
    "check_dict_unchanged",
    "check_fit_idempotent",
    "check_fit_check_is_fitted",
    "check_n_features_in",
    "check_fit2d_predict1d",
)


class OneTrajectoryRankSVM(RankSVM):
    """RankSVM that reads ``groups=None`` as one trajectory (for the checks only)."""

    def fit(self, X, y, groups=None):
        return super().fit(X, y, _one_group(y) if groups is None else groups)

    def score(self, X, y, groups=None):
        return super().score(X, y, _one_group(y) if groups is None else groups)


def _one_group(y):
    return None if y is None else np.zeros(np.shape(y)[:1])


def expected_failures(estimator) -> dict[str, str]:
    if type(estimator) is RankSVM:
        return dict.fromkeys(RANKSVM_FITS, NEEDS_GROUPS)
    return {}


@parametrize_with_checks(
    [RankSVM(), RegressionValue(), OneTrajectoryRankSVM()],
    expected_failed_checks=expected_failures,
    xfail_strict=True,
)
def test_scikit_learn_estimator_checks(estimator, check):
    check(estimator)
