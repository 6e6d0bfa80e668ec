"""The latch reference of issue #26: importance sampling with a defensive kernel-density
proposal (``latch_oracle.defensive_kde_is``: 80 % KDE of a bank's θ cloud, 20 % prior),
checked where the prior-draw IS² reference is itself sound (latch-1 on latch-1 data,
``latch_oracle.REFERENCE``: 49,152 prior draws, ESS 769)."""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from latch_oracle import NOISE, REFERENCE, TARGETS, defensive_kde_is, latch_data

from mechppl.inference import ParticleBank


@pytest.mark.slow  # one bank compile + 3 x 2048 filter likelihoods: ~3 min on 2 loaded cores
def test_defensive_kde_is_agrees_with_the_prior_is2_reference_and_reports_its_ess():
    """A 4000-particle bootstrap bank's θ cloud (one run; it collapsed onto 2 distinct θ
    off the posterior mode) as the first KDE's centres, 3 adaptive rounds of 2048 draws,
    one fresh 1024-particle filter likelihood each: log Ẑ within 4 se of the IS² reference
    (17.584 ± 0.023; measured 17.575 ± 0.040), the ESS a sizeable fraction of the draws
    (measured 5.9, 85, 471 by round; the IS² reference needed 49,152 prior draws for ESS
    769)."""
    obs = latch_data()
    bank = ParticleBank(types=("latch-1",), n_particles=4000, noise=NOISE)
    st, _ = bank.run(jax.random.PRNGKey(3), TARGETS, obs)
    tp = st.types[0]
    r = defensive_kde_is(
        "latch-1",
        TARGETS,
        obs,
        NOISE,
        np.asarray(tp.theta, float),
        np.exp(np.asarray(tp.log_w, float)),
        seed=21,
        m=2048,
    )
    tot = math.hypot(r["log_z_se"], REFERENCE["log_z_se"])
    assert abs(r["log_z"] - REFERENCE["log_z"]) < 4 * tot, (r, REFERENCE["log_z"])
    assert r["ess"] > 200, r  # of 2048 (one round on this collapsed cloud: 5.9)
    assert r["ess_rounds"][0] < r["ess"]  # the refit is what helps
    assert r["log_z_se"] < 0.1, r
    print("defensive KDE IS", r)
