"""The two latches in a plane of unknown orientation: latch-1-3d and latch-2-3d
(``docs/spatial.md``, "The latches in 3-D").

A planar type lifted into a plane through the origin whose normal n is a direction on S²,
in the chart (tilt, azimuth) of :mod:`mechppl.models.sphere` with frame R = (e₁, e₂, n):

    θ = (tilt [rad], azimuth [rad], θ_plane),   h(θ, x) = R (h_plane(θ_plane, x), 0),

θ_plane the planar type's own parameters (the thesis's, in the plane's coordinates along
e₁ and e₂: an in-plane angle is measured from e₁), x its configuration. A push toward a
target q drives the planar flow toward q's projection onto the plane, (e₁·q, e₂·q) — the
handle can only move in its plane, as the spatial revolute's moves in its circle's plane
(``mechppl/models/spatial.py``). Anchoring is the planar type's (h = R·0 = 0 at the
start). The grasp's orientation is the planar one turned into the plane, R O_plane Rᵀ
(latch-1's link turns the grasp about n; latch-2 only translates).

With a vertical normal (tilt 0) the frame is exactly I (``sphere.frame``), so for targets
in z = 0 every number is the planar type's (bit for bit within one program, checked by
``tests/models/test_spatial_latch.py``). n and −n name the same plane
(the in-plane coordinates are mirrored), so a uniform normal prior has two mirror modes,
as the spatial revolute's axis does.

Importing this module (or :mod:`mechppl.models.spatial`) registers the two types. The
latches carry no closed form and no :class:`~mechppl.models.base.Marginal`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Marginal, MechanismType
from mechppl.models.registry import LATCH1, LATCH2, register_type
from mechppl.models.sphere import AxisPrior, angles_from_axis, as_axis_prior, frame

_TOL = 1e-6


@dataclass(frozen=True)
class InPlane(MechanismType):
    """A planar type ``base`` in a plane through the origin with normal n(tilt, azimuth).

    θ = (tilt, azimuth, *θ_base); the configuration, its names, units and joint box are
    the base type's; positions and targets (3,) [m]. See the module docstring.
    """

    base: MechanismType = field(default=LATCH1)
    name: str = field(default="", init=False)
    dim: int = field(default=3, init=False)
    marginal: Marginal | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        b = self.base
        if b.dim != 2:
            raise ValueError(f"InPlane lifts a planar type; {b.name!r} has dim {b.dim}")
        set_ = object.__setattr__
        set_(self, "name", f"{b.name}-3d")
        set_(self, "param_names", ("tilt", "azimuth", *b.param_names))
        set_(self, "param_units", ("rad", "rad", *b.param_units))
        periods = tuple(b.param_periods) or (None,) * b.n_params
        set_(self, "param_periods", (None, 2 * math.pi, *periods))
        set_(self, "config_names", b.config_names)
        set_(self, "config_units", b.config_units)
        set_(self, "angular", b.angular)

    # ------------------------------------------------------------- the plane
    @staticmethod
    def plane(theta):
        """The frame R (3, 3) = (e₁, e₂, n) of θ's plane."""
        return frame(theta[0], theta[1])

    @staticmethod
    def to_plane(theta, q):
        """q (3,) [m] in the plane's coordinates: (e₁·q, e₂·q) (2,) — its projection."""
        R = frame(theta[0], theta[1])
        return jnp.stack([jnp.dot(R[:, 0], q), jnp.dot(R[:, 1], q)])

    @staticmethod
    def from_plane(theta, p):
        """The point (3,) [m] at plane coordinates p (2,): p₁ e₁ + p₂ e₂."""
        R = frame(theta[0], theta[1])
        return p[0] * R[:, 0] + p[1] * R[:, 1]

    # ------------------------------------------------------------- kinematics
    def start(self, theta):
        return self.base.start(theta[2:])

    def handle(self, theta, x):
        return self.from_plane(theta, self.base.handle(theta[2:], x))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self.base.step(theta[2:], x, self.to_plane(theta, target), controller)

    def substep(self, theta, x, target, delta):
        return self.base.substep(theta[2:], x, self.to_plane(theta, target), delta)

    def project(self, theta, x):
        return self.base.project(theta[2:], x)

    def config_scale(self, theta, x):
        return self.base.config_scale(theta[2:], x)

    def orientation(self, theta, x):
        """The planar grasp's rotation turned into the plane: R O_base Rᵀ (3, 3); exactly I
        for a base that only translates (its orientation is the default)."""
        if type(self.base).orientation is MechanismType.orientation:
            return MechanismType.orientation(self, theta, x)
        R = self.plane(theta)
        return R @ self.base.orientation(theta[2:], x) @ R.T

    # ------------------------------------------------------------- priors, checks
    def prior(self, normal="uniform") -> AxisPrior:
        """θ's prior: the plane's normal (``"uniform"``, an
        :func:`~mechppl.models.sphere.axis_prior` such as ``axis_prior((0, 0, 1), 10)`` —
        a horizontal plane ± 10° — or ``(mean, within_deg)``), then the base type's uniform
        prior box; event shape (2 + n_params_base,)."""
        with jax.ensure_compile_time_eval():  # concrete bounds inside a filter's trace too
            bp = self.base.default_prior()
        low = np.asarray(getattr(getattr(bp, "base_dist", bp), "low", None), dtype=float)
        high = np.asarray(getattr(getattr(bp, "base_dist", bp), "high", None), dtype=float)
        if low.shape != (self.base.n_params,) or high.shape != low.shape:
            raise ValueError(
                f"{self.name}: the base type's default prior must be a uniform box over its "
                f"{self.base.n_params} parameters"
            )
        return as_axis_prior(normal).with_box(low, high)

    def default_prior(self):
        """The normal uniform on S², the planar type's own box after it."""
        return self.prior()

    def validate(self, theta):
        arr = super().validate(theta)
        self.base.validate(arr[2:])
        return arr

    def from_explicit(self, normal=(0.0, 0.0, 1.0), **planar) -> np.ndarray:
        """θ from the plane's normal (3,) (any nonzero length) and the base type's explicit
        parameters. A point among them may be given in the plane's coordinates (2,) or in
        space (3,): it must then lie in the plane through the origin ⟂ ``normal``."""
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-12:
            raise ValueError(f"{self.name}: normal must be a nonzero direction; got {normal!r}")
        tilt, az = (float(v) for v in angles_from_axis(n / np.linalg.norm(n)))
        R = np.asarray(frame(tilt, az), dtype=float)
        args = {}
        for k, v in planar.items():
            arr = np.asarray(v, dtype=float)
            if arr.shape == (3,):
                off = abs(float(arr @ R[:, 2]))
                if off > _TOL:
                    raise ValueError(
                        f"{self.name}: {k} lies {off:.4g} m off the plane ⟂ the normal through "
                        "the origin"
                    )
                v = (float(arr @ R[:, 0]), float(arr @ R[:, 1]))
            args[k] = v
        return np.concatenate([[tilt, az], self.base.from_explicit(**args)])

    def explicit(self, theta):
        """The plane's normal (3,) and its angle from vertical [°], then the base type's
        explicit parameters with each point (2,) lifted into space (3,) [m]; in-plane
        angles stay measured from e₁."""
        th = jnp.asarray(theta)
        R = np.asarray(self.plane(th), dtype=float)
        out = {"normal": tuple(float(v) for v in R[:, 2]), "tilt_deg": math.degrees(float(th[0]))}
        for k, v in self.base.explicit(np.asarray(theta, dtype=float)[2:]).items():
            if isinstance(v, tuple) and len(v) == 2:
                v = tuple(float(c) for c in v[0] * R[:, 0] + v[1] * R[:, 1])
            out[k] = v
        return out

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """The base type's locus (M, 2) lifted into the plane (M, 3)."""
        pts = np.asarray(self.base.locus(np.asarray(theta, dtype=float)[2:], n), dtype=float)
        R = np.asarray(self.plane(jnp.asarray(theta, dtype=float)), dtype=float)
        return pts[:, :1] * R[:, 0] + pts[:, 1:2] * R[:, 1]


LATCH_1_3D = register_type(InPlane(LATCH1))
LATCH_2_3D = register_type(InPlane(LATCH2))

#: The two latches in space, in the planar Table 3.1's order.
SPATIAL_LATCHES: tuple[MechanismType, ...] = (LATCH_1_3D, LATCH_2_3D)


def direction_params(kind) -> tuple[int, int] | None:
    """The chart (tilt, azimuth) indices in θ of a type's direction on S², the one a prior
    "on the sphere" is about: its ``axis_params`` (a 3-D hinge's axis, a drawer's line), or
    (0, 1) for a latch in a plane (:class:`InPlane`: the plane's normal, the first argument
    of its ``prior``; the bank does not fold it as an axis); ``None`` without one."""
    if getattr(kind, "axis_params", None) is not None:
        return tuple(kind.axis_params)
    return (0, 1) if isinstance(kind, InPlane) else None
