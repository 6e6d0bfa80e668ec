"""The compliant controller (SPEC §2) and the latch catch behaviours (SPEC §3)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.domain import in_workspace
from mechppl.models import (
    DEFAULT_CONTROLLER,
    FREE,
    LATCH1,
    LATCH2,
    PRISMATIC,
    REVOLUTE,
    batch_step,
    controller_flow,
    get_instance,
    nominal_step,
)

N = 2000


def _random_states(kind, key, n):
    k1, k2, k3 = jax.random.split(key, 3)
    theta = kind.default_prior().sample(k1, (n,)) if kind.n_params else jnp.zeros((n, 0))
    if kind is FREE:
        x = jax.random.uniform(k2, (n, 2), minval=-0.15, maxval=0.15)
    elif kind is REVOLUTE:
        x = theta[:, 1:2] + jax.random.uniform(k2, (n, 1), minval=-0.4, maxval=0.4)
    else:
        x = jax.random.uniform(k2, (n, 1), minval=-0.15, maxval=0.15)
    target = jax.random.uniform(k3, (n, 2), minval=-0.15, maxval=0.15)
    return theta, x, target


@pytest.mark.parametrize("kind", [FREE, REVOLUTE, PRISMATIC], ids=lambda k: k.name)
def test_closed_form_agrees_with_substepped_flow(kind, key):
    """SPEC §2: the closed form equals the sub-stepped flow to 1 mm, random states/targets."""
    theta, x, target = _random_states(kind, jax.random.fold_in(key, 7), N)
    closed = batch_step(kind)(theta, x, target)
    flow = jax.jit(jax.vmap(lambda t, s, g: controller_flow(kind, t, s, g, DEFAULT_CONTROLLER)))(
        theta, x, target
    )
    h = jax.vmap(kind.handle)
    err = np.linalg.norm(np.asarray(h(theta, closed) - h(theta, flow)), axis=-1)
    assert err.max() < 1e-3, err.max()


def test_closed_forms_against_geometry():
    """Limits of the flow: free reaches the target; prismatic projects onto its axis; a
    door goes to the point of its circle nearest the target (SPEC §2)."""
    t = jnp.array([0.12, -0.05])
    np.testing.assert_allclose(np.asarray(FREE.step(jnp.zeros(0), jnp.zeros(2), t)), t, atol=1e-7)
    phi = 0.3
    beta = PRISMATIC.step(jnp.array([phi]), jnp.zeros(1), t)
    np.testing.assert_allclose(float(beta[0]), 0.12 * np.cos(phi) - 0.05 * np.sin(phi), atol=1e-6)
    r, a0 = 0.2, np.pi  # pivot at (0.2, 0)
    th = jnp.array([r, a0])
    x = REVOLUTE.step(th, REVOLUTE.start(th), t)
    h = np.asarray(REVOLUTE.handle(th, x))
    p = np.array([0.2, 0.0])
    expect = p + r * (np.asarray(t) - p) / np.linalg.norm(np.asarray(t) - p)
    np.testing.assert_allclose(h, expect, atol=1e-5)


@functools.cache
def _jitted(mech):
    """``mech.step`` and ``mech.handle`` jitted, once per mechanism for this file's tests.
    Called eagerly, every latch step traces and compiles its sub-step loop anew (~1-3 s a
    step on the test host); jitted, the same step compiles once and runs in microseconds."""
    return jax.jit(mech.step), jax.jit(mech.handle)


def _path(mech, targets):
    step, handle = _jitted(mech)
    x = mech.start()
    out = []
    for t in targets:
        x = step(x, jnp.asarray(t, dtype=jnp.float32))
        out.append(np.asarray(handle(x)))
    return np.array(out)


def test_latch2_slides_out_then_hits_outer_wall():
    """SPEC §3 / §3.5.1: Latch 2 (Table 3.2) from the origin toward (0.12, -0.12) slides out
    of the catch to about (0.12, -0.10); toward (0.12, 0.12) it rises to about (0.12, 0.0);
    toward (-0.12, 0.12) it stops against the catch's outer wall near x = 0.02."""
    path = _path(get_instance("table-3.2/latch-2"), [(0.12, -0.12), (0.12, 0.12), (-0.12, 0.12)])
    np.testing.assert_allclose(path[0], [0.12, -0.10], atol=5e-3)
    np.testing.assert_allclose(path[1], [0.12, 0.0], atol=5e-3)
    np.testing.assert_allclose(path[2], [0.02, 0.0], atol=5e-3)


def test_latch1_blocked_until_retracted():
    """SPEC §3: Latch 1 (Table 3.2) at its start cannot move toward (0.12, -0.12); after
    retracting along its arm by more than d = 0.04 m it can."""
    mech = get_instance("table-3.2/latch-1")
    blocked = _path(mech, [(0.12, -0.12)])
    np.testing.assert_allclose(blocked[0], [0.0, 0.0], atol=1e-6)
    path = _path(mech, [(-0.12, 0.0), (0.12, -0.12)])
    np.testing.assert_allclose(path[0], [-0.10, 0.0], atol=1e-5)  # retracted to beta = 0
    assert np.linalg.norm(path[1] - path[0]) > 0.05
    # it ends on its outer circle (|h - p| = r + beta_L = 0.2) pointing at the target
    p = np.array([-0.2, 0.0])
    np.testing.assert_allclose(np.linalg.norm(path[1] - p), 0.2, atol=1e-4)
    t = np.array([0.12, -0.12])
    np.testing.assert_allclose((path[1] - p) / 0.2, (t - p) / np.linalg.norm(t - p), atol=1e-3)


def test_latch1_shallow_retraction_stays_caught():
    """Retracting by less than the catch depth keeps the handle in the catch: the
    rotation toward (0.12, -0.12) is still blocked (only beta moves, back out to beta_L)."""
    mech = get_instance("table-3.2/latch-1")
    path = _path(mech, [(-0.02, 0.0), (0.12, -0.12)])
    np.testing.assert_allclose(path[0], [-0.02, 0.0], atol=1e-5)
    assert abs(path[1][1]) < 1e-6  # no rotation: y stays 0


def test_latch_wall_blocks_rotation_from_outside():
    """From outside the catch, the walls block c1 while c2 > c2_L - d (SPEC §3)."""
    mech = get_instance("table-3.2/latch-2")
    # out below-right, up to the top stop, then push left along the top: stopped at x=0.02
    path = _path(mech, [(0.12, -0.12), (0.12, 0.12), (-0.12, 0.0)])
    assert path[2][0] == pytest.approx(0.02, abs=1e-3)
    # below the mouth (y < -0.04 here) the handle passes under the catch freely
    path2 = _path(mech, [(0.12, -0.12), (-0.12, -0.12)])
    np.testing.assert_allclose(path2[1], [-0.12, -0.10], atol=1e-3)


def test_latch_relatches_through_the_mouth():
    mech = get_instance("table-3.2/latch-2")
    # out, back under the mouth, and up into the slot: back in the latched pose
    path = _path(mech, [(0.0, -0.12), (0.0, 0.12)])
    np.testing.assert_allclose(path[0], [0.0, -0.10], atol=1e-4)
    np.testing.assert_allclose(path[1], [0.0, 0.0], atol=1e-4)
    step, _ = _jitted(mech)
    x = mech.start()
    for t in [(0.0, -0.12), (0.0, 0.12)]:
        x = step(x, jnp.asarray(t, dtype=jnp.float32))
    assert bool(mech.kind.in_catch(mech.theta_array, x))


@pytest.mark.parametrize("kind", [LATCH1, LATCH2], ids=lambda k: k.name)
def test_latch_step_respects_joint_ranges(kind, key):
    theta = kind.default_prior().sample(key, (N,))
    x0 = jax.vmap(kind.start)(theta)
    target = jax.random.uniform(jax.random.fold_in(key, 1), (N, 2), minval=-0.15, maxval=0.15)
    x1 = np.asarray(batch_step(kind)(theta, x0, target))
    th = np.asarray(theta)
    assert np.all(x1[:, 1] >= -1e-6) and np.all(x1[:, 1] <= th[:, 2] + 1e-6)
    if kind is LATCH2:
        assert np.all(np.abs(x1[:, 0] - th[:, 1]) <= kind.travel + 1e-6)
    # the handle never travels farther than the controller's reach
    h0 = np.zeros((N, 2))
    h1 = np.asarray(jax.vmap(kind.handle)(theta, jnp.asarray(x1)))
    assert np.all(np.linalg.norm(h1 - h0, axis=1) <= DEFAULT_CONTROLLER.reach + 1e-4)


def test_nominal_step_broadcasts_and_checks_shapes():
    mech = get_instance("table-3.3/revolute-1")
    targets = np.array([[0.12, 0.0], [0.0, 0.12], [-0.12, -0.12]])
    out = nominal_step(mech.kind, mech.theta_array, mech.start(), targets)
    assert out.shape == (3, 1)
    with pytest.raises(ValueError, match="must end in"):
        nominal_step(mech.kind, mech.theta_array, jnp.zeros(2), targets)


def test_free_body_stays_in_workspace(key):
    x = jax.random.uniform(key, (500, 2), minval=-0.15, maxval=0.15)
    t = jax.random.uniform(jax.random.fold_in(key, 3), (500, 2), minval=-0.15, maxval=0.15)
    x1 = batch_step(FREE)(jnp.zeros((500, 0)), x, t)
    assert bool(np.all(in_workspace(np.asarray(x1))))
    np.testing.assert_allclose(np.asarray(x1), np.asarray(t), atol=1e-6)
