"""The four closed-form mechanism types: free, fixed, revolute, prismatic (SPEC §3).

Each ``step`` is the exact closed form of the sub-stepped controller flow (SPEC §2,
``docs/decisions.md``): the handle travels toward the point of its locus nearest the
target, by at most ``controller.reach`` metres. ``substep`` is one sub-step of the same
flow, so ``controller_flow`` reproduces ``step`` (tested to 1 mm). Each carries its closed
forms (:class:`~mechppl.models.base.Marginal`, :mod:`mechppl.models.closed_form`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from mechppl.domain import WORKSPACE_HALF_WIDTH
from mechppl.models import closed_form as cf
from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    Marginal,
    MechanismType,
    check_anchored,
    clip_norm,
    toward,
    wrap_angle,
)
from mechppl.models.rotation import rot_z

_TOL = 1e-6


def _marginal(**pieces):
    return field(default=Marginal(**pieces), init=False, repr=False, compare=False)


@dataclass(frozen=True)
class Free(MechanismType):
    """A free body in the plane: configuration (x, y) = handle position; no parameters."""

    name: str = field(default="free", init=False)
    config_names: tuple[str, ...] = field(default=("x", "y"), init=False)
    config_units: tuple[str, ...] = field(default=("m", "m"), init=False)
    angular: tuple[bool, ...] = field(default=(False, False), init=False)
    closed_form: bool = field(default=True, init=False)
    marginal: Marginal = _marginal(
        log_lik=cf.free_log_lik, adapted=cf.free_adapted, cell=cf.free_cell
    )

    def start(self, theta):
        return jnp.zeros((self.dim,), dtype=jnp.result_type(theta))

    def handle(self, theta, x):
        return x

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return x + clip_norm(target - x, controller.reach)

    def substep(self, theta, x, target, delta):
        return x + clip_norm(target - x, delta)

    def locus(self, theta, n: int = 200) -> np.ndarray:
        w = WORKSPACE_HALF_WIDTH
        return np.array([[-w, -w], [w, -w], [w, w], [-w, w]])


@dataclass(frozen=True)
class Fixed(MechanismType):
    """A rigidly fixed body. Anchoring puts it at the origin, so it has no free parameters."""

    name: str = field(default="fixed", init=False)
    closed_form: bool = field(default=True, init=False)
    marginal: Marginal = _marginal(log_lik=cf.fixed_log_lik)

    def start(self, theta):
        return jnp.zeros((0,), dtype=jnp.result_type(theta))

    def handle(self, theta, x):
        return jnp.zeros((self.dim,), dtype=jnp.result_type(x))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return x

    def substep(self, theta, x, target, delta):
        return x

    def from_explicit(self, position=(0.0, 0.0)) -> np.ndarray:
        """Fixed at ``position`` (2,) [m]; must be the origin, the gripper's start."""
        pos = np.asarray(position, dtype=float)
        if pos.shape != (2,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"fixed: position must be two finite numbers; got {position!r}")
        if np.hypot(*pos) > _TOL:
            raise ValueError(
                f"fixed: the origin is not reachable — a body fixed at ({pos[0]:.4g}, "
                f"{pos[1]:.4g}) cannot hold the handle at the gripper's start (0, 0)"
            )
        return np.zeros((0,))

    def explicit(self, theta):
        return {"position": (0.0, 0.0)}


class Hinge:
    """The compliant step of a hinge, planar (:class:`Revolute`) or with its axis anywhere
    (``spatial.Revolute3D``): the handle turns toward the target's angle in the hinge's
    plane, at most ``travel / r`` radians. A type gives ``radius(θ)`` [m] and
    ``goal_angle(θ, target)`` [rad, in its configuration's chart]."""

    def _rotate(self, theta, x, target, travel):
        err = wrap_angle(self.goal_angle(theta, target) - x[0])
        r = self.radius(theta)
        return wrap_angle(x + jnp.clip(err, -travel / r, travel / r))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self._rotate(theta, x, target, controller.reach)

    def substep(self, theta, x, target, delta):
        return self._rotate(theta, x, target, delta)

    def config_scale(self, theta, x):
        return jnp.reshape(self.radius(theta), (1,))


@dataclass(frozen=True)
class Revolute(Hinge, MechanismType):
    """A door: handle on a circle of radius r about a fixed pivot.

    θ = (r [m], α₀ [rad]); pivot p = −r(cos α₀, sin α₀); configuration α [rad];
    handle h = p + r(cos α, sin α); start α = α₀.
    """

    name: str = field(default="revolute", init=False)
    param_names: tuple[str, ...] = field(default=("r", "alpha0"), init=False)
    param_units: tuple[str, ...] = field(default=("m", "rad"), init=False)
    param_periods: tuple = field(default=(None, 2 * math.pi), init=False)  # α₀: a direction
    config_names: tuple[str, ...] = field(default=("alpha",), init=False)
    config_units: tuple[str, ...] = field(default=("rad",), init=False)
    angular: tuple[bool, ...] = field(default=(True,), init=False)
    closed_form: bool = field(default=True, init=False)
    marginal: Marginal = _marginal(
        log_lik=cf.revolute_log_lik, adapted=cf.revolute_adapted, cells=(96, 192)
    )
    r_min: float = 0.05
    r_max: float = 0.8

    @staticmethod
    def pivot(theta):
        r, a0 = theta[0], theta[1]
        return -r * jnp.stack([jnp.cos(a0), jnp.sin(a0)])

    def start(self, theta):
        return jnp.reshape(theta[1], (1,))

    def handle(self, theta, x):
        a = x[0]
        return self.pivot(theta) + theta[0] * jnp.stack([jnp.cos(a), jnp.sin(a)])

    def orientation(self, theta, x):
        """The grasp turns with the leaf: Rz(α − α₀) (3, 3), about +z by the swept angle."""
        return rot_z(x[0] - theta[1])

    def radius(self, theta):
        return theta[0]

    def goal_angle(self, theta, target):
        d = target - self.pivot(theta)
        return jnp.arctan2(d[1], d[0])

    def default_prior(self):
        return dist.Uniform(
            jnp.array([self.r_min, -jnp.pi]), jnp.array([self.r_max, jnp.pi])
        ).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        if arr[0] <= 0:
            raise ValueError(f"revolute: radius r must be positive; got r = {arr[0]:.4g} m")
        return arr

    def from_explicit(self, pivot, radius) -> np.ndarray:
        """θ from a pivot (2,) [m] and radius [m]; the origin must lie on the circle."""
        p = np.asarray(pivot, dtype=float)
        r = float(radius)
        if p.shape != (2,) or not np.all(np.isfinite(p)) or not np.isfinite(r):
            raise ValueError(f"revolute: pivot must be (x, y) and radius finite; got {pivot!r}")
        if r <= 0:
            raise ValueError(f"revolute: radius must be positive; got {r:.4g} m")
        if abs(np.hypot(*p) - r) > _TOL:
            raise ValueError(
                f"revolute: the origin is not reachable — pivot ({p[0]:.4g}, {p[1]:.4g}) is "
                f"{np.hypot(*p):.4g} m from it, radius is {r:.4g} m"
            )
        theta = np.array([r, np.arctan2(-p[1], -p[0])])
        check_anchored(self, theta)
        return theta

    def explicit(self, theta):
        p = np.asarray(self.pivot(jnp.asarray(theta)))
        return {"pivot": tuple(p), "radius": float(theta[0])}

    def locus(self, theta, n: int = 200) -> np.ndarray:
        a = np.linspace(-np.pi, np.pi, n)
        p = np.asarray(self.pivot(jnp.asarray(theta)))
        return p + theta[0] * np.stack([np.cos(a), np.sin(a)], axis=1)


@dataclass(frozen=True)
class Prismatic(MechanismType):
    """A drawer without stops: handle on a line through the origin.

    θ = (φ [rad], axis angle modulo π); configuration β [m]; handle h = β(cos φ, sin φ).
    """

    name: str = field(default="prismatic", init=False)
    param_names: tuple[str, ...] = field(default=("phi",), init=False)
    param_units: tuple[str, ...] = field(default=("rad",), init=False)
    param_periods: tuple = field(default=(math.pi,), init=False)  # φ: an axis, φ ≡ φ + π
    config_names: tuple[str, ...] = field(default=("beta",), init=False)
    config_units: tuple[str, ...] = field(default=("m",), init=False)
    angular: tuple[bool, ...] = field(default=(False,), init=False)
    closed_form: bool = field(default=True, init=False)
    marginal: Marginal = _marginal(
        log_lik=cf.prismatic_log_lik, adapted=cf.prismatic_adapted, cells=(720,)
    )

    @staticmethod
    def axis(theta):
        return jnp.stack([jnp.cos(theta[0]), jnp.sin(theta[0])])

    def start(self, theta):
        return jnp.zeros((1,), dtype=jnp.result_type(theta))

    def handle(self, theta, x):
        return x[0] * self.axis(theta)

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return toward(x, jnp.dot(self.axis(theta), target), controller.reach)

    def substep(self, theta, x, target, delta):
        return toward(x, jnp.dot(self.axis(theta), target), delta)

    def default_prior(self):
        return dist.Uniform(jnp.array([0.0]), jnp.array([jnp.pi])).to_event(1)

    def from_explicit(self, point, angle) -> np.ndarray:
        """θ from an axis point (2,) [m] and axis angle [rad]; the axis must pass the origin."""
        q = np.asarray(point, dtype=float)
        a = float(angle)
        if q.shape != (2,) or not np.all(np.isfinite(q)) or not np.isfinite(a):
            raise ValueError(f"prismatic: point must be (x, y) and angle finite; got {point!r}")
        u = np.array([np.cos(a), np.sin(a)])
        off = abs(u[0] * q[1] - u[1] * q[0])
        if off > _TOL:
            raise ValueError(
                f"prismatic: the origin is not reachable — the axis through ({q[0]:.4g}, "
                f"{q[1]:.4g}) at angle {a:.4g} rad misses it by {off:.4g} m"
            )
        return np.array([a % np.pi])

    def explicit(self, theta):
        return {"point": (0.0, 0.0), "angle": float(theta[0])}

    def locus(self, theta, n: int = 200) -> np.ndarray:
        s = np.linspace(-0.6, 0.6, n)[:, None]
        return s * np.array([np.cos(theta[0]), np.sin(theta[0])])
