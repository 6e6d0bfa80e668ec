"""The door and the drawer as one joint measured from the start: the kinematics the joint
types with physics share (``mechppl.models.stops``, ``springs``, ``friction``;
``docs/physics_types.md``). Each subclass gives its step (how the joint's law moves the
handle) and its parameters after the geometry's.

* :class:`Drawer` — θ = (φ [rad], …): a slide along u = (cos φ, sin φ) through the origin,
  configuration β [m], h = β u.
* :class:`Door` — θ = (r [m], α₀ [rad], …): a hinge at p = −r(cos α₀, sin α₀),
  configuration δ [rad] from the start (not wrapped), h = p + r(cos(α₀ + δ), sin(α₀ + δ)).

Both read the handle through ``project`` (a type with stops clips there; the others leave
x as it is), so the kinematics and the observation see the joint's admissible state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np

from mechppl.models.base import MechanismType
from mechppl.models.rotation import rot_z
from mechppl.models.simple import Prismatic

_TOL = 1e-6


@dataclass(frozen=True)
class Drawer(MechanismType):
    """One slide through the origin at the angle θ[0] (module docstring)."""

    config_names: tuple[str, ...] = field(default=("beta",), init=False)
    config_units: tuple[str, ...] = field(default=("m",), init=False)
    angular: tuple[bool, ...] = field(default=(False,), init=False)

    #: u (2,) of θ's angle: the plain prismatic's own axis, so the two cannot disagree
    axis = staticmethod(Prismatic.axis)

    def start(self, theta):
        return jnp.zeros((1,), dtype=jnp.result_type(theta))

    def handle(self, theta, x):
        return self.project(theta, x)[0] * self.axis(theta)

    @staticmethod
    def line(theta, lo: float, hi: float, n: int) -> np.ndarray:
        """Points (n, 2) of the slide from β = lo to hi [m]."""
        u = np.array([math.cos(theta[0]), math.sin(theta[0])])
        return np.linspace(lo, hi, n)[:, None] * u


@dataclass(frozen=True)
class Door(MechanismType):
    """One hinge at the pivot of θ[:2] = (r, α₀), the leaf's angle from the start the
    configuration (module docstring)."""

    config_names: tuple[str, ...] = field(default=("delta",), init=False)
    config_units: tuple[str, ...] = field(default=("rad",), init=False)
    angular: tuple[bool, ...] = field(default=(False,), init=False)
    r_min: float = 0.05
    r_max: float = 0.8

    @staticmethod
    def pivot(theta):
        return -theta[0] * jnp.stack([jnp.cos(theta[1]), jnp.sin(theta[1])])

    def start(self, theta):
        return jnp.zeros((1,), dtype=jnp.result_type(theta))

    def at(self, theta, d):
        """The handle (2,) at the leaf angle δ = ``d`` from the start, and the unit tangent
        (2,) of increasing δ there."""
        a = theta[1] + d
        c, s = jnp.cos(a), jnp.sin(a)
        return self.pivot(theta) + theta[0] * jnp.stack([c, s]), jnp.stack([-s, c])

    def handle(self, theta, x):
        return self.at(theta, self.project(theta, x)[0])[0]

    def orientation(self, theta, x):
        """The grasp turns with the leaf: Rz(δ) (3, 3), I at the start."""
        return rot_z(self.project(theta, x)[0])

    def config_scale(self, theta, x):
        return jnp.reshape(theta[0], (1,))

    def check_radius(self, arr) -> None:
        if arr[0] <= 0:
            raise ValueError(f"{self.name}: radius r must be positive; got r = {arr[0]:.4g} m")

    def pivot_theta(self, pivot, radius=None) -> tuple[float, float]:
        """(r, α₀) of a pivot (2,) [m] whose circle holds the origin; ``radius`` [m], if
        given, must be the pivot's distance from the origin."""
        p = np.asarray(pivot, dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)) or np.hypot(*p) <= 0:
            raise ValueError(f"{self.name}: pivot must be a nonzero (x, y); got {pivot!r}")
        d = float(np.hypot(*p))
        if radius is not None:
            r = float(radius)
            if not math.isfinite(r) or abs(d - r) > _TOL:
                raise ValueError(
                    f"{self.name}: the origin is not reachable — it is {d:.4g} m from "
                    f"the pivot, not r = {r:.4g} m"
                )
        return d, math.atan2(-p[1], -p[0])

    def explicit_pivot(self, theta) -> dict:
        p = np.asarray(self.pivot(jnp.asarray(theta)), dtype=float)
        return {"pivot": tuple(float(v) for v in p), "radius": float(theta[0])}

    def circle(self, theta, angles) -> np.ndarray:
        """Points (n, 2) of the handle's circle at the absolute angles (n,) [rad]."""
        p = np.asarray(self.pivot(jnp.asarray(theta)), dtype=float)
        return p + float(theta[0]) * np.stack([np.cos(angles), np.sin(angles)], 1)

    def arc(self, theta, lo: float, hi: float, n: int) -> np.ndarray:
        """Points (n, 2) of the circle from δ = lo to hi [rad]."""
        return self.circle(theta, float(theta[1]) + np.linspace(lo, hi, n))
