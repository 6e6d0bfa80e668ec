"""Every filter takes the one observation model (issue #9 item 4).

The grid filter gains the disc model (thesis Eq. 4.7): its evidence and posterior are
checked against an independent float64 NumPy forward recursion (transitions from the model
code, not the filter's), an observation outside every disc is unexplained, and a pair no
disc explains is ruled out (log evidence −inf) as in the particle bank. The precedence rule
(``noise.sigma_obs`` vs a Gaussian's σ), the filters' minimum sizes, and the quadrature
filter's refusal of the disc are checked too.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_grid import log_evidence
from scipy.special import logsumexp as np_lse

from mechppl.inference import GridFilter, ParticleBank, QuadratureFilter, run_filter
from mechppl.inference.base import NoHypothesisExplainsData
from mechppl.inference.grid import MIN_SIGMA as GRID_MIN
from mechppl.models import FIXED, FREE, PRISMATIC, Disc, Gaussian, Mechanism, Noise

KEY = jax.random.key(0)
R = 0.1


@pytest.fixture(scope="module")
def tiny_disc():
    """13 cells (free 3x3 at 0.15 m, fixed 1, prismatic at 45° 3) with the disc model."""
    hyps = [Mechanism(FREE, ()), Mechanism(FIXED, ()), Mechanism(PRISMATIC, (np.pi / 4,))]
    return GridFilter(
        hyps, noise=Noise(0.08, 0.1), resolution=0.15, margin=0.0, observation=Disc(R)
    )


def _numpy_disc_filter(filt, targets, obs):
    """Per-pair log evidence (H,) under the disc density, by the NumPy oracle's float64
    recursion (``tests/oracles/numpy_grid.py``)."""

    def log_lik(hc, target, o):
        inside = np.sum((hc - o) ** 2, axis=1) <= R * R
        with np.errstate(divide="ignore"):
            return np.log(np.where(inside, 1.0 / (math.pi * R * R), 0.0))

    return np.array(
        [log_evidence(filt, i, targets, obs, log_lik) for i in range(filt.n_hypotheses)]
    )


def test_grid_disc_matches_an_independent_numpy_filter(tiny_disc):
    targets = np.array([[0.12, 0.12], [-0.12, 0.0], [0.0, -0.12]])
    obs = np.array([[0.10, 0.13], [-0.05, 0.08], [0.02, -0.09]])
    s, tr = run_filter(tiny_disc, KEY, targets, obs)
    ref = _numpy_disc_filter(tiny_disc, targets, obs)
    le = np.asarray(s.log_evidence, float)
    assert np.isneginf(ref[1]) and np.isneginf(le[1])  # fixed: o is 0.16 m from the origin
    fin = np.isfinite(ref)
    assert fin.sum() >= 2
    np.testing.assert_allclose(le[fin], ref[fin], rtol=1e-5, atol=2e-5)
    post = np.exp(ref[fin] - np_lse(ref[fin]))
    np.testing.assert_allclose(np.asarray(tiny_disc.posterior(s))[fin], post, atol=1e-5)
    assert float(tiny_disc.posterior(s)[1]) == 0.0
    assert int(s.n_unexplained) == 0 and int(s.n_impossible) == 0 and int(s.n_underflow) == 0
    for lb in s.log_belief:
        assert not np.any(np.isnan(np.asarray(lb)))


def test_grid_disc_observation_outside_every_disc_is_unexplained(tiny_disc):
    assert tiny_disc.unexplained_floor == pytest.approx(-math.log(math.pi * R**2) - 1.0)
    targets = np.array([[0.12, 0.12], [0.0, 0.0]])
    obs = np.array([[0.10, 0.13], [1.0, 1.0]])
    with pytest.warns(NoHypothesisExplainsData, match=r"1 of 2 .*\(disc radius 0.1 m\)"):
        s, tr = run_filter(tiny_disc, KEY, targets, obs)
    np.testing.assert_array_equal(np.asarray(tr.n_unexplained), [0, 0, 1])
    # every pair is ruled out: the posterior falls back to the prior, nothing is NaN
    assert np.all(np.isneginf(np.asarray(s.log_evidence)))
    np.testing.assert_allclose(np.asarray(tiny_disc.posterior(s)), np.full(3, 1 / 3), atol=1e-6)
    assert "disc radius 0.1 m" in tiny_disc.diagnosis(s)


def test_grid_disc_predictive_draws_lie_in_some_cells_disc(tiny_disc):
    s = tiny_disc.init(KEY)
    draws = jax.vmap(lambda k: tiny_disc.sample_observation(k, s, jnp.array([0.12, 0.0])))(
        jax.random.split(KEY, 200)
    )
    hc = np.concatenate([tiny_disc.cells(i)[1] for i in range(3)])
    d2 = np.sum((np.asarray(draws)[:, None, :] - hc[None]) ** 2, -1)
    assert np.all(d2.min(axis=1) <= R * R * (1 + 1e-5))


def test_grid_observation_model_is_part_of_its_identity():
    hyps = [Mechanism(FREE, ()), Mechanism(FIXED, ())]
    kw = dict(noise=Noise(0.05, 0.1), resolution=0.15, margin=0.0)
    g = GridFilter(hyps, **kw)
    assert g.observation == Gaussian(0.1)
    assert GridFilter(hyps, observation=Gaussian(0.1), **kw) == g
    d = GridFilter(hyps, observation=Disc(0.05), **kw)
    assert d != g and d == GridFilter(hyps, observation=Disc(0.05), **kw)
    assert hash(d) == hash(GridFilter(hyps, observation=Disc(0.05), **kw))
    assert d != GridFilter(hyps, observation=Disc(0.06), **kw)
    assert "disc (radius 0.05 m)" in repr(d)
    with pytest.raises(ValueError, match="disagree"):
        GridFilter(hyps, observation=Gaussian(0.2), **kw)
    with pytest.raises(ValueError, match="the disc radius = 5e-05 m is below the grid"):
        GridFilter(hyps, observation=Disc(GRID_MIN / 2), **kw)
    with pytest.raises(ValueError, match=r"Gaussian\(sigma\) or Disc\(radius\)"):
        GridFilter(hyps, observation="disc", **kw)


def test_bank_observation_argument():
    b = ParticleBank(types=(FREE, FIXED), n_particles=16)
    assert b.observation == Gaussian(b.noise.sigma_obs)
    assert ParticleBank(types=(FREE, FIXED), n_particles=16, observation=Gaussian(0.01)) == b
    d = ParticleBank(types=(FREE, FIXED), n_particles=16, observation=Disc(0.03))
    assert d != b and hash(d) == hash(
        ParticleBank(types=(FREE, FIXED), n_particles=16, observation=Disc(0.03))
    )
    for bad in ("disc", "gaussian", 0.03):
        with pytest.raises(ValueError, match=r"pass Gaussian\(sigma\) or Disc\(radius\)"):
            ParticleBank(types=(FREE,), n_particles=8, observation=bad)
    with pytest.raises(ValueError, match="disagree"):
        ParticleBank(types=(FREE,), n_particles=8, observation=Gaussian(0.02))
    # the disc's draws stay within its radius of the handle (fixed: always the origin)
    f = ParticleBank(types=(FIXED,), n_particles=8, observation=Disc(0.03))
    s = f.init(KEY)
    o = jax.vmap(lambda k: f.sample_observation(k, s, jnp.array([0.1, 0.0])))(
        jax.random.split(KEY, 256)
    )
    r = np.linalg.norm(np.asarray(o), axis=1)
    assert np.all(r <= 0.03 * (1 + 1e-5)) and r.max() > 0.02
    assert "disc radius 0.03 m" in f.diagnosis(s)


def test_quadrature_filter_takes_only_the_gaussian():
    q = QuadratureFilter(types=("free", "fixed"), noise=Noise(0.02, 0.01))
    assert q.observation == Gaussian(0.01)
    assert (
        QuadratureFilter(
            types=("free", "fixed"), noise=Noise(0.02, 0.01), observation=Gaussian(0.01)
        )
        == q
    )
    with pytest.raises(ValueError, match="needs a Gaussian observation model; use the grid"):
        QuadratureFilter(types=("free",), noise=Noise(0.02, 0.01), observation=Disc(0.03))
    with pytest.raises(ValueError, match="disagree"):
        QuadratureFilter(types=("free",), noise=Noise(0.02, 0.01), observation=Gaussian(0.05))
