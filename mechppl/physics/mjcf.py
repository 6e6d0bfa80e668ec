"""MJCF models of the mechanism types: articulated bodies with contact, friction and a
compliant gripper (the thesis's Bullet setting, §3.2.4; ``docs/physics.md``).

Every mechanism is built from the *same* parameters as its kinematic twin
(:class:`~mechppl.models.base.Mechanism`): the handle is a small sphere (the pin the
gripper holds) at the kinematic handle position, in a horizontal plane at height
:data:`PLANE_Z`; the joints are the kinematic chain's joints, with joint zero at the
anchored start configuration x₀ (so qpos = 0 is x₀ and the handle starts at the origin):

* **free** — a puck on a table (slide joints x, y, z; gravity presses it on the table;
  Coulomb friction μ = ``table_friction``, frictionless when μ = 0);
* **fixed** — the handle welded to the world (a geom of the world body);
* **revolute** — a hinge at the pivot, the handle at radius r;
* **prismatic** — a slide joint along φ through the origin (no stops, as the kinematic
  type);
* **latch-1** — hinge at the pivot (unlimited), then a slide along the arm with range
  [0, β_L] (joint coordinate β − β_L ∈ [−β_L, 0]);
* **latch-2** — slide along u with range β1_L ± 0.3 m, then a slide along v with range
  [0, β2_L];
* **revolute-stops**, **prismatic-stops** — the revolute's hinge and the prismatic's
  slide with MuJoCo's joint range at the stops (``mechppl.models.stops``);
* **revolute-spring**, **prismatic-spring** — the same joints with a spring toward the
  start (MuJoCo's joint stiffness, k_s r² for the hinge; ``mechppl.models.springs``);
* **revolute-friction**, **prismatic-friction** — the same joints with the type's dry
  friction added to the preset's (``frictionloss``; ``mechppl.models.friction``).

**The catch is real geometry** (SPEC §3, ``docs/physics.md``): two convex walls the pin
collides with. Their outer faces stop the pin's centre exactly at c1 = c1_L ± w (as the
kinematic walls); their inner faces form a slot the pin fits with ``catch_gap`` of
clearance (the kinematic rule "inside the catch only c2 moves"), chamfered at the mouth
so a pin entering between the walls is guided into the slot. The walls span
c2 ∈ [c2_L − d, c2_L] for the pin's centre; the closed end c2 = c2_L is the second joint's
stop.

**The gripper** is a mocap body joined to the handle by a zero-length spring-damper (a
spatial tendon, stiffness ``gripper_stiffness`` [N/m], damping ``gripper_damping``
[N s/m]); the controller moves the mocap body (:mod:`mechppl.physics.world`), so a blocked
handle leaves the gripper pressing, not teleporting.

Joint damping and dry friction are given per metre of *handle travel*
(``joint_damping`` [N s/m], ``joint_friction`` [N]); a hinge whose handle sits at radius ρ
gets ρ² · damping [N m s/rad] and ρ · friction [N m] (Latch 1 at its latched radius).

Other types: register a builder with :func:`register_builder` (see
:class:`PhysicsBody` for what a builder returns; ``docs/custom_mechanisms.md``). An MJCF
body is a physics-layer object, so the builders live here, keyed by the type's name (the
type's JAX closed forms are on the type itself, :class:`~mechppl.models.base.Marginal`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np

from mechppl.models.base import Mechanism

#: height of the mechanisms' plane above the table [m] (the free puck rests on the table)
PLANE_Z = 0.05
#: radius of the free body's puck [m]
PUCK_RADIUS = 0.02


@dataclass(frozen=True)
class PhysicsParams:
    """Physical settings of a physics world (units in brackets; defaults: ``"ideal"``).

    Attributes:
        handle_mass: mass at the handle [kg].
        link_mass: mass of each intermediate link of a chain [kg].
        joint_damping: viscous damping per metre of handle travel [N s/m].
        joint_friction: dry (Coulomb) joint friction, as a force at the handle [N].
        table_friction: Coulomb coefficient of the free puck on the table [-].
        gripper_stiffness: the gripper's spring [N/m].
        gripper_damping: the gripper's damper [N s/m]; ``None`` = critical for the handle
            mass, 2 √(k m).
        gripper_force_limit: the largest force the gripper exerts [N] (a compliant
            controller saturates: a blocked handle is pressed with at most this force).
        substep_time: simulated time of one controller sub-step [s] (the gripper moves Δ
            per sub-step: Δ / substep_time is its speed).
        settle_time: simulated time the gripper holds still after the last sub-step [s].
        timestep: MuJoCo time step [s].
        handle_radius: radius of the handle's pin [m].
        catch_gap: clearance of the pin in the catch's slot [m].
        gravity: the acceleration of gravity, along −z [m/s²] (it is ⟂ the planar
            types' plane; a spatial type's lid or sloped drawer feels it).
    """

    handle_mass: float = 0.5
    link_mass: float = 0.05
    joint_damping: float = 5.0
    joint_friction: float = 0.0
    table_friction: float = 0.0
    gripper_stiffness: float = 2000.0
    gripper_damping: float | None = None
    gripper_force_limit: float = 20.0
    substep_time: float = 0.02
    settle_time: float = 1.0
    timestep: float = 0.004
    handle_radius: float = 0.004
    catch_gap: float = 0.0005
    gravity: float = 9.81

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name == "gripper_damping":
                continue
            v = float(v)
            positive = f.name in (
                "handle_mass",
                "link_mass",
                "gripper_stiffness",
                "gripper_force_limit",
                "substep_time",
                "timestep",
                "handle_radius",
            )
            if not math.isfinite(v) or v < 0 or (positive and v == 0):
                need = "positive" if positive else "non-negative"
                raise ValueError(f"physics {f.name} must be finite and {need}; got {v!r}")
            object.__setattr__(self, f.name, v)
        if self.substep_time < self.timestep:
            raise ValueError(
                f"physics substep_time ({self.substep_time:g} s) must be at least one "
                f"timestep ({self.timestep:g} s)"
            )

    @property
    def damping(self) -> float:
        """The gripper's damper [N s/m] (critical if not given)."""
        if self.gripper_damping is not None:
            return float(self.gripper_damping)
        return 2.0 * math.sqrt(self.gripper_stiffness * self.handle_mass)

    @property
    def steps_per_substep(self) -> int:
        return max(1, round(self.substep_time / self.timestep))

    @property
    def settle_steps(self) -> int:
        return round(self.settle_time / self.timestep)

    def with_(self, **changes) -> PhysicsParams:
        """A copy with some settings changed."""
        return replace(self, **changes)


#: Named settings: ``ideal`` (no friction, a stiff gripper — where physics and kinematics
#: must agree within a few mm) and ``realistic`` (friction, compliance, damping).
PHYSICS_PRESETS: dict[str, PhysicsParams] = {
    "ideal": PhysicsParams(),
    "realistic": PhysicsParams(
        joint_damping=10.0,
        joint_friction=1.0,
        table_friction=0.3,
        gripper_stiffness=300.0,
    ),
}


def get_physics(name: str | PhysicsParams) -> PhysicsParams:
    """A physics preset by name (``ideal``, ``realistic``), or the params given."""
    if isinstance(name, PhysicsParams):
        return name
    if name not in PHYSICS_PRESETS:
        raise ValueError(f"unknown physics setting {name!r} (known: {', '.join(PHYSICS_PRESETS)})")
    return PHYSICS_PRESETS[name]


@dataclass(frozen=True)
class PhysicsBody:
    """What a builder returns: a mechanism's bodies, and its joint ↔ configuration maps.

    Attributes:
        xml: MJCF elements inside ``<worldbody>``; must contain a site named ``handle``.
        to_qpos: configuration x (n_config,) -> qpos (nq,) (the joints at rest there).
        from_qpos: qpos (nq,) -> configuration x (n_config,).
        handle_z: height of the handle site [m] (the gripper's plane).
        origin: a spatial type's origin (3,) [m] in the world — the handle's start, from
            which positions are read in 3-D; ``None`` for a planar type (positions are the
            site's (x, y)).
    """

    xml: str
    to_qpos: Callable[[np.ndarray], np.ndarray]
    from_qpos: Callable[[np.ndarray], np.ndarray]
    handle_z: float = PLANE_Z
    origin: tuple | None = None


#: type name -> builder ``(mechanism, params) -> PhysicsBody``
BUILDERS: dict[str, Callable[[Mechanism, PhysicsParams], PhysicsBody]] = {}


def register_builder(name, builder=None, *, overwrite: bool = False):
    """Register the MJCF builder ``(mechanism, params) -> PhysicsBody`` of a mechanism type
    (its name or the type; usable as a decorator)."""
    name = getattr(name, "name", name)

    def add(fn):
        if name in BUILDERS and not overwrite:
            raise ValueError(f"a physics builder for {name!r} is already registered")
        BUILDERS[name] = fn
        return fn

    return add if builder is None else add(builder)


def _f(v) -> str:
    return " ".join(f"{float(u):.9g}" for u in np.atleast_1d(v))


def _wrap(a):
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def _handle_geom(p: PhysicsParams, collide: bool) -> str:
    bits = 'contype="2" conaffinity="2"' if collide else 'contype="0" conaffinity="0"'
    return (
        f'<geom name="pin" type="sphere" size="{_f(p.handle_radius)}" mass="{_f(p.handle_mass)}" '
        f'{bits} condim="1" rgba="0.9 0.2 0.2 1"/><site name="handle" size="0.002"/>'
    )


def _link(length: float, p: PhysicsParams, axis="1 0 0") -> str:
    end = np.asarray([float(v) for v in axis.split()]) * length
    return (
        f'<geom type="capsule" fromto="0 0 0 {_f(end)}" size="0.003" '
        f'mass="{_f(p.link_mass)}" contype="0" conaffinity="0" rgba="0.5 0.5 0.5 1"/>'
    )


def _joint(name, kind, axis, p: PhysicsParams, scale=1.0, rng=None, stiffness=None) -> str:
    """A joint with damping/friction per metre of handle travel (``scale`` = radius for a
    hinge); ``stiffness`` [N/m at the handle] adds a spring toward joint zero (the start)."""
    damping = p.joint_damping * scale**2
    friction = p.joint_friction * scale
    lim = f' limited="true" range="{_f(rng)}"' if rng is not None else ' limited="false"'
    spring = "" if stiffness is None else f' stiffness="{_f(stiffness * scale**2)}" springref="0"'
    return (
        f'<joint name="{name}" type="{kind}" axis="{axis}" damping="{_f(damping)}" '
        f'frictionloss="{_f(friction)}"{lim}{spring}/>'
    )


@register_builder("free")
def _build_free(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    mu = p.table_friction
    contact = f'condim="3" friction="{_f(mu)} 0.005 0.0001"' if mu > 0 else 'condim="1"'
    z0 = PUCK_RADIUS
    xml = (
        f'<body name="puck" pos="0 0 {_f(z0)}">'
        + _joint("x", "slide", "1 0 0", p)
        + _joint("y", "slide", "0 1 0", p)
        + '<joint name="z" type="slide" axis="0 0 1" limited="false"/>'
        f'<geom name="puck" type="sphere" size="{_f(PUCK_RADIUS)}" mass="{_f(p.handle_mass)}" '
        f'contype="1" conaffinity="1" {contact} rgba="0.9 0.2 0.2 1"/>'
        '<site name="handle" size="0.002"/></body>'
    )
    # at rest the puck sinks into the table by its (soft) contact's penetration; z starts 0
    return PhysicsBody(
        xml,
        lambda x: np.array([x[0], x[1], 0.0]),
        lambda q: np.array([q[0], q[1]]),
        handle_z=z0,
    )


@register_builder("fixed")
def _build_fixed(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    xml = (
        f'<geom name="pin" type="sphere" pos="0 0 {_f(PLANE_Z)}" size="{_f(p.handle_radius)}" '
        'contype="0" conaffinity="0" rgba="0.9 0.2 0.2 1"/>'
        f'<site name="handle" pos="0 0 {_f(PLANE_Z)}" size="0.002"/>'
    )
    return PhysicsBody(xml, lambda x: np.zeros(0), lambda q: np.zeros(0))


def door_xml(r: float, a0: float, p: PhysicsParams, **joint) -> str:
    """A planar door: a hinge at the pivot −r(cos α₀, sin α₀) (joint zero = the start),
    the link and the handle at radius r; ``joint``: :func:`_joint`'s ``rng``/``stiffness``
    (the joint types of ``mechppl.physics.joints``)."""
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    return (
        f'<body name="door" pos="{_f(piv)} {_f(PLANE_Z)}" euler="0 0 {_f(a0)}">'
        + _joint("hinge", "hinge", "0 0 1", p, scale=r, **joint)
        + _link(r, p)
        + f'<body name="handle" pos="{_f(r)} 0 0">{_handle_geom(p, False)}</body></body>'
    )


def drawer_xml(phi: float, p: PhysicsParams, **joint) -> str:
    """A planar drawer: a slide along φ through the origin; ``joint`` as :func:`door_xml`."""
    return (
        f'<body name="drawer" pos="0 0 {_f(PLANE_Z)}" euler="0 0 {_f(phi)}">'
        + _joint("slide", "slide", "1 0 0", p, **joint)
        + _handle_geom(p, False)
        + "</body>"
    )


@register_builder("revolute")
def _build_revolute(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    r, a0 = mech.theta
    xml = door_xml(r, a0, p)
    return PhysicsBody(
        xml,
        lambda x: np.array([_wrap(x[0] - a0)]),
        lambda q: np.array([_wrap(q[0] + a0)]),
    )


@register_builder("prismatic")
def _build_prismatic(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    (phi,) = mech.theta
    return PhysicsBody(drawer_xml(phi, p), lambda x: np.array([x[0]]), lambda q: np.array([q[0]]))


def _catch_xml(
    origin, e1, e2, c1_of, c2_lo: float, c2_hi: float, c2_mid: float, p: PhysicsParams
) -> str:
    """Two convex walls (mesh prisms) of a catch; ``c1_of(c2, side, face)`` gives the
    chain's first coordinate of a wall vertex in metres of handle travel along ``e2``
    (the direction of c1), ``e1`` the direction of c2 (both (2,) unit vectors)."""
    out = []
    dz = 0.02
    for side in (+1, -1):
        pts = []
        # outer face at c2_lo, c2_hi; inner (slot) face at c2_hi, c2_mid (chamfer below)
        for c2, face in ((c2_lo, "outer"), (c2_hi, "outer"), (c2_hi, "inner"), (c2_mid, "inner")):
            xy = origin + c2 * e1 + c1_of(c2, side, face) * e2
            pts.append(xy)
        verts = []
        for z in (PLANE_Z - dz, PLANE_Z + dz):
            for xy in pts:
                verts.extend([xy[0], xy[1], z])
        name = f"wall{'p' if side > 0 else 'm'}"
        out.append((name, verts))
    assets = "".join(f'<mesh name="{n}" vertex="{_f(v)}"/>' for n, v in out)
    geoms = "".join(
        f'<geom name="{n}" type="mesh" mesh="{n}" contype="2" conaffinity="2" '
        'condim="1" rgba="0.2 0.4 0.9 0.6"/>'
        for n, _ in out
    )
    return f"<!--asset-->{assets}<!--/asset-->" + geoms


@register_builder("latch-1")
def _build_latch1(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    kind = mech.kind
    r, aL, bL = mech.theta
    rho_L = r + bL
    piv = -rho_L * np.array([math.cos(aL), math.sin(aL)])
    e = np.array([math.cos(aL), math.sin(aL)])
    n = np.array([-e[1], e[0]])
    w1 = kind.catch_width / rho_L
    d, rh, gap = kind.catch_depth, p.handle_radius, p.catch_gap
    c2_lo, c2_hi = rho_L - d + rh, rho_L + rh + 0.005
    c2_mid = min(c2_lo + 0.6 * (c2_hi - c2_lo), c2_lo + 0.015)

    def c1_of(rho, side, face):
        # outer: the radial line at angle side·w1, moved toward the latch line by the pin
        # radius (in the e-n frame the point is rho (cos w1, side sin w1) + rh (sin w1,
        # -side cos w1)); its n-coordinate is what we return (e-coordinate ≈ rho)
        if face == "outer":
            return side * (rho * math.sin(w1) - rh * math.cos(w1))
        return side * (rh + gap)

    catch = _catch_xml(piv, e, n, c1_of, c2_lo, c2_hi, c2_mid, p)
    xml = (
        f'<body name="arm" pos="{_f(piv)} {_f(PLANE_Z)}" euler="0 0 {_f(aL)}">'
        + _joint("hinge", "hinge", "0 0 1", p, scale=rho_L)
        + _link(r, p)
        + f'<body name="slider" pos="{_f(rho_L)} 0 0">'
        + _joint("arm", "slide", "1 0 0", p, rng=(-bL, 0.0))
        + _link(-bL, p)
        + _handle_geom(p, True)
        + "</body></body>"
        + catch
    )
    return PhysicsBody(
        xml,
        lambda x: np.array([_wrap(x[0] - aL), np.clip(x[1], 0.0, bL) - bL]),
        lambda q: np.array([_wrap(q[0] + aL), q[1] + bL]),
    )


@register_builder("latch-2")
def _build_latch2(mech: Mechanism, p: PhysicsParams) -> PhysicsBody:
    kind = mech.kind
    aa, b1, b2 = mech.theta
    u = np.array([math.cos(aa), math.sin(aa)])
    v = np.array([-u[1], u[0]])
    a = -(b1 * u + b2 * v)
    w, d, rh, gap = kind.catch_width, kind.catch_depth, p.handle_radius, p.catch_gap
    c2_lo, c2_hi = b2 - d + rh, b2 + rh + 0.005
    c2_mid = min(c2_lo + 0.6 * (c2_hi - c2_lo), c2_lo + 0.015)

    def c1_of(c2, side, face):
        return b1 + side * ((w - rh) if face == "outer" else (rh + gap))

    catch = _catch_xml(a, v, u, c1_of, c2_lo, c2_hi, c2_mid, p)
    t = kind.travel
    start1 = a + b1 * u
    xml = (
        f'<body name="rail" pos="{_f(start1)} {_f(PLANE_Z)}" euler="0 0 {_f(aa)}">'
        + _joint("rail", "slide", "1 0 0", p, rng=(-t, t))
        + f'<geom type="sphere" size="0.003" mass="{_f(p.link_mass)}" contype="0" '
        'conaffinity="0"/>'
        + f'<body name="slider" pos="0 {_f(b2)} 0">'
        + _joint("slide", "slide", "0 1 0", p, rng=(-b2, 0.0))
        + _link(-b2, p, axis="0 1 0")
        + _handle_geom(p, True)
        + "</body></body>"
        + catch
    )
    return PhysicsBody(
        xml,
        lambda x: np.array([np.clip(x[0], b1 - t, b1 + t) - b1, np.clip(x[1], 0.0, b2) - b2]),
        lambda q: np.array([q[0] + b1, q[1] + b2]),
    )


def build_mjcf(mech: Mechanism, params: PhysicsParams, timestep: float | None = None):
    """The full MJCF document of ``mech`` with the table and the gripper.

    Returns:
        ``(xml str, PhysicsBody)``.

    Raises:
        ValueError: a type without a registered builder.
    """
    name = mech.kind.name
    if name not in BUILDERS:
        raise ValueError(
            f"no physics model for mechanism type {name!r}; register one with "
            f"mechppl.physics.register_builder (known: {', '.join(BUILDERS)})"
        )
    body = BUILDERS[name](mech, params)
    inner = body.xml
    assets = ""
    if "<!--asset-->" in inner:
        head, rest = inner.split("<!--asset-->", 1)
        assets, tail = rest.split("<!--/asset-->", 1)
        inner = head + tail
    k, c = params.gripper_stiffness, params.damping
    mu = params.table_friction  # MuJoCo takes the larger friction of the two geoms
    table = f'condim="3" friction="{_f(mu)} 0.005 0.0001"' if mu > 0 else 'condim="1"'
    ts = params.timestep if timestep is None else timestep
    xml = (
        '<mujoco model="mechppl"><compiler angle="radian"/>'
        f'<option timestep="{_f(ts)}" gravity="0 0 {_f(-params.gravity)}" '
        'integrator="implicitfast" impratio="10" cone="elliptic"/>'
        # stiff constraints (time constant 2 steps): the gripper's force must not push the
        # pin through a wall or past a joint stop by more than ~0.1 mm
        f'<default><geom solref="{_f(2 * ts)} 1" solimp="0.95 0.99 0.001"/>'
        f'<joint solreflimit="{_f(2 * ts)} 1" solimplimit="0.95 0.99 0.001" '
        f'solreffriction="{_f(2 * ts)} 1" solimpfriction="0.95 0.99 0.001"/></default>'
        f"<asset>{assets}</asset>"
        "<worldbody>"
        '<geom name="table" type="plane" size="1 1 0.01" contype="1" conaffinity="1" '
        f'{table} rgba="0.8 0.8 0.8 1"/>'
        f'<body name="gripper" mocap="true" pos="0 0 {_f(body.handle_z)}">'
        '<site name="gripper" size="0.003"/></body>'
        f"{inner}</worldbody>"
        '<tendon><spatial name="gripper"><site site="gripper"/><site site="handle"/>'
        "</spatial></tendon>"
        # the spring-damper as a force-limited tendon actuator: f = -k L - c dL/dt,
        # clamped to [-F, 0] (L >= 0 is the gripper-handle distance)
        f'<actuator><general name="gripper" tendon="gripper" gainprm="0" biastype="affine" '
        f'biasprm="0 {_f(-k)} {_f(-c)}" forcelimited="true" '
        f'forcerange="{_f(-params.gripper_force_limit)} 0"/></actuator>'
        "</mujoco>"
    )
    return xml, body
