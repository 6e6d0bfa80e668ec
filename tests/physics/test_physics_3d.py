"""The physics world in three dimensions (``mechppl/physics/spatial.py``; docs/spatial.md
"Physics in 3-D", issue #23 item 5): a hinge about any axis, a slide along any direction,
a free ball and a fixed pin, pushed by the compliant gripper in 3-D.

References: the spatial types' kinematics (without gravity the physics must reproduce
them: the builders' pivot, axis, direction and joint zero), the free ball's sag m g / k_g
under gravity (closed form), and the evidence of the 3-D bank on physics data.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")

from mechppl.inference.smc import ParticleBank  # noqa: E402
from mechppl.models import Mechanism, Noise  # noqa: E402
from mechppl.models.spatial import (  # noqa: E402
    FIXED_3D,
    FREE_3D,
    PRISMATIC_3D,
    REVOLUTE_3D,
    SPATIAL_TYPES,
)
from mechppl.physics import PhysicsParams, PhysicsWorld  # noqa: E402

LID = Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0, 0.3, 0), axis=(1, 0, 0)))
DOOR = Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0.2, 0.1, 0.1), axis=(-0.5, 1, 0)))
DRAWER = Mechanism(PRISMATIC_3D, PRISMATIC_3D.from_explicit(direction=(1, 1, 0.3)))
BALL, PIN = Mechanism(FREE_3D, np.zeros(0)), Mechanism(FIXED_3D, np.zeros(0))
#: 12 targets (T, 3) [m] in the box [−0.15, 0.15]³ (fixed seed)
TARGETS = np.random.default_rng(3).uniform(-0.15, 0.15, (12, 3))


def _gaps(mech, gravity, n=6):
    """|physics − kinematics| [m] over n pushes from the same configurations."""
    kind, th = mech.kind, jnp.asarray(mech.theta, jnp.float32)
    world = PhysicsWorld(mech, noise=Noise(0.0, 0.0), physics=PhysicsParams(gravity=gravity))
    step = jax.jit(lambda x, q: kind.handle(th, kind.step(th, x, q)))
    x, out = world.start(), []
    for i, q in enumerate(TARGETS[:n]):
        want = np.asarray(step(jnp.asarray(x, jnp.float32), jnp.asarray(q, jnp.float32)))
        x, obs = world.step(jax.random.key(i), x, q)
        out.append(float(np.linalg.norm(obs - want)))
    return np.array(out)


@pytest.mark.parametrize("mech", [LID, DOOR, DRAWER, BALL, PIN], ids=lambda m: m.describe()[:30])
def test_without_gravity_the_physics_is_the_kinematics(mech):
    assert _gaps(mech, 0.0).max() < 1e-4  # measured ≤ 3.3e-6 m


def test_gravity_sags_the_ball_by_its_weight_over_the_gripper_and_pulls_the_lid():
    p = PhysicsParams()
    sag = p.handle_mass * p.gravity / p.gripper_stiffness  # 2.4525 mm
    np.testing.assert_allclose(_gaps(BALL, p.gravity, n=3), sag, atol=5e-5)
    # a horizontal hinge: the capped gripper (20 N) against the handle's and link's weight
    # leaves the lid cm from the kinematic rest (measured up to 6.2 cm over 6 pushes)
    assert _gaps(LID, p.gravity).max() > 0.01


# slow: an evidence reproduction at fixed seeds (a bank's compile):
# `pytest -m slow tests/physics/test_physics_3d.py`
@pytest.mark.slow
def test_the_bank_names_a_lid_in_the_physics_world_with_gravity():
    """The lid under gravity, 12 pushes observed with σ 0.01 m: the bootstrap bank over the
    four spatial types at 2,000 per type (σ_trans 0.02 m) names revolute-3d (measured
    P = 1.0000, log Ẑ −291.9 / −54.1 / 88.6 / 63.0 for free / fixed / revolute / prismatic;
    without gravity 94.3 for revolute-3d: gravity costs 6 nats of fit, not the verdict)."""
    world = PhysicsWorld(LID, noise=Noise(0.0, 0.01), physics="ideal")
    run = world.run(jax.random.key(1), TARGETS, check_workspace=False)
    bank = ParticleBank(types=SPATIAL_TYPES, n_particles=2000, noise=Noise(0.02, 0.01))
    state, _ = bank.run(jax.random.key(2), TARGETS, run.observations)
    p = np.asarray(bank.posterior(state), float)
    assert p[2] > 0.99, p
    assert run.observations.shape == (12, 3)


def _latch_in_plane(name):
    """Table 3.2's latch lifted into the plane of normal (0.3, −0.5, 0.8) (tilt 37°)."""
    from mechppl.models import INSTANCES, get_type
    from mechppl.models.sphere import angles_from_axis

    kind, planar = get_type(f"{name}-3d"), INSTANCES[f"table-3.2/{name}"]
    n = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    tilt, az = (float(v) for v in angles_from_axis(jnp.asarray(n)))
    return Mechanism(kind, (tilt, az, *planar.theta))


@pytest.mark.parametrize("name", ["latch-1", "latch-2"])
def test_a_latch_in_a_tilted_plane_follows_its_kinematics(name):
    """The latches' physics in 3-D (``physics/spatial.py``: the planar latch's MJCF — arm,
    slider, ranges, the catch's walls — in the plane's frame): EVAL24 lifted into the
    plane with 3 cm off it, no gravity, noise-free, against the 3-D type's kinematics (the
    target projected into the plane): within the planar world's own agreement (≤ 2 mm,
    mean ≤ 1 mm; measured 0.6 / 0.1–0.2 mm); the grasp turns as ``kind.orientation`` says
    (latch-1's arm; latch-2's slides do not turn it), within 0.5°."""
    from mechppl.domain import EVAL24
    from mechppl.models.pose import Pose
    from mechppl.models.rotation import quat_to_matrix

    m = _latch_in_plane(name)
    kind, th = m.kind, jnp.asarray(m.theta, jnp.float32)
    R = np.asarray(kind.plane(th), float)
    tg = EVAL24 @ R[:, :2].T + 0.03 * R[:, 2]
    world = PhysicsWorld(
        m,
        noise=Noise(0.0, 1e-6),
        physics=PhysicsParams(gravity=0.0),
        observation=Pose(1e-6, sigma_deg=1e-3),
    )
    run = world.run(jax.random.key(0), tg)
    step = jax.jit(lambda x, q: kind.step(th, x, q))
    x, kin, turn = kind.start(th), [], []
    for t in range(len(tg)):
        x = step(x, jnp.asarray(tg[t], jnp.float32))
        kin.append(np.asarray(kind.handle(th, x)))
        Rk = np.asarray(kind.orientation(th, x), float)
        Ro = np.asarray(quat_to_matrix(jnp.asarray(run.observations[t, -4:])), float)
        turn.append(np.degrees(np.arccos(np.clip((np.trace(Rk.T @ Ro) - 1) / 2, -1, 1))))
    d = np.linalg.norm(run.handles[1:] - np.array(kin), axis=1)
    assert d.max() < 2e-3 and d.mean() < 1e-3, (d.max(), d.mean())
    assert max(turn) < 0.5, max(turn)
