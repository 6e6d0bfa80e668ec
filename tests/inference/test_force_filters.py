"""The gripper's force in the filters' likelihoods (#24 item 2).

The grid filter with force against an independent float64 NumPy forward recursion over the
same cells (transitions from the model code, the force density written out); the particle
bank's evidence with force against the grid's on a prismatic of given θ, where the grid
(0.5 mm cells) is exact to well below the bank's replicate spread; the refusals.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import pytest
from numpy_grid import log_evidence
from scipy.special import logsumexp as np_lse
from scipy.stats import multivariate_normal as mvn

from mechppl.inference import GridFilter, ParticleBank, QuadratureFilter, run_filter
from mechppl.models import PRISMATIC, REVOLUTE, Gaussian, Mechanism, Noise
from mechppl.models.force import GripperForce
from mechppl.models.pose import Pose

KEY = jax.random.key(0)
GF = GripperForce(300.0, 20.0, 0.5)
SO = 0.01
PHI = math.pi / 4
# targets: 3 near the prismatic's axis (below the cap: L < 6.7 cm), 1 far off it (capped)
TARGETS = np.array([[0.1, 0.08], [0.12, 0.14], [0.05, 0.02], [0.13, -0.05]])


def _data(seed=1):
    """A prismatic at 45° pushed to TARGETS: observations (T, 4), the position then the
    force [N] (kinematic model, noise σ_o 1 cm, σ_F 0.5 N)."""
    rng = np.random.default_rng(seed)
    u = np.array([math.cos(PHI), math.sin(PHI)])
    h = (TARGETS @ u)[:, None] * u  # the handle at rest: the target's projection
    d = TARGETS - h
    L = np.linalg.norm(d, axis=-1, keepdims=True)
    f = np.minimum(GF.stiffness * L, GF.force_limit) * d / L
    return np.concatenate(
        [h + SO * rng.normal(size=h.shape), f + GF.sigma_force * rng.normal(size=f.shape)], -1
    )


def _numpy_force_filter(filt, targets, obs):
    """Per-pair log evidence (H,) by the NumPy oracle's recursion (``tests/oracles/
    numpy_grid.py``) under N(o; h, σ_o²) N(o_F; F(q, h), σ_F²), the force written out."""

    def log_lik(hc, tg, o):
        d = tg - hc
        L = np.linalg.norm(d, axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            F = np.where(L > 0, np.minimum(300.0 * L, 20.0) * d / L, 0.0)
        return mvn.logpdf(o[:2] - hc, np.zeros(2), SO**2) + mvn.logpdf(o[2:] - F, np.zeros(2), 0.25)

    return np.array(
        [log_evidence(filt, i, targets, obs, log_lik) for i in range(filt.n_hypotheses)]
    )


def test_grid_force_matches_an_independent_numpy_filter():
    """Grid log evidence per pair with force = the NumPy recursion (float64, 1e-8 relative);
    without force the filter is the position-only one (obs_dim 2)."""
    hyps = [Mechanism(PRISMATIC, (PHI,)), Mechanism(REVOLUTE, (0.25, 0.0))]
    obs = _data()
    with jax.enable_x64(True):
        filt = GridFilter(
            hyps,
            noise=Noise(0.03, SO),
            resolution=0.02,
            margin=0.0,
            observation=Pose(Gaussian(SO), force=GF),
        )
        assert filt.obs_dim == 4 and filt.force == GF
        s, _ = run_filter(filt, KEY, TARGETS, obs)
        le = np.asarray(s.log_evidence, float)
    ref = _numpy_force_filter(filt, TARGETS, obs)
    assert np.all(np.isfinite(ref))
    np.testing.assert_allclose(le, ref, rtol=1e-8, atol=1e-6)
    # the force decides: prismatic ≫ revolute by more than the position alone says
    assert le[0] - le[1] > 20
    plain = GridFilter(hyps, noise=Noise(0.03, SO), resolution=0.02, margin=0.0)
    assert plain.obs_dim == 2
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        filt.update(KEY, filt.init(), jnp.asarray(TARGETS[0]), jnp.asarray(obs[0, :2]))


def test_bank_update_weights_by_the_pose_density():
    """One bootstrap update with force: each particle's log weight is log p(o, o_F | h(x_i),
    q) of Pose.log_prob at its moved handle, and log Ẑ their log-mean-exp (float32, 1e-4)."""
    obs = _data(3)
    model = Pose(Gaussian(SO), force=GF)
    bank = ParticleBank(
        (PRISMATIC,), 64, noise=Noise(0.03, SO), observation=model, ess_threshold=0.0
    )
    s0 = bank.init(KEY)
    s1 = bank.update(jax.random.key(1), s0, jnp.asarray(TARGETS[0]), jnp.asarray(obs[0]))
    for kind, tp in zip(bank.types, s1.types, strict=True):
        hs = jax.vmap(kind.handle)(tp.theta, tp.x)
        ll = np.asarray(model.log_prob(jnp.asarray(obs[0], jnp.float32), hs, target=TARGETS[0]))
        want_z = np_lse(ll) - math.log(64)
        assert float(tp.log_z) == pytest.approx(want_z, abs=1e-4)
        np.testing.assert_allclose(np.asarray(tp.log_w), ll - np_lse(ll), rtol=2e-6, atol=1e-4)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_bank_force_evidence_matches_the_grid(dtype):
    """Prismatic of given φ (prior U(φ ± 1e-7)): the bootstrap bank's log Ẑ with force
    (2000 particles, 8 replicates) agrees with the grid's at 0.5 mm cells within 4 se
    (+ 0.02 nats of the grid's discretisation; measured 14.900 ± 0.022 float64, 14.845 ±
    0.030 float32, grid 14.892); the force's term is in the weight (the position-only
    bank's evidence differs by nats). Extended tier (9 s of compilation)."""
    obs = _data(2)
    noise = Noise(0.01, SO)
    prior = dist.Uniform(jnp.array([PHI - 1e-7]), jnp.array([PHI + 1e-7])).to_event(1)
    with jax.enable_x64(dtype == "float64"):
        grid = GridFilter(
            [Mechanism(PRISMATIC, (PHI,))],
            noise=noise,
            resolution=0.0005,
            margin=0.0,
            observation=Pose(Gaussian(SO), force=GF),
        )
        ref = float(run_filter(grid, KEY, TARGETS, obs)[0].log_evidence[0])
        bank = ParticleBank((PRISMATIC,), 2000, noise=noise, priors=(prior,), force=GF, dtype=dtype)
        assert bank.obs_dim == 4 and bank.pose.force == GF
        st, _ = bank.run_replicates(KEY, TARGETS, obs, 8)
        lz = np.asarray(st.types[0].log_z, float)
        plain = ParticleBank((PRISMATIC,), 2000, noise=noise, priors=(prior,), dtype=dtype)
        lz_plain = float(plain.run(KEY, TARGETS, obs[:, :2])[0].types[0].log_z)
    se = lz.std(ddof=1) / math.sqrt(len(lz))
    assert abs(lz.mean() - ref) < 4 * se + 0.02, (lz.mean(), ref, se)
    assert se < 0.2
    assert abs(lz_plain - ref) > 5


def test_adapted_proposal_is_exact_below_the_cap():
    """The adapted proposal under force draws from the fused position (ĥ, σ): below the cap
    its increment is exact, so a prismatic of given φ has log Ẑ after one push equal, for
    every seed, to ∫ N(β; β̂, σ_t²) N(o; β u, σ_o² I) N(o_F; k(q − β u), σ_F² I) dβ, a
    float64 NumPy sum over 2·10⁵ nodes (float32 bank, 2e-3 nats)."""
    obs = _data(4)[:1]
    q = TARGETS[0]
    noise = Noise(0.01, SO)
    prior = dist.Uniform(jnp.array([PHI - 1e-7]), jnp.array([PHI + 1e-7])).to_event(1)
    bank = ParticleBank((PRISMATIC,), 32, noise=noise, priors=(prior,), force=GF,
                        proposal="adapted")  # fmt: skip
    assert bank.proposals == ("adapted",)
    st, _ = bank.run_replicates(KEY, TARGETS[:1], obs, 3)
    u = np.array([math.cos(PHI), math.sin(PHI)])
    beta = np.linspace(-0.1, 0.4, 200_001)
    hs = beta[:, None] * u
    nom = float(q @ u)  # the drawer's nominal rest: the target's projection
    assert GF.stiffness * np.linalg.norm(q - nom * u) < GF.force_limit
    lp = (
        -0.5 * (beta - nom) ** 2 / 0.01**2 - 0.5 * math.log(2 * math.pi * 0.01**2)
        + mvn.logpdf(obs[0, :2] - hs, np.zeros(2), SO**2)
        + GF.logpdf(obs[0, 2:], hs, q)
    )  # fmt: skip
    ref = np_lse(lp) + math.log(beta[1] - beta[0])
    np.testing.assert_allclose(np.asarray(st.types[0].log_z, float), ref, atol=2e-3)


def test_force_refusals_name_what_works():
    """The quadrature filter and an inconsistent force are refused; an MH move under force
    jitters (no closed form takes the force)."""
    model = Pose(Gaussian(SO), force=GF)
    with pytest.raises(ValueError, match="grid filter"):
        QuadratureFilter((PRISMATIC,), noise=Noise(0.1, SO), observation=model)
    with pytest.raises(ValueError, match="disagree"):
        ParticleBank((PRISMATIC,), 10, observation=model, force=GripperForce(sigma_force=1.0))
    with pytest.raises(ValueError, match="GripperForce"):
        ParticleBank((PRISMATIC,), 10, force=0.5)
    bank = ParticleBank((PRISMATIC,), 10, observation=model, rejuvenation="mh")
    assert bank.force == GF and bank.rejuvenation_moves == ("jitter",)
    # the force travels in the filter's spec (the Pose) and back
    from mechppl.inference.spec import build_filter, spec_of

    assert build_filter(spec_of(bank)) == bank
    grid = GridFilter([Mechanism(PRISMATIC, (PHI,))], noise=Noise(0.03, SO), observation=model)
    back = build_filter(spec_of(grid))
    assert back == grid and back.force == GF


def test_the_unexplained_diagnosis_names_the_force_noise():
    """A bank given ``force=`` apart from its position model names σ_F in its diagnosis,
    as one built with ``observation=Pose(..., force=)`` does (the same words)."""
    from mechppl.inference.bank_checks import described_observation

    apart = ParticleBank(types=("fixed",), n_particles=10, noise=Noise(0.01, SO), force=GF)
    obs = described_observation(apart)
    assert isinstance(obs, Pose) and obs.force == GF
    assert "sigma_F = 0.5 N" in obs.floor_note() and "sigma_obs = 0.01 m" in obs.floor_note()
    plain = ParticleBank(types=("fixed",), n_particles=10, noise=Noise(0.01, SO))
    assert described_observation(plain) is plain.observation
    state, _ = run_filter(apart, KEY, TARGETS[:2], np.full((2, 4), 5.0))
    assert "sigma_F = 0.5 N" in apart.diagnosis(state) and "2 of 2" in apart.diagnosis(state)
