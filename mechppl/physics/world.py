"""``PhysicsWorld``: a true world simulated in MuJoCo, with the kinematic world's interface.

The world a filter is wrong about (``docs/physics.md``): the mechanism of
:mod:`mechppl.physics.mjcf` (joints with damping and dry friction, a puck with table
friction, a catch the pin collides with) pushed by a compliant gripper with the package's
quasi-static controller (SPEC §2, ``Controller(delta, substeps)``):

1. at the start of a push the gripper's commanded point is the handle (the compliant
   controller starts from the measured pose; the system is at rest);
2. in each of the K sub-steps the commanded point moves straight toward the target by
   Δ (at most the remaining distance) and MuJoCo runs ``substep_time`` seconds;
3. the gripper then holds still for ``settle_time`` seconds;
4. the observation is the handle position plus the world's observation noise
   (``observation.sample``, the package's one observation model).

**The force at rest** (#24 item 2). After settling, the gripper's spring-damper actuator
exerts on the handle F = −f (g − h) / ‖g − h‖, f ∈ [−F_cap, 0] MuJoCo's actuator force
(the tendon pulls), g the gripper's point, h the handle: :meth:`PhysicsWorld.push` with
``with_force=True`` returns it (D,) [N], a trace carries it as ``force``, and an
``observation=Pose(position, force=GripperForce(...))`` appends it plus N(0, σ_F² I) to
each observation (drawn with ``fold_in(key, 2)``), (T, D [+ 4] + D): the physics' force,
not the model's F(q, h) — tested against it (mm/N level) in
``tests/physics/test_physics_force.py``.

The world's transition noise σ_trans, if any, perturbs the *commanded target* (an
isotropic 2-D Gaussian [m], the robot's actuation error); the physics adds no
configuration noise of its own. ``bias`` is always 1 (the physics is the bias).

**State.** As in :class:`~mechppl.models.world.World`, the state is the kinematic
configuration x (n_config,) (joint zero = x₀): each push rebuilds the MuJoCo state at rest
from x (the settling time makes the residual velocity negligible — measured in
``docs/physics.md``), so ``step(key, x, target) -> (x', obs)`` is a function of its
arguments, exactly the kinematic world's interface. It runs on the host (NumPy, one
``MjData`` per thread), not inside ``jit``; :mod:`mechppl.simulation.host_loop` drives it in a
closed loop, and :func:`run_many` batches runs over a thread or process pool.
"""

from __future__ import annotations

import functools
import multiprocessing
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import check_targets
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism
from mechppl.models.noise import Noise, check_noise
from mechppl.models.observation import Disc, Gaussian, resolve_observation
from mechppl.models.pose import Pose
from mechppl.models.world import WorldRun
from mechppl.physics.mjcf import PhysicsParams, build_mjcf, get_physics


def walk_gripper(model, data, g0, target, controller, steps_per_substep, place, read=None):
    """The compliant gripper walked from ``g0`` toward ``target`` (D,) [m]: ``controller``'s
    sub-steps of ``delta`` along the line (stopping at the target), each placing the
    gripper's mocap body by ``place(g)`` and stepping MuJoCo ``steps_per_substep`` times.
    ``read()`` (optional) is called after each sub-step. Returns ``(gripper points,
    reads)``, lists of one entry per sub-step when ``read`` is given (else empty) — the
    walk of :meth:`PhysicsWorld.push` and of the third-party objects
    (:mod:`mechppl.physics.external`)."""
    import mujoco

    delta = np.asarray(target, float) - g0
    dist = float(np.hypot(*delta) if delta.shape == (2,) else np.linalg.norm(delta))
    gs, hs = [], []
    for k in range(1, int(controller.substeps) + 1):
        s = min(k * controller.delta, dist)
        g = g0 + (delta * (s / dist) if dist > 0 else 0.0)
        place(g)
        mujoco.mj_step(model, data, nstep=steps_per_substep)
        if read is not None:
            hs.append(read())
            gs.append(g.copy())
    return gs, hs


@dataclass(frozen=True)
class PhysicsWorld:
    """The true mechanism as an articulated body in MuJoCo.

    Args:
        mechanism: the true mechanism (its type needs a builder,
            :data:`mechppl.physics.mjcf.BUILDERS`).
        noise: the world's noise: ``sigma_obs`` on the observation, ``sigma_trans`` on the
            commanded target [m] (default: observation noise 0.01 m, as ``World``).
        physics: :class:`~mechppl.physics.mjcf.PhysicsParams` or a preset name
            (``"ideal"``, ``"realistic"``).
        controller: the compliant controller (Δ per sub-step, K sub-steps).
        observation: the observation model (``None``: ``Gaussian(noise.sigma_obs)``); a
            :class:`~mechppl.models.pose.Pose` with ``sigma_deg`` also reports the grasped
            handle body's orientation relative to its start (MuJoCo's body quaternion),
            R_obs = R Exp(ε): observations (D + 4,).
    """

    mechanism: Mechanism
    noise: Noise = Noise(0.0, 0.01)
    physics: PhysicsParams | str = "ideal"
    controller: Controller = DEFAULT_CONTROLLER
    observation: Gaussian | Disc | None = None
    bias: float = field(default=1.0, init=False)

    def __post_init__(self):
        if not isinstance(self.mechanism, Mechanism):
            raise ValueError(f"mechanism must be a mechppl Mechanism; got {self.mechanism!r}")
        object.__setattr__(self, "noise", check_noise(Noise(*self.noise)))
        object.__setattr__(self, "physics", get_physics(self.physics))
        pose = self.observation if isinstance(self.observation, Pose) else None
        pos = pose.position if pose is not None else self.observation
        pos = resolve_observation(pos, self.noise.sigma_obs, "the physics world")
        keep = pose is not None and not pose.alone  # the handle body's turn, the force
        sd = pose.sigma_deg if keep and pose.orientation else None
        obs = Pose(pos, sd, pose.force) if keep else pos
        object.__setattr__(self, "observation", obs)
        c = self.controller
        if not (c.delta > 0 and int(c.substeps) >= 1):
            raise ValueError(f"controller needs delta > 0 and substeps >= 1; got {c}")
        build_mjcf(self.mechanism, self.physics)  # a type without a builder fails here

    # ------------------------------------------------------------------ MuJoCo
    def _model(self):
        """(MjModel, PhysicsBody, handle site id), built once per world and process."""
        cache = _MODELS.get(self)
        if cache is None:
            import mujoco

            xml, body = build_mjcf(self.mechanism, self.physics)
            model = mujoco.MjModel.from_xml_string(xml)
            cache = (model, body, model.site("handle").id)
            _MODELS[self] = cache
        return cache

    def _data(self):
        import mujoco

        local = _LOCAL.__dict__.setdefault("data", {})
        d = local.get(self)
        if d is None:
            d = local[self] = mujoco.MjData(self._model()[0])
        return d

    def start(self) -> np.ndarray:
        """x₀, (n_config,)."""
        return np.asarray(self.mechanism.start(), dtype=float)

    def push(self, x, target, *, data=None, trace: bool = False, with_force: bool = False):
        """One noise-free push from configuration ``x`` toward ``target`` (D,) [m] (D the
        type's ``dim``: 2 in the plane, 3 for the spatial types).

        Returns:
            ``(x_next (n_config,), handle (D,) [m])``; with ``with_force=True`` also the
            gripper's force on the handle at rest (D,) [N] (module docstring) after the
            handle; with ``trace=True`` also a dict of per-sub-step arrays ``handle``
            (K+1, D), ``gripper`` (K+1, D), the handle's speed after settling ``speed``
            [m/s] and the force at rest ``force`` (D,) [N].
        """
        import mujoco

        model, body, hid = self._model()
        d = self._data() if data is None else data
        p, c = self.physics, self.controller
        mujoco.mj_resetData(model, d)
        if model.nq:
            d.qpos[:] = body.to_qpos(np.asarray(x, float))
        mujoco.mj_forward(model, d)
        g0 = self._read(d, hid, body)
        gs, hs = walk_gripper(
            model,
            d,
            g0,
            target,
            c,
            p.steps_per_substep,
            lambda g: d.mocap_pos.__setitem__(0, self._mocap(g, body)),
            (lambda: self._read(d, hid, body)) if trace else None,
        )
        hs, gs = [g0.copy(), *hs], [g0.copy(), *gs]
        if p.settle_steps:
            mujoco.mj_step(model, d, nstep=p.settle_steps)
        x_next = body.from_qpos(d.qpos.copy()) if model.nq else np.zeros(0)
        h = self._read(d, hid, body)
        # the actuator's force of the last step's forward pass: the state h was read in
        force = self._force(model, d, hid, body) if (with_force or trace) else None
        if not trace:
            return (x_next, h, force) if with_force else (x_next, h)
        mujoco.mj_forward(model, d)
        speed = 0.0
        if model.nv:
            jac = np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, d, jac, None, hid)
            speed = float(np.linalg.norm((jac @ d.qvel)[: self._dim]))
        hs.append(h)
        gs.append(gs[-1])
        tr = {"handle": np.array(hs), "gripper": np.array(gs), "speed": speed, "force": force}
        return (x_next, h, force, tr) if with_force else (x_next, h, tr)

    def _force(self, model, d, hid, body) -> np.ndarray:
        """The gripper's force on the handle (D,) [N] in the current (forwarded) state:
        −f (g − h) / L, f the actuator's (tendon) force ≤ 0, g and h the sites."""
        gid = model.site("gripper").id
        v = d.site_xpos[gid] - d.site_xpos[hid]
        L = float(np.linalg.norm(v))
        f3 = np.zeros(3) if L == 0.0 else -float(d.actuator_force[0]) * v / L
        return f3[:2].copy() if body.origin is None else f3

    # ------------------------------------------------------------- world API
    def step(self, key, x, target):
        """One action from configuration ``x``: returns ``(x_next, observation)``.

        Args:
            key: PRNG key (the target's perturbation and the observation noise).
            x: the current configuration (n_config,) (e.g. ``start()``).
            target: the absolute target (2,) [m].

        Returns:
            ``(x_next (n_config,) NumPy, observation (2,) NumPy)`` [m].

        Raises:
            ValueError: ``x`` or ``target`` of the wrong shape or not finite.
        """
        x_next, obs, _ = self._step(key, x, target)
        return x_next, obs

    def _step(self, key, x, target):
        """:meth:`step`, also returning the handle (2,) the physics left [m]."""
        kind = self.mechanism.kind
        x = _check(x, (kind.n_config,), "x", f"the {kind.name} configuration {kind.config_names}")
        D = self._dim
        target = _check(
            target, (D,), "target", f"an absolute target ({'x, y, z'[: 3 * D - 2]}) [m]"
        )
        k_obs, eps = _split_normal(key, D)
        if self.noise.sigma_trans > 0:
            target = target + self.noise.sigma_trans * np.asarray(eps, float)
        wants = isinstance(self.observation, Pose) and self.observation.force is not None
        x_next, h, force = (
            self.push(x, target, with_force=True) if wants else (*self.push(x, target), None)
        )
        if isinstance(self.observation, Pose):
            pose = self.observation
            R = jnp.asarray(self._turn(self._data()), jnp.float32) if pose.orientation else None
            base = Pose(pose.position, pose.sigma_deg) if pose.orientation else pose.position
            h32 = jnp.asarray(h, jnp.float32)
            o = base.sample(k_obs, h32) if R is None else base.sample(k_obs, h32, R)
            o = np.asarray(o, float)
            if pose.force is not None:  # the physics' force at rest, plus its noise
                eps = jax.random.normal(jax.random.fold_in(k_obs, 2), (D,), jnp.float32)
                o = np.concatenate([o, force + pose.force.sigma_force * np.asarray(eps, float)])
            return x_next, o, h
        obs = np.asarray(_sample(self.observation, k_obs, jnp.asarray(h, jnp.float32)), float)
        return x_next, obs, h

    def _turn(self, d) -> np.ndarray:
        """The grasped handle body's rotation (3, 3) relative to its start pose, from
        MuJoCo's body quaternion: R(now) R(x₀)ᵀ (world frame; I for a body that only
        translates) — what ``kind.orientation`` predicts."""
        import mujoco

        model, body, hid = self._model()
        bid = int(model.site_bodyid[hid])
        R0 = _START_ROT.get(self)
        if R0 is None:
            d0 = mujoco.MjData(model)
            if model.nq:
                d0.qpos[:] = body.to_qpos(self.start())
            mujoco.mj_forward(model, d0)
            R0 = _START_ROT[self] = _quat_mat(d0.xquat[bid])
        return _quat_mat(d.xquat[bid]) @ R0.T

    def run(self, key, targets, *, check_workspace: bool = True) -> WorldRun:
        """Run an action sequence of absolute targets (T, 2) from x₀ with PRNG ``key``
        (keys as :meth:`mechppl.models.world.World.run`: ``split(key, T)``)."""
        D = self._dim  # the square in the plane, the box in 3-D
        tg = check_targets(targets, workspace=check_workspace, dim=D)
        keys = jax.random.split(key, tg.shape[0])
        x = self.start()
        xs, obs, hs = [x], [], [np.asarray(self.mechanism.handle(x), float)]
        for k, t in zip(keys, tg, strict=True):
            x, o, h = self._step(k, x, t)
            xs.append(x)
            obs.append(o)
            hs.append(h)
        o = self.observation
        width = o.width(self._dim) if isinstance(o, Pose) else self._dim
        return WorldRun(tg, np.array(obs).reshape(-1, width), np.array(xs), np.array(hs))

    def _handle_of(self, x) -> np.ndarray:
        """The handle (2,) of configuration ``x`` in the physics model (MuJoCo's kinematics)."""
        import mujoco

        model, body, hid = self._model()
        d = self._data()
        mujoco.mj_resetData(model, d)
        if model.nq:
            d.qpos[:] = body.to_qpos(np.asarray(x, float))
        mujoco.mj_kinematics(model, d)
        return self._read(d, hid, body)

    @property
    def _dim(self) -> int:
        return int(self.mechanism.kind.dim)

    def _read(self, d, hid, body) -> np.ndarray:
        """The handle site's position (D,) [m] in the mechanism's frame: (x, y) in the
        plane, or the 3-D offset from the mechanism's origin (``body.origin``)."""
        if body.origin is None:
            return d.site_xpos[hid][:2].copy()
        return d.site_xpos[hid][:3] - np.asarray(body.origin, float)

    def _mocap(self, g, body):
        """The gripper's world position for a commanded point ``g`` (D,)."""
        if body.origin is None:
            return (g[0], g[1], body.handle_z)
        return tuple(np.asarray(body.origin, float) + g)

    def describe(self) -> str:
        p = self.physics
        return (
            f"MuJoCo physics world: {self.mechanism.describe()}; gripper "
            f"{p.gripper_stiffness:g} N/m, joint damping {p.joint_damping:g} N s/m, joint "
            f"friction {p.joint_friction:g} N, table friction {p.table_friction:g}"
        )


#: each world's handle body rotation at x₀ (3, 3), for :meth:`PhysicsWorld._turn`
_START_ROT: dict = {}


def _quat_mat(q) -> np.ndarray:
    """The rotation matrix (3, 3) of MuJoCo's unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@functools.partial(jax.jit, static_argnums=1)
def _split_normal(key, dim: int = 2):
    """(observation key, a standard normal (dim,) for the target's perturbation)."""
    k1, k2 = jax.random.split(key)
    return k2, jax.random.normal(k1, (dim,))


@functools.partial(jax.jit, static_argnums=0)
def _sample(observation, key, handle):
    return observation.sample(key, handle)


_MODELS: dict = {}
_LOCAL = threading.local()


def _check(v, shape, name, what) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} ({what}); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values: {arr}")
    return arr


def _run_one(args):
    world, key, targets = args
    return world.run(jnp.asarray(key), targets, check_workspace=False)


def run_many(worlds, keys, targets, *, workers: int = 1, pool: str = "thread", executor=None):
    """Many runs of physics worlds: ``worlds[i].run(keys[i], targets[i])`` for each i.

    Args:
        worlds: a sequence of :class:`PhysicsWorld` (or one, used for every key).
        keys: (R, ...) PRNG keys; targets: (T, 2) or (R, T, 2) absolute targets [m].
        workers: threads or processes (1: in this thread).
        pool: ``"thread"`` or ``"process"`` (spawned processes: JAX does not survive a
            fork).
        executor: an open ``concurrent.futures`` executor to use instead (its start-up
            then is not paid per call).

    Returns:
        list of R :class:`~mechppl.models.world.WorldRun`.
    """
    keys = np.asarray(keys)
    r = keys.shape[0]
    if isinstance(worlds, PhysicsWorld):
        worlds = [worlds] * r
    tg = np.asarray(targets, float)
    tgs = [tg] * r if tg.ndim == 2 else list(tg)
    if not (len(worlds) == len(tgs) == r):
        raise ValueError("worlds, keys and targets must give the same number of runs")
    jobs = list(zip(worlds, keys, tgs, strict=True))
    if executor is not None:
        return list(executor.map(_run_one, jobs))
    if int(workers) <= 1:
        return [_run_one(j) for j in jobs]
    if pool not in ("thread", "process"):
        raise ValueError(f"pool must be 'thread' or 'process'; got {pool!r}")
    if pool == "thread":
        ex = ThreadPoolExecutor(max_workers=int(workers))
    else:
        ex = ProcessPoolExecutor(int(workers), mp_context=multiprocessing.get_context("spawn"))
    with ex as p:
        return list(p.map(_run_one, jobs))
