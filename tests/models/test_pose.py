"""The pose observation model (models/pose.py), the rotation maps (models/rotation.py) and
the types' grasp orientations (``MechanismType.orientation``).

References: ``scipy.spatial.transform.Rotation`` for quaternions, matrices and rotation
vectors; the NumPy Rodrigues formula of tests/oracles/numpy_spatial.py for the 3-D
revolute's turn; hand-written Rz for the planar ones; the χ₃ law of the angle (KS test);
the density's mass over SO(3), by Monte Carlo against Haar draws and by quadrature over
the angle; the Gaussian's own log_prob and sample (bit for bit) with the orientation off.
"""

import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import numpy_spatial as ref
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from mechppl.models import FIXED, FREE, LATCH1, LATCH2, PRISMATIC, REVOLUTE, Disc, Gaussian
from mechppl.models import rotation as rot
from mechppl.models.base import MechanismType
from mechppl.models.observation import has_convolution, jit_argument
from mechppl.models.pose import MAX_SIGMA_DEG, QUAT_TOL, Pose
from mechppl.models.spatial import FIXED_3D, FREE_3D, PRISMATIC_3D, REVOLUTE_3D

ANGLES = [0.0, 1e-8, 1e-3, 0.3, 2.0, math.pi - 1e-6, math.pi]
AXES = np.array(
    [[1, 0, 0], [0, 0, 1], [1, 1, 1], [-0.3, 0.8, 0.52], [0.6, -0.7, -0.2]], dtype=float
)
AXES /= np.linalg.norm(AXES, axis=1, keepdims=True)
DTYPES = ["float32", "float64"]
#: float32 / float64 tolerance of the maps against SciPy (entries of R, q, v)
TOL = {"float32": 1e-6, "float64": 1e-12}


def _dt(name):
    return jnp.float64 if name == "float64" else jnp.float32


# --------------------------------------------------------------------- rotation maps
#: the maps behind one ``jax.jit`` each: the per-angle loops below call each map dozens of
#: times, and op-by-op dispatch compiled a program per primitive, dtype and shape (the file
#: took ~60 s; the arithmetic is the same functions')
J = {
    name: jax.jit(getattr(rot, name))
    for name in ("exp_map", "quat_exp", "quat_to_matrix", "matrix_to_quat", "log_map", "quat_log")
}


@pytest.mark.parametrize("dtype", DTYPES)
def test_maps_match_scipy_at_small_and_half_turn_angles(dtype):
    """exp_map, quat_exp, quat_to_matrix, matrix_to_quat, log_map and quat_log against
    SciPy's Rotation at angles 0, 1e-8, 1e-3, 0.3, 2, π − 1e-6 and π about five axes:
    1e-6 (float32) and 1e-12 (float64) per entry; at π the vector is ±v (one rotation)."""
    with jax.enable_x64(dtype == "float64"):
        dt, tol = _dt(dtype), TOL[dtype]
        for ang in ANGLES:
            for ax in AXES:
                v = ax * ang
                R_ref = Rotation.from_rotvec(v)
                M, q = R_ref.as_matrix(), R_ref.as_quat(scalar_first=True)
                q = q if q[0] >= 0 else -q
                got_M = J["exp_map"](jnp.asarray(v, dt))
                assert got_M.dtype == dt
                np.testing.assert_allclose(np.asarray(got_M, float), M, atol=tol, rtol=0)
                got_q = np.asarray(J["quat_exp"](jnp.asarray(v, dt)), float)
                sign = 1.0 if np.dot(got_q, q) >= 0 else -1.0  # w = 0 at π: ±q
                np.testing.assert_allclose(sign * got_q, q, atol=tol, rtol=0)
                np.testing.assert_allclose(
                    J["quat_to_matrix"](jnp.asarray(q, dt)), M, atol=tol, rtol=0
                )
                got_q = np.asarray(J["matrix_to_quat"](jnp.asarray(M, dt)), float)
                sign = 1.0 if np.dot(got_q, q) >= 0 else -1.0  # w = 0 at π: ±q
                np.testing.assert_allclose(sign * got_q, q, atol=tol, rtol=0)
                for got_v in (J["log_map"](jnp.asarray(M, dt)), J["quat_log"](jnp.asarray(q, dt))):
                    got_v = np.asarray(got_v, float)
                    if ang == math.pi:
                        got_v = got_v if np.dot(got_v, v) >= 0 else -got_v
                    np.testing.assert_allclose(got_v, v, atol=2 * tol, rtol=0)
                    assert np.linalg.norm(got_v) <= math.pi + 2 * tol


@pytest.mark.parametrize("dtype", DTYPES)
def test_maps_round_trip_on_random_rotations(dtype):
    """500 Haar-random rotations (SciPy, seed 3): Log then Exp gives R back, quaternion and
    matrix agree, the product of quaternions is the product of matrices, and −q is q."""
    with jax.enable_x64(dtype == "float64"):
        dt, tol = _dt(dtype), TOL[dtype]
        R1, R2 = Rotation.random(500, random_state=3), Rotation.random(500, random_state=4)
        M1, q1 = jnp.asarray(R1.as_matrix(), dt), jnp.asarray(R1.as_quat(scalar_first=True), dt)
        q2 = jnp.asarray(R2.as_quat(scalar_first=True), dt)
        np.testing.assert_allclose(rot.exp_map(rot.log_map(M1)), M1, atol=4 * tol)
        np.testing.assert_allclose(rot.log_map(M1), R1.as_rotvec(), atol=4 * tol)
        np.testing.assert_allclose(rot.quat_log(-q1), R1.as_rotvec(), atol=4 * tol)
        prod = rot.quat_to_matrix(rot.quat_multiply(q1, q2))
        np.testing.assert_allclose(prod, (R1 * R2).as_matrix(), atol=4 * tol)
        inv = rot.quat_to_matrix(rot.quat_conjugate(q1))
        np.testing.assert_allclose(inv, R1.inv().as_matrix(), atol=4 * tol)


def test_maps_are_exact_at_zero():
    """Exp(0) = I, Log(I) = 0, quat_exp(0) = (1, 0, 0, 0), log det J(0) = 0, bit for bit."""
    z = jnp.zeros(3)
    assert jnp.array_equal(rot.exp_map(z), jnp.eye(3))
    assert jnp.array_equal(rot.log_map(jnp.eye(3)), z)
    assert jnp.array_equal(rot.quat_exp(z), jnp.array([1.0, 0, 0, 0]))
    assert jnp.array_equal(rot.quat_log(jnp.array([1.0, 0, 0, 0])), z)
    assert float(rot.log_det_jacobian(z)) == 0.0


@pytest.mark.parametrize("dtype", DTYPES)
def test_gradients_are_exact_at_zero_and_finite_near_pi(dtype):
    """dExp/dv at 0 is the generators [e_i]ₓ and dLog/du at q = 1 is 2I (exactly, the
    Taylor branches); the gradient of the orientation density is finite at angles 0, 1e-8,
    π − 1e-6 and π."""
    with jax.enable_x64(dtype == "float64"):
        dt = _dt(dtype)
        J = jax.jacfwd(rot.exp_map)(jnp.zeros(3, dt))  # (3, 3, 3): ∂R_jk/∂v_i at [..., i]
        for i in range(3):
            np.testing.assert_allclose(J[..., i], rot.hat(jnp.eye(3, dtype=dt)[i]), atol=1e-7)
        Jl = jax.jacfwd(rot.quat_log)(jnp.array([1.0, 0, 0, 0], dt))
        np.testing.assert_allclose(Jl[:, 1:], 2 * np.eye(3), atol=1e-7)
        model = Pose(0.01, sigma_deg=5)
        R_true = jnp.asarray(Rotation.from_rotvec([0.2, -0.1, 0.4]).as_matrix(), dt)
        q_true = rot.matrix_to_quat(R_true)

        def f(v):
            q = rot.quat_multiply(q_true, rot.quat_exp(v))
            return model.log_prob_rotation(q, R_true)

        fns = (rot.exp_map, rot.log_det_jacobian, lambda v: rot.quat_log(rot.quat_exp(v)))

        @jax.jit
        def derivatives(v):  # every derivative the claim reads, one program per dtype
            q = rot.quat_multiply(q_true, rot.quat_exp(v))
            gq = jax.grad(lambda q: model.log_prob_rotation(q, R_true))(q)
            return (jax.grad(f)(v), gq, *(jax.jacfwd(fn)(v) for fn in fns))

        for ang in (0.0, 1e-8, math.pi - 1e-6, math.pi):
            g, gq, *jacs = derivatives(jnp.asarray(AXES[3] * ang, dt))
            assert np.all(np.isfinite(g)) and np.all(np.isfinite(gq)), (ang, g, gq)
            for jac in jacs:
                assert np.all(np.isfinite(jac)), ang


def test_log_det_jacobian_is_the_determinant_of_the_right_jacobian():
    """log |det J_r(v)| against det of the closed-form J_r = I − ((1 − cos θ)/θ²)[v]ₓ +
    ((θ − sin θ)/θ³)[v]ₓ² in NumPy float64 (1e-12), and against a central difference of
    Exp: Exp(v)ᵀ ∂Exp/∂v_i = [J_r e_i]ₓ (1e-7)."""
    with jax.enable_x64(True):
        for ang in (1e-3, 0.5, 2.0, 3.0):
            v = AXES[3] * ang
            K = np.asarray(rot.hat(v))
            t = ang
            Jr = np.eye(3) - (1 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * K @ K
            got = float(rot.log_det_jacobian(jnp.asarray(v)))
            np.testing.assert_allclose(got, np.log(np.linalg.det(Jr)), atol=1e-12)
            h = 1e-6
            cols = []
            for i in range(3):
                e = np.eye(3)[i] * h
                dR = (
                    Rotation.from_rotvec(v + e).as_matrix()
                    - Rotation.from_rotvec(v - e).as_matrix()
                ) / (2 * h)
                W = Rotation.from_rotvec(v).as_matrix().T @ dR
                cols.append([W[2, 1], W[0, 2], W[1, 0]])
            np.testing.assert_allclose(np.array(cols).T, Jr, atol=1e-7)


# ------------------------------------------------------------------------ orientation
def _rz(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_planar_revolute_turned_30_degrees_is_rz_30():
    th = jnp.asarray(REVOLUTE.from_explicit(pivot=(0.2, -0.3), radius=math.hypot(0.2, 0.3)))
    x0 = REVOLUTE.start(th)
    assert jnp.array_equal(REVOLUTE.orientation(th, x0), jnp.eye(3))
    for deg in (30.0, -75.0, 170.0):
        x = x0 + math.radians(deg)
        np.testing.assert_allclose(REVOLUTE.orientation(th, x), _rz(deg), atol=1e-6)
        # the grasp turns with the leaf: R (h₀ − p) = h − p, in the plane
        p = np.append(np.asarray(REVOLUTE.pivot(th)), 0.0)
        h = np.append(np.asarray(REVOLUTE.handle(th, x)), 0.0)
        np.testing.assert_allclose(np.asarray(REVOLUTE.orientation(th, x)) @ (-p), h - p, atol=1e-6)


def test_latch1_turns_with_its_link_and_latch2_not():
    """latch-1: Rz(α − α_L), whatever β (the arm slides, it does not turn); latch-2, the
    prismatic, fixed and free bodies: the identity, at any configuration."""
    th = jnp.asarray(LATCH1.default_prior().sample(jax.random.key(1)))
    x0 = LATCH1.start(th)
    assert jnp.array_equal(LATCH1.orientation(th, x0), jnp.eye(3))
    for deg, beta in ((30.0, 0.1), (-40.0, 0.02), (200.0, 0.07)):  # 200°: wrapped to −160°
        x = jnp.stack([x0[0] + math.radians(deg), jnp.asarray(beta)])
        np.testing.assert_allclose(LATCH1.orientation(th, x), _rz(deg), atol=1e-6)
    cases = [
        (LATCH2, jnp.asarray(LATCH2.default_prior().sample(jax.random.key(0))), [0.05, 0.02]),
        (PRISMATIC, jnp.array([0.7]), [0.3]),
        (FIXED, jnp.zeros(0), []),
        (FREE, jnp.zeros(0), [0.1, -0.2]),
        (PRISMATIC_3D, jnp.array([1.0, 0.4]), [0.3]),
        (FIXED_3D, jnp.zeros(0), []),
        (FREE_3D, jnp.zeros(0), [0.1, -0.2, 0.3]),
    ]
    for kind, th, x in cases:
        R = kind.orientation(th, jnp.asarray(x, jnp.float32))
        assert R.shape == (3, 3) and jnp.array_equal(R, jnp.eye(3)), kind.name


@pytest.mark.parametrize("dtype", DTYPES)
def test_revolute_3d_turns_about_its_axis_like_rodrigues(dtype):
    """revolute-3d about a horizontal axis (a lid) and 300 θ drawn from the uniform-axis
    prior: R(θ, α) u = rodrigues(u, n, α − α₀) for the basis vectors u (NumPy reference),
    1e-12 in float64 and 2e-6 in float32; R is I at the start, and R turns the radius
    vector: R (h₀ − p) = h − p."""
    with jax.enable_x64(dtype == "float64"):
        dt = _dt(dtype)
        tol = 1e-12 if dtype == "float64" else 2e-6
        lid = REVOLUTE_3D.from_explicit(pivot=(0, 0.3, 0), axis=(1, 0, 0))
        ths = np.asarray(REVOLUTE_3D.default_prior().sample(jax.random.key(5), (300,)), float)
        ths = np.concatenate([lid[None], ths])
        alphas = np.asarray(jax.random.uniform(jax.random.key(6), (301,), minval=-3, maxval=3))
        Rs = jax.jit(jax.vmap(REVOLUTE_3D.orientation))(
            jnp.asarray(ths, dt), jnp.asarray(alphas[:, None], dt)
        )
        assert Rs.dtype == dt and Rs.shape == (301, 3, 3)
        for th, a, R in zip(ths, alphas, np.asarray(Rs), strict=True):
            pivot, n, _ = ref.revolute_geometry(th)
            want = np.stack([ref.rodrigues(u, n, a - th[3]) for u in np.eye(3)], axis=1)
            np.testing.assert_allclose(np.asarray(R, float), want, atol=tol, rtol=0)
            h = ref.revolute_handle(th, a)
            np.testing.assert_allclose(np.asarray(R, float) @ (-pivot), h - pivot, atol=5 * tol)
        assert jnp.array_equal(
            REVOLUTE_3D.orientation(jnp.asarray(lid, dt), REVOLUTE_3D.start(jnp.asarray(lid, dt))),
            jnp.eye(3, dtype=dt),
        )
        # the lid (axis +x) lifted by 0.7 rad: Rx(0.7)
        R = REVOLUTE_3D.orientation(jnp.asarray(lid, dt), jnp.asarray([lid[3] + 0.7], dt))
        np.testing.assert_allclose(R, Rotation.from_rotvec([0.7, 0, 0]).as_matrix(), atol=tol)


def test_a_user_type_gets_the_identity_in_its_inputs_dtype():
    class Slider(MechanismType):
        def start(self, theta):
            return jnp.zeros((1,))

    with jax.enable_x64(True):
        R = Slider().orientation(jnp.zeros(0), jnp.zeros(1))
        assert R.dtype == jnp.float64 and jnp.array_equal(R, jnp.eye(3))
    R = Slider().orientation(jnp.zeros(0), jnp.zeros(1))
    assert R.dtype == jnp.float32


# ---------------------------------------------------------------------------- density
def _relative_angle(q_obs, R_true):
    """The angle [rad] of R_trueᵀ R_obs by SciPy (the reference)."""
    r_obs = Rotation.from_quat(np.asarray(q_obs, float), scalar_first=True)
    return (Rotation.from_matrix(np.asarray(R_true, float)).inv() * r_obs).magnitude()


def test_log_prob_rotation_is_the_gaussian_over_the_jacobian():
    """log_prob_rotation against −θ²/(2σ²) − (3/2) log 2πσ² − log(2(1 − cos θ)/θ²), θ the
    angle of R_trueᵀ R_obs by SciPy, float64, 1e-10; q and −q give the same value."""
    with jax.enable_x64(True):
        model = Pose(0.01, sigma_deg=12.0)
        s = math.radians(12.0)
        R_true = Rotation.random(200, random_state=1)
        R_obs = R_true * Rotation.from_rotvec(np.random.default_rng(2).normal(0, 2 * s, (200, 3)))
        q = R_obs.as_quat(scalar_first=True)
        got = np.asarray(model.log_prob_rotation(jnp.asarray(q), jnp.asarray(R_true.as_matrix())))
        t = _relative_angle(q, R_true.as_matrix())
        want = (
            -0.5 * t**2 / s**2 - 1.5 * np.log(2 * np.pi * s**2) - np.log(2 * (1 - np.cos(t)) / t**2)
        )
        np.testing.assert_allclose(got, want, atol=1e-10, rtol=0)
        neg = model.log_prob_rotation(jnp.asarray(-q), jnp.asarray(R_true.as_matrix()))
        np.testing.assert_allclose(neg, got, atol=1e-12)


@pytest.mark.parametrize("sigma_deg", [5.0, 20.0])
def test_sampled_angles_follow_sigma_chi3(sigma_deg):
    """20 000 draws at a random R_true (seed 0): the angle of R_trueᵀ R_obs is σ·χ₃ (KS
    test, α = 0.01), and not 1.05σ·χ₃ (p < 1e-6: the test can fail); the tangent vector
    Log(R_trueᵀ R_obs) has covariance σ² I₃ (each entry within 4 se)."""
    s = math.radians(sigma_deg)
    model = Pose(Gaussian(0.01), sigma_deg=sigma_deg)
    R_true = jnp.asarray(Rotation.from_rotvec([0.4, -1.1, 0.9]).as_matrix(), jnp.float32)
    n = 20_000
    obs = model.sample(jax.random.key(0), jnp.zeros((n, 3)), R_true)
    assert obs.shape == (n, 7)
    q = np.asarray(obs[:, 3:], float)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    ang = _relative_angle(q, R_true)
    assert stats.kstest(ang, stats.chi(3, scale=s).cdf).pvalue > 0.01
    assert stats.kstest(ang, stats.chi(3, scale=1.05 * s).cdf).pvalue < 1e-6
    r_true = Rotation.from_matrix(np.asarray(R_true, float))
    v = (r_true.inv() * Rotation.from_quat(q, scalar_first=True)).as_rotvec()
    cov = v.T @ v / n
    se = s**2 * math.sqrt(2 / n)  # se of a variance; an off-diagonal's is σ²/√n < that
    np.testing.assert_array_less(np.abs(cov - s**2 * np.eye(3)), 4 * se)


def _mass_mc(model, n, key, jacobian=True):
    """8π² E_Haar[p] and its se, from n Haar draws (normalised Gaussian quaternions)."""
    g = jax.random.normal(key, (n, 4))
    q = g / jnp.linalg.norm(g, axis=1, keepdims=True)
    lp = model.log_prob_rotation(q, jnp.eye(3))
    if not jacobian:  # the tangent-space ("wrapped") density, without the Jacobian
        lp = lp + rot.log_det_jacobian(rot.quat_log(q))
    w = 8 * np.pi**2 * np.exp(np.asarray(lp, float))
    return w.mean(), w.std() / math.sqrt(n)


@pytest.mark.parametrize("sigma_deg", [20.0, 30.0])
def test_density_integrates_to_one_against_haar(sigma_deg):
    """∫ p dVol = 8π² E_Haar[p] over 2²⁰ Haar draws (seed 11): 1 within 4 se (se from the
    draws; 0.006 at 20°, 0.0035 at 30°). The density without the Jacobian does not (its
    mass is E[J(σχ₃)] ≈ 1 − σ²/4, 0.931 at 30°: more than 4 se off)."""
    model = Pose(0.01, sigma_deg=sigma_deg)
    m, se = _mass_mc(model, 2**20, jax.random.key(11))
    assert abs(m - 1) < 4 * se, (m, se)
    if sigma_deg == 30.0:
        m2, se2 = _mass_mc(model, 2**20, jax.random.key(11), jacobian=False)
        assert abs(m2 - 1) > 4 * se2 and abs(m2 - (1 - math.radians(30) ** 2 / 4)) < 0.01


@pytest.mark.parametrize("sigma_deg", [5.0, 20.0, 30.0])
def test_density_mass_by_quadrature_is_one_less_the_wrap(sigma_deg):
    """4π ∫₀^π 2(1 − cos θ) p(θ) dθ (Riemannian volume in angle-axis coordinates;
    SciPy quad of log_prob_rotation in float64) equals 1 − P(σχ₃ > π) to 1e-9."""
    from scipy.integrate import quad

    with jax.enable_x64(True):
        model = Pose(0.01, sigma_deg=sigma_deg)
        axis = jnp.asarray(AXES[2])

        def f(t):
            q = rot.quat_exp(axis * t)
            return (
                4
                * np.pi
                * 2
                * (1 - np.cos(t))
                * float(jnp.exp(model.log_prob_rotation(q, jnp.eye(3))))
            )

        s = math.radians(sigma_deg)
        mass, _ = quad(f, 0, np.pi, points=[s, 3 * s], epsabs=1e-12, limit=200)
        assert abs(mass - (1 - stats.chi(3, scale=s).sf(np.pi))) < 1e-9


# --------------------------------------------------------------------- Pose off = Gaussian
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("dim", [2, 3])
def test_pose_without_orientation_is_the_gaussian_bit_for_bit(dim, dtype):
    """log_prob and sample of Pose(Gaussian(σ)) equal Gaussian(σ)'s to the bit, eager and
    under jit (the model a static argument), planar and 3-D; the 3-D Gaussian is SciPy's
    multivariate normal (1e-12 / 2e-5)."""
    with jax.enable_x64(dtype == "float64"):
        dt = _dt(dtype)
        g, p = Gaussian(0.02), Pose(Gaussian(0.02))
        rng = np.random.default_rng(dim)
        obs = jnp.asarray(rng.normal(0, 0.05, (7, 4, dim)), dt)
        h = jnp.asarray(rng.normal(0, 0.05, (4, dim)), dt)
        R = jnp.broadcast_to(jnp.eye(3, dtype=dt), (4, 3, 3))
        assert jnp.array_equal(p.log_prob(obs, h), g.log_prob(obs, h))
        assert jnp.array_equal(p.log_prob(obs, h, R), g.log_prob(obs, h))  # R ignored
        lp = jax.jit(lambda m, o: m.log_prob(o, h), static_argnums=0)
        assert jnp.array_equal(lp(p, obs), lp(g, obs))
        k = jax.random.key(4)
        assert jnp.array_equal(p.sample(k, h), g.sample(k, h))
        sm = jax.jit(lambda m, k: m.sample(k, h), static_argnums=0)
        assert jnp.array_equal(sm(p, k), sm(g, k))
        assert jnp.array_equal(
            p.log_prob_convolved(obs, h, 1e-4), g.log_prob_convolved(obs, h, 1e-4)
        )
        assert p.variance == g.variance and has_convolution(p)
        want = np.array(
            [
                [
                    stats.multivariate_normal(h[j], 0.02**2 * np.eye(dim)).logpdf(obs[i, j])
                    for j in range(4)
                ]
                for i in range(7)
            ]
        )
        tol = 1e-12 if dtype == "float64" else 2e-5
        np.testing.assert_allclose(np.asarray(g.log_prob(obs, h), float), want, rtol=tol, atol=tol)
        np.testing.assert_allclose(g.logpdf(obs, h), want, rtol=1e-12, atol=1e-12)


def test_pose_with_orientation_keeps_the_position_draw_and_adds_the_densities():
    """With the orientation on, the position columns are the Gaussian's draw with the same
    key, and log_prob is the Gaussian's plus log_prob_rotation."""
    g, p = Gaussian(0.01), Pose(Gaussian(0.01), sigma_deg=3.0)
    h = jnp.asarray(np.random.default_rng(0).normal(0, 0.1, (50, 3)), jnp.float32)
    th = jnp.asarray(REVOLUTE_3D.from_explicit(pivot=(0, 0.3, 0), axis=(1, 0, 0)), jnp.float32)
    R = REVOLUTE_3D.orientation(th, jnp.asarray([th[3] + 0.5]))
    k = jax.random.key(9)
    obs = p.sample(k, h, R)
    assert jnp.array_equal(obs[:, :3], g.sample(k, h))
    lp = p.log_prob(obs, h, R)
    want = g.log_prob(obs[:, :3], h) + p.log_prob_rotation(obs[:, 3:], R)
    assert jnp.array_equal(lp, want) and lp.shape == (50,)
    planar = Pose(Disc(0.03), sigma_deg=3.0)
    o2 = planar.sample(k, jnp.zeros(2), jnp.eye(3))
    assert o2.shape == (6,) and np.isfinite(float(planar.log_prob(o2, jnp.zeros(2), jnp.eye(3))))


def test_pose_is_a_pytree_and_a_static_argument():
    p = Pose(Gaussian(0.01), sigma_deg=5.0)
    leaves, tree = jax.tree_util.tree_flatten(p)
    assert leaves == [0.01, math.radians(5.0)]
    assert jax.tree_util.tree_unflatten(tree, leaves) == p and hash(p) == hash(Pose(0.01, 5.0))
    assert jax.tree_util.tree_leaves(Pose(Gaussian(0.01))) == [0.01]
    assert jax.tree_util.tree_leaves(Pose(Disc(0.03), sigma_deg=2)) == [math.radians(2)]
    assert jit_argument(p) is p
    assert has_convolution(Pose(Gaussian(0.01))) and not has_convolution(p)
    assert not has_convolution(Pose(Disc(0.03)))
    # σ_rot traced: the orientation part is traceable in the model's leaf
    q = jnp.asarray(Rotation.from_rotvec([0.05, 0, 0]).as_quat(scalar_first=True), jnp.float32)
    f = jax.jit(lambda m: m.log_prob_rotation(q, jnp.eye(3)))
    np.testing.assert_allclose(f(p), p.log_prob_rotation(q, jnp.eye(3)), rtol=1e-6)


def test_describe_and_repr():
    p = Pose(Gaussian(0.01), sigma_deg=5)
    assert repr(p) == "Pose(Gaussian(0.01), sigma_deg=5.0)"
    assert str(p) == "pose: gaussian (sigma_obs = 0.01 m); orientation sigma_rot = 5°"
    assert repr(Pose(0.01)) == "Pose(Gaussian(0.01))"
    assert Pose(0.01).describe() == Gaussian(0.01).describe()
    assert Pose(Disc(0.03)).bounded and not p.bounded
    assert p.sigma_rot == math.radians(5) and p.sigma_deg == pytest.approx(5.0)
    assert p.unexplained_floor() < Gaussian(0.01).unexplained_floor()
    assert Pose(0.01).unexplained_floor() == Gaussian(0.01).unexplained_floor()


# ------------------------------------------------------------------------------ errors
def test_errors():
    p = Pose(0.01, sigma_deg=5.0)
    h, R = jnp.zeros(3), jnp.eye(3)
    good = p.pack(jnp.zeros(3), jnp.array([1.0, 0, 0, 0]))
    for bad in (0, -1, float("nan"), float("inf"), "5", [5.0], True):
        with pytest.raises(ValueError, match="sigma_deg"):
            Pose(0.01, sigma_deg=bad)
    with pytest.raises(ValueError, match=f"above {MAX_SIGMA_DEG:g}°"):
        Pose(0.01, sigma_deg=31)
    with pytest.raises(ValueError, match="position must be an observation model"):
        Pose("gaussian")
    with pytest.raises(ValueError, match=r"is \(…, 7\)"):
        p.log_prob(jnp.zeros(3), h, R)
    with pytest.raises(ValueError, match="give the predicted orientation"):
        p.log_prob(good, h)
    with pytest.raises(ValueError, match=r"rotation matrices \(…, 3, 3\)"):
        p.log_prob(good, h, jnp.eye(2))
    with pytest.raises(ValueError, match=r"handle must be a position"):
        p.log_prob(good, jnp.zeros(4), R)
    with pytest.raises(ValueError, match="does not observe the orientation"):
        Pose(0.01).log_prob(good, h)
    with pytest.raises(ValueError, match="NaN or infinite values"):
        p.log_prob(good.at[1].set(jnp.nan), h, R)
    with pytest.raises(ValueError, match="NaN or infinite values"):
        Pose(0.01).log_prob(jnp.array([0.0, jnp.nan]), jnp.zeros(2))
    with pytest.raises(ValueError, match="not of unit length: ‖q‖ = 1.01"):
        p.log_prob(good.at[3].set(1.01), h, R)
    # within the tolerance: accepted, and normalised
    near = good.at[3].set(1 + QUAT_TOL / 2)
    assert float(p.log_prob(near, h, R)) == pytest.approx(float(p.log_prob(good, h, R)), abs=1e-6)
    with pytest.raises(ValueError, match="no sigma_rot"):
        Pose(0.01).sigma_rot  # noqa: B018
    with pytest.raises(ValueError, match="needs the predicted grasp rotation"):
        p.distribution(h)  # the NumPyro form takes the orientation (test_program_pose.py)
    with pytest.raises(ValueError, match="also observes the orientation"):
        p.logpdf(np.zeros(7), np.zeros(3))
    with pytest.raises(ValueError, match=r"\(…, 2\) or \(…, 3\)"):
        Gaussian(0.01).log_prob(jnp.zeros(3), jnp.zeros(2))
    with pytest.raises(ValueError, match=r"points \(…, 2\) \[m\]"):
        Disc(0.03).log_prob(jnp.zeros(3), jnp.zeros(3))


def test_docs_pose_example_runs(capsys):
    """docs/spatial.md's pose example runs as written: a (7,) observation, and the turned
    grasp explains it better than an unturned one by more than 10 nats (0.5 rad at 2°)."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "spatial.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```", doc, re.S | re.M)
    exec(compile(blocks[1], "docs/spatial.md", "exec"), {})
    out = capsys.readouterr().out
    assert "(7,) pose: gaussian (sigma_obs = 0.01 m); orientation sigma_rot = 2° True" in out
