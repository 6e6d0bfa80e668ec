"""The force observation (mechppl.models.force) and its composition in Pose (#24 item 2):
exact densities against SciPy, the fused-position identity below the cap, validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal as mvn

from mechppl.models.force import GripperForce
from mechppl.models.observation import Disc, Gaussian
from mechppl.models.pose import Pose, position_only

K, CAP, SF, SO = 300.0, 20.0, 0.5, 0.01


def _force_np(h, q, k=K, cap=CAP):
    d = np.asarray(q, float) - np.asarray(h, float)
    L = np.linalg.norm(d, axis=-1, keepdims=True)
    return np.minimum(k * L, cap) * d / np.where(L > 0, L, 1.0)


def _cases(rng, n=40):
    h = rng.uniform(-0.3, 0.3, (n, 2))
    # half below the cap (L < 20/300 = 6.7 cm), half above it
    L = np.concatenate([rng.uniform(0.0, 0.06, n // 2), rng.uniform(0.08, 0.4, n - n // 2)])
    ang = rng.uniform(0, 2 * np.pi, n)
    q = h + L[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    o = h + SO * rng.normal(size=(n, 2)) * 1.5
    f = _force_np(h, q) + SF * rng.normal(size=(n, 2)) * 1.5
    return h, q, o, f


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_pose_with_force_against_scipy(dtype):
    """log p(o, o_F | h, q) = log N(o; h, σ_o²) + log N(o_F; F(q, h), σ_F²), both sides of the
    cap; float32 to 2e-4 relative, float64 to 1e-10 absolute."""
    rng = np.random.default_rng(3)
    h, q, o, f = _cases(rng)
    model = Pose(Gaussian(SO), force=GripperForce(K, CAP, SF))
    ref = np.array(
        [
            mvn.logpdf(o[i], h[i], SO**2) + mvn.logpdf(f[i], _force_np(h[i], q[i]), SF**2)
            for i in range(len(h))
        ]
    )
    with jax.enable_x64(dtype == "float64"):
        dt = jnp.dtype(dtype)
        obs = jnp.asarray(np.concatenate([o, f], -1), dt)
        got = np.asarray(model.log_prob(obs, jnp.asarray(h, dt), target=jnp.asarray(q, dt)))
        assert got.dtype == dt
    if dtype == "float64":
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    else:
        np.testing.assert_allclose(got, ref, rtol=2e-4, atol=2e-4)
    # the NumPy density of the force part agrees too
    fnp = GripperForce(K, CAP, SF).logpdf(f, h, q)
    np.testing.assert_allclose(fnp, ref - mvn.logpdf(o - h, np.zeros(2), SO**2), atol=1e-9)


def test_fused_position_identity_below_cap():
    """Below the cap the pair is c · N(ĥ; h, σ²), σ⁻² = σ_o⁻² + k²σ_F⁻², c independent of h:
    log p(o, o_F | h) − log N(ĥ; h, σ²) is the same for 50 random handles (to 1e-8 nats in
    float64 NumPy), so a Bayes factor between two handles is the fused model's."""
    rng = np.random.default_rng(7)
    gf = GripperForce(K, CAP, SF)
    q = np.array([0.1, -0.05])
    o, fo = np.array([0.12, -0.04]), np.array([-5.0, -2.0])
    h = q + rng.uniform(-0.045, 0.045, (50, 2))  # k L < 20 N: L < 6.7 cm
    assert np.all(K * np.linalg.norm(q - h, axis=-1) < CAP)
    pair = mvn.logpdf(o - h, np.zeros(2), SO**2) + gf.logpdf(fo, h, q)
    s = gf.fused_sigma(SO)
    assert s == pytest.approx((SO**-2 + (K / SF) ** 2) ** -0.5, rel=1e-15)
    hhat = np.asarray(gf.fused_position(o, fo, q, SO), float)
    fused = np.array([mvn.logpdf(hhat, hi, s**2) for hi in h])
    c = pair - fused
    assert np.ptp(c) < 1e-8
    # σ of the design doc: 1.64 mm at 300 N/m, 0.25 mm at 2000 N/m (σ_o 1 cm, σ_F 0.5 N)
    assert s == pytest.approx(1.644e-3, rel=1e-3)
    assert GripperForce(2000.0, CAP, SF).fused_sigma(SO) == pytest.approx(2.5e-4, rel=1e-3)


def test_force_at_the_cap_and_sampling():
    """F is k(q − h) below the cap, F_cap along q − h above it, 0 at q = h; a sample is
    F + σ_F · normal(fold_in(key, 2)) after the position's own draw."""
    gf = GripperForce(K, CAP, SF)
    h = jnp.zeros((3, 2))
    q = jnp.array([[0.01, 0.0], [0.0, 0.3], [0.0, 0.0]])
    np.testing.assert_allclose(
        np.asarray(gf.force(h, q)), [[3.0, 0.0], [0.0, 20.0], [0.0, 0.0]], atol=1e-5
    )
    model = Pose(Gaussian(SO), force=gf)
    key = jax.random.key(0)
    obs = model.sample(key, h, target=q)
    assert obs.shape == (3, 4)
    np.testing.assert_array_equal(obs[:, :2], Gaussian(SO).sample(key, h))
    want = gf.force(h, q) + SF * jax.random.normal(jax.random.fold_in(key, 2), (3, 2))
    np.testing.assert_allclose(np.asarray(obs[:, 2:]), np.asarray(want), atol=1e-6)


def test_orientation_and_force_compose():
    """Position, quaternion, force: (…, 8), the log density the sum of the parts' (the
    orientation's eager quaternion ops cost 5 s: extended tier)."""
    gf = GripperForce(K, CAP, SF)
    h = jnp.zeros((3, 2))
    q = jnp.array([[0.01, 0.0], [0.0, 0.3], [0.0, 0.0]])
    key = jax.random.key(0)
    both = Pose(Gaussian(SO), sigma_deg=5.0, force=gf)
    ob = both.sample(key, h, jnp.broadcast_to(jnp.eye(3), (3, 3, 3)), target=q)
    assert ob.shape == (3, 8) and both.width(2) == 8
    lp = both.log_prob(ob, h, jnp.broadcast_to(jnp.eye(3), (3, 3, 3)), target=q)
    rot = Pose(Gaussian(SO), sigma_deg=5.0).log_prob(ob[:, :6], h, jnp.eye(3))
    np.testing.assert_allclose(lp, rot + gf.log_prob(ob[:, 6:], h, q), rtol=1e-6)


def test_without_force_unchanged_and_refusals():
    """Pose without force is the model of before (equality, hash, width); bad inputs and
    the position-only consumers are refused with messages naming what works."""
    assert Pose(Gaussian(SO)) == Pose(Gaussian(SO), force=None)
    assert hash(Pose(Gaussian(SO), force=GripperForce())) == hash(
        Pose(Gaussian(SO), force=GripperForce())
    )
    assert Pose(Gaussian(SO)).width(2) == 2 and Pose(Gaussian(SO)).isotropic
    m = Pose(Disc(0.03), force=GripperForce())
    assert not m.isotropic and m.name == "pose" and "sigma_F = 0.5 N" in m.describe()
    for bad in (dict(stiffness=-1.0), dict(force_limit=0.0), dict(sigma_force=float("nan"))):
        with pytest.raises(ValueError, match="positive"):
            GripperForce(**bad)
    with pytest.raises(ValueError, match="GripperForce"):
        Pose(Gaussian(SO), force=0.5)
    with pytest.raises(ValueError, match="target="):
        Pose(Gaussian(SO), force=GripperForce()).log_prob(jnp.zeros(4), jnp.zeros(2))
    with pytest.raises(ValueError, match=r"\(…, 4\)"):
        Pose(Gaussian(SO), force=GripperForce()).log_prob(
            jnp.zeros(2), jnp.zeros(2), target=jnp.zeros(2)
        )
    with pytest.raises(ValueError, match="grid filter"):
        position_only(Pose(Gaussian(SO), force=GripperForce()), "the quadrature filter")
    with pytest.raises(ValueError, match="the particle bank and the grid filter do"):
        Pose(Gaussian(SO), force=GripperForce()).log_prob_convolved(jnp.zeros(2), jnp.zeros(2))
    # the floor: position's plus the force's χ²(2) floor at σ_F
    f = Pose(Gaussian(SO), force=GripperForce(sigma_force=SF)).unexplained_floor()
    want = Gaussian(SO).unexplained_floor() + (-np.log(2 * np.pi * SF**2) + np.log(1e-6))
    assert f == pytest.approx(want, abs=1e-9)
