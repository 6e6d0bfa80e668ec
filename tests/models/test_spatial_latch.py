"""The latches in a plane of unknown orientation (``mechppl/models/spatial_latch.py``,
docs/spatial.md "The latches in 3-D", issue #23 item 1's last bullet).

References: the planar latches themselves (a vertical normal is the plane z = 0, bit for
bit), the NumPy kinematics oracle ``tests/oracles/numpy_kinematics.py`` (the per-state
sub-stepped controller) inside a plane built with Rodrigues' formula
(``tests/oracles/numpy_spatial.py``), and the Rodrigues rotation for the grasp.
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import numpy_kinematics as nk  # tests/oracles, on sys.path via tests/conftest.py
import pytest
from numpy_spatial import direction, rodrigues

from mechppl.inference.smc import ParticleBank
from mechppl.models import LATCH1, LATCH2, get_type
from mechppl.models.base import check_anchored
from mechppl.models.noise import Noise, perturb
from mechppl.models.spatial import PRISMATIC_3D, REVOLUTE_3D
from mechppl.models.spatial_latch import LATCH_1_3D, LATCH_2_3D
from mechppl.models.sphere import axis_prior

PAIRS = [(LATCH_1_3D, LATCH1), (LATCH_2_3D, LATCH2)]
IDS = ["latch-1", "latch-2"]
N = 48


def _np_frame(tilt, azimuth):
    """(e₁, e₂, n) by Rodrigues: +x, +y, +z turned by the tilt about (−sin a, cos a, 0)."""
    k = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0])
    e1, e2 = rodrigues([1.0, 0, 0], k, tilt), rodrigues([0, 1.0, 0], k, tilt)
    return e1, e2, direction(tilt, azimuth)


@partial(jax.jit, static_argnums=(0, 1))
def _two_pushes(kind, planar, theta3, q3a, q3b, q2a, q2b):
    """Two pushes of the 3-D type (targets (N, 3)) and of the planar type (targets (N, 2))
    from their starts: configurations and handles."""

    def one(k, th, qa, qb):
        x = k.step(th, k.start(th), qa)
        x = k.step(th, x, qb)
        return x, k.handle(th, x)

    return jax.vmap(partial(one, kind))(theta3, q3a, q3b), jax.vmap(partial(one, planar))(
        theta3[:, 2:], q2a, q2b
    )


def _thetas(kind, seed, vertical):
    th = np.array(kind.default_prior().sample(jax.random.key(seed), (N,)))
    if vertical:
        th[:, 0] = 0.0  # tilt 0: the frame is I at any azimuth
    return jnp.asarray(th, jnp.float32)


@pytest.mark.parametrize(("kind", "planar"), PAIRS, ids=IDS)
def test_a_vertical_normal_is_the_planar_latch_bit_for_bit(kind, planar):
    rng = np.random.default_rng(1)
    th = _thetas(kind, 2, vertical=True)
    q2a, q2b = (rng.uniform(-0.15, 0.15, (N, 2)).astype(np.float32) for _ in range(2))
    z = rng.uniform(-0.2, 0.2, (N, 1)).astype(np.float32)  # off the plane: projected away
    q3a, q3b = np.concatenate([q2a, z], 1), np.concatenate([q2b, -z], 1)
    (x3, h3), (x2, h2) = _two_pushes(kind, planar, th, q3a, q3b, q2a, q2b)
    np.testing.assert_array_equal(np.asarray(x3), np.asarray(x2))
    np.testing.assert_array_equal(np.asarray(h3)[:, :2], np.asarray(h2))
    np.testing.assert_array_equal(np.asarray(h3)[:, 2], 0.0)
    assert (
        np.mean(np.linalg.norm(np.asarray(h2), axis=1) > 0.01) > 0.5
    )  # most pushes moved (measured 0.63–0.71)


@pytest.mark.parametrize(("kind", "planar"), PAIRS, ids=IDS)
def test_a_tilted_plane_against_the_numpy_oracle(kind, planar):
    rng = np.random.default_rng(3)
    th = _thetas(kind, 4, vertical=False)
    q3a, q3b = (rng.uniform(-0.15, 0.15, (N, 3)).astype(np.float32) for _ in range(2))
    dummy = np.zeros((N, 2), np.float32)
    (_, h3), _ = _two_pushes(kind, planar, th, q3a, q3b, dummy, dummy)
    ref = []
    for t, qa, qb in zip(np.asarray(th, float), q3a, q3b, strict=True):
        e1, e2, _ = _np_frame(t[0], t[1])
        tb = t[2:]
        x = np.asarray(planar.start(jnp.asarray(tb)), float)
        for q in (qa, qb):
            x = nk.reference_step(planar.name, tb, x, [e1 @ q, e2 @ q])
        h = np.asarray(planar.handle(jnp.asarray(tb), jnp.asarray(x)), float)
        ref.append(h[0] * e1 + h[1] * e2)
    err = np.linalg.norm(np.asarray(h3, float) - np.array(ref), axis=1)
    # float32 (JAX) vs float64 (NumPy) over 2 × 100 sub-steps; contacts may flip at a wall
    assert np.median(err) < 1e-5, np.median(err)
    assert np.mean(err < 1e-3) >= 0.95, np.sort(err)[-5:]
    moved = np.linalg.norm(np.array(ref), axis=1)
    assert np.mean(moved > 0.01) > 0.5  # a latched handle can stay put


@pytest.mark.parametrize(("kind", "planar"), PAIRS, ids=IDS)
def test_names_prior_anchoring_and_refusals(kind, planar):
    assert kind.name == f"{planar.name}-3d" and kind.dim == 3
    assert kind.param_names == ("tilt", "azimuth", *planar.param_names)
    assert kind.config_names == planar.config_names and kind.angular == planar.angular
    assert get_type(kind.name) is kind
    assert get_type(f"mechppl.models.spatial_latch:{kind.name.upper().replace('-', '_')}") is kind
    prior = kind.default_prior()
    th = np.asarray(prior.sample(jax.random.key(5), (20,)))
    assert th.shape == (20, 5)
    lo, hi = (
        np.asarray(planar.default_prior().base_dist.low),
        np.asarray(planar.default_prior().base_dist.high),
    )
    assert np.all(th[:, 2:] >= lo) and np.all(th[:, 2:] <= hi)
    check_anchored(kind, th[0])
    h0 = jax.jit(jax.vmap(lambda t: kind.handle(t, kind.start(t))))(jnp.asarray(th))
    assert float(jnp.max(jnp.abs(h0))) < 1e-6  # every prior draw is anchored
    # a horizontal plane ± 10°: 95 % of the normals within 10° of ±z (here all near +z)
    near = np.asarray(
        kind.prior(normal=axis_prior((0, 0, 1), 10)).sample(jax.random.key(6), (400,))
    )
    assert 0.92 < np.mean(np.degrees(near[:, 0]) < 10.0) < 0.98
    bad = th[0].copy()
    bad[4] = 0.001  # β_L / β2_L below the catch depth
    with pytest.raises(ValueError, match="catch does not fit"):
        kind.validate(bad)
    with pytest.raises(ValueError, match="takes 5 parameters"):
        kind.validate(th[0][:4])


@partial(jax.jit, static_argnums=0)
def _grasps(kind, theta, x):
    return jax.vmap(kind.orientation)(theta, x)


def test_the_grasp_turns_about_the_normal_with_latch_1_and_not_with_latch_2():
    # the tilted-plane test's program: two pushes from the start (no new flow to compile)
    rng = np.random.default_rng(3)
    th = _thetas(LATCH_1_3D, 4, vertical=False)
    q3a, q3b = (rng.uniform(-0.15, 0.15, (N, 3)).astype(np.float32) for _ in range(2))
    dummy = np.zeros((N, 2), np.float32)
    (x, _), _ = _two_pushes(LATCH_1_3D, LATCH1, th, q3a, q3b, dummy, dummy)
    rot = np.asarray(_grasps(LATCH_1_3D, th, x))
    for t, xx, got in zip(np.asarray(th, float), np.asarray(x, float), rot, strict=True):
        _, _, n = _np_frame(t[0], t[1])
        np.testing.assert_allclose(got, _rot(n, xx[0] - t[3]), atol=2e-6)
    assert np.ptp(np.asarray(x)[:, 0] - np.asarray(th)[:, 3]) > 0.05  # the links turned
    t2 = _thetas(LATCH_2_3D, 9, vertical=False)
    rot2 = np.asarray(_grasps(LATCH_2_3D, t2, jax.vmap(LATCH_2_3D.start)(t2)))
    np.testing.assert_array_equal(rot2, np.broadcast_to(np.eye(3), (N, 3, 3)))


def _rot(n, angle):
    """The rotation matrix (3, 3) by ``angle`` about the unit n (Rodrigues, column by column)."""
    return np.stack([rodrigues(e, n, angle) for e in np.eye(3)], axis=1)


def test_explicit_round_trip_and_an_off_plane_point_is_refused():
    n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)  # a plane tilted 45° about y
    e1, e2, _ = _np_frame(np.pi / 4, 0.0)
    pivot = -0.35 * np.array([np.cos(0.3), np.sin(0.3)])  # latch-1's pivot in plane coords
    p3 = pivot[0] * e1 + pivot[1] * e2
    th = LATCH_1_3D.from_explicit(
        normal=2 * n, pivot=p3, radius=0.25, alpha_latch=0.3, beta_latch=0.1
    )
    np.testing.assert_allclose(th, [np.pi / 4, 0.0, 0.25, 0.3, 0.1], atol=1e-12)
    ex = LATCH_1_3D.explicit(th)
    np.testing.assert_allclose(ex["normal"], n, atol=1e-7)
    np.testing.assert_allclose(ex["pivot"], p3, atol=1e-6)
    assert ex["tilt_deg"] == pytest.approx(45.0)
    with pytest.raises(ValueError, match="off the plane"):
        LATCH_1_3D.from_explicit(
            normal=n, pivot=p3 + 0.01 * n, radius=0.25, alpha_latch=0.3, beta_latch=0.1
        )
    with pytest.raises(ValueError, match="nonzero direction"):
        LATCH_2_3D.from_explicit(normal=(0, 0, 0), axis_point=(0.1, 0), axis_angle=0.0)


SIGMA_O, T = 0.01, 10
NOISE = Noise(0.02, SIGMA_O)
#: pushes (T, 3) [m] in a tilted plane's neighbourhood (fixed seed)
TARGETS = np.random.default_rng(11).uniform(-0.15, 0.15, (T, 3))


@partial(jax.jit, static_argnums=0)
def _simulate(kind, theta, key):
    """The type's step, transition noise σ_T and observation noise σ_O over TARGETS."""

    def body(x, inp):
        k, a = inp
        k1, k2 = jax.random.split(k)
        x = perturb(kind, k1, theta, kind.step(theta, x, a), NOISE.sigma_trans)
        h = kind.handle(theta, x)
        return x, h + SIGMA_O * jax.random.normal(k2, h.shape, h.dtype)

    keys = jax.random.split(key, T)
    return jax.lax.scan(body, kind.start(theta), (keys, jnp.asarray(TARGETS, theta.dtype)))[1]


# slow: an evidence reproduction at fixed seeds (a bank's compile):
# `pytest -m slow tests/models/test_spatial_latch.py`
@pytest.mark.slow
def test_the_bank_names_a_latch_in_a_tilted_plane():
    """A latch-2 in a plane tilted 60°, observed in 3-D: the bootstrap bank over
    {revolute-3d, prismatic-3d, latch-2-3d} names latch-2-3d (fixed seeds; measured
    P = 1.0000, log Ẑ −46.5 / −92.0 / 19.6 for revolute-3d / prismatic-3d / latch-2-3d)."""
    th = np.array([np.pi / 3, 0.7, 0.4, 0.12, 0.1])
    check_anchored(LATCH_2_3D, th)
    obs = np.asarray(_simulate(LATCH_2_3D, jnp.asarray(th, jnp.float32), jax.random.key(12)))
    bank = ParticleBank(
        types=(REVOLUTE_3D, PRISMATIC_3D, LATCH_2_3D), n_particles=1000, noise=NOISE
    )
    state, _ = bank.run(jax.random.key(13), TARGETS, obs)
    p = np.asarray(bank.posterior(state))
    assert p[2] > 0.99, p
    assert float(np.max(np.linalg.norm(obs, axis=1))) > 0.1  # the handle moved out and back
