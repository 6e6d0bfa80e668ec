"""Dry joint friction: the door and the drawer with a dead band, ``revolute-friction`` and
``prismatic-friction`` (issue #24 item 1; ``docs/physics_types.md``).

A stiff hinge or a sticky drawer moves only while the gripper's pull along the joint
exceeds the joint's Coulomb friction F_c [N] (as a force at the handle; a hinge's friction
torque is F_c r). With the gripper of :mod:`mechppl.models.springs` (stiffness k_g, force
cap F) held at the target q, the handle at rest at s₀ either stays — the pull
p(s₀) = min(k_g L, F) (q − h)·t̂ / L is at most F_c: stiction — or moves toward the plain
type's goal and stops where the pull has fallen to F_c, short of the goal by the dead band
(F_c / k_g when the gripper's force is not capped). The stop is the root of p(s) − F_c
between s₀ and the goal (bisection), reached by at most the reach. F_c = 0 is the plain
type.

* ``prismatic-friction`` — θ = (φ [rad], F_c [N]), configuration β [m], φ modulo π.
* ``revolute-friction`` — θ = (r [m], α₀ [rad], F_c [N]), configuration δ [rad] from the
  start.

F_c ~ U(0, 10) N: up to half the ideal gripper's force cap; with its 2000 N/m a 10 N
friction leaves a 5 mm dead band — below the thesis's 1 cm observation noise, so position
alone sees friction only over many pushes (force observations are the sensor for it).

Importing this module registers the two types; the physics world builds them with
MuJoCo's joint ``frictionloss`` (``mechppl/physics/mjcf.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from mechppl.models.base import DEFAULT_CONTROLLER, Controller, toward, wrap_angle
from mechppl.models.registry import register_type
from mechppl.models.springs import PrismaticSpring, RevoluteSpring, _root

#: the friction prior's upper bound [N]
F_MAX = 10.0


class _Friction:
    def stiffness(self, theta):
        """No spring: the last parameter is the friction force (not a log stiffness)."""
        raise AttributeError(f"{self.name} has no spring; its last parameter is F_c [N]")

    def friction(self, theta):
        """F_c [N] of θ."""
        return theta[-1]

    def _check_f(self, arr):
        f = float(arr[-1])
        if not (math.isfinite(f) and f >= 0):
            raise ValueError(f"{self.name}: friction must be a finite force ≥ 0 N; got {f}")

    def _stop(self, s0, pull, goal, fc):
        """Where a handle at rest at ``s0`` stops: s₀ if the pull there is at most F_c,
        else the root of pull(s) − F_c·sign between s₀ and ``goal``."""
        p0 = pull(s0)
        moves = jnp.abs(p0) > fc
        sgn = jnp.sign(p0)
        root = _root(lambda s: pull(s) - sgn * fc, s0, goal)
        return jnp.where(moves, root, s0)


@dataclass(frozen=True)
class PrismaticFriction(_Friction, PrismaticSpring):
    """A drawer with dry friction (module docstring): θ = (φ, F_c), configuration β."""

    name: str = field(default="prismatic-friction", init=False)
    param_names: tuple[str, ...] = field(default=("phi", "friction"), init=False)
    param_units: tuple[str, ...] = field(default=("rad", "N"), init=False)

    def equilibrium(self, theta, x, target):
        """The handle's rest β* [m] from β = x[0] under the gripper held at ``target``."""
        u = self.axis(theta)
        goal = jnp.dot(u, target)
        return self._stop(x[0], lambda b: self._pull(target, b * u, u), goal, theta[1])

    def _move(self, theta, x, target, travel):
        return toward(x, self.equilibrium(theta, x, target), travel)

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self._move(theta, x, target, controller.reach)

    def substep(self, theta, x, target, delta):
        return self._move(theta, x, target, delta)

    def default_prior(self):
        """φ ~ U(0, π), F_c ~ U(0, 10) N."""
        return dist.Uniform(jnp.array([0.0, 0.0]), jnp.array([jnp.pi, F_MAX])).to_event(1)

    def validate(self, theta):
        arr = super(PrismaticSpring, self).validate(theta)
        self._check_f(arr)
        return arr

    def from_explicit(self, angle, friction) -> np.ndarray:
        """θ from the axis angle [rad] and the friction force F_c [N] (≥ 0)."""
        return self.validate([float(angle) % math.pi, float(friction)])

    def explicit(self, theta):
        return {"angle": float(theta[0]), "friction": float(theta[1])}


@dataclass(frozen=True)
class RevoluteFriction(_Friction, RevoluteSpring):
    """A door with dry friction (module docstring): θ = (r, α₀, F_c), configuration δ."""

    name: str = field(default="revolute-friction", init=False)
    param_names: tuple[str, ...] = field(default=("r", "alpha0", "friction"), init=False)
    param_units: tuple[str, ...] = field(default=("m", "rad", "N"), init=False)

    def equilibrium(self, theta, x, target):
        """The door's rest δ* [rad] from δ = x[0], on the short way toward the target's
        angle, under the gripper held at ``target``."""
        v = target - self.pivot(theta)
        goal = x[0] + wrap_angle(jnp.arctan2(v[1], v[0]) - theta[1] - x[0])

        def pull(d):
            h, t_hat = self.at(theta, d)
            return self._pull(target, h, t_hat)

        return self._stop(x[0], pull, goal, theta[2])

    def default_prior(self):
        """r ~ U(r_min, r_max), α₀ ~ U(−π, π), F_c ~ U(0, 10) N."""
        return dist.Uniform(
            jnp.array([self.r_min, -jnp.pi, 0.0]), jnp.array([self.r_max, jnp.pi, F_MAX])
        ).to_event(1)

    def validate(self, theta):
        arr = super(RevoluteSpring, self).validate(theta)
        self.check_radius(arr)
        self._check_f(arr)
        return arr

    def from_explicit(self, pivot, friction) -> np.ndarray:
        """θ from a pivot (2,) [m] (the radius is its distance from the origin) and the
        friction force at the handle F_c [N] (≥ 0)."""
        r, a0 = self.pivot_theta(pivot)
        return self.validate([r, a0, float(friction)])

    def explicit(self, theta):
        return {**self.explicit_pivot(theta), "friction": float(theta[2])}


PRISMATIC_FRICTION = register_type(PrismaticFriction())
REVOLUTE_FRICTION = register_type(RevoluteFriction())

#: The kinematic types with dry joint friction.
FRICTION_TYPES = (REVOLUTE_FRICTION, PRISMATIC_FRICTION)
