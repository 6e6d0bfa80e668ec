"""The door and the drawer with dry joint friction (``mechppl/models/friction.py``; issue
#24 item 1).

References: the plain types (no friction), and an independent quasi-static simulation in
float64 NumPy/SciPy — the gripper walked from the handle to the target in the controller's
sub-steps, the handle sliding at each to where the capped pull falls to F_c (``brentq``)
or sticking — whose end the closed form claims. (MuJoCo's ``frictionloss`` is not a
reference here: it is a soft constraint that creeps under a sustained load below F_c,
docs/physics_types.md.)
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from mechppl.models import PRISMATIC, REVOLUTE
from mechppl.models.base import DEFAULT_CONTROLLER
from mechppl.models.friction import PRISMATIC_FRICTION, REVOLUTE_FRICTION

N = 48
KG, FCAP = 2000.0, 20.0  # the types' default gripper [N/m], [N]
DELTA, SUBSTEPS = DEFAULT_CONTROLLER.delta, DEFAULT_CONTROLLER.substeps


@partial(jax.jit, static_argnums=0)
def _pushes(kind, theta, targets):
    """Three pushes per row (targets (N, 3, 2)) from the start: configurations (N, 3, 1)
    and handles (N, 3, 2)."""

    def one(th, tg):
        def body(x, q):
            x = kind.step(th, x, q)
            return x, (x, kind.handle(th, x))

        return jax.lax.scan(body, kind.start(th), tg)[1]

    return jax.vmap(one)(theta, targets)


def _targets(seed):
    return np.random.default_rng(seed).uniform(-0.15, 0.15, (N, 3, 2)).astype(np.float32)


def _with_friction(plain_theta, fc):
    return jnp.concatenate([plain_theta, jnp.full((plain_theta.shape[0], 1), fc)], 1)


def test_no_friction_is_the_plain_type():
    tg = _targets(1)
    phi = jnp.asarray(PRISMATIC.default_prior().sample(jax.random.key(2), (N,)), jnp.float32)
    _, h = _pushes(PRISMATIC_FRICTION, _with_friction(phi, 0.0), tg)
    err = np.abs(
        np.asarray(h)
        - np.asarray(
            jax.vmap(jax.vmap(PRISMATIC.handle, (None, 0)))(phi, _pushes(PRISMATIC, phi, tg)[0])
        )
    )
    assert err.max() < 1e-6, err.max()
    th = jnp.asarray(REVOLUTE.default_prior().sample(jax.random.key(3), (N,)), jnp.float32)
    _, h = _pushes(REVOLUTE_FRICTION, _with_friction(th, 0.0), tg)
    x_plain, _ = _pushes(REVOLUTE, th, tg)
    h_plain = jax.vmap(jax.vmap(REVOLUTE.handle, (None, 0)))(th, x_plain)
    assert np.abs(np.asarray(h) - np.asarray(h_plain)).max() < 2e-6


def _pull(q, h, t):
    d = q - h
    L = math.hypot(*d)
    return min(KG * L, FCAP) * (d @ t) / max(L, 1e-30)


def _quasi_static(geom, s0, q, fc):
    """The handle's rest after the gripper walks from h(s₀) to q in sub-steps, the handle
    sliding at each to where the pull is F_c (or sticking); ``geom(s) -> (h, t̂)``."""
    s = s0
    g0 = geom(s0)[0]
    dist = math.hypot(*(q - g0))
    for k in range(1, SUBSTEPS + 1):
        g = g0 + (q - g0) * (min(k * DELTA, dist) / dist if dist > 0 else 0.0)
        p = _pull(g, *geom(s))
        if abs(p) <= fc:
            continue
        sgn = math.copysign(1.0, p)

        def f(u, g=g, sgn=sgn):
            return _pull(g, *geom(u)) - sgn * fc

        hi = s + sgn * 0.01
        while f(hi) * sgn > 0:  # the pull still exceeds F_c: look farther
            hi += sgn * 0.01
        s = brentq(f, s, hi, xtol=1e-13)
    return s


def test_the_closed_form_is_the_quasi_static_walk_with_stiction():
    for kind in (PRISMATIC_FRICTION, REVOLUTE_FRICTION):
        th = np.asarray(kind.default_prior().sample(jax.random.key(5), (N,)), float)
        tg = _targets(6)
        x, _ = _pushes(kind, jnp.asarray(th, jnp.float32), tg)
        ref, stuck = [], 0
        for t, q3 in zip(th, tg.astype(float), strict=True):
            if kind is PRISMATIC_FRICTION:
                u = np.array([math.cos(t[0]), math.sin(t[0])])

                def geom(b, u=u):
                    return b * u, u
            else:
                r, a0 = t[0], t[1]
                p = -r * np.array([math.cos(a0), math.sin(a0)])

                def geom(d, r=r, a0=a0, p=p):
                    a = a0 + d
                    return p + r * np.array([math.cos(a), math.sin(a)]), np.array(
                        [-math.sin(a), math.cos(a)]
                    )

            s, row = 0.0, []
            for q in q3:
                s_new = _quasi_static(geom, s, q, t[-1])
                stuck += s_new == s
                s = s_new
                row.append(s)
            ref.append(row)
        err = np.abs(np.asarray(x, float)[:, :, 0] - np.array(ref))
        scale = 1.0 if kind is PRISMATIC_FRICTION else 1.0 / th[:, :1]  # radians → metres
        assert (err / scale).max() < 2e-5, (kind.name, (err / scale).max())
        assert stuck >= 1  # some pushes were too weak to move the handle (stiction)


def test_the_dead_band_is_friction_over_the_gripper_stiffness():
    """A drawer along x pulled to 0.1 m stops F_c / k_g short of it; pushed back by less
    than that, it does not move."""
    th = jnp.array([0.0, 8.0])
    x = PRISMATIC_FRICTION.step(th, jnp.zeros(1), jnp.array([0.1, 0.0]))
    assert abs(float(x[0]) - (0.1 - 8.0 / KG)) < 1e-7
    x2 = PRISMATIC_FRICTION.step(th, x, jnp.array([float(x[0]) - 0.003, 0.0]))
    assert float(x2[0]) == float(x[0])  # a 6 N pull against 8 N of friction: stuck
