"""MJCF builders of the joint types with physics: stops, springs and dry friction
(``mechppl.models.stops``, ``springs``, ``friction``; ``docs/physics_types.md``) — the
thesis types' hinge and slide (:func:`mechppl.physics.mjcf.door_xml`, ``drawer_xml``) with
MuJoCo's joint range, stiffness and friction loss."""

from __future__ import annotations

import math

import numpy as np

from mechppl.models.base import Mechanism
from mechppl.physics.mjcf import PhysicsBody, PhysicsParams, door_xml, drawer_xml, register_builder


def _body(xml: str, lo=None, hi=None) -> PhysicsBody:
    """One joint whose coordinate is the configuration (joint zero = the start), clipped to
    [lo, hi] on the way in when the joint has stops."""
    if lo is None:
        return PhysicsBody(xml, lambda x: np.array([x[0]]), lambda q: np.array([q[0]]))
    return PhysicsBody(
        xml, lambda x: np.clip(np.asarray(x[:1], float), lo, hi), lambda q: np.array([q[0]])
    )


def _with_friction(p: PhysicsParams, fc) -> PhysicsParams:
    return p.with_(joint_friction=p.joint_friction + float(fc))


@register_builder("revolute-stops")
def _build_revolute_stops(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The revolute's hinge with MuJoCo's joint range [δ_min, δ_max] (joint zero = start)."""
    r, a0, d_lo, d_hi = mech.theta
    return _body(door_xml(r, a0, p, rng=(d_lo, d_hi)), d_lo, d_hi)


@register_builder("prismatic-stops")
def _build_prismatic_stops(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The prismatic's slide with MuJoCo's joint range [β_min, β_max]."""
    phi, lo, hi = mech.theta
    return _body(drawer_xml(phi, p, rng=(lo, hi)), lo, hi)


@register_builder("revolute-spring")
def _build_revolute_spring(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The revolute's hinge with a torsional spring k_s r² toward the start."""
    r, a0, log_k = mech.theta
    return _body(door_xml(r, a0, p, stiffness=math.exp(log_k)))


@register_builder("prismatic-spring")
def _build_prismatic_spring(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The prismatic's slide with a spring k_s toward the start."""
    phi, log_k = mech.theta
    return _body(drawer_xml(phi, p, stiffness=math.exp(log_k)))


@register_builder("revolute-friction")
def _build_revolute_friction(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The revolute's hinge with the type's dry friction F_c (torque F_c r) added."""
    r, a0, fc = mech.theta
    return _body(door_xml(r, a0, _with_friction(p, fc)))


@register_builder("prismatic-friction")
def _build_prismatic_friction(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    """The prismatic's slide with the type's dry friction F_c added."""
    phi, fc = mech.theta
    return _body(drawer_xml(phi, _with_friction(p, fc)))
