"""Table V's statistics (quadtank.studies.stats), checked against scipy and by hand."""

import numpy as np
import pytest
import scipy.stats

from quadtank.studies import stats

A = np.array([0.4403, 0.4362, 0.4445, 0.4410, 0.4391, 0.4420, 0.4380, 0.4399, 0.4412, 0.4408])
B = A + 0.0125 + np.linspace(-0.004, 0.004, 10)


def test_summary_is_the_student_t_interval_of_table_v():
    s = stats.summary(A, 0.99)
    lo, hi = scipy.stats.t.interval(0.99, df=9, loc=A.mean(), scale=scipy.stats.sem(A))
    assert s["mean"] == pytest.approx(A.mean())
    assert s["std"] == pytest.approx(A.std(ddof=1))
    assert s["ci"][0] == pytest.approx(lo) and s["ci"][1] == pytest.approx(hi)
    assert s["n"] == 10 and s["values"] == pytest.approx(list(A))
    # by hand: t_{0.995, 9} = 3.2498
    assert s["ci"][1] - s["mean"] == pytest.approx(3.2498 * A.std(ddof=1) / np.sqrt(10), rel=1e-4)


def test_summary_rejects_bad_input():
    with pytest.raises(ValueError, match="at least two"):
        stats.summary([1.0])
    with pytest.raises(ValueError, match="finite"):
        stats.summary([1.0, np.nan])
    with pytest.raises(ValueError, match="confidence"):
        stats.summary([1.0, 2.0], 1.5)


def test_compare_matches_scipy_welch_and_mann_whitney():
    c = stats.compare(A, B)
    welch = scipy.stats.ttest_ind(A, B, equal_var=False)
    mw = scipy.stats.mannwhitneyu(A, B, alternative="two-sided")
    assert c["welch_t"] == pytest.approx(welch.statistic) and c["welch_p"] == pytest.approx(welch.pvalue)
    assert c["mannwhitney_u"] == pytest.approx(mw.statistic) and c["mannwhitney_p"] == pytest.approx(mw.pvalue)
    assert c["a_lower"] and not c["a_higher"] and c["ratio"] < 1
    assert stats.compare(B, A)["a_higher"] and not stats.compare(B, A)["a_lower"]  # the same tests, the other way
    # every value of A is below every value of B: U = 0, rank-biserial -1
    assert c["mannwhitney_u"] == 0 and c["rank_biserial"] == -1.0


def test_hedges_g_by_hand():
    a, b = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0])
    # pooled sd 1, difference -1, J = 1 - 3 / (4 * 6 - 9) = 0.8
    assert stats.hedges_g(a, b) == pytest.approx(-0.8)


def test_identical_samples_are_not_different():
    c = stats.compare([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])
    assert c["welch_p"] == 1.0 and not c["a_lower"] and c["hedges_g"] == 0.0


def test_overlapping_samples_are_not_called_lower():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 0.1, 10), rng.normal(1.0, 0.1, 10)
    assert not stats.compare(a, b)["a_lower"]
