"""The bias sweep (§5.3.1, issue #5 item 4b) run with the particle bank as the filter.

A world that moves only a fraction f of the way to its nominal state (World(bias=f)) makes
the true type lose to the others; a larger filter σ_trans buys some of it back. Fixed
seed; 6 trials x 5 types x 8 random absolute actions; 2000 particles per type.
"""

import jax
import numpy as np
import pytest

from mechppl.analysis import bias_sweep
from mechppl.inference.smc import ParticleBank

TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1")


@pytest.fixture(scope="module")
def sweep():
    return bias_sweep(
        jax.random.PRNGKey(0),
        fractions=(1.0, 0.3),
        sigma_trans=(0.02, 0.1),
        types=TYPES,
        n_trials=6,
        n_actions=8,
        make_filter=lambda ts, nz: ParticleBank(types=ts, n_particles=2000, noise=nz),
    )


@pytest.mark.slow  # ~30 s; the default suite checks the sweep with the quadrature filter
def test_unbiased_world_is_identified(sweep):
    mis = sweep["misclassified"].sel(fraction=1.0, sigma_trans=0.02)
    # free and fixed are never confused when the world is unbiased; a door and a drawer
    # can be, from 8 random actions: measured over seeds 0-3 (this sweep, 6 trials each),
    # 1 of the 24 simple-type runs is misclassified every time (a revolute or a prismatic)
    assert int(mis.sel(true_type=["free", "fixed"]).sum()) == 0
    assert int(mis.sel(true_type=["free", "fixed", "revolute", "prismatic"]).sum()) <= 2
    ratio = sweep["log_evidence_ratio"].sel(fraction=1.0, sigma_trans=0.02).mean("trial")
    assert float(ratio.min()) > 0.0  # the true type wins on average, every type


@pytest.mark.slow
def test_bias_flips_the_winner_and_larger_sigma_trans_buys_some_back(sweep):
    biased = sweep.sel(fraction=0.3)
    moving = ["free", "revolute", "prismatic"]
    # a tight transition model (σ_trans = 2 cm) against a world moving 30 % of the way:
    # the moving types lose more often than not
    assert (
        float(biased["misclassification_rate"].sel(sigma_trans=0.02, true_type=moving).min()) >= 0.5
    )
    # the fixed body does not move, so a bias cannot hurt it
    assert float(biased["misclassification_rate"].sel(true_type="fixed").max()) == 0.0
    # a 10 cm σ_trans tolerates the mismatch better: higher mean evidence ratio, each type
    r = biased["log_evidence_ratio"].sel(true_type=moving).mean("trial")
    assert np.all(r.sel(sigma_trans=0.1).values > r.sel(sigma_trans=0.02).values)


@pytest.mark.slow  # the same check with the exact quadrature filter: test_sequential.py
def test_model_quality_check_through_the_bank_flags_a_biased_revolute():
    """Issue #5 item 4c through the particle bank: on data from a true door, the revolute
    model is calibrated when the world is unbiased and flagged (χ² or PIT p < 0.01) when the
    world moves only 30 % of the way; the prismatic model is flagged either way."""
    from mechppl.analysis import filter_predictive_check
    from mechppl.domain import ABSOLUTE_TARGETS
    from mechppl.models import Noise, World, get_instance

    idx = np.asarray(jax.random.randint(jax.random.PRNGKey(3), (12,), 0, 9))
    targets = ABSOLUTE_TARGETS[idx]
    checks = {}
    for bias in (1.0, 0.3):
        run = World(get_instance("table-3.2/revolute"), Noise(0.0, 0.01), bias=bias).run(
            jax.random.PRNGKey(7), targets
        )
        checks[bias] = filter_predictive_check(
            lambda t: ParticleBank(types=(t,), n_particles=4000, noise=Noise(0.02, 0.01)),
            ["revolute", "prismatic"],
            jax.random.PRNGKey(5),
            targets,
            run.observations,
            num_samples=256,
        )
    assert not checks[1.0]["revolute"].flagged and checks[1.0]["revolute"].p_value > 0.01
    assert checks[1.0]["prismatic"].flagged
    assert checks[0.3]["revolute"].flagged
    # the log score (= log evidence) falls with the bias: the model got worse, not the data
    assert checks[0.3]["revolute"].log_score < checks[1.0]["revolute"].log_score - 20
