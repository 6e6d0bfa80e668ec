"""The physics world reports the gripper's force at rest (#24 item 2): against the spring
law F = min(k_g L, F_cap)(q − h)/L at MuJoCo's settled handle, against statics (a
frictionless slide or hinge at rest takes no force along its motion), and in the
observations of a world with ``Pose(position, force=...)``."""

import jax
import numpy as np
import pytest

from mechppl.models import INSTANCES, Noise
from mechppl.models.force import GripperForce
from mechppl.models.observation import Gaussian
from mechppl.models.pose import Pose
from mechppl.physics import PhysicsWorld

TARGETS = np.array([[0.1, 0.05], [0.12, -0.1], [-0.05, 0.14], [0.005, 0.003]])


def _pushes(world):
    x, out = world.start(), []
    for t in TARGETS:
        x, h, f = world.push(x, t, with_force=True)
        out.append((h, f))
    return out


@pytest.mark.parametrize("physics", ["ideal", "realistic"])
@pytest.mark.parametrize("name", ["table-3.2/revolute", "table-3.2/prismatic", "table-3.2/fixed"])
def test_force_at_rest_is_the_capped_spring(physics, name):
    """|F − min(k L, F_cap)(q − h)/L| < 0.02 N at the settled handle h, q the target, both
    regimes (k_g 2000 N/m ideal, 300 realistic; cap 20 N; measured ≤ 7e-3 N, the damper's
    residual speed); with friction off, F has no component along the free motion (< 0.02 N):
    along the slide's axis, or about the hinge (F radial)."""
    world = PhysicsWorld(INSTANCES[name], noise=Noise(0.0, 0.0), physics=physics)
    k, cap = world.physics.gripper_stiffness, world.physics.gripper_force_limit
    mech = INSTANCES[name]
    capped = 0
    for t, (h, f) in zip(TARGETS, _pushes(world), strict=True):
        d = t - h
        L = np.linalg.norm(d)
        want = min(k * L, cap) * d / L
        capped += k * L > cap
        assert np.abs(f - want).max() < 0.02, (t, f, want)
        if physics == "ideal" and mech.kind.name == "prismatic":
            u = np.array([np.cos(mech.theta[0]), np.sin(mech.theta[0])])
            assert abs(f @ u) < 0.02
        if physics == "ideal" and mech.kind.name == "revolute":
            r, a0 = mech.theta  # the start handle is the origin
            centre = -r * np.array([np.cos(a0), np.sin(a0)])
            radial = (h - centre) / np.linalg.norm(h - centre)
            assert abs(f[0] * radial[1] - f[1] * radial[0]) < 0.02  # no tangential force
    assert 0 < capped < len(TARGETS) or name == "table-3.2/fixed"


def test_observations_carry_the_physics_force():
    """A world observing Pose(σ_o, force=GripperForce(σ_F)) gives (T, 4) observations whose
    force columns are the reported force plus N(0, σ_F²) drawn with fold_in(key, 2), and whose
    positions are those of the position-only world with the same key."""
    mech = INSTANCES["table-3.2/prismatic"]
    gf = GripperForce(2000.0, 20.0, 0.5)
    world = PhysicsWorld(mech, noise=Noise(0.0, 0.01), observation=Pose(Gaussian(0.01), force=gf))
    plain = PhysicsWorld(mech, noise=Noise(0.0, 0.01))
    key = jax.random.key(3)
    run, ref = world.run(key, TARGETS), plain.run(key, TARGETS)
    assert run.observations.shape == (4, 4)
    np.testing.assert_array_equal(run.observations[:, :2], ref.observations)
    keys = jax.random.split(key, 4)
    x = world.start()
    for i, t in enumerate(TARGETS):
        x, _, f = world.push(x, t, with_force=True)
        k_obs = jax.random.split(keys[i])[1]  # _split_normal's observation key
        eps = np.asarray(jax.random.normal(jax.random.fold_in(k_obs, 2), (2,)), float)
        np.testing.assert_allclose(run.observations[i, 2:], f + 0.5 * eps, atol=1e-9)
