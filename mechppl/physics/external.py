"""Third-party MuJoCo object models driven by mechppl's compliant gripper (issue #23 item 6;
``docs/spatial.md``, "Third-party object models").

An articulated object from a public asset package (Franka Kitchen's microwave and
cabinets in ``gymnasium-robotics``, Meta-World's door, drawer, window and faucet in
``metaworld``; the optional extra ``objects``) is loaded from its *own* scene file with
:class:`mujoco.MjSpec` and changed only where it must be:

* the robot is removed (the top-level bodies holding the named robot bodies, every mocap
  body, and the scene's actuators, tendons, equality constraints, sensors and keyframes —
  all of them the robot's in these scenes);
* every joint but the driven one is deleted, so the rest of the scene (other doors, the
  kettle's free joint, the oven's knobs) is welded where it stands;
* the driven joint keeps the object's own axis, range, damping, dry friction
  (``frictionloss``), armature, spring (stiffness, springref) and geometry, and the
  object's own time step, solver and contacts;
* our compliant gripper is attached as :func:`mechppl.physics.mjcf.build_mjcf` attaches it: a
  mocap body, a zero-length spatial tendon from it to the handle site, and a force-capped
  affine actuator f = −k L − c L̇ clamped to [−F, 0] (``PhysicsParams``'s
  ``gripper_stiffness``, ``damping``, ``gripper_force_limit``); gravity −9.81 m/s² along −z;
  the implicit-fast integrator (the tendon's damper is then integrated implicitly).

The controller is the package's quasi-static one (:mod:`mechppl.physics.world`): from the
handle, K sub-steps of Δ toward the target, ``substep_time`` each, then ``settle_time``
holding still. The object's state carries over from push to push (an object with dry
friction stays where it was left). Positions are read in the world frame's axes, relative
to the handle's start (the log's frame, ``mechppl.logs``).

**Ground truth** (:class:`GroundTruth`) is read from the compiled model at the start: the
joint's type, its axis in the world frame (``xaxis``), for a hinge the pivot (the foot of
the handle on the axis: the centre of the handle's circle) and the radius (the handle's
distance to the axis), for a slide the direction of travel, and the range with the handle
travel left to each stop [m].

Nothing here imports ``mujoco``'s asset packages at import time; :func:`asset_path` finds
a package's files through :mod:`importlib.util` only when a scene is loaded.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mechppl.models.base import DEFAULT_CONTROLLER, Controller
from mechppl.physics.mjcf import PhysicsParams, get_physics

#: the name of the site our loader adds at the handle (when the object names a geom or a
#: point instead of a site), and of the gripper's mocap body, site, tendon and actuator
HANDLE_SITE = "mechppl_handle"
GRIPPER = "mechppl_gripper"


@dataclass(frozen=True)
class ObjectSpec:
    """Where a third-party object lives and what to drive.

    Attributes:
        name: the benchmark's name for it (e.g. ``"kitchen-microwave"``).
        package: the Python package holding the asset (``"gymnasium_robotics"``).
        path: the scene file, relative to the package's directory.
        joint: the joint to drive (every other joint is removed).
        handle: a site or a geom of the object to hold (a geom gets a site at its centre).
        handle_pos: instead of ``handle``, a point (3,) [m] in the driven joint's body frame.
        robot: bodies of the robot; the top-level body holding each is removed.
        start: the driven joint's start: ``"mid"`` (the middle of its range), ``"default"``
            (the scene's qpos0, often a closed door at its stop) or a value [rad or m].
        source: the package and file, in words (for the report).
    """

    name: str
    package: str
    path: str
    joint: str
    handle: str | None = None
    handle_pos: tuple | None = None
    robot: tuple = ()
    start: str | float = "mid"
    source: str = ""


_KITCHEN = "envs/assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml"


def _kitchen(name, joint, handle, start="mid"):
    return ObjectSpec(
        name,
        "gymnasium_robotics",
        _KITCHEN,
        joint,
        handle=handle,
        robot=("panda0_link0",),
        start=start,
        source="gymnasium-robotics Franka Kitchen (kitchen_env_model.xml)",
    )


def _metaworld(name, scene, joint, handle=None, handle_pos=None, start="mid"):
    return ObjectSpec(
        name,
        "metaworld",
        f"assets/sawyer_xyz/{scene}",
        joint,
        handle=handle,
        handle_pos=handle_pos,
        robot=("base",),
        start=start,
        source=f"metaworld ({scene})",
    )


#: The bundled objects: name -> :class:`ObjectSpec` (``benchmarks/bench_third_party.py``).
OBJECTS: dict[str, ObjectSpec] = {
    o.name: o
    for o in (
        _kitchen("kitchen-microwave", "microwave", "microhandle_site"),
        _kitchen("kitchen-hinge-cabinet", "left_hinge_cabinet", "hinge_site1"),
        _kitchen("kitchen-slide-cabinet", "slide_cabinet", "slide_site"),
        _metaworld("metaworld-door", "sawyer_door_pull.xml", "doorjoint", handle="handle"),
        _metaworld("metaworld-drawer", "sawyer_drawer.xml", "goal_slidey", handle="objGeom"),
        _metaworld(
            "metaworld-window", "sawyer_window.xml", "window_slide", handle_pos=(0, -0.095, 0.014)
        ),
        _metaworld("metaworld-faucet", "sawyer_faucet.xml", "knob_Joint_1", "handleStartClose"),
        # a lever about a horizontal axis (gravity pulls it toward its lower stop)
        _metaworld("metaworld-lever", "sawyer_lever_pull.xml", "LeverAxis", "leverStart"),
        # the microwave closed, as the scene has it: the door starts at its stop
        _kitchen("kitchen-microwave-closed", "microwave", "microhandle_site", start="default"),
    )
}


class GroundTruth(NamedTuple):
    """What the compiled model says of the driven joint, at the start (world axes, metres).

    Attributes:
        kind: ``"hinge"`` or ``"slide"``.
        axis: the joint's axis (3,) in the world frame (unit; a hinge's sign is MuJoCo's).
        pivot: a hinge's circle centre (3,) relative to the handle's start [m] (a point on
            the axis; ``None`` for a slide).
        radius: the handle's distance to a hinge's axis [m] (``None`` for a slide).
        handle: the handle's start (3,) in the world [m].
        q0: the joint's start [rad or m]; range: its (lo, hi), ``None`` if unlimited.
        to_stops: the handle travel from the start to each stop (lo, hi) [m] (arc length
            for a hinge); ``None`` if unlimited.
        damping, frictionloss, stiffness, armature: the joint's own (MuJoCo units).
    """

    kind: str
    axis: np.ndarray
    pivot: np.ndarray | None
    radius: float | None
    handle: np.ndarray
    q0: float
    range: tuple | None
    to_stops: tuple | None
    damping: float
    frictionloss: float
    stiffness: float
    armature: float


def asset_path(spec: ObjectSpec) -> Path:
    """The scene file of ``spec`` in its installed package.

    Raises:
        ModuleNotFoundError: the package is not installed (with the install command).
    """
    found = importlib.util.find_spec(spec.package)
    if found is None or not found.submodule_search_locations:
        raise ModuleNotFoundError(
            f"{spec.name}: the asset package {spec.package!r} is not installed; install the "
            "assets without their pinned dependencies: pip install --no-deps "
            "gymnasium-robotics metaworld (docs/spatial.md, 'Third-party object models')"
        )
    path = Path(list(found.submodule_search_locations)[0]) / spec.path
    if not path.is_file():
        raise FileNotFoundError(f"{spec.name}: no scene file {path}")
    return path


def _top(body):
    """The top-level body (a child of the world) holding ``body``."""
    while body.parent is not None and body.parent.name != "world":
        body = body.parent
    return body


def _strip(spec: ObjectSpec, ms):
    """Remove the robot, its actuators and constraints, and every other joint (in place)."""
    tops = []
    for name in spec.robot:
        b = ms.body(name)
        if b is None:
            raise ValueError(f"{spec.name}: no robot body {name!r} in {spec.path}")
        tops.append(_top(b))
    tops += [b for b in ms.bodies if b.mocap]
    for kind in ("actuators", "sensors", "equalities", "tendons", "keys", "excludes", "pairs"):
        for el in list(getattr(ms, kind)):
            ms.delete(el)
    seen = set()
    for b in tops:
        if b.name not in seen:
            seen.add(b.name)
            ms.delete(b)
    if ms.joint(spec.joint) is None:
        raise ValueError(f"{spec.name}: no joint {spec.joint!r} in {spec.path}")
    for j in list(ms.joints):
        if j.name != spec.joint:
            ms.delete(j)


def _handle_site(spec: ObjectSpec, ms):
    """The handle's site in the spec (adding :data:`HANDLE_SITE` for a geom or a point)."""
    if spec.handle is not None:
        s = ms.site(spec.handle)
        if s is not None:
            return s
        g = ms.geom(spec.handle)
        if g is None:
            raise ValueError(f"{spec.name}: no site or geom {spec.handle!r}")
        # the geom's centre, in its body's frame (mesh geoms: their frame's origin)
        return g.parent.add_site(name=HANDLE_SITE, pos=np.array(g.pos, float), size=[0.005] * 3)
    if spec.handle_pos is None:
        raise ValueError(f"{spec.name}: give handle (a site or geom) or handle_pos")
    body = ms.joint(spec.joint).parent
    return body.add_site(name=HANDLE_SITE, pos=np.asarray(spec.handle_pos, float), size=[0.005] * 3)


class ObjectScene:
    """A third-party object with our gripper on its handle (module docstring).

    Args:
        spec: an :class:`ObjectSpec` (or a name in :data:`OBJECTS`).
        physics: the gripper's settings (``PhysicsParams`` or a preset name; only the
            gripper's stiffness, damping, force limit and the controller's sub-step and
            settling times are used — the object keeps its own joint and contact physics).
        controller: the compliant controller (Δ per sub-step, K sub-steps).
    """

    def __init__(self, spec, physics="ideal", controller: Controller = DEFAULT_CONTROLLER):
        import mujoco

        self.spec = OBJECTS[spec] if isinstance(spec, str) else spec
        self.physics: PhysicsParams = get_physics(physics)
        self.controller = controller
        ms = mujoco.MjSpec.from_file(str(asset_path(self.spec)))
        _strip(self.spec, ms)
        site = _handle_site(self.spec, ms)
        site_name = site.name
        ms.option.gravity = np.array([0.0, 0.0, -float(self.physics.gravity)])
        ms.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        # where the handle is at the start: compile once without the gripper
        m0 = ms.compile()
        d0 = mujoco.MjData(m0)
        j0 = m0.joint(self.spec.joint).id
        q0 = self._start_q(m0, j0)
        d0.qpos[m0.jnt_qposadr[j0]] = q0
        mujoco.mj_forward(m0, d0)
        h0 = d0.site(site_name).xpos.copy()
        g = ms.worldbody.add_body(name=GRIPPER, mocap=True, pos=h0)
        g.add_site(name=GRIPPER, size=[0.003] * 3)
        ten = ms.add_tendon(name=GRIPPER)
        ten.wrap_site(GRIPPER)
        ten.wrap_site(site_name)
        p = self.physics
        act = ms.add_actuator(name=GRIPPER, target=GRIPPER)
        act.trntype = mujoco.mjtTrn.mjTRN_TENDON
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm[0] = 0.0
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.biasprm[:3] = [0.0, -p.gripper_stiffness, -p.damping]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-p.gripper_force_limit, 0.0]
        self.model = ms.compile()
        self.xml = ms.to_xml()
        self.data = mujoco.MjData(self.model)
        self._jid = self.model.joint(self.spec.joint).id
        self._qadr = int(self.model.jnt_qposadr[self._jid])
        self._sid = self.model.site(site_name).id
        self.q0 = q0
        self.reset()
        self.truth = self._truth()

    def _start_q(self, m, j) -> float:
        s = self.spec.start
        lo, hi = (float(v) for v in m.jnt_range[j])
        if s == "default":
            return float(m.qpos0[m.jnt_qposadr[j]])
        if s == "mid":
            if not m.jnt_limited[j]:
                return float(m.qpos0[m.jnt_qposadr[j]])
            return 0.5 * (lo + hi)
        return float(s)

    @property
    def steps_per_substep(self) -> int:
        return max(1, round(self.physics.substep_time / float(self.model.opt.timestep)))

    def reset(self) -> None:
        """The object at its start, at rest, the gripper on the handle."""
        import mujoco

        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = self.q0
        mujoco.mj_forward(self.model, self.data)
        self.origin = self.data.site_xpos[self._sid].copy()
        self.data.mocap_pos[0] = self.origin

    def handle(self) -> np.ndarray:
        """The handle (3,) [m] relative to its start, in the world frame's axes."""
        return self.data.site_xpos[self._sid] - self.origin

    def joint_q(self) -> float:
        """The driven joint's position [rad or m]."""
        return float(self.data.qpos[self._qadr])

    def push(self, target, *, trace: bool = False):
        """One push toward ``target`` (3,) [m] (relative to the handle's start).

        Returns:
            the handle (3,) [m] after settling; with ``trace=True`` also a dict of
            per-sub-step arrays ``handle`` (K+1, 3) and ``q`` (K+1,).
        """
        import mujoco

        from mechppl.physics.world import walk_gripper

        m, d = self.model, self.data
        d.qvel[:] = 0.0
        g0 = self.handle().copy()  # the compliant controller starts from the handle
        q0 = self.joint_q()
        _, read = walk_gripper(
            m,
            d,
            g0,
            target,
            self.controller,
            self.steps_per_substep,
            lambda g: d.mocap_pos.__setitem__(0, self.origin + g),
            (lambda: (self.handle().copy(), self.joint_q())) if trace else None,
        )
        hs = [g0.copy(), *(h for h, _ in read)]
        qs = [q0, *(q for _, q in read)]
        settle = round(self.physics.settle_time / float(m.opt.timestep))
        if settle:
            mujoco.mj_step(m, d, nstep=settle)
        h = self.handle().copy()
        if not trace:
            return h
        hs.append(h)
        qs.append(self.joint_q())
        return h, {"handle": np.array(hs), "q": np.array(qs)}

    def _truth(self) -> GroundTruth:
        import mujoco

        m, d, j = self.model, self.data, self._jid
        kind = {
            int(mujoco.mjtJoint.mjJNT_HINGE): "hinge",
            int(mujoco.mjtJoint.mjJNT_SLIDE): "slide",
        }
        jt = int(m.jnt_type[j])
        if jt not in kind:
            raise ValueError(
                f"{self.spec.name}: joint {self.spec.joint!r} is not a hinge or a slide"
            )
        n = d.xaxis[j] / np.linalg.norm(d.xaxis[j])
        h0 = self.origin.copy()
        rng = tuple(float(v) for v in m.jnt_range[j]) if m.jnt_limited[j] else None
        dof = int(m.jnt_dofadr[j])
        pivot = radius = None
        scale = 1.0
        if kind[jt] == "hinge":
            a = d.xanchor[j]
            centre = a + float(np.dot(h0 - a, n)) * n
            pivot = centre - h0
            radius = float(np.linalg.norm(pivot))
            scale = radius
        stops = None if rng is None else ((rng[0] - self.q0) * scale, (rng[1] - self.q0) * scale)
        return GroundTruth(
            kind[jt],
            n,
            pivot,
            radius,
            h0,
            self.q0,
            rng,
            stops,
            float(m.dof_damping[dof]),
            float(m.dof_frictionloss[dof]),
            float(m.jnt_stiffness[j]),
            float(m.dof_armature[dof]),
        )

    def describe(self) -> str:
        t = self.truth
        geo = (
            f"hinge, axis {np.round(t.axis, 3)}, radius {t.radius:.3f} m"
            if t.kind == "hinge"
            else f"slide along {np.round(t.axis, 3)}"
        )
        stops = (
            "" if t.to_stops is None else f", stops at {t.to_stops[0]:+.3f}/{t.to_stops[1]:+.3f} m"
        )
        return f"{self.spec.name} ({self.spec.source}): {geo}{stops}"


def axis_error_deg(a, b, *, signed: bool = False) -> float:
    """The angle between two directions (3,) [°] (:func:`mechppl.inference.circular.
    line_angle_deg`): a line's sign does not count unless ``signed``."""
    from mechppl.inference.circular import line_angle_deg

    return line_angle_deg(a, b, signed=signed)
