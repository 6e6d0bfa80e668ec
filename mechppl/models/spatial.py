"""The closed-form mechanism types in three dimensions: free-3d, fixed-3d, revolute-3d,
prismatic-3d (``docs/spatial.md``).

Handle positions and targets are (3,) [m] (``dim = 3``); every type is anchored (its start
puts the handle at (0, 0, 0)). A direction — the revolute's axis, the prismatic's line — is
the chart (tilt, azimuth) of :mod:`mechppl.models.sphere`, with frame R = (e₁, e₂, n).
Each ``step`` is the closed form of the sub-stepped compliant flow (SPEC §2): the handle
moves only along its locus, so the flow is the planar one driven by the target's
projection (onto the circle's plane, onto the line), and ``substep`` is one sub-step of it.
A vertical revolute axis (tilt 0) and a horizontal prismatic direction (tilt π/2) are the
planar ``revolute`` (θ = (r, α₀)) and ``prismatic`` (φ = azimuth) in the plane z = 0.

Importing this module registers the four types under their names (naming one does too:
``models.registry``'s opt-in types); the package does not import it otherwise, so the
planar registry, its listings and every planar number are what they were. Each carries a
:class:`~mechppl.models.base.Marginal` for the particle bank's adapted proposal and exact
MH move: the free and fixed bodies the planar functions (written over the point's
dimension), the revolute and the prismatic the planar closed forms read in their frame
(:mod:`mechppl.models.closed_form_3d`). The revolute and the prismatic declare their
direction's chart (``axis_params`` = (0, 1)) and give :meth:`flip_axis` (the same mechanism
named with −n). The latches in a plane of unknown orientation are
:mod:`mechppl.models.spatial_latch`'s (importing this module registers them too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import WORKSPACE_HALF_WIDTH
from mechppl.models import closed_form as cf
from mechppl.models import closed_form_3d as cf3
from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    Marginal,
    MechanismType,
    check_anchored,
    toward,
)
from mechppl.models.registry import register_type
from mechppl.models.rotation import axis_angle
from mechppl.models.simple import Fixed, Free, Hinge
from mechppl.models.sphere import (
    AxisPrior,
    angles_from_axis,
    as_axis_prior,
    axis_from_angles,
    frame,
)

_TOL = 1e-6


def _marginal(**pieces):
    return field(default=Marginal(**pieces), init=False, repr=False, compare=False)


def _flipped_chart(theta):
    """(π − t, a + π wrapped into [−π, π)): the chart of −n(t, a), on (..., ≥ 2) arrays."""
    t, a = theta[..., 0], theta[..., 1]
    return jnp.pi - t, jnp.where(a >= 0, a - jnp.pi, a + jnp.pi)


def _vector3(v, what: str) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be three finite numbers (x, y, z); got {v!r}")
    return arr


def _unit3(v, what: str) -> np.ndarray:
    arr = _vector3(v, what)
    n = float(np.linalg.norm(arr))
    if n < 1e-12:
        raise ValueError(f"{what} must be a nonzero direction; got {v!r}")
    return arr / n


@dataclass(frozen=True)
class Free3D(Free):
    """A free body in space: configuration (x, y, z) = handle position; no parameters.
    The planar free body's kinematics, closed forms and quadrature cell in ``dim`` 3."""

    name: str = field(default="free-3d", init=False)
    config_names: tuple[str, ...] = field(default=("x", "y", "z"), init=False)
    config_units: tuple[str, ...] = field(default=("m", "m", "m"), init=False)
    angular: tuple[bool, ...] = field(default=(False, False, False), init=False)
    dim: int = field(default=3, init=False)
    marginal: Marginal = _marginal(
        log_lik=cf.free_log_lik, adapted=cf.free_adapted, cell=cf.free_cell
    )

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """The corners (8, 3) of the workspace cube [−w, w]³."""
        w = WORKSPACE_HALF_WIDTH
        return np.array([[i, j, k] for i in (-w, w) for j in (-w, w) for k in (-w, w)])


@dataclass(frozen=True)
class Fixed3D(Fixed):
    """A rigidly fixed body, anchored at the origin: no parameters, no configuration. The
    planar fixed body's kinematics and closed form in ``dim`` 3."""

    name: str = field(default="fixed-3d", init=False)
    dim: int = field(default=3, init=False)
    marginal: Marginal = _marginal(log_lik=cf.fixed_log_lik)

    def from_explicit(self, position=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Fixed at ``position`` (3,) [m]; must be the origin, the gripper's start."""
        pos = _vector3(position, "fixed-3d: position")
        if np.linalg.norm(pos) > _TOL:
            raise ValueError(
                f"fixed-3d: the origin is not reachable — a body fixed at "
                f"({pos[0]:.4g}, {pos[1]:.4g}, {pos[2]:.4g}) cannot hold the handle at the "
                "gripper's start (0, 0, 0)"
            )
        return np.zeros((0,))

    def explicit(self, theta):
        return {"position": (0.0, 0.0, 0.0)}

    def locus(self, theta, n: int = 200) -> np.ndarray:
        return np.zeros((1, 3))


@dataclass(frozen=True)
class Revolute3D(Hinge, MechanismType):
    """A hinge with its axis anywhere on S²: the handle on a circle of radius r in the plane
    ⟂ the axis through the pivot.

    θ = (tilt [rad], azimuth [rad], r [m], α₀ [rad]); frame R(tilt, azimuth) = (e₁, e₂, n)
    (:func:`mechppl.models.sphere.frame`), n the axis; pivot p = −r(cos α₀ e₁ + sin α₀ e₂);
    configuration α [rad]; handle h = p + r(cos α e₁ + sin α e₂); start α = α₀.
    A push toward a target q turns α toward atan2(e₂·(q − p), e₁·(q − p)) — the angle of
    q's projection onto the circle's plane — by at most reach / r. n and −n are one
    mechanism (the circle is the same; α₀ differs).
    """

    name: str = field(default="revolute-3d", init=False)
    param_names: tuple[str, ...] = field(default=("tilt", "azimuth", "r", "alpha0"), init=False)
    param_units: tuple[str, ...] = field(default=("rad", "rad", "m", "rad"), init=False)
    param_periods: tuple = field(default=(None, 2 * math.pi, None, 2 * math.pi), init=False)
    config_names: tuple[str, ...] = field(default=("alpha",), init=False)
    config_units: tuple[str, ...] = field(default=("rad",), init=False)
    angular: tuple[bool, ...] = field(default=(True,), init=False)
    closed_form: bool = field(default=True, init=False)
    dim: int = field(default=3, init=False)
    axis_params: tuple[int, int] = field(default=(0, 1), init=False, repr=False, compare=False)
    marginal: Marginal = _marginal(log_lik=cf3.revolute3d_log_lik, adapted=cf3.revolute3d_adapted)
    r_min: float = 0.05
    r_max: float = 0.8

    @staticmethod
    def axes(theta):
        """(e₁, e₂, n), each (3,): the circle's plane and the axis."""
        R = frame(theta[0], theta[1])
        return R[:, 0], R[:, 1], R[:, 2]

    @staticmethod
    def pivot(theta):
        e1, e2, _ = Revolute3D.axes(theta)
        r, a0 = theta[2], theta[3]
        return -r * (jnp.cos(a0) * e1 + jnp.sin(a0) * e2)

    def start(self, theta):
        return jnp.reshape(theta[3], (1,))

    def handle(self, theta, x):
        e1, e2, _ = self.axes(theta)
        a = x[0]
        return self.pivot(theta) + theta[2] * (jnp.cos(a) * e1 + jnp.sin(a) * e2)

    def orientation(self, theta, x):
        """The grasp turns with the leaf: the rotation (3, 3) by α − α₀ about the axis n
        (Rodrigues; exactly I at the start)."""
        return axis_angle(axis_from_angles(theta[0], theta[1]), x[0] - theta[3])

    def radius(self, theta):
        return theta[2]

    def flip_axis(self, theta):
        """The same hinge named with the axis −n, θ (..., 4) -> (..., 4): tilt π − t, azimuth
        a + π, the same r, and α₀ re-measured in the new frame so that the pivot and the
        circle are unchanged (JAX; any leading shape)."""
        th = jnp.asarray(theta)
        flat = th.reshape(-1, 4)
        t2, a2 = _flipped_chart(flat)

        def one(old, tt, aa):
            R, R2 = frame(old[0], old[1]), frame(tt, aa)
            u = jnp.cos(old[3]) * R[:, 0] + jnp.sin(old[3]) * R[:, 1]
            return jnp.arctan2(jnp.dot(R2[:, 1], u), jnp.dot(R2[:, 0], u))

        a0 = jax.vmap(one)(flat, t2, a2)
        return jnp.stack([t2, a2, flat[:, 2], a0], -1).reshape(th.shape)

    def goal_angle(self, theta, target):
        e1, e2, _ = self.axes(theta)
        d = target - self.pivot(theta)
        return jnp.arctan2(jnp.dot(e2, d), jnp.dot(e1, d))

    def prior(self, axis="uniform", r=None) -> AxisPrior:
        """θ's prior: the axis (``"uniform"``, an :func:`~mechppl.models.sphere.axis_prior`
        such as ``axis_prior((0, 0, 1), 10)`` — vertical ± 10° — or ``(mean, within_deg)``),
        r ~ U(``r``) (default (r_min, r_max)), α₀ ~ U(−π, π); event shape (4,)."""
        lo, hi = (self.r_min, self.r_max) if r is None else (float(r[0]), float(r[1]))
        if not 0.0 < lo < hi:
            raise ValueError(f"revolute-3d: r must be a range 0 < low < high; got {r!r}")
        return as_axis_prior(axis).with_box([lo, -math.pi], [hi, math.pi])

    def default_prior(self):
        """Axis uniform on S², r ~ U(0.05, 0.8) m, α₀ ~ U(−π, π) (SPEC §3's broad prior)."""
        return self.prior()

    def validate(self, theta):
        arr = super().validate(theta)
        if arr[2] <= 0:
            raise ValueError(f"revolute-3d: radius r must be positive; got r = {arr[2]:.4g} m")
        return arr

    def from_explicit(self, pivot, axis, radius=None) -> np.ndarray:
        """θ from a pivot (3,) [m] and an axis direction (3,) (any nonzero length); the
        origin must lie on the circle: in the plane ⟂ ``axis`` through ``pivot``, at
        distance ``radius`` (default ‖pivot‖) from it."""
        p = _vector3(pivot, "revolute-3d: pivot")
        n = _unit3(axis, "revolute-3d: axis")
        r = float(np.linalg.norm(p)) if radius is None else float(radius)
        if not np.isfinite(r) or r <= 0:
            raise ValueError(f"revolute-3d: radius must be positive; got {radius!r}")
        off_plane = abs(float(np.dot(p, n)))
        if off_plane > _TOL or abs(np.linalg.norm(p) - r) > _TOL:
            raise ValueError(
                f"revolute-3d: the origin is not reachable — it lies {off_plane:.4g} m off the "
                f"circle's plane and {np.linalg.norm(p):.4g} m from the pivot (radius "
                f"{r:.4g} m)"
            )
        tilt, az = (float(v) for v in angles_from_axis(n))
        R = np.asarray(frame(tilt, az), dtype=float)
        u = -p / r  # the handle's direction from the pivot at the start
        theta = np.array([tilt, az, r, math.atan2(u @ R[:, 1], u @ R[:, 0])])
        check_anchored(self, theta)
        return theta

    def explicit(self, theta):
        """Pivot (3,) [m], radius [m], axis (3,) unit vector, its angle from vertical [°]."""
        th = jnp.asarray(theta)
        _, _, n = self.axes(th)
        return {
            "pivot": tuple(float(v) for v in self.pivot(th)),
            "radius": float(th[2]),
            "axis": tuple(float(v) for v in n),
            "tilt_deg": math.degrees(float(theta[0])),
        }

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """Points (n, 3) of the circle."""
        th = jnp.asarray(theta, dtype=float)
        R = np.asarray(frame(th[0], th[1]))
        a = np.linspace(-np.pi, np.pi, n)[:, None]
        c = np.asarray(self.pivot(th))
        return c + float(th[2]) * (np.cos(a) * R[:, 0] + np.sin(a) * R[:, 1])


@dataclass(frozen=True)
class Prismatic3D(MechanismType):
    """A drawer without stops along any direction: the handle on a line through the origin.

    θ = (tilt [rad], azimuth [rad]), the direction u = n(tilt, azimuth) (u and −u are one
    line); configuration β [m]; handle h = β u; a push toward q moves β toward u·q by at
    most the reach.
    """

    name: str = field(default="prismatic-3d", init=False)
    param_names: tuple[str, ...] = field(default=("tilt", "azimuth"), init=False)
    param_units: tuple[str, ...] = field(default=("rad", "rad"), init=False)
    param_periods: tuple = field(default=(None, 2 * math.pi), init=False)
    config_names: tuple[str, ...] = field(default=("beta",), init=False)
    config_units: tuple[str, ...] = field(default=("m",), init=False)
    angular: tuple[bool, ...] = field(default=(False,), init=False)
    closed_form: bool = field(default=True, init=False)
    dim: int = field(default=3, init=False)
    axis_params: tuple[int, int] = field(default=(0, 1), init=False, repr=False, compare=False)
    marginal: Marginal = _marginal(log_lik=cf3.prismatic3d_log_lik, adapted=cf3.prismatic3d_adapted)

    def flip_axis(self, theta):
        """The same line named with −u, θ (..., 2) -> (..., 2): (π − t, a + π) (JAX)."""
        th = jnp.asarray(theta)
        return jnp.stack(_flipped_chart(th), -1)

    @staticmethod
    def direction(theta):
        """The unit direction u (3,) of the line."""
        return axis_from_angles(theta[0], theta[1])

    def start(self, theta):
        return jnp.zeros((1,), dtype=jnp.result_type(theta))

    def handle(self, theta, x):
        return x[0] * self.direction(theta)

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return toward(x, jnp.dot(self.direction(theta), target), controller.reach)

    def substep(self, theta, x, target, delta):
        return toward(x, jnp.dot(self.direction(theta), target), delta)

    def prior(self, direction="uniform") -> AxisPrior:
        """θ's prior: the direction (``"uniform"``, an
        :func:`~mechppl.models.sphere.axis_prior` such as ``axis_prior((1, 0, 0), 10)``, or
        ``(mean, within_deg)``); event shape (2,)."""
        return as_axis_prior(direction)

    def default_prior(self):
        """The direction uniform on S²."""
        return self.prior()

    def from_explicit(self, direction, point=(0.0, 0.0, 0.0)) -> np.ndarray:
        """θ from the line's direction (3,) (any nonzero length) and a point on it (3,) [m];
        the line must pass through the origin."""
        u = _unit3(direction, "prismatic-3d: direction")
        q = _vector3(point, "prismatic-3d: point")
        off = float(np.linalg.norm(np.cross(q, u)))
        if off > _TOL:
            raise ValueError(
                f"prismatic-3d: the origin is not reachable — the line through "
                f"({q[0]:.4g}, {q[1]:.4g}, {q[2]:.4g}) misses it by {off:.4g} m"
            )
        return np.array([float(v) for v in angles_from_axis(u)])

    def explicit(self, theta):
        """Point (the origin), direction (3,) unit vector, its angle from vertical [°]."""
        u = self.direction(jnp.asarray(theta))
        return {
            "point": (0.0, 0.0, 0.0),
            "direction": tuple(float(v) for v in u),
            "tilt_deg": math.degrees(float(theta[0])),
        }

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """Points (n, 3) of the line within ±0.6 m of the origin."""
        s = np.linspace(-0.6, 0.6, n)[:, None]
        return s * np.asarray(self.direction(jnp.asarray(theta, dtype=float)))


FREE_3D = register_type(Free3D())
FIXED_3D = register_type(Fixed3D())
REVOLUTE_3D = register_type(Revolute3D())
PRISMATIC_3D = register_type(Prismatic3D())

#: The four spatial types, in the planar Table 3.1's order.
SPATIAL_TYPES: tuple[MechanismType, ...] = (FREE_3D, FIXED_3D, REVOLUTE_3D, PRISMATIC_3D)

# the two latches in a plane of unknown orientation register with the four (docs/spatial.md)
from mechppl.models.spatial_latch import LATCH_1_3D, LATCH_2_3D  # noqa: E402, F401
