"""Nested sampling (issue #14 item 3): a third route to log p(o | m), against closed forms,
the quadrature filter and the particle bank."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from smc_oracles import prismatic_log_z
from test_mcmc import NOISE, TARGETS, dataset

from mechppl.inference.nested import log_evidence, nested_sampling


def _gauss(theta, s):
    d = (theta - jnp.array([0.4, 0.7])) / s
    return -0.5 * jnp.sum(d**2) - jnp.log(2 * jnp.pi * s * s)


@pytest.mark.slow
def test_nested_sampling_of_a_gaussian_in_the_unit_square():
    # Z = 1 (log Z = 0) for a normalised Gaussian well inside the box; H = log(1/(2 pi e s^2))
    s = 0.02
    res = nested_sampling(
        partial(_gauss, s=s), [0, 0], [1, 1], jax.random.PRNGKey(0), n_live=100, n_batch=10
    )
    assert abs(res.log_z) < 3 * res.se + 0.05
    assert 0.05 < res.se < 0.6
    assert res.information == pytest.approx(-np.log(2 * np.pi * np.e * s * s), abs=0.5)
    w = np.exp(res.log_w)
    np.testing.assert_allclose(w @ res.theta, [0.4, 0.7], atol=0.01)


@pytest.mark.slow  # ~7 s of compile under load (the default-suite budget, docs/analysis.md)
def test_log_evidence_prismatic_matches_the_exact_integral():
    mech, obs = dataset("table-3.3/prismatic-1")
    exact = prismatic_log_z(TARGETS, obs, *NOISE)
    res = log_evidence(
        "prismatic", TARGETS, obs, NOISE, key=jax.random.PRNGKey(0), n_live=100, n_batch=10
    )
    assert res.method == "nested"
    assert abs(res.log_z - exact) < 3 * res.se + 0.02
    free = log_evidence("free", TARGETS, obs, NOISE, key=jax.random.PRNGKey(0))
    assert free.method == "exact" and free.se == 0


def test_free_and_fixed_evidence_are_the_closed_form():
    from smc_oracles import fixed_log_z, free_log_z

    _, obs = dataset("table-3.3/free")
    free = log_evidence("free", TARGETS, obs, NOISE, key=jax.random.PRNGKey(0))
    assert free.method == "exact" and free.se == 0
    assert free.log_z == pytest.approx(free_log_z(TARGETS, obs, *NOISE), abs=1e-3)
    fixed = log_evidence("fixed", TARGETS, obs, NOISE, key=jax.random.PRNGKey(0))
    assert fixed.log_z == pytest.approx(fixed_log_z(TARGETS, obs, *NOISE), rel=1e-5)


def test_nested_bad_box_is_one_line():
    with pytest.raises(ValueError, match="upper > lower"):
        nested_sampling(partial(_gauss, s=0.1), [0, 1], [1, 1], jax.random.PRNGKey(0))


@pytest.mark.slow
def test_three_routes_agree_on_the_issue_revolute():
    """Nested sampling, the quadrature filter and a 10^4-particle bank (8 replicates)."""
    from mechppl.inference import ParticleBank, QuadratureFilter, run_filter
    from mechppl.inference.evidence import replicate_evidence

    _, obs = dataset("table-3.3/revolute-1")
    qf = QuadratureFilter(("revolute",), noise=NOISE)
    st, _ = run_filter(qf, jax.random.PRNGKey(0), TARGETS, obs)
    lz_q = float(qf.log_evidence(st)[0])
    ns = log_evidence("revolute", TARGETS, obs, NOISE, key=jax.random.PRNGKey(1), n_live=300)
    assert abs(ns.log_z - lz_q) < 3 * ns.se
    bank = ParticleBank(types=("revolute",), n_particles=10_000, noise=NOISE)
    est = replicate_evidence(bank, jax.random.PRNGKey(2), TARGETS, obs, n_replicates=8)
    assert abs(ns.log_z - est.log_z[0]) < 3 * np.hypot(ns.se, est.se[0])


@pytest.mark.slow
def test_nested_latch_against_the_importance_sampling_reference_and_the_bank():
    """Latches: nested sampling on the fixed-θ filter (1024 particles, common random
    numbers, the default 4 keys) against the IS² reference (``latch_oracle.py``,
    17.58 ± 0.02; prior draws, ESS 769 here) and a 20,000-particle bank (8 replicates).
    Measured (2026-12-17, one key, n_live 50): 17.15 at 1024 particles, 13.70 at 256 — a
    rough likelihood field biases log Z low, so the particle count matters more than
    n_live (docs/analysis.md)."""
    from latch_oracle import NOISE as LNOISE
    from latch_oracle import REFERENCE, latch_data
    from latch_oracle import TARGETS as LTARGETS

    from mechppl.inference import ParticleBank
    from mechppl.inference.evidence import replicate_evidence

    obs = latch_data()
    ns = log_evidence("latch-1", LTARGETS, obs, LNOISE, key=jax.random.PRNGKey(0), n_live=50)
    assert ns.method == "nested-pf" and 0.05 < ns.se < 1.0
    assert abs(ns.log_z - REFERENCE["log_z"]) < 3 * math.hypot(ns.se, REFERENCE["log_z_se"])
    bank = ParticleBank(types=("latch-1",), n_particles=20_000, noise=LNOISE)
    est = replicate_evidence(bank, jax.random.PRNGKey(2), LTARGETS, obs, n_replicates=8)
    assert abs(float(est.log_z[0]) - REFERENCE["log_z"]) < 4 * math.hypot(
        float(est.se[0]), REFERENCE["log_z_se"]
    )
    assert abs(ns.log_z - float(est.log_z[0])) < 3 * math.hypot(ns.se, float(est.se[0]))


#: six common-random-number keys' nested-sampling integrals (± 0.2 each) on the
#: revolute-1/latch-2 data of docs/analysis.md, and the reference there (~18.85)
SIX_KEYS = (21.36, 16.65, 15.16, 17.72, 15.11, 20.11)


def test_latch_keys_are_pooled_by_default_with_the_key_spread(monkeypatch):
    """A latch's nested sampling pools 4 keys by default, one key is refused, and the error
    bar is the delta method's spread of exp(log Z_k) (computed here independently) with the
    volume error: on the six keys' integrals it covers the reference, one key's does not."""
    from latch_oracle import NOISE as LNOISE
    from latch_oracle import TARGETS as LTARGETS

    import mechppl.inference.nested as nested

    calls = []

    def fake(f, lo, hi, key, **kw):
        calls.append(f.seed)
        v = SIX_KEYS[len(calls) - 1]
        return nested.NestedResult(v, 0.2, 3.0, 10, 100, np.zeros((1, 3)), np.zeros(1))

    monkeypatch.setattr(nested, "nested_sampling", fake)
    obs = np.zeros((len(LTARGETS), 2))
    res = nested.log_evidence("latch-1", LTARGETS, obs, LNOISE, key=jax.random.PRNGKey(0))
    assert len(calls) == 4 and len(set(calls)) == 4  # four distinct keys
    v = np.array(SIX_KEYS[:4])
    ref = math.log(np.mean(np.exp(v)))
    assert res.log_z == pytest.approx(ref, abs=1e-9)
    rel = np.exp(v - ref)
    spread = rel.std(ddof=1) / 2.0
    assert res.se == pytest.approx(math.hypot(spread, 0.2 / 2.0), rel=1e-9)
    assert res.key_log_z == pytest.approx(tuple(v))
    with pytest.raises(ValueError, match="n_keys must be an integer >= 2"):
        nested.log_evidence("latch-1", LTARGETS, obs, LNOISE, key=jax.random.PRNGKey(0), n_keys=1)
    runs = [
        nested.NestedResult(z, 0.2, 3.0, 10, 100, np.zeros((1, 3)), np.zeros(1)) for z in SIX_KEYS
    ]
    six = nested.pool_keys(runs)
    assert abs(six.log_z - 18.85) < 2 * six.se  # 19.85 ± 0.71
    assert abs(SIX_KEYS[0] - 18.85) > 2 * 0.2  # one key's volume error does not cover it
