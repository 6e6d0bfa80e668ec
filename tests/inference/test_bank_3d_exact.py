"""The adapted proposal, exact MH on the sphere and the axis summaries in 3-D (issue #23,
docs/spatial.md slice 3).

References are independent of the bank and of the planar closed forms it reuses
(``tests/oracles/numpy_spatial_evidence.py``): the prismatic-3d step as one full-covariance
3-D Gaussian, the revolute-3d step by a trapezoid along the circle in the oracle's own
basis, the prismatic-3d evidence by an equal-area Fibonacci lattice over S², the free
body's by the Kalman filter, the fixed body's in closed form, and the mean axis of
von Mises–Fisher draws by a brute-force search over a sphere lattice.
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_kalman import kalman_log_evidence
from numpy_spatial_evidence import (
    fibonacci_sphere,
    prismatic_log_evidence,
    prismatic_step_log_lik,
    revolute_step_log_lik,
    vmf_draws,
)
from scipy.stats import chi2

from mechppl.inference.circular import axes_from_chart, axial_mean, axis_sign
from mechppl.inference.evidence import (
    evidence_from_replicates,
    single_run_evidence,
    summary_rows,
)
from mechppl.inference.marginal import step_log_lik
from mechppl.inference.readout import param_summary
from mechppl.inference.rejuvenation import _fold_axis, _mh_rejuvenate
from mechppl.inference.smc import ParticleBank
from mechppl.models.noise import Noise, perturb
from mechppl.models.observation import Gaussian
from mechppl.models.spatial import FIXED_3D, FREE_3D, PRISMATIC_3D, REVOLUTE_3D
from mechppl.models.sphere import axis_prior

SIGMA_O = 0.01  # [m]
NOISE = Noise(0.02, SIGMA_O)
T = 10
#: 10 absolute targets (T, 3) [m] in [−0.2, 0.2]³ (test_bank_3d.py's, fixed seed)
TARGETS = np.random.default_rng(3).uniform(-0.2, 0.2, (T, 3))
LID = REVOLUTE_3D.from_explicit(pivot=(0, 0.3, 0), axis=(1, 0, 0))
DRAWER = PRISMATIC_3D.from_explicit(direction=(math.cos(0.6), math.sin(0.6), 0.0))


@partial(jax.jit, static_argnums=(0, 3, 4))
def _simulate(kind, theta, key, sigma_t, sigma_o, targets):
    """The type's compliant step, transition noise ``sigma_t`` and observation noise
    ``sigma_o`` over ``targets``: observations (T, 3) [m]."""

    def body(x, inp):
        k, a = inp
        k1, k2 = jax.random.split(k)
        x = perturb(kind, k1, theta, kind.step(theta, x, a), sigma_t)
        h = kind.handle(theta, x)
        return x, h + sigma_o * jax.random.normal(k2, h.shape, h.dtype)

    keys = jax.random.split(key, targets.shape[0])
    return jax.lax.scan(body, kind.start(theta), (keys, targets))[1]


def _observations(kind, theta, seed, noise=NOISE, targets=TARGETS):
    th = jnp.asarray(theta, jnp.float32)
    tg = jnp.asarray(targets, jnp.float32)
    key = jax.random.key(seed)
    return np.asarray(_simulate(kind, th, key, noise.sigma_trans, noise.sigma_obs, tg), float)


# ------------------------------------------------------------------ the closed forms
#: (tilt, azimuth) of the test directions: near +z, across a pole's neighbourhood, the
#: horizontal, below it and near −z
CHARTS = [(0.03, 2.0), (0.4, -1.0), (math.pi / 2, 0.6), (2.2, 3.0), (math.pi - 0.02, -2.5)]


def _cases():
    rng = np.random.default_rng(7)
    rev, pri = [], []
    for t, a in CHARTS:
        rev.append([t, a, rng.uniform(0.1, 0.6), rng.uniform(-math.pi, math.pi)])
        pri.append([t, a])
    tg = rng.uniform(-0.2, 0.2, (len(CHARTS), 3))
    return np.array(rev), np.array(pri), tg


@pytest.fixture(scope="module")
def closed_form_cases():
    """Per dtype: the JAX ℓ_t (prismatic (5,), revolute (5, 2 noises)) and the nominal
    handles (5, 3), on observations 2 cm from the nominal handle."""
    rev, pri, tg = _cases()
    rng = np.random.default_rng(8)
    noises = (0.02, 0.10)
    out = {}
    for dtype in ("float32", "float64"):
        with jax.enable_x64(dtype == "float64"):
            dt = jnp.dtype(dtype)

            @jax.jit
            def run(rev, pri, tg, off):
                def one(kind, th, a, o_off, s_t):
                    h = kind.handle(th, kind.step(th, kind.start(th), a))
                    o = h + o_off
                    return step_log_lik(kind, th, a, o, s_t, Gaussian(SIGMA_O)), h, o

                res = {}
                for s_t in noises:
                    res[("rev", s_t)] = jax.vmap(partial(one, REVOLUTE_3D, s_t=s_t))(rev, tg, off)
                    res[("pri", s_t)] = jax.vmap(partial(one, PRISMATIC_3D, s_t=s_t))(pri, tg, off)
                return res

            off = rng.normal(0, 0.02 / math.sqrt(3), (len(CHARTS), 3))
            args = (jnp.asarray(v, dt) for v in (rev, pri, tg, off))
            res = run(*args)
            out[dtype] = {k: tuple(np.asarray(x, float) for x in v) for k, v in res.items()}
    return rev, pri, tg, noises, out


#: measured: ≤ 1e-4 nats (float32), ≤ 5e-13 (float64), against the oracles' float64
@pytest.mark.parametrize(("dtype", "tol"), [("float32", 1e-3), ("float64", 1e-9)])
def test_3d_closed_forms_against_numpy_integrals(closed_form_cases, dtype, tol):
    rev, pri, tg, noises, out = closed_form_cases
    for s_t in noises:
        ll, h, o = out[dtype][("rev", s_t)]
        for i, th in enumerate(rev):
            with jax.enable_x64(True):  # the pivot and axis in float64 whatever the case's
                e = REVOLUTE_3D.explicit(th)
            ref = revolute_step_log_lik(e["pivot"], e["axis"], th[2], h[i], o[i], s_t, SIGMA_O)
            assert ll[i] == pytest.approx(ref, abs=tol), (s_t, i)
        ll, _, o = out[dtype][("pri", s_t)]
        u = axes_from_chart(pri[:, 0], pri[:, 1])
        ref = [prismatic_step_log_lik(u[i], tg[i], o[i], s_t, SIGMA_O) for i in range(len(u))]
        np.testing.assert_allclose(ll, ref, atol=tol)


def test_the_prismatic_oracle_against_numpy_linalg():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(4, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    a, o = rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2, 3)
    for ui in u:
        d = o - np.clip(ui @ a, -0.5, 0.5) * ui
        cov = 0.01**2 * np.eye(3) + 0.02**2 * np.outer(ui, ui)
        ref = -0.5 * d @ np.linalg.solve(cov, d) - 0.5 * np.linalg.slogdet(2 * np.pi * cov)[1]
        assert prismatic_step_log_lik(ui, a, o, 0.02, 0.01) == pytest.approx(ref, abs=1e-9)


# ------------------------------------------------------------------ the adapted bank
def test_adapted_fixed_and_free_3d_are_exact():
    # σ_T = σ_O = 1 cm: every target is within the reach, so the free body is
    # linear-Gaussian (test_bank_3d.py::_free_exact) and each adapted increment is its
    # exact ℓ_t, the same for every particle: log Ẑ is the Kalman evidence itself
    noise = Noise(0.01, SIGMA_O)
    obs = _observations(FREE_3D, np.zeros(0), 11, noise)
    bank = ParticleBank(types=(FIXED_3D, FREE_3D), n_particles=200, noise=noise, proposal="adapted")
    lz = np.asarray(bank.log_evidence(bank.run(jax.random.key(0), TARGETS, obs)[0]), float)
    fixed = np.sum(-0.5 * np.sum(obs**2, 1) / SIGMA_O**2 - 1.5 * np.log(2 * np.pi * SIGMA_O**2))
    eye = np.eye(3)
    free = kalman_log_evidence(
        obs, 0 * eye, TARGETS, 0.01**2 * eye, eye, SIGMA_O**2 * eye, np.zeros(3), 0 * eye
    )
    assert lz[0] == pytest.approx(fixed, rel=1e-6)
    assert lz[1] == pytest.approx(free, abs=2e-4)


@pytest.fixture(scope="module")
def drawer_data():
    obs = _observations(PRISMATIC_3D, DRAWER, 22)
    # the Fibonacci lattice, refined: 2^17 and 2^19 points agree (below)
    coarse = prismatic_log_evidence(TARGETS, obs, NOISE.sigma_trans, SIGMA_O, 2**17)
    fine = prismatic_log_evidence(TARGETS, obs, NOISE.sigma_trans, SIGMA_O, 2**19)
    return obs, coarse, fine


def _runs(bank, obs, seed, r):
    """log Ẑ (r, H) and the last state of ``r`` runs on fresh keys (one compiled ``run``)."""
    lz, state = [], None
    for k in jax.random.split(jax.random.key(seed), r):
        state = bank.run(k, TARGETS, obs)[0]
        lz.append(np.asarray(bank.log_evidence(state), float))
    return np.stack(lz), state


def _drawer_bank(rejuvenation=None, dtype="float32"):
    return ParticleBank(
        types=(PRISMATIC_3D,),
        n_particles=1000,
        noise=NOISE,
        proposal="adapted",
        rejuvenation=rejuvenation,
        dtype=dtype,
    )


@pytest.fixture(scope="module")
def drawer_bank(drawer_data):
    """8 runs of the adapted prismatic-3d bank at 1000 particles: (bank, log Ẑ (8, 1), the
    last state)."""
    bank = _drawer_bank()
    return (bank, *_runs(bank, drawer_data[0], 3, 8))


def test_the_sphere_lattice_has_converged(drawer_data):
    _, coarse, fine = drawer_data
    assert coarse == pytest.approx(fine, abs=1e-4)


def test_adapted_prismatic_3d_evidence_against_the_sphere_quadrature(drawer_data, drawer_bank):
    exact = drawer_data[2]
    bank, lz, _ = drawer_bank
    est = evidence_from_replicates(bank, lz)
    assert abs(est.log_z[0] - exact) < 4 * est.se[0] + 0.02, (est.log_z[0], est.se[0], exact)


@pytest.mark.slow
def test_adapted_mh_and_float64_prismatic_3d_evidence(drawer_data, drawer_bank):
    """With MH (resample-move fires: the θ-weight ESS falls below 20), 8 runs within 4 se
    of the quadrature; one float64 run (no MH) within 4 SD of the float32 runs.
    ``pytest -m slow tests/inference/test_bank_3d_exact.py`` (about 30 s)."""
    obs, exact = drawer_data[0], drawer_data[2]
    bank = _drawer_bank("mh")
    lz, state = _runs(bank, obs, 3, 8)
    est = evidence_from_replicates(bank, lz)
    assert abs(est.log_z[0] - exact) < 4 * est.se[0] + 0.02, (est.log_z[0], est.se[0], exact)
    assert int(state.types[0].n_proposed) > 0  # the move ran, on the sphere
    assert float(bank.acceptance(state)[0]) > 0.1
    sd = float(np.std(drawer_bank[1][:, 0], ddof=1))
    with jax.enable_x64(True):
        b64 = _drawer_bank(dtype="float64")
        lz64 = np.asarray(b64.log_evidence(b64.run(jax.random.key(4), TARGETS, obs)[0]))
    assert lz64.dtype == np.float64
    assert abs(float(lz64[0]) - exact) < 4 * sd + 0.02


def test_drawer_axis_summary_and_rows(drawer_bank):
    bank, _, state = drawer_bank
    s = bank.axis_summary(state)
    truth = np.array([math.cos(0.6), math.sin(0.6), 0.0])
    # the sign rule: a horizontal line is reported with n_z ≥ 0 (within the spread)
    assert s.axis[2] >= 0
    err = math.degrees(math.acos(min(1.0, abs(float(np.dot(s.axis, truth))))))
    assert err < 4 * s.spread_deg + 0.5 and s.spread_deg < 5
    mean = bank.posterior_mean(state)
    u = PRISMATIC_3D.explicit(np.asarray(mean.theta))["direction"]
    np.testing.assert_allclose(u, s.axis, atol=1e-6)  # the mean's chart is the mean axis
    rows = param_summary(summary_rows(bank, state), PRISMATIC_3D, "prismatic-3d")
    assert set(rows) == {"tilt", "azimuth", "axis_x", "axis_y", "axis_z", "tilt_deg", "spread_deg"}
    np.testing.assert_allclose([rows[f"axis_{c}"]["mean"] for c in "xyz"], s.axis, atol=1e-12)
    assert (
        rows["tilt_deg"]["mean"] == pytest.approx(s.tilt_deg) and rows["tilt_deg"]["unit"] == "deg"
    )
    assert rows["spread_deg"]["mean"] == pytest.approx(s.spread_deg)


@pytest.mark.slow
def test_adapted_revolute_3d_on_a_lid_against_the_bootstrap():
    """The lid's revolute evidence: the adapted bank (1000 particles, 8 runs) against one
    bootstrap run at 10⁴ particles with its Lee–Whiteley se (test_bank_3d.py's lid:
    revolute by 13 nats). ``pytest -m slow tests/inference/test_bank_3d_exact.py``."""
    obs = _observations(REVOLUTE_3D, LID, 21)
    adapted = ParticleBank(types=(REVOLUTE_3D,), n_particles=1000, noise=NOISE, proposal="adapted")
    est = evidence_from_replicates(adapted, _runs(adapted, obs, 5, 8)[0])
    boot = ParticleBank(types=(REVOLUTE_3D,), n_particles=10_000, noise=NOISE)
    ref = single_run_evidence(boot, boot.run(jax.random.key(6), TARGETS, obs)[0], warn=False)
    gap = est.log_z[0] - ref.log_z[0]
    assert abs(gap) < 4 * math.hypot(est.se[0], ref.se[0]) + 0.1, (est, ref)


# ------------------------------------------------------------------ MH on the sphere
def test_a_fold_past_a_pole_is_the_same_mechanism():
    rng = np.random.default_rng(2)
    th = np.column_stack(
        [
            rng.uniform(-0.5, 0.5, 6),
            rng.uniform(-3, 3, 6),
            rng.uniform(0.1, 0.5, 6),
            rng.uniform(-3, 3, 6),
        ]
    )
    th[:3, 0] += math.pi  # past the south pole; the rest around the north one
    x = rng.uniform(-3, 3, (6, 1))

    @jax.jit
    def handles(th, x):
        return jax.vmap(REVOLUTE_3D.handle)(th, x), jax.vmap(PRISMATIC_3D.direction)(th[:, :2])

    folded = _fold_axis(jnp.asarray(th), REVOLUTE_3D)
    assert np.all((folded[:, 0] >= 0) & (folded[:, 0] <= math.pi))
    h0, u0 = handles(jnp.asarray(th), jnp.asarray(x))
    h1, u1 = handles(folded, jnp.asarray(x))
    np.testing.assert_allclose(h1, h0, atol=1e-6)
    np.testing.assert_allclose(u1, u0, atol=1e-6)
    # and flip_axis names the same hinge with −n: the angle runs the other way about it,
    # from the start α₀' in the new frame
    flipped = REVOLUTE_3D.flip_axis(folded)
    d = jnp.asarray(x) - folded[:, 3:]
    h2, u2 = handles(flipped, flipped[:, 3:] - d)
    np.testing.assert_allclose(h2, h0, atol=1e-5)
    np.testing.assert_allclose(u2, -u0, atol=1e-6)
    np.testing.assert_allclose(PRISMATIC_3D.flip_axis(folded[:, :2]), flipped[:, :2])


#: near-vertical line: tilt 8° at azimuth 0.7, three pushes, prior "vertical ± 25°"
POLE_TARGETS = np.array([[0.02, -0.01, 0.15], [-0.03, 0.02, -0.12], [0.01, 0.03, 0.08]])
POLE_NOISE = Noise(0.02, 0.03)  # [m]: a posterior some 10° wide


def _exact_pole_posterior(obs, prior):
    """The posterior on a fine chart grid (t ∈ [0, 1.2], a ∈ [−π, π)): cell midpoints,
    densities (chart: vMF × sin t × Π ℓ_t from the NumPy oracle), normalised weights."""
    nt, na = 480, 480
    t = (np.arange(nt) + 0.5) * 1.2 / nt
    a = -math.pi + (np.arange(na) + 0.5) * 2 * math.pi / na
    tt, aa = np.meshgrid(t, a, indexing="ij")
    u = axes_from_chart(tt, aa).reshape(-1, 3)
    mu, kap = np.asarray(prior.mean_direction, float), float(prior.concentration)
    lp = kap * (u @ mu) + np.log(np.sin(tt.ravel()))
    for tg, o in zip(POLE_TARGETS, obs, strict=True):
        lp = lp + prismatic_step_log_lik(u, tg, o, *POLE_NOISE)
    w = np.exp(lp - lp.max())
    return np.column_stack([tt.ravel(), aa.ravel()]), w / w.sum(), (1.2 / nt, 2 * math.pi / na)


def _statistics(theta):
    """(mean of n (3,), the tilt histogram's bin) of chart samples (M, 2)."""
    n = axes_from_chart(theta[:, 0], theta[:, 1])
    return n, np.digitize(theta[:, 0], np.linspace(0, 0.5, 9)[1:-1])


def test_mh_on_the_sphere_leaves_the_posterior_invariant():
    # exact posterior draws (a fine chart grid, uniform within the cell), 40 MH moves of
    # the bank's own kernel (the adapted type's target: the θ-posterior with every step
    # integrated out), then the same statistics against the exact posterior: the mean of
    # n within 4 se per component, the tilt histogram by χ² (p > 1e-3). The posterior
    # straddles the pole, so a third of the moves fold past it.
    prior = axis_prior((0, 0, 1), 25)
    truth = PRISMATIC_3D.from_explicit(direction=axes_from_chart(math.radians(8), 0.7))
    obs = _observations(PRISMATIC_3D, truth, 31, POLE_NOISE, POLE_TARGETS)
    grid, w, (dt_, da) = _exact_pole_posterior(obs, prior)
    n = 4000
    rng = np.random.default_rng(9)
    idx = rng.choice(w.size, n, p=w)
    draws = grid[idx] + (rng.uniform(size=(n, 2)) - 0.5) * [dt_, da]
    bank = ParticleBank(
        types=(PRISMATIC_3D,),
        priors=(prior,),
        n_particles=n,
        noise=POLE_NOISE,
        proposal="adapted",
        rejuvenation="mh",
        mh_moves=40,
        history=4,
    )
    hist = np.zeros((4, 3), np.float32)
    state = bank.init(jax.random.key(1))._replace(
        t=jnp.int32(3),
        targets_hist=jnp.asarray(hist + np.pad(POLE_TARGETS, ((0, 1), (0, 0)))),
        obs_hist=jnp.asarray(hist + np.pad(obs, ((0, 1), (0, 0)))),
    )  # as after the three updates: the kernel reads the history and t
    tp = state.types[0]._replace(theta=jnp.asarray(draws, jnp.float32))
    moved = jax.jit(lambda k, tp, st: _mh_rejuvenate(bank, 0, k, tp, st, importance=True))(
        jax.random.key(2), tp, state
    )
    after = np.asarray(moved.theta, float)
    acc = int(moved.n_accepted) / int(moved.n_proposed)
    assert 0.15 < acc < 0.9
    n_ref, bins_ref = _statistics(grid)
    mean_ref = w @ n_ref
    probs = np.bincount(bins_ref, weights=w, minlength=8)
    for sample in (draws, after):  # the exact draws themselves pass, and so do the moved
        nn, bins = _statistics(sample)
        se = nn.std(0) / math.sqrt(n)
        assert np.all(np.abs(nn.mean(0) - mean_ref) < 4 * se + 1e-4), (nn.mean(0), mean_ref)
        counts = np.bincount(bins, minlength=8)
        stat = np.sum((counts - n * probs) ** 2 / (n * probs))
        assert chi2.sf(stat, 7) > 1e-3, stat
    # the moves did move the cloud: most particles changed θ
    assert np.mean(np.any(after != np.asarray(draws, np.float32), 1)) > 0.9


# ------------------------------------------------------------------ the axial mean
def test_axial_mean_of_vmf_draws_with_both_signs():
    rng = np.random.default_rng(4)
    lattice = fibonacci_sphere(20_000)  # spacing √(4π/20000) = 1.4°
    for mu, kappa in (((0.3, -0.5, -0.8), 50.0), ((1.0, 0.2, 0.0), 200.0), ((0, 0, 1), 20.0)):
        mu = np.asarray(mu) / np.linalg.norm(mu)
        n = vmf_draws(rng, mu, kappa, 3000)
        n *= rng.choice([-1.0, 1.0], (n.shape[0], 1))  # n ~ −n: signs mixed
        w = rng.uniform(0.2, 1.0, n.shape[0])
        s = axial_mean(n, w)
        m = np.asarray(s.axis)
        # the maximiser of Σ w (n·m)² by brute force over the lattice: m beats every
        # lattice point, and the best of them is within a lattice spacing of m
        obj = w @ (n @ lattice.T) ** 2
        assert w @ (n @ m) ** 2 >= obj.max() - 1e-9
        assert abs(lattice[np.argmax(obj)] @ m) > math.cos(math.radians(1.5))
        # near the truth (its spread / √M is ~0.03° to 0.1°)
        assert math.degrees(math.acos(min(1.0, abs(mu @ m)))) < 0.5
        # the sign rule: z > 0, or x > 0 for a horizontal axis
        assert m[2] > 0 or (abs(m[2]) <= 1e-9 and m[0] > 0)
        np.testing.assert_allclose(axis_sign(-m), m)
        # the spread, directly: RMS of arccos |n·m|, and for a vMF ≈ √(2/κ)
        psi = np.degrees(np.arccos(np.clip(np.abs(n @ m) / np.linalg.norm(n, axis=1), 0, 1)))
        assert s.spread_deg == pytest.approx(math.sqrt(np.sum(w * psi**2) / w.sum()), rel=1e-6)
        assert s.spread_deg == pytest.approx(math.degrees(math.sqrt(2 / kappa)), rel=0.05)
        assert s.tilt_deg == pytest.approx(math.degrees(math.acos(m[2])), abs=1e-9)
