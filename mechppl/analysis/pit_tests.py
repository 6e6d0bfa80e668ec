"""The model-quality check's statistical tests (issue #24 item 3; ``docs/logs.md``, "The
model-quality verdict, calibrated"): three one-sided tests of a check's PIT values — tails,
mean offset, sign offset — whose Bonferroni combination is the check's p-value, and the χ²
lower tail that reads a conservative predictive. Pure NumPy/SciPy over a check's ``pit``
(T, C), ``chi2`` and ``dof``; :mod:`mechppl.app.verdict` reads them as the verdict's rule
and :class:`~mechppl.analysis.model_quality.ModelCheck.flagged` is the same rule.
"""

from __future__ import annotations

import math

import numpy as np


def chi2_lower_p(check) -> float:
    """P(χ²(dof) ≤ χ²): small when the residuals are smaller than the predictive allows."""
    from scipy import stats

    return float(stats.chi2.cdf(check.chi2, check.dof))


def pit_tail_p(check) -> float:
    """One-sided test that the PIT values lie in the tails more than uniform ones do.

    v = |2u − 1| is uniform on [0, 1] when u is; observations further out in the
    predictive's tails than it allows make v stochastically larger. The p-value is the
    one-sided Kolmogorov–Smirnov test of that alternative (``alternative="less"``: the
    empirical CDF of v below the uniform's). A predictive wider than the data piles u in
    the middle — v small — which this test does not count against the type.
    """
    from scipy import stats

    v = np.abs(2.0 * np.asarray(check.pit, float).reshape(-1) - 1.0)
    return float(stats.kstest(v, "uniform", alternative="less").pvalue)


def pit_bias_p(check) -> float:
    """Test of a systematic offset, from the PIT values u (T, D): under the model each
    coordinate's mean of u − 1/2 over the T steps has variance 1/(12 T), so
    z_j = (mean_t u_tj − 1/2) √(12 T) is about N(0, 1); the p-value is the smallest
    coordinate's two-sided p, times D (Bonferroni: the coordinates of one step are not
    independent). A predictive wider than the data pulls u toward 1/2 and z toward 0
    (conservative); observations falling on one side of it grow |z|."""
    from scipy import stats

    u = np.asarray(check.pit, float)
    u = u.reshape(u.shape[0], -1)
    z = (u.mean(0) - 0.5) * math.sqrt(12.0 * u.shape[0])
    return float(min(1.0, u.shape[1] * 2.0 * stats.norm.sf(np.max(np.abs(z)))))


def pit_sign_p(check) -> float:
    """Sign test of an offset: per coordinate, how many of the T PIT values lie below
    1/2 (values at exactly 1/2 left out) is Binomial(n, 1/2) under the model whatever the
    predictive's width, as long as its median is the data's; the p-value is the smallest
    coordinate's two-sided binomial p, times D (Bonferroni). Where observations fall
    consistently on one side of a wide predictive (a hand that stops short of where the
    type puts it) the PIT values sit near 1/2 — which :func:`pit_bias_p`'s mean hardly
    moves — but on one side of it."""
    from scipy import stats

    u = np.asarray(check.pit, float)
    u = u.reshape(u.shape[0], -1)
    ps = []
    for col in u.T:
        below, n = int(np.sum(col < 0.5)), int(np.sum(col != 0.5))
        ps.append(float(stats.binomtest(below, n, 0.5).pvalue) if n else 1.0)
    return float(min(1.0, u.shape[1] * min(ps)))


def check_p(p_tails: float, p_bias: float, p_sign: float) -> float:
    """The check's p-value from its three PIT tests' (:func:`pit_tail_p`,
    :func:`pit_bias_p`, :func:`pit_sign_p`): Bonferroni, ``min(1, 3 min(p...))``."""
    return min(1.0, 3.0 * min(float(p_tails), float(p_bias), float(p_sign)))


def misfit_p(check) -> float:
    """The check's p-value (:func:`check_p` of its three PIT tests)."""
    return check_p(pit_tail_p(check), pit_bias_p(check), pit_sign_p(check))
