"""The information-gain strategy (issue #11 item 2; SPEC §6 "beyond the thesis"): exact
enumeration on a tiny grid, agreement with the entropy strategy, the particle bank."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.actions import STRATEGIES, candidate_targets, infogain_scores, select_action
from mechppl.inference.grid import GridFilter
from mechppl.inference.smc import ParticleBank
from mechppl.models import Noise, get_instance
from mechppl.models.registry import FIXED, FREE

NOISE = Noise(0.03, 0.03)


@pytest.fixture(scope="module")
def tiny():
    """Two revolute pairs and a prismatic one: types (revolute, prismatic)."""
    hyps = tuple(
        get_instance(n)
        for n in ("table-3.3/revolute-1", "table-3.3/revolute-2", "table-3.3/prismatic-1")
    )
    return GridFilter(hyps, noise=NOISE, resolution=0.04)


def _exact_infogain(filt: GridFilter, target) -> float:
    """I(type; o | a) from the prior belief by 2-D quadrature over o, in NumPy: each pair's
    mass sits on its start cell, moves to the cell handles ∝ N(h_c; nominal, σ_t²) (the
    normalised kernel, SPEC §5), and o ~ N(h_c, σ_o²)."""
    so, st = NOISE.sigma_obs, NOISE.sigma_trans
    prior = np.full(filt.n_hypotheses, 1.0 / filt.n_hypotheses)
    types = list(dict.fromkeys(filt.hypothesis_types))
    g = np.linspace(-0.45, 0.45, 241)
    ox, oy = np.meshgrid(g, g, indexing="ij")
    o = np.stack([ox.ravel(), oy.ravel()], 1)
    dens = np.zeros((len(types), o.shape[0]))
    for i, m in enumerate(filt.hypotheses):
        _, handles = filt.cells(i)
        x1 = m.kind.step(m.theta_array, m.kind.start(m.theta_array), jnp.asarray(target))
        nom = np.asarray(m.kind.handle(m.theta_array, x1), float)
        w = np.exp(-0.5 * np.sum((handles - nom) ** 2, 1) / st**2)
        w /= w.sum()
        d2 = np.sum((o[:, None, :] - handles[None]) ** 2, -1)
        k = np.exp(-0.5 * d2 / so**2) / (2 * math.pi * so**2)
        dens[types.index(m.kind.name)] += prior[i] * (k @ w)
    pm = np.array([prior[[t == n for t in filt.hypothesis_types]].sum() for n in types])
    po = dens.sum(0)
    cell = (g[1] - g[0]) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        integrand = np.where(dens > 0, dens * np.log(dens / (pm[:, None] * po[None])), 0.0)
    return float(np.sum(integrand) * cell)


def test_infogain_matches_exact_enumeration_on_a_tiny_grid(tiny):
    st = tiny.init()
    targets, valid = candidate_targets("absolute", jnp.zeros(2))
    scores = np.asarray(
        jax.jit(lambda k: infogain_scores(tiny, k, st, targets, k=4000))(jax.random.PRNGKey(0))
    )
    exact = np.array([_exact_infogain(tiny, t) for t in np.asarray(targets)])
    # 4000 stratified draws per type: MC se ≲ 0.01 nats (terms have SD ≲ 0.6)
    np.testing.assert_allclose(scores, exact, atol=0.03)
    assert exact.max() - exact.min() > 0.1  # the actions differ: the test discriminates
    assert np.argmax(scores) == np.argmax(exact)


@pytest.mark.slow  # default cover: the exact-enumeration test
def test_infogain_and_entropy_agree_where_they_must(tiny):
    """One pair per type (so the hypothesis entropy is the type entropy): I = H(type) −
    E H(type | o), so both rank the actions alike; with many samples both choose the
    same action up to ties, and the scores differ by the constant H(type) = log 2."""
    hyps = tuple(get_instance(n) for n in ("table-3.3/revolute-1", "table-3.3/prismatic-1"))
    filt = GridFilter(hyps, noise=NOISE, resolution=0.04)
    st = filt.init()
    targets, valid = candidate_targets("absolute", jnp.zeros(2))
    key = jax.random.PRNGKey(1)
    ig = np.asarray(infogain_scores(filt, key, st, targets, k=1500))
    i_ig, _ = select_action(filt, key, st, targets, valid, "infogain", k=1500)
    i_en, en = select_action(filt, key, st, targets, valid, "entropy", k=1500)
    en = np.asarray(en)
    np.testing.assert_allclose(ig, math.log(2) + en, atol=0.04)
    # the two choices are equally good by either score (ties between mirror-image pushes
    # are broken at random), and clearly better than the worst action
    assert ig[int(i_en)] > ig.max() - 0.04 and en[int(i_ig)] > en.max() - 0.04
    assert ig.max() - ig.min() > 0.1


@pytest.mark.slow  # default cover: the exact-enumeration test
def test_bank_infogain_is_log2_for_perfectly_distinguishable_types():
    """Fixed vs free at the prior: any push away from the origin tells them apart (the free
    handle lands ~0.12 m away, σ ≤ 0.03 m), so I(type; o | a) = log 2; the push to the
    origin tells them apart far less. Registered and selectable like every strategy."""
    assert "infogain" in STRATEGIES
    bank = ParticleBank(types=(FIXED, FREE), n_particles=500, noise=Noise(0.02, 0.01))
    st = bank.init(jax.random.PRNGKey(0))
    targets, valid = candidate_targets("absolute", jnp.zeros(2))
    sc = np.asarray(infogain_scores(bank, jax.random.PRNGKey(1), st, targets, k=50))
    far = np.linalg.norm(np.asarray(targets), axis=1) > 0.1
    np.testing.assert_allclose(sc[far], math.log(2), atol=0.02)
    centre = np.flatnonzero(np.linalg.norm(np.asarray(targets), axis=1) == 0)[0]
    assert sc[centre] < math.log(2) - 0.2
    i, _ = select_action(bank, jax.random.PRNGKey(2), st, targets, valid, "infogain", k=20)
    assert bool(far[int(i)])


def test_infogain_needs_a_predictive():
    class NoPredictive:
        hypothesis_types = ("a", "b")

    with pytest.raises(ValueError, match="has no predictive"):
        infogain_scores(NoPredictive(), jax.random.PRNGKey(0), None, jnp.zeros((2, 2)))
