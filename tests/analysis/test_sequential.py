"""Sequential analyses: exact reference, Occam diagnostics, model quality, hinge (SPEC §8)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.special import logsumexp

from mechppl.analysis import (
    bias_sweep,
    filter_predictive_check,
    hinge_example,
    occam_decomposition,
    predictive_check,
    tangent_study,
)
from mechppl.inference import QuadratureFilter, run_filter
from mechppl.inference.base import BeliefFilter
from mechppl.inference.quadrature import sequence_terms, theta_grid
from mechppl.models import PRISMATIC, REVOLUTE, Noise, World, get_instance, mechanism_program

#: coarse grids keep the default suite fast; exactness does not depend on the resolution here
GRIDS = {"revolute": theta_grid("revolute", (40, 80)), "prismatic": theta_grid("prismatic", (360,))}
TARGETS = np.array([[0.12, 0], [0.12, -0.12], [0, -0.12], [-0.12, 0.12], [0.12, 0.12]])


@pytest.mark.parametrize("kind", [REVOLUTE, pytest.param(PRISMATIC, marks=pytest.mark.slow)])
def test_reference_matches_numpyro_importance_sampling(kind):
    """SPEC §5: the reference's T = 1 evidence equals simple importance sampling of
    `mechanism_program` from its prior (θ and x drawn by Predictive)."""
    from numpyro.infer import Predictive
    from numpyro.infer.util import log_likelihood

    noise = Noise(0.05, 0.02)
    tg = jnp.asarray(TARGETS[:1])
    o = jnp.asarray([[0.10, 0.02]])
    # 1e5 prior draws: relative se 0.009 (0.006 at 2e5); the bound is 4 of the sample's own
    # se + 2e-3, so it keeps its meaning at this size
    prior = Predictive(mechanism_program, num_samples=100_000)(jax.random.key(2), kind, tg, noise)
    ll = log_likelihood(
        mechanism_program, {"theta": prior["theta"], "x": prior["x"]}, kind, tg, noise, obs=o
    )["obs"].sum(-1)
    ll = np.asarray(ll, float)
    w = np.exp(ll - ll.max())
    is_est, rel_se = ll.max() + np.log(w.mean()), w.std() / w.mean() / np.sqrt(w.size)
    g = theta_grid(kind)
    ref = float(logsumexp(g.log_prior + sequence_terms(kind, g, tg, o, noise).log_lik.sum(0)))
    assert abs(ref - is_est) < 4 * rel_se + 2e-3


@pytest.fixture(scope="module")
def prismatic_run():
    run = World(get_instance("table-3.2/prismatic"), Noise(0.0, 0.01)).run(
        jax.random.key(0), TARGETS
    )
    return run


def test_decomposition_identity_and_dimension_story(prismatic_run):
    noise = Noise(0.05, 0.01)
    filt = QuadratureFilter(noise=noise, grids=GRIDS, nodes=64)
    assert isinstance(filt, BeliefFilter)
    state, trace = run_filter(filt, jax.random.key(1), TARGETS, prismatic_run.observations)
    d = occam_decomposition(
        filt.hypothesis_names,
        TARGETS,
        prismatic_run.observations,
        noise,
        filter_log_evidence=trace.log_evidence[-1],
        grids=GRIDS,
        nodes=64,
    )
    for v in d.values():
        assert v.log_evidence == pytest.approx(v.fit - v.occam, abs=2e-3)
        assert v.occam >= -1e-4 and v.occam_factor <= 1e-6
        assert v.log_evidence == pytest.approx(v.filter_log_evidence, abs=2e-2)
    # free fits as well as prismatic but pays about twice the configuration Occam price
    assert d["free"].occam_config > 1.8 * d["prismatic"].occam_config
    assert d["prismatic"].log_evidence > d["free"].log_evidence
    assert np.argmax(np.asarray(filt.posterior(state))) == 3


def test_tangent_study_flips_winner():
    """§4.2.1: perfect revolute model wins near the origin; a biased one loses to the
    tangent prismatic; far from the origin the perfect revolute wins clearly."""
    r = tangent_study(jax.random.key(0), distances=(0.03, 0.12), model_bias=(1.0, 0.5), num_obs=400)
    assert r.expected_llr[0, 0] > 0 and r.expected_llr[0, 1] > 1.0  # perfect: revolute
    assert r.expected_llr[1, 0] < 0 and r.expected_llr[1, 1] < 0  # biased: prismatic
    assert r.revolute_wins[0, 1] > 0.7 and r.revolute_wins[1, 1] < 0.1
    # the sampled mean agrees with the quadrature expectation
    se = r.sampled_llr.std(-1) / np.sqrt(r.sampled_llr.shape[-1])
    assert np.all(np.abs(r.sampled_llr.mean(-1) - r.expected_llr) < 4 * se + 1e-3)


def test_predictive_check_flags_poor_model():
    tg = np.array(
        [
            [0.12, 0],
            [0.12, -0.12],
            [0, -0.12],
            [-0.12, 0.12],
            [0.12, 0.12],
            [0, 0.12],
            [-0.12, -0.12],
            [0.12, 0],
        ]
    )
    mech = get_instance("table-3.2/revolute")
    good = World(mech, Noise(0.0, 0.01)).run(jax.random.key(0), tg)
    c = predictive_check(
        ["revolute", "free"], tg, good.observations, Noise(0.01, 0.01), grids=GRIDS, nodes=64
    )
    assert not c["revolute"].flagged and c["free"].flagged
    assert c["revolute"].p_value > 0.05 and c["free"].p_value < 1e-6
    assert c["revolute"].residuals.shape == (8, 2) and c["revolute"].dof == 16
    assert np.all((c["revolute"].pit >= 0) & (c["revolute"].pit <= 1))
    # the log score is the log evidence (chain rule)
    g = GRIDS["revolute"]
    st = sequence_terms("revolute", g, tg, good.observations, Noise(0.01, 0.01), nodes=64)
    lz = float(logsumexp(g.log_prior + st.log_lik.sum(0)))
    assert c["revolute"].log_score == pytest.approx(lz, abs=1e-2)
    biased = World(mech, Noise(0.0, 0.01), bias=0.5).run(jax.random.key(0), tg)
    cb = predictive_check(
        ["revolute"], tg, biased.observations, Noise(0.01, 0.01), grids=GRIDS, nodes=64
    )
    assert cb["revolute"].flagged


def test_filter_predictive_check_protocol_seam():
    tg = TARGETS[:3]
    run = World(get_instance("table-3.2/prismatic"), Noise(0.0, 0.01)).run(jax.random.key(4), tg)
    noise = Noise(0.02, 0.01)
    grids = {"prismatic": theta_grid("prismatic", (180,))}
    c = filter_predictive_check(
        lambda t: QuadratureFilter((t,), noise, grids=grids, nodes=64),
        ["prismatic"],
        jax.random.key(5),
        tg,
        run.observations,
        num_samples=128,
    )
    ref = predictive_check(["prismatic"], tg, run.observations, noise, grids=grids, nodes=64)
    assert c["prismatic"].log_score == pytest.approx(ref["prismatic"].log_score, abs=1e-2)
    assert c["prismatic"].residuals.shape == (3, 2)


def test_bias_sweep_small():
    ds = bias_sweep(
        jax.random.key(0),
        fractions=(1.0, 0.3),
        sigma_trans=(0.02,),
        types=("fixed", "revolute", "prismatic"),
        n_trials=1,
        n_actions=6,
    )
    assert ds["misclassified"].dims == ("fraction", "sigma_trans", "true_type", "trial")
    unbiased = ds.sel(fraction=1.0)
    assert not bool(unbiased["misclassified"].any())
    assert float(unbiased["log_evidence_ratio"].min()) > 0


def test_hinge_posterior_bimodal():
    """§4.1: after one forward move observed slightly right, two separated hinge modes."""
    r = hinge_example()
    assert len(r.modes) == 2
    (a1, p1, m1), (a2, p2, m2) = r.modes
    sep = abs((a1 - a2 + np.pi) % (2 * np.pi) - np.pi)
    assert sep > 2.5  # nearly opposite: one hinge left, one right
    assert {np.sign(p1[0]), np.sign(p2[0])} == {-1.0, 1.0}
    assert min(m1, m2) > 0.2
    # hinges ahead/behind (α₀ = ∓π/2) are far less probable than the modes
    i_ahead = np.argmin(np.abs(r.alpha0 + np.pi / 2))
    assert r.density[i_ahead] < 1e-3 * r.density.max()


def test_reference_bad_input():
    with pytest.raises(ValueError, match="no mass"):
        theta_grid("prismatic", bounds=([1.0], [1.0]))
    with pytest.raises(ValueError, match="at most one configuration variable"):
        latch = QuadratureFilter(("latch-1",), grids={"latch-1": theta_grid("latch-1", (2, 2, 2))})
        latch.update(None, latch.init(None), jnp.zeros(2), jnp.zeros(2))
    with pytest.raises(ValueError, match="radius"):
        hinge_example(radius=0.0)
    with pytest.raises(ValueError):
        tangent_study(jax.random.key(0), model_bias=(1.5,))


@pytest.mark.parametrize("far", [1e4, 1e6, 1e7, -3e5])
def test_reference_posterior_is_a_distribution_under_extreme_observations(far):
    # issue #8 item 1's property for the quadrature filter: normalised max-first (softmax),
    # so float32 ties at |log evidence| ~ 1e9 cannot make it sum to more than one
    f = QuadratureFilter()
    s = f.update(None, f.init(), np.array([0.12, 0.0]), np.array([far, far / 3]))
    p = np.asarray(f.posterior(s))
    assert np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= 1))
    assert p.sum() == pytest.approx(1.0, abs=1e-6)
