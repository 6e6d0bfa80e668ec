"""The MuJoCo physics world (issue #13): adequacy against the kinematic models, the latch
behaviours of SPEC §3, friction against its closed form, the world interface."""

import jax
import numpy as np
import numpy_kinematics as nk  # tests/oracles, on sys.path via tests/conftest.py
import pytest

from mechppl.domain import EVAL24
from mechppl.models import INSTANCES, Mechanism, Noise, get_type
from mechppl.models.observation import Gaussian
from mechppl.physics import PhysicsParams, PhysicsWorld, build_mjcf

G = 9.81


def _handle(mech, x):
    """The kinematic handle (2,) of configuration x, in NumPy."""
    name, th = mech.kind.name, np.asarray(mech.theta)
    if name == "latch-2":
        a, b1, b2 = th
        u, v = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        return -(b1 * u + b2 * v) + x[0] * u + x[1] * v
    if name == "latch-1":
        return nk.l1_handle(th[None], np.asarray(x)[None])[0]
    if name == "revolute":
        return nk.rev_handle(th[None], np.asarray(x)[None])[0]
    return np.asarray(mech.handle(x), float)


def _kinematic_path(mech, targets):
    x = np.asarray(mech.start(), float)
    out = []
    for t in targets:
        x = nk.reference_step(mech.kind.name, mech.theta, x, t)
        out.append(_handle(mech, x))
    return np.array(out)


@pytest.mark.parametrize("name", ["table-3.2/revolute", "table-3.2/latch-1", "table-3.2/latch-2"])
def test_ideal_physics_agrees_with_the_kinematic_model(name):
    """EVAL24, noise-free, near-ideal physics (no friction, stiff gripper) against the NumPy
    kinematics oracle: within a few mm at every step (measured: <= 0.6 mm, docs/physics.md)."""
    mech = INSTANCES[name]
    run = PhysicsWorld(mech, noise=Noise(0.0, 0.0), physics="ideal").run(
        jax.random.PRNGKey(0), EVAL24
    )
    d = np.linalg.norm(run.handles[1:] - _kinematic_path(mech, EVAL24), axis=1)
    assert d.max() < 2e-3 and d.mean() < 1e-3, (d.max(), d.mean())


@pytest.mark.parametrize("physics", ["ideal", "realistic"])
def test_latch_behaviours_of_spec3_in_physics(physics):
    """SPEC §3's latch behaviours with the catch as colliding geometry."""
    none = Noise(0.0, 0.0)
    l1 = PhysicsWorld(INSTANCES["table-3.2/latch-1"], noise=none, physics=physics)
    x, h = l1.push(l1.start(), (0.12, -0.12))
    assert np.hypot(*h) < 3e-3  # blocked by the catch
    x, h = l1.push(l1.start(), (-0.12, 0.0))  # retract along the arm by r... beyond d
    assert h[0] < -0.04 - 0.02 and abs(h[1]) < 3e-3
    x, h = l1.push(x, (0.12, -0.12))  # now it swings out
    assert np.hypot(h[0] + 0.1, h[1]) > 0.05

    l2 = PhysicsWorld(INSTANCES["table-3.2/latch-2"], noise=none, physics=physics)
    run = l2.run(jax.random.PRNGKey(0), [(0.12, -0.12), (0.12, 0.12), (-0.12, 0.12)])
    np.testing.assert_allclose(run.handles[1], [0.12, -0.10], atol=6e-3)
    np.testing.assert_allclose(run.handles[2], [0.12, 0.0], atol=6e-3)
    np.testing.assert_allclose(run.handles[3], [0.02, 0.0], atol=3e-3)  # the outer wall


def test_friction_and_compliance_against_closed_forms():
    """A puck on the table stops short of the gripper's target by μ m g / k (Coulomb
    friction against the gripper's spring); joint dry friction f by about f / k (MuJoCo's
    friction is regularised and creeps, measured ~80 %)."""
    free = INSTANCES["table-3.2/free"]
    p = PhysicsParams(table_friction=0.3, gripper_stiffness=300.0)
    x, h = PhysicsWorld(free, noise=Noise(0, 0), physics=p).push(np.zeros(2), (0.1, 0.0))
    short = 0.1 - h[0]
    assert short == pytest.approx(0.3 * p.handle_mass * G / 300.0, rel=0.15)
    assert abs(h[1]) < 1e-5
    p = PhysicsParams(joint_friction=1.0, gripper_stiffness=300.0)
    pri = INSTANCES["table-3.2/prismatic"]  # axis pi/4 through the origin
    x, h = PhysicsWorld(pri, noise=Noise(0, 0), physics=p).push(np.zeros(1), (0.1, 0.1))
    short = np.hypot(0.1, 0.1) - x[0]
    assert 0.5 * 1.0 / 300.0 < short < 1.1 * 1.0 / 300.0


def test_a_blocked_handle_leaves_the_gripper_pressing():
    """The fixed handle does not move; the gripper goes to the target (not teleporting the
    handle) and the force limit keeps the pin on its stop."""
    w = PhysicsWorld(INSTANCES["table-3.2/latch-1"], noise=Noise(0, 0))
    x, h, tr = w.push(w.start(), (0.12, -0.12), trace=True)
    np.testing.assert_allclose(tr["gripper"][-1], [0.12, -0.12], atol=1e-9)
    assert np.abs(tr["handle"]).max() < 3e-3 and tr["speed"] < 1e-3
    assert np.hypot(*h) < 3e-3 and abs(x[1] - w.start()[1]) < 1e-3


def test_world_interface_noise_and_errors():
    mech = INSTANCES["table-3.2/prismatic"]
    w = PhysicsWorld(mech, noise=Noise(0.0, 0.01))
    key = jax.random.PRNGKey(3)
    x1, o1 = w.step(key, w.start(), (0.1, 0.1))
    x2, o2 = w.step(key, w.start(), (0.1, 0.1))
    np.testing.assert_array_equal(o1, o2)  # a function of its arguments
    assert x1.shape == (1,) and o1.shape == (2,)
    # the observation is the package's Gaussian model about the physical handle
    h = x1[0] * np.array([np.cos(mech.theta[0]), np.sin(mech.theta[0])])
    k_obs = jax.random.split(key)[1]
    expect = np.asarray(Gaussian(0.01).sample(k_obs, jax.numpy.asarray(h, "float32")))
    np.testing.assert_allclose(o1, expect, atol=1e-6)
    run = w.run(key, EVAL24[:4])
    assert run.observations.shape == (4, 2) and run.configs.shape == (5, 1)
    assert 0.001 < np.abs(run.observations - run.handles[1:]).mean() < 0.03
    with pytest.raises(ValueError, match="x must have shape"):
        w.step(key, np.zeros(2), (0.1, 0.1))
    with pytest.raises(ValueError, match="NaN"):
        w.step(key, np.zeros(1), (np.nan, 0.1))
    with pytest.raises(ValueError, match="gripper_stiffness"):
        PhysicsParams(gripper_stiffness=-1.0)
    with pytest.raises(ValueError, match="unknown physics"):
        PhysicsWorld(mech, physics="sticky")
    from mechppl.models.custom import custom_type

    drawer = custom_type(
        "physics-test-drawer",
        config_names=("s",),
        start=lambda th: jax.numpy.zeros((1,)),
        handle=lambda th, x: jax.numpy.stack([x[0], 0.0 * x[0]]),
        substep=lambda th, x, t, d: x,
    )
    with pytest.raises(ValueError, match="no physics model"):
        build_mjcf(Mechanism(drawer, ()), PhysicsParams())
    assert get_type("latch-2").name == "latch-2"
