"""The particle bank over ``dim`` (issue #23 item 4, docs/spatial.md slice 3): 3-D types
with the bootstrap proposal and the isotropic Gaussian position model (the adapted
proposal and exact MH: ``test_bank_3d_exact.py``).

References are independent of the bank: the fixed body's evidence in closed form (NumPy),
the free body's by a float64 Kalman filter (``tests/oracles/numpy_kalman.py``), and the χ²(3)
tail in closed form. The lid and drawer data come from the types' own ``step`` and the
transition noise (the kinematic World refuses 3-D types); the spatial kinematics are held to
the Rodrigues oracle in ``tests/models/test_spatial.py``.
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_kalman import kalman_log_evidence  # tests/oracles is on sys.path (conftest)

from mechppl.inference.base import NoHypothesisExplainsData
from mechppl.inference.smc import ParticleBank
from mechppl.models import FREE
from mechppl.models.noise import Noise, perturb
from mechppl.models.observation import UNEXPLAINED_TAIL, Disc
from mechppl.models.spatial import FIXED_3D, FREE_3D, PRISMATIC_3D, REVOLUTE_3D

SIGMA_O = 0.01  # [m]
#: the lid/drawer banks' and data's noise; the reference banks' (σ_T = σ_O: a healthy
#: bootstrap ESS, so the 16-replicate mean of log Ẑ is not held off by Jensen's bias)
NOISE, NOISE_REF = Noise(0.02, SIGMA_O), Noise(0.01, SIGMA_O)
T = 10
#: 10 absolute targets (T, 3) [m] in the box [−0.2, 0.2]³ (fixed seed)
TARGETS = np.random.default_rng(3).uniform(-0.2, 0.2, (T, 3))


@partial(jax.jit, static_argnums=(0, 3))
def _simulate(kind, theta, key, sigma_t):
    """The type's compliant step, the transition noise ``sigma_t`` and the observation
    noise σ_O over TARGETS: observations (T, 3) [m]."""

    def body(x, inp):
        k, a = inp
        k1, k2 = jax.random.split(k)
        x = perturb(kind, k1, theta, kind.step(theta, x, a), sigma_t)
        h = kind.handle(theta, x)
        return x, h + SIGMA_O * jax.random.normal(k2, h.shape, h.dtype)

    keys = jax.random.split(key, T)
    return jax.lax.scan(body, kind.start(theta), (keys, jnp.asarray(TARGETS, theta.dtype)))[1]


def _observations(kind, theta, seed, noise=NOISE):
    th = jnp.asarray(theta, jnp.float32)
    return np.asarray(_simulate(kind, th, jax.random.key(seed), noise.sigma_trans))


def _fixed_exact(obs):
    """Σ_t log N(o_t; 0, σ_O² I₃) in float64 NumPy."""
    o = np.asarray(obs, float)
    return float(np.sum(-0.5 * np.sum(o**2, 1) / SIGMA_O**2 - 1.5 * np.log(2 * np.pi * SIGMA_O**2)))


def _free_exact(obs):
    """The free body's exact evidence: every target is within the controller's reach of
    the configuration (|a_t − x_{t−1}| ≤ 0.4 m + a 0.02 m noise ≪ 0.5 m), so the step is
    x' = a_t whatever x and the model is linear-Gaussian with F = 0, u_t = a_t,
    Q = σ_T² I₃ (NOISE_REF), H = I₃, R = σ_O² I₃ (the clipped region, |w| > 0.1 m = 10 σ_T
    in some step, has probability < 1e-20)."""
    eye, q = np.eye(3), NOISE_REF.sigma_trans**2
    return kalman_log_evidence(
        obs, 0 * eye, TARGETS, q * eye, eye, SIGMA_O**2 * eye, np.zeros(3), 0 * eye
    )


def test_kalman_oracle_matches_the_stacked_gaussian():
    # the oracle itself, on a model where the steps are not independent (a random walk,
    # F = I): against log N(o_1:T; ·, ·) of the stacked observations
    rng = np.random.default_rng(0)
    t, q, r = 5, 0.3**2, 0.1**2
    u = rng.normal(size=(t, 1))
    obs = rng.normal(size=(t, 1))
    mean = np.cumsum(u[:, 0])
    cov = q * np.minimum.outer(np.arange(1, t + 1), np.arange(1, t + 1)) + r * np.eye(t)
    d = obs[:, 0] - mean
    direct = -0.5 * d @ np.linalg.solve(cov, d) - 0.5 * np.linalg.slogdet(2 * np.pi * cov)[1]
    got = kalman_log_evidence(obs, [[1.0]], u, [[q]], [[1.0]], [[r]], [0.0], [[0.0]])
    assert got == pytest.approx(direct, abs=1e-10)


@pytest.fixture(scope="module")
def reference_bank():
    return ParticleBank(types=(FIXED_3D, FREE_3D), n_particles=1000, noise=NOISE_REF)


@pytest.fixture(scope="module")
def free_obs():
    return _observations(FREE_3D, np.zeros(0), 11, NOISE_REF)


@pytest.fixture(scope="module")
def replicates(reference_bank, free_obs):
    """log Ẑ (R, H) of 16 runs on fresh keys: one compiled ``run`` called 16 times (the
    vmapped ``run_replicates`` compiles 2.5 times slower here, for the same numbers)."""
    keys = jax.random.split(jax.random.key(5), 16)
    runs = [reference_bank.run(k, TARGETS, free_obs)[0] for k in keys]
    return np.stack([np.asarray(reference_bank.log_evidence(s), float) for s in runs]), runs[0]


def test_fixed_3d_evidence_is_exact(reference_bank, free_obs, replicates):
    lz = replicates[0][:, 0]
    exact = _fixed_exact(free_obs)
    # no parameters, no configuration: every replicate is the exact sum, to float32
    # rounding of T log-densities of size ~|exact| / T
    assert np.all(np.abs(lz - exact) <= 1e-5 * abs(exact) + 1e-4), (lz, exact)


def test_free_3d_evidence_against_the_kalman_filter(reference_bank, free_obs, replicates):
    lz = replicates[0][:, 1]
    exact = _free_exact(free_obs)
    se = lz.std(ddof=1) / math.sqrt(lz.size)
    assert 0 < se < 0.3, se  # measured 0.11 (replicate SD 0.44 nats)
    assert abs(lz.mean() - exact) < 4 * se, (lz.mean(), se, exact)
    # and the data are not the fixed body's: the free body wins by far
    assert lz.mean() > _fixed_exact(free_obs) + 100


def test_the_3d_unexplained_floor_is_the_chi2_3_tail(reference_bank, replicates):
    floor = reference_bank.unexplained_floor
    q = -2 * (floor + 1.5 * math.log(2 * math.pi * SIGMA_O**2))
    tail = math.erfc(math.sqrt(q / 2)) + math.sqrt(2 * q / math.pi) * math.exp(-q / 2)
    assert tail == pytest.approx(UNEXPLAINED_TAIL, rel=1e-9)
    assert reference_bank.explains_data(replicates[1])


LID = REVOLUTE_3D.from_explicit(pivot=(0.0, 0.3, 0.0), axis=(1.0, 0.0, 0.0))  # r = 0.3 m
DRAWER = PRISMATIC_3D.from_explicit(direction=(math.cos(0.6), math.sin(0.6), 0.0))


@pytest.fixture(scope="module")
def spatial_bank():
    return ParticleBank(types=(FIXED_3D, PRISMATIC_3D, REVOLUTE_3D), n_particles=2000, noise=NOISE)


@pytest.fixture(scope="module")
def spatial_runs(spatial_bank):
    out = {}
    for name, kind, theta, seed in (
        ("lid", REVOLUTE_3D, LID, 21),
        ("drawer", PRISMATIC_3D, DRAWER, 22),
    ):
        obs = _observations(kind, theta, seed)
        state, _ = spatial_bank.run(jax.random.key(seed), TARGETS, obs)
        out[name] = (obs, state)
    return out


def test_a_lid_is_identified_as_revolute(spatial_bank, spatial_runs):
    obs, state = spatial_runs["lid"]
    # the lid turns the handle through y and z in the plane x = 0
    assert np.ptp(obs[:, 2]) > 0.1 and np.all(np.abs(obs[:, 0]) < 0.05)
    lz = np.asarray(spatial_bank.log_evidence(state), float)
    post = np.asarray(spatial_bank.posterior(state), float)
    assert int(np.argmax(post)) == 2, (lz, post)
    # measured: log Ẑ (fixed, prismatic, revolute) = (−194.4, 67.0, 80.0), so the
    # revolute leads the prismatic by 13 nats (P = 0.999998)
    assert post[2] > 0.999 and lz[2] > lz[1] + 10, (lz, post)
    assert spatial_bank.posterior_mean(state).kind is REVOLUTE_3D


def test_a_drawer_is_identified_as_prismatic(spatial_bank, spatial_runs):
    obs, state = spatial_runs["drawer"]
    lz = np.asarray(spatial_bank.log_evidence(state), float)
    post = np.asarray(spatial_bank.posterior(state), float)
    assert int(np.argmax(post)) == 1 and post[1] > 0.99, (lz, post)
    mean = spatial_bank.posterior_mean(state, "prismatic-3d")
    n = np.asarray(PRISMATIC_3D.explicit(np.asarray(mean.theta))["direction"])
    truth = np.array([math.cos(0.6), math.sin(0.6), 0.0])
    assert abs(float(np.dot(n, truth))) > math.cos(math.radians(10)), n  # n ~ −n


def test_readouts_have_the_bank_dim(spatial_bank, spatial_runs):
    _, state = spatial_runs["lid"]
    assert spatial_bank.dim == 3
    tg = jnp.asarray(TARGETS[:4], jnp.float32)
    pred = spatial_bank.predictive(jax.random.key(0), state, tg)
    assert pred.handles.shape == (4, 3 * 1000, 3)
    np.testing.assert_allclose(np.exp(np.asarray(pred.log_w, float)).sum(1), 1.0, atol=1e-5)
    nom = np.asarray(spatial_bank.nominal_observations(state, tg[0]))
    assert nom.shape == (3, 3) and np.all(nom[0] == 0.0)  # the fixed body stays put
    assert spatial_bank.sample_observation(jax.random.key(1), state, tg[0]).shape == (3,)


def test_update_steps_a_3d_bank(reference_bank, free_obs):
    # one update from the prior is the run's first step: the fixed body's increment is
    # exactly log N(o_1; 0, σ_O² I₃)
    s = reference_bank.update(
        jax.random.key(2), reference_bank.init(jax.random.key(3)), TARGETS[0], free_obs[0]
    )
    assert int(s.t) == 1 and s.obs_hist.shape == (reference_bank.history, 3)
    assert float(s.types[0].log_z) == pytest.approx(_fixed_exact(free_obs[:1]), rel=1e-6)
    with pytest.warns(NoHypothesisExplainsData, match=r"observation 2 at \(5, 5, 5\) m"):
        reference_bank.update(jax.random.key(4), s, TARGETS[1], np.full(3, 5.0))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        reference_bank.update(jax.random.key(2), s, TARGETS[0][:2], free_obs[0])
    with pytest.raises(ValueError, match=r"shape \(T, 3\)"):
        reference_bank.run(jax.random.key(2), TARGETS[:, :2], free_obs)


def test_mixed_dimensions_are_refused():
    with pytest.raises(ValueError, match=r"one dimension.*'free' \(2-D\), 'free-3d' \(3-D\)"):
        ParticleBank(types=(FREE, FREE_3D), n_particles=10)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"observation": Disc(0.01)}, r"isotropic Gaussian.*the disc is planar"),
        ({"observation": Disc(0.01), "proposal": "adapted"}, r"isotropic Gaussian"),
        ({"observation": Disc(0.01), "rejuvenation": "mh"}, r"isotropic Gaussian"),
    ],
)
def test_planar_only_options_are_refused_for_3d_types(options, message):
    # the adapted proposal and exact MH have 3-D closed forms (test_bank_3d_exact.py); the
    # disc has none in 3-D, and the message names the model that works
    with pytest.raises(ValueError, match=message):
        ParticleBank(types=(FREE_3D, REVOLUTE_3D), n_particles=10, noise=NOISE, **options)


def test_jitter_runs_on_3d_types_and_is_flagged():
    bank = ParticleBank(types=(PRISMATIC_3D,), n_particles=200, noise=NOISE, rejuvenation="jitter")
    obs = _observations(PRISMATIC_3D, DRAWER, 22)
    state, _ = bank.run(jax.random.key(0), TARGETS, obs)
    assert bank.rejuvenation_moves == ("jitter",)
    assert np.isfinite(np.asarray(bank.log_evidence(state))).all()
    assert bank.unreliable(state)[0] == (int(state.types[0].n_proposed) > 0)


def test_float64_bank_is_exact_for_the_fixed_body(free_obs):
    with jax.enable_x64(True):
        bank = ParticleBank(
            types=(FIXED_3D, FREE_3D), n_particles=1000, noise=NOISE_REF, dtype="float64"
        )
        state, _ = bank.run(jax.random.key(1), TARGETS, free_obs)
        lz = np.asarray(bank.log_evidence(state))
        assert lz.dtype == np.float64
    assert lz[0] == pytest.approx(_fixed_exact(free_obs), abs=1e-9)
    # one run of 1000 free particles, within 2 nats of the Kalman evidence (4.5 times the
    # replicate SD of the float32 bank at this size, 0.44 nats: test above)
    assert abs(lz[1] - _free_exact(free_obs)) < 2.0


def test_targets_are_checked_by_the_one_check_in_three_dimensions():
    """``domain.check_targets`` checks (T, 3) targets for the bank (shape, empty, NaN) and,
    asked to, the 3-D workspace (the box)."""
    from mechppl.domain import check_targets

    assert check_targets(np.zeros(3), workspace=False, dim=3).shape == (1, 3)
    with pytest.raises(ValueError, match=r"shape \(T, 3\)"):
        check_targets(np.zeros((2, 2)), workspace=False, dim=3)
    with pytest.raises(ValueError, match="NaN"):
        check_targets(np.array([[0.0, np.nan, 0.0]]), workspace=False, dim=3)
    assert check_targets(np.zeros((2, 3)), dim=3).shape == (2, 3)
    with pytest.raises(ValueError, match=r"outside the workspace \[-0.15, 0.15\]\^2 x \[-0.15"):
        check_targets(np.array([[0.0, 0.0, 0.2]]), dim=3)
    with pytest.raises(ValueError, match="the workspace is 2-D or 3-D"):
        check_targets(np.zeros((2, 4)), dim=4)
