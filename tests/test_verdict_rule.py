"""The model-quality verdict's decision rule (issue #24 item 3; docs/logs.md, "The
model-quality verdict, calibrated"): one-sided PIT tests, so that a predictive wider than
the data (the ch. 5 filter's σ_trans 0.10 m on a world of 0–0.025 m) is not read as a
misfit, while residuals too large or on one side of the predictive still fail.

Constructed checks (NumPy, no filter) against independent references — the PIT tests'
null law by Monte Carlo on uniform PITs, the one-sided KS statistic written out — and,
in the extended tier, 40 logs of a drawer from its prior checked the way ``identify``
checks a leading type (``benchmarks/calibrate_verdict.py``'s programs).
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from mechppl.analysis.model_quality import ModelCheck
from mechppl.app.verdict import (
    ALPHA,
    assess,
    check_p,
    check_passes,
    chi2_lower_p,
    pit_bias_p,
    pit_sign_p,
    pit_tail_p,
    verdict_of,
)

T = 12  # the benchmark's pushes


def _check(pit, res=None) -> ModelCheck:
    """A ``ModelCheck`` from its PIT values (T, 2) and residuals (default: the Gaussian
    quantiles of the PIT, the residuals of a Gaussian predictive)."""
    pit = np.asarray(pit, float)
    res = stats.norm.ppf(np.clip(pit, 1e-9, 1 - 1e-9)) if res is None else np.asarray(res)
    chi2 = float(np.sum(res**2))
    p = float(stats.chi2.sf(chi2, res.size))
    pk = float(stats.kstest(pit.reshape(-1), "uniform").pvalue)
    steps = np.zeros(pit.shape[0])
    return ModelCheck(res, pit, chi2, res.size, p, pk, 0.0, steps, p < ALPHA or pk < ALPHA)


def test_an_over_wide_predictive_passes_where_the_two_sided_test_rejected():
    """The ideal-physics drawer under the ch. 5 filter: residuals a fifth of the
    predictive's σ — χ² 0.7 on 24 dof, the PIT piled in the middle (two-sided KS p
    = 7.7e-4: the old rule's "does not pass") — is "overdispersed" and passes."""
    rng = np.random.default_rng(0)
    res = rng.normal(size=(T, 2)) / 5.0
    c = _check(stats.norm.cdf(res), res)
    assert c.pit_p_value < 1e-3 and c.chi2 < 0.05 * c.dof  # what the old rule flagged
    assert pit_tail_p(c) > 0.99 and pit_bias_p(c) > 0.1
    assert assess(c) == "overdispersed" and check_passes(c)


def test_residuals_on_one_side_fail_though_the_predictive_is_wide():
    """The sinusoid's case (the hand falls short; the free body's predictive is wide):
    every x PIT in (0.7, 0.95), χ² on the small side — a bias, read as a misfit."""
    rng = np.random.default_rng(1)
    pit = np.stack([rng.uniform(0.7, 0.95, T), rng.uniform(0.4, 0.6, T)], 1)
    c = _check(pit)
    assert chi2_lower_p(c) < 0.05 and pit_tail_p(c) > 0.9  # narrow in χ², no heavy tails
    z = (pit[:, 0].mean() - 0.5) * math.sqrt(12 * T)  # the x coordinate's z, by hand
    assert pit_bias_p(c) == pytest.approx(2 * 2 * stats.norm.sf(z), rel=1e-9)
    ps = pit_tail_p(c), pit_bias_p(c), pit_sign_p(c)
    assert check_p(*ps) == pytest.approx(3 * min(ps))
    assert pit_bias_p(c) < 2e-4 and assess(c) == "misfit" and not check_passes(c)


def test_residuals_too_large_fail():
    """Observations in the predictive's outer 4 % on half the steps (residuals ~2.5σ):
    a misfit by the tail test, with the one-sided KS statistic written out."""
    rng = np.random.default_rng(2)
    pit = rng.uniform(size=(T, 2))
    out = rng.uniform(size=T) < 0.5
    pit[out] = np.where(rng.uniform(size=(out.sum(), 2)) < 0.5, 0.02, 0.98)
    c = _check(pit)
    v = np.sort(np.abs(2 * pit.reshape(-1) - 1))
    n = v.size
    d_minus = np.max(v - np.arange(n) / n)  # the empirical CDF of v below the uniform's
    assert pit_tail_p(c) == pytest.approx(stats.ksone.sf(d_minus, n), rel=1e-6)
    assert pit_tail_p(c) < ALPHA and assess(c) == "misfit" and not check_passes(c)


def test_the_tests_hold_their_level_on_uniform_pit():
    """Under the model (PIT uniform, independent): each test's rate of p < 0.05 over
    500 checks is at most 0.05 up to its binomial 99.9 % bound (≤ 41 of 500), and the
    rule's (misfit) at most ALPHA's (≤ 13 of 500) — a rule at 5 % would give about 25."""
    rng = np.random.default_rng(3)
    n = 500
    count = np.zeros(4, int)  # tails, bias, sign (p < 0.05), misfit
    zeros = np.zeros((T, 2))
    for u in rng.uniform(size=(n, T, 2)):
        c = ModelCheck(zeros, u, 24.0, 24, 0.5, 0.5, 0.0, zeros[:, 0], False)
        ps = pit_tail_p(c), pit_bias_p(c), pit_sign_p(c)
        count += [*(p < 0.05 for p in ps), check_p(*ps) < ALPHA]
    assert np.all(count[:3] <= stats.binom.isf(0.001, n, 0.05))
    assert count[3] <= stats.binom.isf(0.001, n, ALPHA)
    assert np.all(count[:3] > 2)  # each test does reject (the sign test, discrete: ~1.3 %)


def test_the_verdict_names_the_failed_test():
    """A misfit's sentence says which PIT test failed, with its p-value."""
    rng = np.random.default_rng(1)
    pit = np.stack([rng.uniform(0.7, 0.95, T), rng.uniform(0.4, 0.6, T)], 1)
    names = ("free", "revolute")
    p = np.array([1.0, 0.0])
    explained, identified, text = verdict_of(
        names, p, p, p, [0, 1], {"free": _check(pit)}, 0, "", n_steps=T
    )
    assert not explained and not identified
    assert text.startswith("no hypothesis explains the log: the one checked type fails")
    assert "bias p = " in text and "PIT tails p = " in text


# ------------------------------------------------------------------ the real check (extended)
def _bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "calibrate_verdict.py"
    spec = importlib.util.spec_from_file_location("calibrate_verdict", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_false_alarms_on_correct_drawers_within_a_binomial_bound():
    """40 drawers from the prismatic prior in ideal physics (world σ_trans 0, σ_obs
    0.01 m; 12 pushes from the 3 × 3 grid; seed 0), each checked against the prismatic
    type as ``identify`` checks it (identify's bank, 2,000 particles, 256 draws): at most
    7 of 40 fail — a rule with a 5 % false-alarm rate exceeds 7 with probability 7e-4 —
    where the old rule (χ² upper tail or the two-sided PIT test) flagged about half
    (28 of 50 in the benchmark; 20 or more here)."""
    import jax

    from mechppl.app.identify import DEFAULT_PROPOSAL, make_filter
    from mechppl.models import get_type

    b = _bench()
    kind = get_type("prismatic")
    bank = make_filter(n_particles=2000, proposal=DEFAULT_PROPOSAL)
    sim = b.simulator(kind, b._prior_theta(kind), T)
    chk = b.checker(bank, "prismatic", T)
    checks, _, _ = b.run_batches(sim, chk, jax.random.key(0), 40, 40, 0.0)
    fails = sum(not check_passes(c) for c in checks)
    old = sum(c.p_value < 0.01 or c.pit_p_value < 0.01 for c in checks)
    assert fails <= 7 and stats.binom.sf(7, 40, 0.05) < 1e-3
    assert old >= 20
