"""Return springs: the door and the drawer pulled back toward their start,
``revolute-spring`` and ``prismatic-spring`` (issue #24 item 1; ``docs/physics_types.md``).

A cabinet door with a closing spring, a drawer with a return spring: the handle does not
stay where the gripper left it, it settles where the gripper's pull balances the spring.
Each is a type of its own; the plain types are the limit of a vanishing spring.

**The gripper.** The compliant gripper is a spring of stiffness k_g [N/m] between its
position and the handle, its force capped at F [N] (``gripper_stiffness``,
``force_limit``: the physics world's ideal preset, 2000 N/m and 20 N, by default; a robot
with another gripper builds the types with its own). At the end of a push the gripper
holds at the target q, and the handle comes to rest where, along the joint, the
gripper's force balances the spring's:

    f_t(h) = min(k_g L, F) · (q − h)·t̂ / L = k_s s,     L = ‖q − h‖,

with t̂ the joint's direction at h, s the handle's travel from the spring's rest (the
start) and k_s [N/m] the spring's stiffness felt at the handle (a door's torsional spring
is k_s r² [N m/rad]). The left side falls from the plain step's pull to zero at the plain
type's goal (the target's projection on the line, its angle about the pivot), the right
side grows from zero, so a root lies between the start and that goal. The door starts
from its current angle δ the way the net force there points; along that way the plain
goal, the spring's rest and ±1.01 F / (k_s r) (where the spring beats any capped pull) are
breakpoints, and the first at which the net force has flipped sign closes the bracket,
the one before it opening it. Bisection finds the root (``_ROOT_STEPS`` halvings, far
below float32's resolution; where the net force flips twice between two breakpoints it
returns one of the roots), and the handle moves toward it by at most the reach, as the
plain step does. With k_s → 0 the root is
the plain goal and the step the plain type's.

* ``prismatic-spring`` — θ = (φ [rad], ln k_s [ln(N/m)]); configuration β [m];
  h = β (cos φ, sin φ); φ modulo π (the spring is symmetric about the start).
* ``revolute-spring`` — θ = (r [m], α₀ [rad], ln k_s); configuration δ [rad] from the
  start (not wrapped: the spring holds the door within a turn of it),
  h = p + r(cos(α₀ + δ), sin(α₀ + δ)), p = −r(cos α₀, sin α₀).

ln k_s ~ U(ln 1, ln 3000): from a spring the gripper barely feels (1 N/m moves a 0.15 m
pull by 0.1 mm) to one that holds the handle within F / k_s = 7 mm of its rest.

Importing this module registers the two types (``models.registry`` resolves their names on
first use); the physics world builds them with MuJoCo's joint stiffness
(``mechppl/physics/mjcf.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    MechanismType,
    toward,
    wrap_angle,
)
from mechppl.models.one_joint import Door, Drawer
from mechppl.models.registry import register_type

#: bisection halvings of the equilibrium's bracket (2⁻⁴⁰ of a ≤ π or ≤ 1 m bracket)
_ROOT_STEPS = 40
#: the stiffness prior's range [N/m]
K_MIN, K_MAX = 1.0, 3000.0


def _root(f, lo, hi, sign_lo=None):
    """A root of ``f`` between ``lo`` and ``hi`` (f(lo), f(hi) of opposite signs or zero),
    by :data:`_ROOT_STEPS` bisections; scalars. ``sign_lo``: f's sign at ``lo`` when it is
    known exactly (a float evaluation there may be noise: at the plain goal f is ±0)."""
    s_lo = jnp.sign(f(lo)) if sign_lo is None else sign_lo

    def body(_, b):
        a, c = b
        m = 0.5 * (a + c)
        same = jnp.sign(f(m)) == s_lo
        return jnp.where(same, m, a), jnp.where(same, c, m)

    a, c = jax.lax.fori_loop(0, _ROOT_STEPS, body, (lo, hi))
    return 0.5 * (a + c)


@dataclass(frozen=True)
class _Spring(MechanismType):
    gripper_stiffness: float = 2000.0
    force_limit: float = 20.0

    def _pull(self, q, h, t_hat):
        """The gripper's force along the unit ``t_hat`` at handle ``h`` (target ``q``) [N]."""
        d = q - h
        L = jnp.sqrt(jnp.sum(d * d))
        mag = jnp.minimum(self.gripper_stiffness * L, self.force_limit)
        return mag * jnp.dot(d, t_hat) / jnp.maximum(L, 1e-30)

    def stiffness(self, theta):
        """k_s [N/m] of θ."""
        return jnp.exp(theta[-1])

    def _check_k(self, arr):
        lk = float(arr[-1])
        if not math.isfinite(lk):
            raise ValueError(f"{self.name}: log_k must be finite; got {lk}")


@dataclass(frozen=True)
class PrismaticSpring(_Spring, Drawer):
    """A drawer with a return spring (module docstring): θ = (φ, ln k_s), configuration β."""

    name: str = field(default="prismatic-spring", init=False)
    param_names: tuple[str, ...] = field(default=("phi", "log_k"), init=False)
    param_units: tuple[str, ...] = field(default=("rad", "ln(N/m)"), init=False)
    param_periods: tuple = field(default=(math.pi, None), init=False)

    def equilibrium(self, theta, target):
        """The handle's rest β* [m] under the gripper held at ``target`` (2,)."""
        u = self.axis(theta)
        k = self.stiffness(theta)
        goal = jnp.dot(u, target)
        return _root(lambda b: self._pull(target, b * u, u) - k * b, jnp.zeros_like(goal), goal)

    def _move(self, theta, x, target, travel):
        return toward(x, self.equilibrium(theta, target), travel)

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self._move(theta, x, target, controller.reach)

    def substep(self, theta, x, target, delta):
        return self._move(theta, x, target, delta)

    def default_prior(self):
        """φ ~ U(0, π), ln k_s ~ U(ln 1, ln 3000)."""
        return dist.Uniform(
            jnp.array([0.0, math.log(K_MIN)]), jnp.array([jnp.pi, math.log(K_MAX)])
        ).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        self._check_k(arr)
        return arr

    def from_explicit(self, angle, stiffness) -> np.ndarray:
        """θ from the axis angle [rad] and the spring's stiffness k_s [N/m] (> 0)."""
        k = float(stiffness)
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"{self.name}: stiffness must be a positive force per metre; got {k}")
        return self.validate([float(angle) % math.pi, math.log(k)])

    def explicit(self, theta):
        return {"angle": float(theta[0]), "stiffness": float(math.exp(theta[1]))}

    def locus(self, theta, n: int = 200) -> np.ndarray:
        return self.line(theta, -0.6, 0.6, n)


@dataclass(frozen=True)
class RevoluteSpring(_Spring, Door):
    """A door with a closing spring (module docstring): θ = (r, α₀, ln k_s), configuration δ."""

    name: str = field(default="revolute-spring", init=False)
    param_names: tuple[str, ...] = field(default=("r", "alpha0", "log_k"), init=False)
    param_units: tuple[str, ...] = field(default=("m", "rad", "ln(N/m)"), init=False)
    param_periods: tuple = field(default=(None, 2 * math.pi, None), init=False)

    def equilibrium(self, theta, x, target):
        """The door's rest δ* [rad] under the gripper held at ``target`` (2,), on the short
        way from δ = x toward the target's angle (the plain door's goal)."""
        r, k = theta[0], self.stiffness(theta)
        v = target - self.pivot(theta)
        goal = x[0] + wrap_angle(jnp.arctan2(v[1], v[0]) - theta[1] - x[0])

        def g(d):
            h, t_hat = self.at(theta, d)
            return self._pull(target, h, t_hat) - k * r * d

        # from x the door moves the way the net force g(x) points. If the plain goal is that
        # way, g changes sign on [x, goal] (g(goal) = −k r goal); else the spring wins and
        # the door swings back: |pull| ≤ F, so g has g(x)'s opposite sign at
        # sign(g(x)) · 1.01 F / (k r), beyond x that way — the bracket ends there
        x0 = x[0]
        gx = g(x0)
        s = jnp.sign(gx)
        far = s * 1.01 * self.force_limit / (k * r)
        # the breakpoints ahead of x (the plain goal, the spring's rest, far), in order: the
        # first where g's sign flips closes the bracket, the last before it opens it, so the
        # root found is the first one along the way unless g flips twice between them
        cands = jnp.stack([goal, jnp.zeros_like(goal), far])
        t = s * (cands - x0)
        # g at the goal is −k r goal exactly (the pull vanishes there: its float value's
        # sign is noise when the spring is weak); at far its sign is −s by construction
        gc = jnp.stack([-k * r * goal, g(jnp.zeros_like(goal)), -s])
        ahead = t > 0
        flips = ahead & (jnp.sign(gc) != s)
        i_hi = jnp.argmin(jnp.where(flips, t, jnp.inf))
        before = ahead & ~flips & (t < t[i_hi])
        i_lo = jnp.argmax(jnp.where(before, t, -jnp.inf))
        lo = jnp.where(jnp.any(before), cands[i_lo], x0)
        return jnp.where(s == 0, x0, _root(g, lo, cands[i_hi], sign_lo=s))

    def _move(self, theta, x, target, travel):
        d = self.equilibrium(theta, x, target)
        lim = travel / theta[0]
        return jnp.reshape(x[0] + jnp.clip(d - x[0], -lim, lim), (1,))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self._move(theta, x, target, controller.reach)

    def substep(self, theta, x, target, delta):
        return self._move(theta, x, target, delta)

    def default_prior(self):
        """r ~ U(r_min, r_max), α₀ ~ U(−π, π), ln k_s ~ U(ln 1, ln 3000)."""
        return dist.Uniform(
            jnp.array([self.r_min, -jnp.pi, math.log(K_MIN)]),
            jnp.array([self.r_max, jnp.pi, math.log(K_MAX)]),
        ).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        self.check_radius(arr)
        self._check_k(arr)
        return arr

    def from_explicit(self, pivot, stiffness) -> np.ndarray:
        """θ from a pivot (2,) [m] (the radius is its distance from the origin) and the
        spring's stiffness at the handle k_s [N/m] (> 0)."""
        r, a0 = self.pivot_theta(pivot)
        k = float(stiffness)
        if not (math.isfinite(k) and k > 0):
            raise ValueError(f"{self.name}: stiffness must be a positive force per metre; got {k}")
        return self.validate([r, a0, math.log(k)])

    def explicit(self, theta):
        return {**self.explicit_pivot(theta), "stiffness": float(math.exp(theta[2]))}

    def locus(self, theta, n: int = 200) -> np.ndarray:
        return self.circle(theta, np.linspace(-np.pi, np.pi, n))


PRISMATIC_SPRING = register_type(PrismaticSpring())
REVOLUTE_SPRING = register_type(RevoluteSpring())

#: The kinematic types with return springs.
SPRING_TYPES: tuple[MechanismType, ...] = (REVOLUTE_SPRING, PRISMATIC_SPRING)
