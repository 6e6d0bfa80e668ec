"""The closed forms reach the observation model through its Gaussian convolution
(``log_prob_convolved``/``log_prob_sq``; ``mechppl.models.observation.has_convolution``),
not through a class check: a test-only observation model that gives the convolution gets
the adapted proposal, the exact MH move and the quadrature filter, its evidence the NumPy
oracles' (``smc_oracles.py``); one without it falls back (bootstrap refused, jitter
flagged, no closed form)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import smc_oracles as oracle  # tests/inference is on sys.path under pytest

from mechppl.inference.evidence import evidence_from_replicates
from mechppl.inference.marginal import has_adapted, has_marginal, step_log_lik
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.smc import ParticleBank
from mechppl.models import Noise, get_instance
from mechppl.models.observation import Gaussian, has_convolution
from mechppl.models.registry import FREE, LATCH1, PRISMATIC, REVOLUTE
from mechppl.models.world import World

TARGETS = oracle.ISSUE_TARGETS
NOISE = Noise(0.05, 0.02)
#: the names of the convolution methods a closed form called (recorded while tracing)
CALLS: set = set()


@dataclass(frozen=True)
class PlainNoise:
    """A test-only isotropic observation model o ~ N(h, σ² I), written out here (not a
    ``Gaussian``): the members every model has, without the Gaussian convolution."""

    sigma: float
    bounded: ClassVar[bool] = False
    isotropic: ClassVar[bool] = True

    @property
    def name(self):
        return "plain"

    def describe(self):
        return f"plain (sigma {self.sigma:g} m)"

    def floor_note(self, tail=True):
        return f"plain sigma {self.sigma:g} m"

    def log_prob(self, obs, handle):
        d = jnp.asarray(obs) - jnp.asarray(handle)
        s2 = self.sigma**2
        return -0.5 * jnp.sum(d * d, -1) / s2 - math.log(2 * math.pi * s2)

    def sample(self, key, handle):
        handle = jnp.asarray(handle)
        return handle + self.sigma * jax.random.normal(key, handle.shape, handle.dtype)

    def unexplained_floor(self):
        return -math.log(2 * math.pi * self.sigma**2) + math.log(1e-6)


@dataclass(frozen=True)
class ConvolvingNoise(PlainNoise):
    """:class:`PlainNoise` with the Gaussian convolution, each method recording its call."""

    @property
    def variance(self):
        return self.sigma**2

    def log_prob_sq(self, d2, var=None):
        CALLS.add("log_prob_sq")
        v = self.variance if var is None else var + self.variance
        return -0.5 * d2 / v - jnp.log(2 * math.pi * v)

    def log_prob_convolved(self, obs, mean, var=None):
        CALLS.add("log_prob_convolved")
        d = jnp.asarray(obs) - jnp.asarray(mean)
        if not isinstance(var, tuple):
            return self.log_prob_sq(jnp.sum(d * d, -1), var)
        v = jnp.stack([self.variance if c is None else c + self.variance for c in var])
        return jnp.sum(-0.5 * d * d / v - 0.5 * jnp.log(2 * math.pi * v), -1)

    def axis_cdf(self, d, var=None):
        v = self.variance if var is None else var + self.variance
        return jax.scipy.special.ndtr(d / jnp.sqrt(v))


def _data(instance):
    w = World(get_instance(instance), noise=NOISE)
    return np.asarray(w.run(jax.random.PRNGKey(3), TARGETS).observations)


def test_the_rule_asks_the_observation_model():
    assert has_convolution(Gaussian(0.02)) and has_convolution(ConvolvingNoise(0.02))
    assert not has_convolution(PlainNoise(0.02))
    assert not has_convolution(Gaussian(cov=[[1e-4, 0.0], [0.0, 4e-4]]))  # not isotropic
    for kind in (FREE, PRISMATIC, REVOLUTE):
        assert has_marginal(kind) and has_adapted(kind, ConvolvingNoise(0.02))
        assert not has_marginal(kind, PlainNoise(0.02))
        assert not has_adapted(kind, PlainNoise(0.02))
    assert not has_marginal(LATCH1, ConvolvingNoise(0.02))
    with pytest.raises(ValueError, match="no closed form under the observation model"):
        step_log_lik(
            PRISMATIC, jnp.array([0.3]), jnp.zeros(2), jnp.zeros(2), 0.05, PlainNoise(0.02)
        )


def test_closed_forms_through_the_convolution_equal_the_gaussian():
    """Every closed form (free, fixed, prismatic, revolute) gives the same ℓ_t through the
    test model's methods as through the Gaussian's (float32 rounding), and calls them."""
    CALLS.clear()
    tg, ob = jnp.array([0.1, -0.05]), jnp.array([0.08, -0.02])
    for kind, th in ((FREE, []), (PRISMATIC, [0.7]), (REVOLUTE, [0.3, -2.0])):
        th = jnp.asarray(th, float)
        f = jax.jit(lambda t, m, k=kind: step_log_lik(k, t, tg, ob, 0.05, m), static_argnums=1)
        a, b = float(f(th, ConvolvingNoise(0.02))), float(f(th, Gaussian(0.02)))
        assert a == pytest.approx(b, abs=1e-4), kind.name
    assert CALLS == {"log_prob_sq", "log_prob_convolved"}


def test_filters_take_the_model_by_its_methods():
    """The bank and the quadrature filter accept either test model (no class check); the
    convolution gives the adapted proposal and MH, its absence bootstrap-refused, jitter
    and no quadrature filter."""
    conv = ParticleBank(
        types=(FREE, PRISMATIC, LATCH1),
        noise=NOISE,
        observation=ConvolvingNoise(0.02),
        proposal="adapted",
        rejuvenation="mh",
    )
    assert conv.proposals == ("adapted", "adapted", "bootstrap")
    assert conv.rejuvenation_moves == ("none", "mh", "jitter")
    plain = ParticleBank(
        types=(FREE, PRISMATIC), noise=NOISE, observation=PlainNoise(0.02), rejuvenation="mh"
    )
    assert plain.rejuvenation_moves == ("none", "jitter")
    with pytest.raises(ValueError, match="proposal='adapted' needs an observation model"):
        ParticleBank(
            types=(PRISMATIC,), noise=NOISE, observation=PlainNoise(0.02), proposal="adapted"
        )
    QuadratureFilter(("prismatic",), noise=NOISE, observation=ConvolvingNoise(0.02))
    with pytest.raises(ValueError, match="needs a Gaussian observation model"):
        QuadratureFilter(("prismatic",), noise=NOISE, observation=PlainNoise(0.02))


@pytest.mark.slow  # default cover: the two tests above
def test_bank_gets_the_adapted_proposal_and_exact_mh_through_the_method():
    """Free and prismatic on prismatic data, 2000 particles × 6 replicates: the adapted
    bank with MH under the test model is within 4 se (+0.05) of the exact log Z (NumPy
    oracles), moves by "mh" and is not flagged; the quadrature filter takes the model too."""
    ob = _data("table-3.3/prismatic-1")
    exact = [oracle.free_log_z(TARGETS, ob, *NOISE), oracle.prismatic_log_z(TARGETS, ob, *NOISE)]
    bank = ParticleBank(
        types=(FREE, PRISMATIC),
        n_particles=2000,
        noise=NOISE,
        observation=ConvolvingNoise(NOISE.sigma_obs),
        proposal="adapted",
        rejuvenation="mh",
        history=len(TARGETS),
    )
    assert bank.proposals == ("adapted", "adapted")
    assert bank.rejuvenation_moves == ("none", "mh")
    CALLS.clear()
    states, _ = bank.run_replicates(jax.random.PRNGKey(0), TARGETS, ob, 6)
    assert "log_prob_convolved" in CALLS
    est = evidence_from_replicates(bank, states)
    for h in range(2):
        assert abs(est.log_z[h] - exact[h]) < 4 * est.se[h] + 0.05, (h, est.log_z, exact, est.se)
    assert not np.any(bank.unreliable(states))
    quad = QuadratureFilter(("free", "prismatic"), noise=NOISE, observation=ConvolvingNoise(0.02))
    st = quad.init()
    for t, o in zip(TARGETS, ob, strict=True):
        st = quad.update(None, st, t, o)
    np.testing.assert_allclose(np.asarray(quad.log_evidence(st)), exact, atol=0.02)


@pytest.mark.slow  # default cover: test_filters_take_the_model_by_its_methods
def test_a_model_without_the_convolution_falls_back_and_is_flagged():
    """Without ``log_prob_convolved``: MH jitters (named so) and the type is flagged once
    moved."""
    ob = _data("table-3.3/prismatic-1")
    bank = ParticleBank(
        types=(FREE, PRISMATIC),
        n_particles=300,
        noise=NOISE,
        observation=PlainNoise(NOISE.sigma_obs),
        rejuvenation="mh",
        history=8,
    )
    assert bank.rejuvenation_moves == ("none", "jitter")
    st, _ = bank.run(jax.random.PRNGKey(2), TARGETS, ob)
    assert int(st.types[1].n_proposed) > 0
    assert bool(bank.unreliable(st)[1])  # jittered: flagged
