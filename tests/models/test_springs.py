"""The door and the drawer with return springs (``mechppl/models/springs.py``; issue #24
item 1).

References: MuJoCo (the physics world's joint springs and its force-capped compliant
gripper settle where the kinematic equilibrium says, to 1e-8 m in the ideal preset), the
plain types (a vanishing spring), bisection's own residual, and evidence at fixed seeds.
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.inference.smc import ParticleBank
from mechppl.models import PRISMATIC, REVOLUTE, Mechanism, Noise
from mechppl.models.springs import PRISMATIC_SPRING, REVOLUTE_SPRING

N = 64


@partial(jax.jit, static_argnums=0)
def _pushes(kind, theta, targets):
    """Two pushes per row (targets (N, 2, 2)) from the start: handles (N, 2, 2)."""

    def one(th, tg):
        def body(x, q):
            x = kind.step(th, x, q)
            return x, kind.handle(th, x)

        return jax.lax.scan(body, kind.start(th), tg)[1]

    return jax.vmap(one)(theta, targets)


def _targets(seed, n=N):
    return np.random.default_rng(seed).uniform(-0.15, 0.15, (n, 2, 2)).astype(np.float32)


def test_a_vanishing_spring_is_the_plain_type():
    tg = _targets(1)
    phi = jnp.asarray(PRISMATIC.default_prior().sample(jax.random.key(2), (N,)), jnp.float32)
    weak = jnp.concatenate([phi, jnp.full((N, 1), math.log(1e-6))], 1)
    err = np.abs(np.asarray(_pushes(PRISMATIC_SPRING, weak, tg) - _pushes(PRISMATIC, phi, tg)))
    assert err.max() < 1e-6, err.max()
    th = jnp.asarray(REVOLUTE.default_prior().sample(jax.random.key(3), (N,)), jnp.float32)
    weak = jnp.concatenate([th, jnp.full((N, 1), math.log(1e-6))], 1)
    err = np.abs(np.asarray(_pushes(REVOLUTE_SPRING, weak, tg) - _pushes(REVOLUTE, th, tg)))
    assert err.max() < 2e-6, err.max()


@pytest.mark.parametrize("kind", [PRISMATIC_SPRING, REVOLUTE_SPRING], ids=lambda k: k.name)
def test_the_equilibrium_balances_the_gripper_against_the_spring(kind):
    """At the step's end (within reach) the gripper's capped pull along the joint equals
    the spring's force k_s s, to float32 rounding; strong springs hold the handle near
    the start, weak ones let it follow."""
    th = jnp.asarray(kind.default_prior().sample(jax.random.key(4), (N,)), jnp.float32)
    tg = jnp.asarray(_targets(5)[:, 0])

    @jax.jit
    def residual(th, q):
        def one(t, qq):
            x = kind.step(t, kind.start(t), qq)
            h = kind.handle(t, x)
            if kind is PRISMATIC_SPRING:
                t_hat, s = kind.axis(t), x[0]
            else:
                t_hat, s = kind.at(t, x[0])[1], t[0] * x[0]
            return kind._pull(qq, h, t_hat) - kind.stiffness(t) * s, kind.stiffness(t) * s

        return jax.vmap(one)(th, q)

    res, spring = (np.asarray(a) for a in residual(th, tg))
    assert np.all(np.abs(res) <= 1e-4 * np.maximum(np.abs(spring), 1.0)), np.abs(res).max()
    assert np.max(np.abs(spring)) > 5.0  # real forces [N], not a trivial zero


@pytest.mark.parametrize(
    ("kind", "theta"),
    [(PRISMATIC_SPRING, (0.3, math.log(300.0))), (REVOLUTE_SPRING, (0.3, -1.0, math.log(300.0)))],
    ids=["drawer-300N/m", "door-300N/m"],
)
def test_the_physics_world_settles_where_the_kinematic_equilibrium_says(kind, theta):
    """Eight pushes in MuJoCo (ideal preset: gripper 2000 N/m capped at 20 N, the joint's
    spring): the settled handle against the kinematic step from the same configuration
    (measured: ≤ 4e-8 m)."""
    pytest.importorskip("mujoco")
    from mechppl.physics import PhysicsWorld

    th = np.asarray(theta)
    world = PhysicsWorld(Mechanism(kind, th), noise=Noise(0.0, 0.0), physics="ideal")
    x = world.start()
    rng = np.random.default_rng(0)
    moved = 0.0
    step = jax.jit(lambda x, q: kind.handle(th, kind.step(th, x, q)))
    for i in range(8):
        q = rng.uniform(-0.15, 0.15, 2)
        want = np.asarray(step(jnp.asarray(x, jnp.float32), jnp.asarray(q, jnp.float32)))
        x, obs = world.step(jax.random.key(i), x, q)
        assert np.linalg.norm(np.asarray(obs) - want) < 1e-4, (obs, want)
        moved = max(moved, float(np.linalg.norm(obs)))
    assert moved > 0.04  # the spring let the handle move, and held it short of the target


NOISE = Noise(0.02, 0.01)
#: eight pushes across the workspace (T = 8) [m]
TARGETS = np.array(
    [
        (0.12, 0.0),
        (0.0, 0.12),
        (-0.12, 0.0),
        (0.0, -0.12),
        (0.12, 0.12),
        (-0.12, 0.12),
        (-0.12, -0.12),
        (0.12, -0.12),
    ]
)


# slow: an evidence reproduction at fixed seeds (a bank's compile):
# `pytest -m slow tests/models/test_springs.py`
@pytest.mark.slow
def test_the_bank_names_a_door_with_a_closing_spring():
    """A door with a 300 N/m closing spring in the ideal physics world, observed with
    σ 0.01 m: the bank over {revolute, prismatic, revolute-spring, prismatic-spring}
    rules out both plain types and leads with revolute-spring (fixed seeds; measured
    P 1e-35 / 2e-17 / 0.77 / 0.23, log Ẑ −35.8 / 6.2 / 44.5 / 43.3 — a stiff spring holds
    the handle within a few cm of the start, where a short arc and a short line differ
    by little)."""
    pytest.importorskip("mujoco")
    from mechppl.physics import PhysicsWorld

    th = REVOLUTE_SPRING.from_explicit((0.0, 0.3), 300.0)
    world = PhysicsWorld(Mechanism(REVOLUTE_SPRING, th), noise=Noise(0.0, 0.01), physics="ideal")
    obs = world.run(jax.random.key(9), TARGETS).observations
    bank = ParticleBank(
        types=(REVOLUTE, PRISMATIC, REVOLUTE_SPRING, PRISMATIC_SPRING),
        n_particles=2000,
        noise=NOISE,
    )
    state, _ = bank.run(jax.random.key(10), TARGETS, obs)
    p = np.asarray(bank.posterior(state), float)
    assert p[2] + p[3] > 1 - 1e-9 and p[2] > 0.6, p


def test_a_spring_that_swings_the_door_back_past_its_start():
    """A door opened to δ = 1.5 rad (r 0.5 m, k_s 10 N/m), pushed toward a target behind its
    pivot (0.05 m away, at −3.0 rad): the short way to the target's angle is 3.28 rad, away
    from the start, but the spring wins at δ and swings the door back; it rests where the
    net force first vanishes going down from δ (an independent NumPy scan: −0.080 rad).
    A bracket from the start to the plain goal had missed it (found in review)."""
    th = np.array([0.5, 0.0, math.log(10.0)])
    p = -0.5 * np.array([1.0, 0.0])
    q = p + 0.05 * np.array([math.cos(-3.0), math.sin(-3.0)])

    def g(d):  # float64: the gripper's capped pull along the leaf minus the spring
        h = p + 0.5 * np.array([math.cos(d), math.sin(d)])
        t = np.array([-math.sin(d), math.cos(d)])
        L = np.linalg.norm(q - h)
        return min(2000.0 * L, 20.0) * ((q - h) @ t) / L - 10.0 * 0.5 * d

    ds = np.linspace(1.5, -math.pi, 200_001)
    vals = np.array([g(d) for d in ds[::100]])  # coarse, then refine
    i = int(np.argmax(np.sign(vals) != np.sign(vals[0])))
    fine = ds[max(0, (i - 1) * 100) : i * 100 + 1]
    fv = np.array([g(d) for d in fine])
    want = fine[int(np.argmax(np.sign(fv) != np.sign(fv[0])))]
    assert -0.09 < want < -0.07
    got = float(REVOLUTE_SPRING.equilibrium(jnp.asarray(th), jnp.array([1.5]), jnp.asarray(q)))
    assert abs(got - want) < 1e-4, (got, want)
    x1 = REVOLUTE_SPRING.step(jnp.asarray(th), jnp.array([1.5]), jnp.asarray(q))
    assert float(x1[0]) == pytest.approx(0.5, abs=1e-6)  # one push turns at most reach / r
