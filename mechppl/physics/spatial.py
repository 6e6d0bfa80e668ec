"""MJCF builders of the spatial types (``mechppl.models.spatial``; ``docs/spatial.md``,
"Physics in 3-D"): a hinge about any axis, a slide along any direction, a fixed pin and a
free ball, around an origin :data:`SPACE_ORIGIN` above the table, under gravity. The
physics world reads 3-D positions from that origin (``PhysicsBody.origin``)."""

from __future__ import annotations

import numpy as np

from mechppl.models.base import Mechanism
from mechppl.physics.mjcf import (
    PhysicsBody,
    PhysicsParams,
    _f,
    _handle_geom,
    _joint,
    _wrap,
    register_builder,
)

#: where a spatial type's origin (the handle's start) sits in the world [m]: high enough
#: above the table for a lid or a drawer at any heading to move freely
SPACE_ORIGIN = (0.0, 0.0, 0.5)


def _spatial_xml(pos, axis, kind, handle_at, p: PhysicsParams, scale=1.0) -> str:
    """One body at ``pos`` (world, 3,) with a joint of ``kind`` about/along ``axis`` (3,),
    a link to the handle at ``handle_at`` (body frame, 3,) and the handle there."""
    link = (
        f'<geom type="capsule" fromto="0 0 0 {_f(handle_at)}" size="0.003" '
        f'mass="{_f(p.link_mass)}" contype="0" conaffinity="0" rgba="0.5 0.5 0.5 1"/>'
        if np.linalg.norm(handle_at) > 0
        else ""
    )
    return (
        f'<body name="mech" pos="{_f(pos)}">'
        + _joint("j", kind, _f(axis), p, scale=scale)
        + link
        + f'<body name="handle" pos="{_f(handle_at)}">{_handle_geom(p, False)}</body></body>'
    )


@register_builder("revolute-3d")
def _build_revolute_3d(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """A hinge about the axis n at the pivot, the handle at the origin at the start (joint
    zero = α₀); gravity acts on the handle and the link (a lid, an oven door)."""
    kind, th = mech.kind, np.asarray(mech.theta, float)
    pivot = np.asarray(kind.pivot(th), float)
    _, _, n = (np.asarray(v, float) for v in kind.axes(th))
    o = np.asarray(SPACE_ORIGIN)
    xml = _spatial_xml(o + pivot, n, "hinge", -pivot, p, scale=float(th[2]))
    a0 = float(th[3])
    return PhysicsBody(
        xml,
        lambda x: np.array([_wrap(x[0] - a0)]),
        lambda q: np.array([_wrap(q[0] + a0)]),
        handle_z=o[2],
        origin=SPACE_ORIGIN,
    )


@register_builder("prismatic-3d")
def _build_prismatic_3d(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """A slide along the direction u through the origin (gravity along u·ẑ pulls it)."""
    u = np.asarray(mech.kind.direction(np.asarray(mech.theta, float)), float)
    xml = _spatial_xml(np.asarray(SPACE_ORIGIN), u, "slide", np.zeros(3), p)
    return PhysicsBody(
        xml,
        lambda x: np.array([x[0]]),
        lambda q: np.array([q[0]]),
        handle_z=SPACE_ORIGIN[2],
        origin=SPACE_ORIGIN,
    )


@register_builder("fixed-3d")
def _build_fixed_3d(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    xml = (
        f'<geom name="pin" type="sphere" pos="{_f(SPACE_ORIGIN)}" size="{_f(p.handle_radius)}" '
        'contype="0" conaffinity="0" rgba="0.9 0.2 0.2 1"/>'
        f'<site name="handle" pos="{_f(SPACE_ORIGIN)}" size="0.002"/>'
    )
    return PhysicsBody(
        xml, lambda x: np.zeros(0), lambda q: np.zeros(0), SPACE_ORIGIN[2], SPACE_ORIGIN
    )


@register_builder("free-3d")
def _build_free_3d(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """A ball on three slide joints in space (gravity: the gripper holds its weight)."""
    xml = (
        f'<body name="ball" pos="{_f(SPACE_ORIGIN)}">'
        + _joint("x", "slide", "1 0 0", p)
        + _joint("y", "slide", "0 1 0", p)
        + _joint("z", "slide", "0 0 1", p)
        + _handle_geom(p, False)
        + "</body>"
    )
    return PhysicsBody(
        xml,
        lambda x: np.asarray(x[:3], float),
        lambda q: np.asarray(q[:3], float),
        SPACE_ORIGIN[2],
        SPACE_ORIGIN,
    )


def _in_plane(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """A latch in the plane of normal n (``models.spatial_latch.InPlane``): the planar
    latch's own MJCF (its arm, slider, joint ranges and the catch's walls, built at the
    planar world's height ``PLANE_Z`` with the handle's start at (0, 0, PLANE_Z)) inside a
    body whose frame is R = (e₁, e₂, n) placed so that the planar start lands on
    :data:`SPACE_ORIGIN`: a planar point (x, y, PLANE_Z) sits at SPACE_ORIGIN + R (x, y, 0).
    The joints and their maps to the configuration are the planar ones; gravity acts in
    the plane's tilt (a tilted latch sags toward its low side)."""
    from mechppl.models.rotation import matrix_to_quat
    from mechppl.physics.mjcf import BUILDERS, PLANE_Z

    kind, th = mech.kind, np.asarray(mech.theta, float)
    R = np.asarray(kind.plane(th), float)
    planar = BUILDERS[kind.base.name](Mechanism(kind.base, tuple(th[2:])), p)
    pos = np.asarray(SPACE_ORIGIN) - PLANE_Z * R[:, 2]
    quat = np.asarray(matrix_to_quat(R), float)
    xml = f'<body name="plane" pos="{_f(pos)}" quat="{_f(quat)}">' + planar.xml + "</body>"
    return PhysicsBody(
        xml, planar.to_qpos, planar.from_qpos, handle_z=SPACE_ORIGIN[2], origin=SPACE_ORIGIN
    )


register_builder("latch-1-3d", _in_plane)
register_builder("latch-2-3d", _in_plane)
