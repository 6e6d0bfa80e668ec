"""Range limits: the door and the drawer with end stops, ``revolute-stops`` and
``prismatic-stops`` (issue #24 item 1; ``docs/physics_types.md``).

A real hinge opens through a limited angle and a drawer runs between its closed and its
open stop. Each is a type of its own, compared with the plain types by evidence: the plain
``revolute`` and ``prismatic`` are the special cases of stops beyond any push's reach
(they keep their own numbers; nothing here changes them).

* ``prismatic-stops`` — θ = (φ [rad], β_min [m], β_max [m]), β_min ≤ 0 ≤ β_max: the
  handle h = β (cos φ, sin φ) with β ∈ [β_min, β_max] (the start β = 0 inside, as
  anchoring asks). φ ∈ [0, π): with stops a direction and its opposite differ only by the
  stops' signs, (φ + π, β_min, β_max) ≡ (φ, −β_max, −β_min), so the half-circle covers
  every drawer once.
* ``revolute-stops`` — θ = (r [m], α₀ [rad], δ_min [rad], δ_max [rad]),
  −π ≤ δ_min ≤ 0 ≤ δ_max ≤ π: a door about the pivot p = −r(cos α₀, sin α₀) whose leaf
  turns through δ ∈ [δ_min, δ_max] from its start; configuration δ [rad] (the angle from
  the start, not wrapped: the stops make it an interval), h = p + r(cos(α₀ + δ),
  sin(α₀ + δ)).

**The quasi-static step at a stop** (SPEC §2's compliant controller): the gripper pulls
the handle toward the target; along the joint the handle moves as the plain type's flow
would — the drawer toward the target's projection by at most the reach, the door toward
the target's angle the short way round by at most reach / r — until it reaches a stop,
where the joint's reaction balances the pull and the handle stays, pressed against it. As
the direction of the pull along the joint does not change during one push (a fixed
target), the flow's end is the plain step clipped to the stops:
β' = clip(toward(β, u·q, reach), β_min, β_max) and
δ' = clip(δ + clip(wrap(γ − δ), ±reach / r), δ_min, δ_max), γ the target's angle from the
start. The transition noise may carry a state past a stop; the stop holds the handle, so
``project`` clips it there (the kinematics and the observation see the clipped state).

Importing this module registers the two types (``mechppl.models.registry`` resolves their
names on first use, as the spatial types'); the physics world builds them with MuJoCo's
joint ranges (``mechppl/physics/mjcf.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    MechanismType,
    check_anchored,
    toward,
    wrap_angle,
)
from mechppl.models.one_joint import Door, Drawer
from mechppl.models.registry import register_type

_TOL = 1e-6


def _stops(lo: float, hi: float, what: str, unit: str, bound: float | None = None):
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo <= 0.0 <= hi or lo == hi:
        raise ValueError(
            f"{what}: the stops must enclose the start, min ≤ 0 ≤ max with min < max; got "
            f"[{lo:.4g}, {hi:.4g}] {unit}"
        )
    if bound is not None and (lo < -bound - _TOL or hi > bound + _TOL):
        raise ValueError(
            f"{what}: the stops must lie within ±{bound:.4g} {unit}; got [{lo:.4g}, {hi:.4g}]"
        )


@dataclass(frozen=True)
class PrismaticStops(Drawer):
    """A drawer with end stops (module docstring): θ = (φ, β_min, β_max), configuration β."""

    name: str = field(default="prismatic-stops", init=False)
    param_names: tuple[str, ...] = field(default=("phi", "beta_min", "beta_max"), init=False)
    param_units: tuple[str, ...] = field(default=("rad", "m", "m"), init=False)
    param_periods: tuple = field(default=(None, None, None), init=False)
    #: the prior's largest travel either way [m]: beyond the reach of two pushes in the
    #: thesis's workspace (0.15 m), a stop is not seen
    travel: float = 0.3

    def project(self, theta, x):
        return jnp.clip(x, theta[1], theta[2])

    def _move(self, theta, x, target, travel):
        goal = jnp.dot(self.axis(theta), target)
        return self.project(theta, toward(self.project(theta, x), goal, travel))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self._move(theta, x, target, controller.reach)

    def substep(self, theta, x, target, delta):
        return self._move(theta, x, target, delta)

    def default_prior(self):
        """φ ~ U(0, π), β_min ~ U(−travel, 0), β_max ~ U(0, travel)."""
        t = self.travel
        return dist.Uniform(jnp.array([0.0, -t, 0.0]), jnp.array([jnp.pi, 0.0, t])).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        _stops(float(arr[1]), float(arr[2]), self.name, "m")
        return arr

    def from_explicit(self, angle, beta_min, beta_max) -> np.ndarray:
        """θ from the axis angle [rad] (any; folded into [0, π) with the stops mirrored)
        and the stops [m] along it, measured from the start."""
        a, lo, hi = float(angle), float(beta_min), float(beta_max)
        _stops(lo, hi, self.name, "m")
        a = a % (2 * math.pi)
        if a >= math.pi:
            a, lo, hi = a - math.pi, -hi, -lo
        theta = self.validate([a, lo, hi])
        check_anchored(self, theta)
        return theta

    def explicit(self, theta):
        u = np.array([math.cos(theta[0]), math.sin(theta[0])])
        return {
            "angle": float(theta[0]),
            "beta_min": float(theta[1]),
            "beta_max": float(theta[2]),
            "stop_min": tuple(float(v) for v in theta[1] * u),
            "stop_max": tuple(float(v) for v in theta[2] * u),
        }

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """Points (n, 2) of the travel between the stops."""
        return self.line(theta, theta[1], theta[2], n)


@dataclass(frozen=True)
class RevoluteStops(Door):
    """A door with end stops (module docstring): θ = (r, α₀, δ_min, δ_max), configuration δ."""

    name: str = field(default="revolute-stops", init=False)
    param_names: tuple[str, ...] = field(
        default=("r", "alpha0", "delta_min", "delta_max"), init=False
    )
    param_units: tuple[str, ...] = field(default=("m", "rad", "rad", "rad"), init=False)
    param_periods: tuple = field(default=(None, 2 * math.pi, None, None), init=False)

    def project(self, theta, x):
        return jnp.clip(x, theta[2], theta[3])

    def _move(self, theta, x, target, travel):
        d = self.project(theta, x)
        v = target - self.pivot(theta)
        goal = jnp.arctan2(v[1], v[0]) - theta[1]  # the target's angle from the start
        lim = travel / theta[0]
        return self.project(theta, d + jnp.clip(wrap_angle(goal - d), -lim, lim))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self._move(theta, x, target, controller.reach)

    def substep(self, theta, x, target, delta):
        return self._move(theta, x, target, delta)

    def default_prior(self):
        """r ~ U(r_min, r_max), α₀ ~ U(−π, π), δ_min ~ U(−π, 0), δ_max ~ U(0, π)."""
        return dist.Uniform(
            jnp.array([self.r_min, -jnp.pi, -jnp.pi, 0.0]),
            jnp.array([self.r_max, jnp.pi, 0.0, jnp.pi]),
        ).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        self.check_radius(arr)
        _stops(float(arr[2]), float(arr[3]), self.name, "rad", bound=math.pi)
        return arr

    def from_explicit(self, pivot, radius, delta_min, delta_max) -> np.ndarray:
        """θ from a pivot (2,) [m], the radius [m] and the stops [rad] from the start; the
        origin must lie on the circle."""
        r, a0 = self.pivot_theta(pivot, radius)
        theta = self.validate([r, a0, delta_min, delta_max])
        check_anchored(self, theta)
        return theta

    def explicit(self, theta):
        return {
            **self.explicit_pivot(theta),
            "delta_min_deg": math.degrees(float(theta[2])),
            "delta_max_deg": math.degrees(float(theta[3])),
        }

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """Points (n, 2) of the arc between the stops."""
        return self.arc(theta, float(theta[2]), float(theta[3]), n)


PRISMATIC_STOPS = register_type(PrismaticStops())
REVOLUTE_STOPS = register_type(RevoluteStops())

#: The kinematic types with range limits.
STOP_TYPES: tuple[MechanismType, ...] = (REVOLUTE_STOPS, PRISMATIC_STOPS)
