"""MJCF builders of the joint types with physics: stops, springs and dry friction
(``mechppl.models.stops``, ``springs``, ``friction``; ``docs/physics_types.md``) — the
thesis types' hinge and slide (:mod:`mechppl.physics.mjcf`) with MuJoCo's joint range,
stiffness and friction loss."""

from __future__ import annotations

import math

import numpy as np

from mechppl.models.base import Mechanism
from mechppl.physics.mjcf import (
    PLANE_Z,
    PhysicsBody,
    PhysicsParams,
    _f,
    _handle_geom,
    _joint,
    _link,
    register_builder,
)


@register_builder("revolute-stops")
def _build_revolute_stops(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The revolute's hinge with MuJoCo's joint range [δ_min, δ_max] (joint zero = start)."""
    r, a0, d_lo, d_hi = mech.theta
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    xml = (
        f'<body name="door" pos="{_f(piv)} {_f(PLANE_Z)}" euler="0 0 {_f(a0)}">'
        + _joint("hinge", "hinge", "0 0 1", p, scale=r, rng=(d_lo, d_hi))
        + _link(r, p)
        + f'<body name="handle" pos="{_f(r)} 0 0">{_handle_geom(p, False)}</body></body>'
    )
    return PhysicsBody(
        xml, lambda x: np.clip(np.asarray(x[:1], float), d_lo, d_hi), lambda q: np.array([q[0]])
    )


@register_builder("prismatic-stops")
def _build_prismatic_stops(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The prismatic's slide with MuJoCo's joint range [β_min, β_max]."""
    phi, lo, hi = mech.theta
    xml = (
        f'<body name="drawer" pos="0 0 {_f(PLANE_Z)}" euler="0 0 {_f(phi)}">'
        + _joint("slide", "slide", "1 0 0", p, rng=(lo, hi))
        + _handle_geom(p, False)
        + "</body>"
    )
    return PhysicsBody(
        xml, lambda x: np.clip(np.asarray(x[:1], float), lo, hi), lambda q: np.array([q[0]])
    )


@register_builder("revolute-spring")
def _build_revolute_spring(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The revolute's hinge with a torsional spring k_s r² toward the start."""
    r, a0, log_k = mech.theta
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    xml = (
        f'<body name="door" pos="{_f(piv)} {_f(PLANE_Z)}" euler="0 0 {_f(a0)}">'
        + _joint("hinge", "hinge", "0 0 1", p, scale=r, stiffness=math.exp(log_k))
        + _link(r, p)
        + f'<body name="handle" pos="{_f(r)} 0 0">{_handle_geom(p, False)}</body></body>'
    )
    return PhysicsBody(xml, lambda x: np.array([x[0]]), lambda q: np.array([q[0]]))


@register_builder("prismatic-spring")
def _build_prismatic_spring(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The prismatic's slide with a spring k_s toward the start."""
    phi, log_k = mech.theta
    xml = (
        f'<body name="drawer" pos="0 0 {_f(PLANE_Z)}" euler="0 0 {_f(phi)}">'
        + _joint("slide", "slide", "1 0 0", p, stiffness=math.exp(log_k))
        + _handle_geom(p, False)
        + "</body>"
    )
    return PhysicsBody(xml, lambda x: np.array([x[0]]), lambda q: np.array([q[0]]))


@register_builder("revolute-friction")
def _build_revolute_friction(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The revolute's hinge with the type's dry friction F_c (torque F_c r) added."""
    r, a0, fc = mech.theta
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    q = p.with_(joint_friction=p.joint_friction + float(fc))
    xml = (
        f'<body name="door" pos="{_f(piv)} {_f(PLANE_Z)}" euler="0 0 {_f(a0)}">'
        + _joint("hinge", "hinge", "0 0 1", q, scale=r)
        + _link(r, p)
        + f'<body name="handle" pos="{_f(r)} 0 0">{_handle_geom(p, False)}</body></body>'
    )
    return PhysicsBody(xml, lambda x: np.array([x[0]]), lambda qp: np.array([qp[0]]))


@register_builder("prismatic-friction")
def _build_prismatic_friction(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The prismatic's slide with the type's dry friction F_c added."""
    phi, fc = mech.theta
    q = p.with_(joint_friction=p.joint_friction + float(fc))
    xml = (
        f'<body name="drawer" pos="0 0 {_f(PLANE_Z)}" euler="0 0 {_f(phi)}">'
        + _joint("slide", "slide", "1 0 0", q)
        + _handle_geom(p, False)
        + "</body>"
    )
    return PhysicsBody(xml, lambda x: np.array([x[0]]), lambda qp: np.array([qp[0]]))
