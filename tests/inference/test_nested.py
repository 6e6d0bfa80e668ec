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
    numbers, 2 keys) against the IS² reference (``latch_oracle.py``, 17.58 ± 0.02) and a
    20,000-particle bank (8 replicates). Measured (2026-12-17, one key, n_live 50): 17.15
    at 1024 particles, 13.70 at 256 — a rough likelihood field biases log Z low, so the
    particle count matters more than n_live (docs/analysis.md)."""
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
