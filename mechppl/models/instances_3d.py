"""Mechanisms in three dimensions for ``mechppl simulate`` (issue #23 item 7; docs/logs.md):
a few named 3-D instances, and the lift of a planar thesis instance into its 3-D type.

Names (:data:`SPATIAL_INSTANCE_NAMES`), each anchored (the handle starts at the origin):

* ``3d/lid`` — ``revolute-3d``, a hinge along +x through (0, 0.2, 0) m, r = 0.2 m: the
  handle turns in the plane x = 0 (docs/spatial.md's lid).
* ``3d/oven-door`` — ``revolute-3d``, a horizontal hinge along +x 0.3 m below the handle.
* ``3d/drawer`` — ``prismatic-3d``, horizontal, at a heading of atan2(0.6, 0.8) = 36.9°.
* ``3d/sloped-drawer`` — ``prismatic-3d``, along (0.96, 0, 0.28): 16.3° above the
  horizontal.

:func:`lift` puts a planar mechanism into space as the special case of docs/spatial.md: a
vertical axis (a revolute turns in the horizontal plane: θ = (0, 0, r, α₀)), a horizontal
line (a prismatic at heading φ: θ = (π/2, φ)), the latches in the horizontal plane
(θ = (0, 0, θ_plane)), and free and fixed in R³. On targets with z = 0 the lifted
mechanism moves as the planar one, at z = 0 (tested to 1e-6 m).

Built on first use: importing this module compiles nothing.
"""

from __future__ import annotations

import difflib
import functools
import math

import numpy as np

from mechppl.models.base import Mechanism, format_number

#: the lift's 3-D type and the chart angles put before the planar θ, by planar type
_LIFT = {
    "free": ("free-3d", ()),
    "fixed": ("fixed-3d", ()),
    "revolute": ("revolute-3d", (0.0, 0.0)),
    "prismatic": ("prismatic-3d", (math.pi / 2,)),
    "latch-1": ("latch-1-3d", (0.0, 0.0)),
    "latch-2": ("latch-2-3d", (0.0, 0.0)),
}

SPATIAL_INSTANCE_NAMES: tuple[str, ...] = (
    "3d/lid",
    "3d/oven-door",
    "3d/drawer",
    "3d/sloped-drawer",
)


@functools.cache
def _instances() -> dict[str, Mechanism]:
    from mechppl.models.spatial import PRISMATIC_3D, REVOLUTE_3D

    def rev(name, pivot, axis):
        return Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=pivot, axis=axis), name)

    def pri(name, direction):
        return Mechanism(PRISMATIC_3D, PRISMATIC_3D.from_explicit(direction=direction), name)

    built = [
        rev("3d/lid", (0.0, 0.2, 0.0), (1.0, 0.0, 0.0)),
        rev("3d/oven-door", (0.0, 0.0, -0.3), (1.0, 0.0, 0.0)),
        pri("3d/drawer", (0.8, 0.6, 0.0)),
        pri("3d/sloped-drawer", (0.96, 0.0, 0.28)),
    ]
    return {m.label: m for m in built}


def is_spatial_instance(name) -> bool:
    """Whether ``name`` names a 3-D instance (``3d/...``)."""
    return isinstance(name, str) and name.startswith("3d/")


def get_spatial_instance(name: str) -> Mechanism:
    """A 3-D instance by name (module docstring).

    Raises:
        ValueError: an unknown name, with the closest and the known names.
    """
    if name in SPATIAL_INSTANCE_NAMES:
        return _instances()[name]
    close = difflib.get_close_matches(str(name), SPATIAL_INSTANCE_NAMES, n=2, cutoff=0.5)
    hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
    raise ValueError(
        f"unknown 3-D instance {name!r}{hint} (the 3-D instances: "
        f"{', '.join(SPATIAL_INSTANCE_NAMES)}; or a planar instance with --dim 3)"
    )


def lift(mechanism: Mechanism) -> Mechanism:
    """A planar mechanism as its 3-D type, in the horizontal plane (module docstring).

    Raises:
        ValueError: a type without a 3-D version (a user's planar type), or a 3-D one.
    """
    from mechppl.models import get_type

    name = mechanism.kind.name
    if name not in _LIFT:
        if getattr(mechanism.kind, "dim", 2) == 3:
            raise ValueError(f"{name!r} is already a 3-D type")
        raise ValueError(
            f"{name!r} has no 3-D version (the thesis's six types lift: {', '.join(_LIFT)})"
        )
    kind3, chart = _LIFT[name]
    theta = (*chart, *(float(v) for v in np.asarray(mechanism.theta, dtype=float)))
    return Mechanism(get_type(kind3), theta, label=mechanism.label)


def describe_spatial(mechanism: Mechanism) -> str:
    """One line: the type, the anchored θ and the explicit axis, pivot or direction."""
    kind = mechanism.kind
    theta = ", ".join(
        f"{k}={format_number(v)} {u}"
        for (k, v), u in zip(mechanism.params.items(), kind.param_units, strict=True)
    )
    ex = kind.explicit(np.asarray(mechanism.theta, dtype=float))
    shown = []
    for k in ("axis", "pivot", "radius", "direction", "normal", "tilt_deg"):
        if k in ex:
            v = np.atleast_1d(np.asarray(ex[k], dtype=float))
            text = ", ".join(format_number(float(c)) for c in v)
            shown.append(f"{k}=({text})" if v.size > 1 else f"{k}={text}")
    return f"{kind.name:<12} theta: {theta or '(none)'}" + (
        f" | {', '.join(shown)}" if shown else ""
    )


__all__ = [
    "SPATIAL_INSTANCE_NAMES",
    "describe_spatial",
    "get_spatial_instance",
    "is_spatial_instance",
    "lift",
]
