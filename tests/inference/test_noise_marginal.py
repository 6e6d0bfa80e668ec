"""Noise learned from the data (mechppl.inference.noise_marginal; issue #10 item 4): the
exact marginal over a grid of σ_obs, checked against the component filters run apart."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

from mechppl.inference import GridFilter, run_filter
from mechppl.inference.noise_marginal import NoiseMarginal, learned_noise
from mechppl.models import TABLE_3_2, Noise, World

PAIRS = [m for m in TABLE_3_2 if m.kind.name in ("fixed", "prismatic", "revolute")]
SIGMAS = (0.01, 0.05, 0.2)
TARGETS = np.array([[0.12, 0.0], [0.12, -0.12], [0.0, -0.12], [-0.12, 0.0]] * 3)


def _grid(noise):
    return GridFilter(PAIRS, noise=noise, resolution=0.05)


@pytest.fixture(scope="module")
def marginal():
    return learned_noise(_grid, sigma_obs=SIGMAS, log_weights=np.log([0.5, 0.3, 0.2]))


@pytest.fixture(scope="module")
def data():
    """A door (Table 3.2's revolute) observed with 0.05 m noise."""
    run = World(PAIRS[2], Noise(0.0, 0.05)).run(jax.random.key(3), TARGETS)
    return np.asarray(run.observations, float)


@pytest.mark.filterwarnings("ignore::mechppl.inference.base.NoHypothesisExplainsData")
def test_marginal_equals_components_run_apart(marginal, data):
    _, tr = run_filter(marginal, jax.random.key(0), TARGETS, data)
    le = np.stack(
        [
            np.asarray(
                run_filter(_grid(Noise(0.01, s)), jax.random.key(0), TARGETS, data)[1].log_evidence
            )
            for s in SIGMAS
        ]
    )  # (K, T+1, H)
    lw = np.log([0.5, 0.3, 0.2])[:, None, None]
    want = logsumexp(lw + le, axis=0)
    np.testing.assert_allclose(np.asarray(tr.log_evidence), want, rtol=1e-5, atol=1e-3)
    prior = np.full(len(PAIRS), 1 / len(PAIRS))
    post = np.exp(np.log(prior) + want - logsumexp(np.log(prior) + want, axis=-1, keepdims=True))
    np.testing.assert_allclose(np.asarray(tr.posterior), post, atol=1e-5)


def test_noise_posterior_finds_the_worlds_noise_and_the_door(marginal, data):
    state, _ = run_filter(marginal, jax.random.key(0), TARGETS, data)
    pn = np.asarray(marginal.noise_posterior(state))
    assert pn.argmax() == 1 and pn[1] > 0.9, pn  # σ_obs = 0.05, the world's
    assert np.asarray(marginal.posterior(state)).argmax() == 2  # the revolute


def test_one_component_is_that_filter(data):
    g = _grid(Noise(0.01, 0.05))
    one = learned_noise(_grid, sigma_obs=(0.05,))
    s1, t1 = run_filter(one, jax.random.key(0), TARGETS, data)
    s0, t0 = run_filter(g, jax.random.key(0), TARGETS, data)
    np.testing.assert_allclose(np.asarray(t1.posterior), np.asarray(t0.posterior), atol=1e-6)
    tg = jnp.asarray(TARGETS[0])
    np.testing.assert_allclose(
        np.asarray(one.nominal_observations(s1, tg)), np.asarray(g.nominal_observations(s0, tg))
    )
    draw = one.sample_observation(jax.random.key(1), s1, tg)
    assert draw.shape == (2,) and np.all(np.isfinite(np.asarray(draw)))


def test_bad_input():
    with pytest.raises(ValueError, match="positive"):
        learned_noise(_grid, sigma_obs=(0.01, -1.0))
    with pytest.raises(ValueError, match="distinct"):
        learned_noise(_grid, sigma_obs=(0.05, 0.05))
    g1, g2 = (
        _grid(Noise(0.01, 0.05)),
        GridFilter(PAIRS[:2], noise=Noise(0.01, 0.1), resolution=0.05),
    )
    with pytest.raises(ValueError, match="same hypotheses"):
        NoiseMarginal((g1, g2), (0.0, 0.0), ("a", "b"))
    with pytest.raises(ValueError, match="log_weights"):
        NoiseMarginal((g1,), (0.0, 0.0), ("a",))


def test_learned_noise_over_particle_banks():
    """The same marginal over particle banks (thesis ch. 5's filter): a door observed with
    0.05 m noise, revolute banks; the bank components' σ_obs posterior favours 0.05 over
    0.01 and 0.2, and the marginal log evidence is the weighted log-sum-exp of the
    components'."""
    from mechppl.inference import ParticleBank

    # one type: the claim is about σ_obs (the door's type against another is the grid
    # tests' above); a second type only adds to the three banks' compile
    m = learned_noise(
        lambda n: ParticleBank(types=("revolute",), n_particles=400, noise=n),
        sigma_obs=SIGMAS,
        sigma_trans=0.02,
    )
    run = World(PAIRS[2], Noise(0.0, 0.05)).run(jax.random.key(5), TARGETS)
    state, tr = run_filter(m, jax.random.key(6), TARGETS, run.observations)
    pn = np.asarray(m.noise_posterior(state))
    assert pn.argmax() == 1 and pn[1] > 0.8, pn
    le = np.asarray(m.component_log_evidence(state))
    want = logsumexp(np.log(1 / 3) + le, axis=0)
    np.testing.assert_allclose(np.asarray(tr.log_evidence[-1]), want, rtol=1e-5)


@pytest.mark.filterwarnings("ignore::mechppl.inference.base.NoHypothesisExplainsData")
def test_grid_components_run_as_one_vmap_over_sigma(marginal, data, monkeypatch):
    """K grid filters equal but for σ_obs run as one traced step (component 0's update
    traced once, not K times), agreeing with each component run apart to float32
    rounding: measured ≤ 8e-6 nats of log evidence after 24 thesis-sized steps (XLA
    fuses the batched step otherwise than K separate ones, so not bit for bit)."""
    import mechppl.inference.noise_batch as nb

    assert marginal.batched and marginal.groups == ((0, 1, 2),)
    calls = []
    real = nb._grid_update_impl
    monkeypatch.setattr(nb, "_grid_update_impl", lambda *a: calls.append(1) or real(*a))
    fresh = learned_noise(_grid, sigma_obs=(0.02, 0.04, 0.08))  # not compiled yet
    s0 = fresh.init(jax.random.key(0))
    jax.make_jaxpr(lambda s: fresh.update(jax.random.key(1), s, TARGETS[0], data[0]))(s0)
    assert len(calls) == 1

    state, _ = run_filter(marginal, jax.random.key(0), TARGETS, data)
    for c, s in zip(marginal.components, marginal.component_states(state), strict=True):
        alone, _ = run_filter(c, jax.random.key(0), TARGETS, data)
        np.testing.assert_allclose(
            np.asarray(s.log_evidence), np.asarray(alone.log_evidence), rtol=1e-6, atol=2e-5
        )
        for a, b in zip(s.log_belief, alone.log_belief, strict=True):
            a, b = np.asarray(a), np.asarray(b)
            np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
            np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-6)
        for f in ("t", "n_underflow", "n_impossible", "n_unexplained"):
            assert int(getattr(s, f)) == int(getattr(alone, f))
    tg = jnp.asarray(TARGETS[1])
    k = int(np.argmax(np.asarray(marginal.noise_posterior(state))))
    np.testing.assert_allclose(
        np.asarray(marginal.nominal_observations(state, tg)),
        np.asarray(
            marginal.components[k].nominal_observations(marginal.component_state(state, k), tg)
        ),
    )
    draw = marginal.sample_observation(jax.random.key(2), state, tg)
    k1, k2 = jax.random.split(jax.random.key(2))
    kk = int(jax.random.categorical(k1, jnp.log(marginal.noise_posterior(state))))
    want = marginal.components[kk].sample_observation(
        jax.random.split(k2, marginal.n_components)[kk], marginal.component_state(state, kk), tg
    )
    np.testing.assert_allclose(np.asarray(draw), np.asarray(want), atol=1e-6)


def test_components_that_differ_otherwise_keep_the_loop():
    """Grid components differing in more than σ_obs (here σ_trans: baked into the
    transition table) run as one group per σ_trans; a single component and a disc
    observation model are not batched."""
    from mechppl.models.observation import Disc

    two_st = learned_noise(_grid, sigma_obs=(0.05, 0.1), sigma_trans=(0.01, 0.02))
    assert two_st.groups == ((0, 1), (2, 3))
    assert not learned_noise(_grid, sigma_obs=(0.05,)).batched
    discs = NoiseMarginal(
        tuple(
            GridFilter(PAIRS, noise=Noise(0.01, 0.05), resolution=0.05, observation=Disc(r))
            for r in (0.05, 0.1)
        ),
        (0.0, 0.0),
        ("a", "b"),
    )
    assert not discs.batched
