r"""Statistics over seeds (Table V and the paper's claims).

- :func:`summary`: mean, sample standard deviation (``ddof = 1``) and the
  two-sided confidence interval of the mean from Student's t with
  :math:`n - 1` degrees of freedom, :math:`\bar x \pm t_{1-\alpha/2,\,n-1}\, s/\sqrt n`
  (Table V's 99 % interval, its note: "Student's t-distribution based on a
  sample size of n = 10").
- :func:`compare`: two samples side by side: Welch's t-test (unequal
  variances), the Mann-Whitney U test, Hedges' g (the bias-corrected
  standardised mean difference) and the rank-biserial correlation
  (the effect size that goes with U).

Examples
--------
>>> s = summary([0.4403, 0.4410, 0.4390])
>>> round(s["mean"], 4), s["n"]
(0.4401, 3)
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from quadtank.core.validate import as_finite_array

__all__ = ["summary", "compare", "hedges_g", "rank_biserial"]


def _sample(x, name: str) -> np.ndarray:
    x = as_finite_array(x, name)
    if x.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {x.shape}")
    if x.size < 2:
        raise ValueError(f"{name} needs at least two values, got {x.size}")
    return x


def summary(values, confidence: float = 0.99) -> dict:
    """Mean, standard deviation and Student-t confidence interval of the mean.

    Parameters
    ----------
    values : array_like, shape (n,)
        One value per seed; ``n >= 2``.
    confidence : float
        Confidence level of the interval, in (0, 1).

    Returns
    -------
    dict
        ``mean``, ``std`` (``ddof = 1``), ``ci`` as ``(lo, hi)``, ``n``,
        ``confidence`` and ``values``.
    """
    x = _sample(values, "values")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    n = x.size
    mean = float(np.mean(x))
    std = float(np.std(x, ddof=1))
    half = float(scipy.stats.t.ppf(0.5 + confidence / 2, n - 1) * std / np.sqrt(n))
    return {"mean": mean, "std": std, "ci": (mean - half, mean + half), "n": n, "confidence": confidence,
            "values": [float(v) for v in x]}


def hedges_g(a, b) -> float:
    """Standardised mean difference (a - b) / pooled std, with the small-sample correction J.

    Parameters
    ----------
    a, b : array_like, shape (n,)
        The two samples, at least two values each.

    Returns
    -------
    float
        Hedges' g.
    """
    a, b = _sample(a, "a"), _sample(b, "b")
    na, nb = a.size, b.size
    pooled = np.sqrt(((na - 1) * np.var(a, ddof=1) + (nb - 1) * np.var(b, ddof=1)) / (na + nb - 2))
    diff = np.mean(a) - np.mean(b)
    if pooled == 0:
        return 0.0 if diff == 0 else float(np.sign(diff) * np.inf)
    J = 1 - 3 / (4 * (na + nb) - 9)
    return float(J * diff / pooled)


def rank_biserial(a, b) -> float:
    """Rank-biserial correlation of the Mann-Whitney U of ``a`` against ``b``: 2 U / (n_a n_b) - 1.

    +1 when every value of ``a`` exceeds every value of ``b``, -1 in the opposite case.

    Parameters
    ----------
    a, b : array_like, shape (n,)
        The two samples, at least two values each.

    Returns
    -------
    float
        The correlation, in [-1, 1].
    """
    a, b = _sample(a, "a"), _sample(b, "b")
    u = scipy.stats.mannwhitneyu(a, b, alternative="two-sided").statistic
    return float(2 * u / (a.size * b.size) - 1)


def compare(a, b, alpha: float = 0.01) -> dict:
    """Two samples (for example RMSE over seeds of two controllers) compared four ways.

    Returns
    -------
    dict
        ``mean_a``, ``mean_b``, ``ratio`` (mean_a / mean_b), ``welch_t``,
        ``welch_p`` (two-sided), ``mannwhitney_u``, ``mannwhitney_p``
        (two-sided), ``hedges_g``, ``rank_biserial``, ``a_lower``: True
        when a's mean is below b's and both tests reject equality at level
        ``alpha``, and ``a_higher``: the same with a's mean above b's.

    Parameters
    ----------
    a, b : array_like, shape (n,)
        The two samples, at least two values each.
    alpha : float
        Significance level of both tests.
    """
    a, b = _sample(a, "a"), _sample(b, "b")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    if np.all(a == a[0]) and np.all(b == b[0]):
        # two constant samples: the t statistic is undefined; equal constants are indistinguishable
        t, p_t = (0.0, 1.0) if a[0] == b[0] else (float(np.sign(a[0] - b[0]) * np.inf), 0.0)
    else:
        res = scipy.stats.ttest_ind(a, b, equal_var=False)
        t, p_t = float(res.statistic), float(res.pvalue)
    mw = scipy.stats.mannwhitneyu(a, b, alternative="two-sided")
    out = {
        "mean_a": float(np.mean(a)), "mean_b": float(np.mean(b)),
        "ratio": float(np.mean(a) / np.mean(b)) if np.mean(b) != 0 else float("nan"),
        "welch_t": t, "welch_p": p_t,
        "mannwhitney_u": float(mw.statistic), "mannwhitney_p": float(mw.pvalue),
        "hedges_g": hedges_g(a, b), "rank_biserial": rank_biserial(a, b),
    }
    differ = p_t < alpha and out["mannwhitney_p"] < alpha
    out["a_lower"] = bool(differ and out["mean_a"] < out["mean_b"])
    out["a_higher"] = bool(differ and out["mean_a"] > out["mean_b"])
    return out
