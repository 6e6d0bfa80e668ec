"""The two latches of the thesis (Table 3.1, Fig. 3-1; SPEC §3 "Latch geometry").

A latch is a 2-DOF serial chain in chain coordinates (c1, c2) with a U-shaped catch fixed
in the world around the latched handle position:

* Latch 1 (RevPrisL): c1 = α (revolute, wrapped), c2 = β (prismatic along the arm);
  θ = (r, α_L, β_L); pivot p = −(r+β_L)(cos α_L, sin α_L); h = p + (r+β)(cos α, sin α).
* Latch 2 (PrisPrisL): c1 = β1, c2 = β2 along u = (cos α_axis, sin α_axis) and v = u
  rotated +90°; θ = (α_axis, β1_L, β2_L); axis point a = −(β1_L u + β2_L v);
  h = a + β1 u + β2 v; β1 ∈ [β1_L − 0.3, β1_L + 0.3].

Both start latched at (c1_L, c2_L). The second joint ranges over [0, c2_L]; its closed
end c2 = c2_L is the catch's closed end. The catch has two walls at c1 = c1_L ± w
spanning c2 ∈ [c2_L − d, c2_L] (w = 0.02 m of handle travel, an angle w/(r+β_L) for
Latch 1; d = 0.04 m). Inside the catch only c2 moves (and only below c2_L); from
outside, the walls block c1 while c2 > c2_L − d.

The nominal step is the sub-stepped controller flow (``controller_flow``); one sub-step
moves the handle at most Δ metres: straight toward the target when both joints are free,
along the one free joint (toward the point of that joint's curve nearest the target)
when the other is at a stop or held by the catch.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
from jax.custom_batching import custom_vmap

from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    MechanismType,
    check_anchored,
    clip_norm,
    toward,
    wrap_angle,
)
from mechppl.models.rotation import rot_z

_TOL = 1e-6
#: a latch-1 flow whose handle moved less than this in 10 sub-steps has stopped [m]
_STILL = 1e-7


@dataclass(frozen=True)
class _Latch(MechanismType):
    """Shared catch logic; subclasses give the chain's kinematics in chain coordinates."""

    #: catch half-width [m of handle travel]
    catch_width: float = 0.02
    #: catch depth along c2 [m]
    catch_depth: float = 0.04
    #: wall-crossing guard: a blocked handle is parked this far outside the wall [c1 units]
    _eps: float = 1e-7

    # chain-specific pieces ------------------------------------------------
    # The flow runs in chain-local coordinates with its loop invariants hoisted out of the
    # 100 sub-steps (see benchmarks/bench_simulator.py): ``_setup`` computes the constants
    # of one push, ``_to_local``/``_from_local`` convert configurations, and
    # ``_local_substep`` is one trig-free sub-step.
    def c1_latch(self, theta):
        raise NotImplementedError

    def c2_latch(self, theta):
        raise NotImplementedError

    def half_width(self, theta):
        """Catch half-width in c1 units."""
        raise NotImplementedError

    def d1(self, theta, c1):
        """c1 − c1_L (wrapped for angles)."""
        return c1 - self.c1_latch(theta)

    def clamp_c1(self, theta, c1):
        return c1

    def _setup(self, theta, target):
        raise NotImplementedError

    def _to_local(self, theta, x, k):
        raise NotImplementedError

    def _from_local(self, theta, s, k):
        raise NotImplementedError

    def _local_substep(self, k, s, delta):
        raise NotImplementedError

    # shared -----------------------------------------------------------------
    def start(self, theta):
        return jnp.stack([self.c1_latch(theta), self.c2_latch(theta)])

    def project(self, theta, x):
        c1 = self.clamp_c1(theta, x[0])
        if self.angular[0]:
            c1 = wrap_angle(c1)
        c2 = jnp.clip(x[1], 0.0, self.c2_latch(theta))
        return jnp.stack([c1, c2])

    def in_catch(self, theta, x):
        """Whether configuration x is inside the catch (between the walls, above the mouth)."""
        return (jnp.abs(self.d1(theta, x[0])) < self.half_width(theta)) & (
            x[1] > self.c2_latch(theta) - self.catch_depth
        )

    def substep(self, theta, x, target, delta):
        k = self._setup(theta, target)
        s = self._to_local(theta, self.project(theta, x), k)
        return self._from_local(theta, self._local_substep(k, s, delta), k)

    def step(self, theta, x, target, controller=None):
        controller = controller or DEFAULT_CONTROLLER
        k = self._setup(theta, target)
        s = self._to_local(theta, self.project(theta, x), k)
        return self._from_local(theta, _traced_flow(self, controller)(k, s), k)

    def _flow(self, k, s, controller):
        """All ``controller.substeps`` local sub-steps of one push (called through
        :func:`_traced_flow`). Unroll 10 kept: 5 or 2 give the same bits and a slightly
        smaller program, not measured apart in a study loop (``benchmarks/RESULTS.md``)."""
        return jax.lax.fori_loop(
            0,
            controller.substeps,
            lambda _, s: self._local_substep(k, s, controller.delta),
            s,
            unroll=10,  # fewer loop iterations per chunk; see benchmarks/RESULTS.md
        )

    def _check_catch(self, c2_latch: float, label: str):
        if c2_latch <= 0:
            raise ValueError(f"{self.name}: {label} must be positive; got {c2_latch:.4g} m")
        if c2_latch <= self.catch_depth:
            raise ValueError(
                f"{self.name}: the catch does not fit — {label} = {c2_latch:.4g} m must exceed "
                f"the catch depth d = {self.catch_depth:.4g} m, or the handle can never leave it"
            )


@dataclass(frozen=True)
class Latch1(_Latch):
    """Latch 1 (RevPrisL): a revolute joint followed by a prismatic arm, with a catch.

    θ = (r [m], α_L [rad], β_L [m]); configuration (α [rad], β [m]), β ∈ [0, β_L].
    """

    name: str = field(default="latch-1", init=False)
    param_names: tuple[str, ...] = field(default=("r", "alpha_L", "beta_L"), init=False)
    param_units: tuple[str, ...] = field(default=("m", "rad", "m"), init=False)
    param_periods: tuple = field(default=(None, 2 * math.pi, None), init=False)
    config_names: tuple[str, ...] = field(default=("alpha", "beta"), init=False)
    config_units: tuple[str, ...] = field(default=("rad", "m"), init=False)
    angular: tuple[bool, ...] = field(default=(True, False), init=False)
    r_min: float = 0.05
    r_max: float = 0.8
    beta_min: float = 0.05
    beta_max: float = 0.15

    @staticmethod
    def pivot(theta):
        r, aL, bL = theta[0], theta[1], theta[2]
        return -(r + bL) * jnp.stack([jnp.cos(aL), jnp.sin(aL)])

    def c1_latch(self, theta):
        return theta[1]

    def c2_latch(self, theta):
        return theta[2]

    def half_width(self, theta):
        return self.catch_width / (theta[0] + theta[2])

    def d1(self, theta, c1):
        return wrap_angle(c1 - theta[1])

    def handle(self, theta, x):
        x = self.project(theta, x)
        rho = theta[0] + x[1]
        return self.pivot(theta) + rho * jnp.stack([jnp.cos(x[0]), jnp.sin(x[0])])

    def orientation(self, theta, x):
        """The grasp turns with the link: Rz(α − α_L) (3, 3) about +z (the difference
        wrapped, so exactly I at the start); the prismatic arm does not turn it."""
        return rot_z(self.d1(theta, x[0]))

    def _setup(self, theta, target):
        r, aL, bL = theta[0], theta[1], theta[2]
        ex, ey = jnp.cos(aL), jnp.sin(aL)
        p = self.pivot(theta)
        gx, gy = target[0] - p[0], target[1] - p[1]
        gn = jnp.sqrt(gx * gx + gy * gy)
        ok = gn > 0
        gn1 = jnp.where(ok, gn, 1.0)
        w1 = self.half_width(theta)
        return {
            "r": r,
            "rmax": r + bL,
            "mouth": r + bL - self.catch_depth,
            "ex": ex,
            "ey": ey,
            "gx": gx,
            "gy": gy,
            "hx": jnp.where(ok, gx / gn1, ex),
            "hy": jnp.where(ok, gy / gn1, ey),
            "cw": jnp.cos(w1),
            "co": jnp.cos(w1 + self._eps),
            "so": jnp.sin(w1 + self._eps),
            "ci": jnp.cos(w1 - self._eps),
            "si": jnp.sin(w1 - self._eps),
        }

    def _to_local(self, theta, x, k):
        rho = theta[0] + x[1]
        return rho * jnp.cos(x[0]), rho * jnp.sin(x[0])

    def _from_local(self, theta, z, k):
        zx, zy = z
        c2 = jnp.clip(jnp.sqrt(zx * zx + zy * zy) - theta[0], 0.0, theta[2])
        return jnp.stack([jnp.arctan2(zy, zx), c2])

    def _local_substep(self, k, z, delta):
        """One sub-step on z = handle − pivot, as two scalars (so a vmapped batch is two
        contiguous arrays), without trigonometric functions."""
        zx, zy = z
        ex, ey, r, rmax, mouth = k["ex"], k["ey"], k["r"], k["rmax"], k["mouth"]
        gx, gy = k["gx"], k["gy"]

        def band(x, y, rho):  # |angle(z) − α_L| < w1
            return x * ex + y * ey > rho * k["cw"]

        def side(x, y):
            return jnp.where(ex * y - ey * x >= 0, 1.0, -1.0)

        rho = jnp.sqrt(zx * zx + zy * zy)
        ux, uy = zx / rho, zy / rho
        # 1. both joints free: straight toward the target
        dx, dy = gx - zx, gy - zy
        sc = jnp.minimum(1.0, delta / jnp.maximum(jnp.sqrt(dx * dx + dy * dy), 1e-30))
        fx, fy = zx + sc * dx, zy + sc * dy
        rf = jnp.sqrt(fx * fx + fy * fy)
        # 2. arm at a stop: rotate on the circle toward the target's direction, ≤ delta
        at_stop = (rf < r) | (rf > rmax)
        rs = jnp.clip(rf, r, rmax)
        qx, qy = _rotate_toward(ux, uy, k["hx"], k["hy"], delta / rs)
        nx, ny = jnp.where(at_stop, rs * qx, fx), jnp.where(at_stop, rs * qy, fy)
        # 3. walls seen from outside, and the slot's walls seen from inside below the mouth
        rn = jnp.sqrt(nx * nx + ny * ny)
        band_old, band_new = band(zx, zy, rho), band(nx, ny, rn)
        s_old, s_new = side(zx, zy), side(nx, ny)
        flipped = (s_new != s_old) & (nx * ex + ny * ey > 0)
        crosses = (~band_old) & (band_new | flipped) & (rn > mouth)
        in_slot = band_old & (rn > mouth) & ~band_new
        # parked at a wall: rn (cos w e + side sin w n), n = e rotated +90°
        cw_ = jnp.where(crosses, k["co"], k["ci"])
        sw_ = jnp.where(crosses, s_old * k["so"], s_new * k["si"])
        park = crosses | in_slot
        nx = jnp.where(park, rn * (cw_ * ex - sw_ * ey), nx)
        ny = jnp.where(park, rn * (cw_ * ey + sw_ * ex), ny)
        # 4. inside the catch only the arm moves, and only below the closed end
        inside = band_old & (rho > mouth)
        r_in = jnp.clip(toward(rho, ux * gx + uy * gy, delta), r, rmax)
        return jnp.where(inside, r_in * ux, nx), jnp.where(inside, r_in * uy, ny)

    def _flow(self, k, z, controller):
        """The sub-steps of one push, stopped early once no state of the batch has moved more
        than ``_STILL`` in a block of 10 (a stopped flow stays stopped: fixed target).
        The block stays unrolled in Python: 5 sub-steps per iteration (check every 10)
        give the same bits and 30 % less program but 13–30 % less throughput; an inner
        ``fori_loop`` changes the last bit (``benchmarks/RESULTS.md``)."""
        block = 10

        def body(c):
            i, z, _ = c
            z0 = z
            for _ in range(block):
                z = self._local_substep(k, z, controller.delta)
            moved = jnp.maximum(jnp.abs(z[0] - z0[0]), jnp.abs(z[1] - z0[1])) > _STILL
            return i + block, z, moved

        _, z, _ = jax.lax.while_loop(
            lambda c: (c[0] < controller.substeps) & c[2], body, (0, z, jnp.array(True))
        )
        return z

    def _batched_flow(self, k, z, controller):
        """:meth:`_flow` on a batch (every leaf of ``k`` and ``z`` with one leading axis),
        written as ``vmap`` would batch it — every sub-step computed for every state, a
        state's carry kept once its own block stops — but traced once, not re-batched by
        ``while_loop``'s batching rule at every ``vmap`` level (:func:`_traced_flow`)."""
        block = 10
        n = z[0].shape[0]

        def live(c):
            return (c[0] < controller.substeps) & c[2]

        def body(c):
            i, z, moved = c
            pred = live(c)
            z0, zn = z, z
            for _ in range(block):
                zn = self._local_substep(k, zn, controller.delta)
            mv = jnp.maximum(jnp.abs(zn[0] - z0[0]), jnp.abs(zn[1] - z0[1])) > _STILL
            return (
                jnp.where(pred, i + block, i),
                tuple(jnp.where(pred, a, b) for a, b in zip(zn, z, strict=True)),
                jnp.where(pred, mv, moved),
            )

        c0 = (jnp.zeros((n,), jnp.int32), tuple(z), jnp.ones((n,), bool))
        _, z, _ = jax.lax.while_loop(lambda c: jnp.any(live(c)), body, c0)
        return z

    def config_scale(self, theta, x):
        return jnp.stack([theta[0] + jnp.clip(x[1], 0.0, theta[2]), jnp.ones((), x.dtype)])

    def default_prior(self):
        return dist.Uniform(
            jnp.array([self.r_min, -jnp.pi, self.beta_min]),
            jnp.array([self.r_max, jnp.pi, self.beta_max]),
        ).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        if arr[0] <= 0:
            raise ValueError(f"latch-1: radius r must be positive; got r = {arr[0]:.4g} m")
        self._check_catch(arr[2], "beta_L")
        if self.catch_width / (arr[0] + arr[2]) >= np.pi / 2:
            raise ValueError("latch-1: the catch does not fit — its width exceeds the arm's circle")
        return arr

    def from_explicit(self, pivot, radius, alpha_latch, beta_latch) -> np.ndarray:
        """θ from the thesis's (pivot, r, α_latch, β_latch); the origin must be the latched
        handle position."""
        p = np.asarray(pivot, dtype=float)
        theta = self.validate([radius, alpha_latch, beta_latch])
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f"latch-1: pivot must be two finite numbers; got {pivot!r}")
        h = p + (theta[0] + theta[2]) * np.array([np.cos(theta[1]), np.sin(theta[1])])
        if np.hypot(*h) > _TOL:
            raise ValueError(
                f"latch-1: the origin is not reachable — the latched handle sits at "
                f"({h[0]:.4g}, {h[1]:.4g}), not (0, 0)"
            )
        theta[1] = float(np.asarray(wrap_angle(theta[1])))
        check_anchored(self, theta)
        return theta

    def explicit(self, theta):
        p = np.asarray(self.pivot(jnp.asarray(theta)))
        return {
            "pivot": tuple(p),
            "radius": float(theta[0]),
            "alpha_latch": float(theta[1]),
            "beta_latch": float(theta[2]),
        }

    def locus(self, theta, n: int = 200) -> np.ndarray:
        a = np.linspace(-np.pi, np.pi, n)
        p = np.asarray(self.pivot(jnp.asarray(theta)))
        radii = (theta[0], theta[0] + theta[2])
        rings = [p + rho * np.stack([np.cos(a), np.sin(a)], 1) for rho in radii]
        return np.concatenate(rings)

    def catch_polyline(self, theta) -> np.ndarray:
        """The U-shaped catch as a polyline (M, 2) in the world [m]."""
        r, aL, bL = theta
        w1 = self.catch_width / (r + bL)
        p = np.asarray(self.pivot(jnp.asarray(theta)))
        rr = [r + bL - self.catch_depth, r + bL]
        pts = [(rr[0], aL - w1), (rr[1], aL - w1)]
        pts += [(rr[1], a) for a in np.linspace(aL - w1, aL + w1, 9)]
        pts += [(rr[1], aL + w1), (rr[0], aL + w1)]
        return np.array([p + rho * np.array([np.cos(a), np.sin(a)]) for rho, a in pts])


@dataclass(frozen=True)
class Latch2(_Latch):
    """Latch 2 (PrisPrisL): two perpendicular prismatic joints, with a catch.

    θ = (α_axis [rad], β1_L [m], β2_L [m]); configuration (β1, β2) [m];
    β1 ∈ [β1_L − travel, β1_L + travel], β2 ∈ [0, β2_L].
    """

    name: str = field(default="latch-2", init=False)
    param_names: tuple[str, ...] = field(default=("alpha_axis", "beta1_L", "beta2_L"), init=False)
    param_units: tuple[str, ...] = field(default=("rad", "m", "m"), init=False)
    param_periods: tuple = field(default=(2 * math.pi, None, None), init=False)
    config_names: tuple[str, ...] = field(default=("beta1", "beta2"), init=False)
    config_units: tuple[str, ...] = field(default=("m", "m"), init=False)
    angular: tuple[bool, ...] = field(default=(False, False), init=False)
    #: half-range of the first joint about β1_L [m]
    travel: float = 0.3
    beta1_min: float = 0.03
    beta1_max: float = 0.15
    beta2_min: float = 0.05
    beta2_max: float = 0.15

    @staticmethod
    def frame(theta):
        a = theta[0]
        u = jnp.stack([jnp.cos(a), jnp.sin(a)])
        v = jnp.stack([-jnp.sin(a), jnp.cos(a)])
        return u, v

    def axis_point(self, theta):
        u, v = self.frame(theta)
        return -(theta[1] * u + theta[2] * v)

    def c1_latch(self, theta):
        return theta[1]

    def c2_latch(self, theta):
        return theta[2]

    def half_width(self, theta):
        return jnp.asarray(self.catch_width)

    def clamp_c1(self, theta, c1):
        return jnp.clip(c1, theta[1] - self.travel, theta[1] + self.travel)

    def handle(self, theta, x):
        x = self.project(theta, x)
        u, v = self.frame(theta)
        return self.axis_point(theta) + x[0] * u + x[1] * v

    def _setup(self, theta, target):
        u, v = self.frame(theta)
        d = target - self.axis_point(theta)
        return {
            "t": jnp.stack([jnp.dot(u, d), jnp.dot(v, d)]),
            "c1L": theta[1],
            "c2L": theta[2],
            "lo": theta[1] - self.travel,
            "hi": theta[1] + self.travel,
            "mouth": theta[2] - self.catch_depth,
        }

    def _to_local(self, theta, x, k):
        return x

    def _from_local(self, theta, s, k):
        return s

    def _local_substep(self, k, s, delta):
        """One sub-step in the chain's own (orthonormal) coordinates (β1, β2)."""
        c1, c2 = s[0], s[1]
        t1, t2, c1L, c2L, mouth = k["t"][0], k["t"][1], k["c1L"], k["c2L"], k["mouth"]
        w = self.catch_width
        # 1. both joints free: straight toward the target
        d = clip_norm(k["t"] - s, delta)
        c1f, c2f = c1 + d[0], c2 + d[1]
        # 2. second joint at a stop: slide along the first
        at_stop = (c2f < 0.0) | (c2f > c2L)
        c2n = jnp.clip(c2f, 0.0, c2L)
        c1n = jnp.where(at_stop, toward(c1, t1, delta), c1f)
        # 3. first joint at a stop: slide along the second
        c1c = jnp.clip(c1n, k["lo"], k["hi"])
        c2n = jnp.where(c1c != c1n, jnp.clip(toward(c2, t2, delta), 0.0, c2L), c2n)
        c1n = c1c
        # 4. walls seen from outside, and the slot's walls seen from inside below the mouth
        d_old, d_new = c1 - c1L, c1n - c1L
        outside = jnp.abs(d_old) >= w
        crosses = outside & ((jnp.abs(d_new) < w) | (d_old * d_new < 0)) & (c2n > mouth)
        c1n = jnp.where(crosses, c1L + jnp.sign(d_old) * (w + self._eps), c1n)
        in_slot = (~outside) & (c2n > mouth) & (jnp.abs(d_new) >= w)
        c1n = jnp.where(in_slot, c1L + jnp.sign(d_new) * (w - self._eps), c1n)
        # 5. inside the catch only the second joint moves, and only below the closed end
        inside = (~outside) & (c2 > mouth)
        c2_in = jnp.clip(toward(c2, t2, delta), 0.0, c2L)
        return jnp.stack([jnp.where(inside, c1, c1n), jnp.where(inside, c2_in, c2n)])

    def default_prior(self):
        return dist.Uniform(
            jnp.array([-jnp.pi, self.beta1_min, self.beta2_min]),
            jnp.array([jnp.pi, self.beta1_max, self.beta2_max]),
        ).to_event(1)

    def validate(self, theta):
        arr = super().validate(theta)
        self._check_catch(arr[2], "beta2_L")
        if self.catch_width >= self.travel:
            raise ValueError(
                "latch-2: the catch does not fit — wider than the first joint's travel"
            )
        return arr

    def from_explicit(self, axis_point, axis_angle, beta1_latch, beta2_latch) -> np.ndarray:
        """θ from the thesis's (axis point, α_axis, β1_latch, β2_latch); the origin must be
        the latched handle position."""
        q = np.asarray(axis_point, dtype=float)
        theta = self.validate([axis_angle, beta1_latch, beta2_latch])
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise ValueError(f"latch-2: axis point must be two finite numbers; got {axis_point!r}")
        a = theta[0]
        u, v = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        h = q + theta[1] * u + theta[2] * v
        if np.hypot(*h) > _TOL:
            raise ValueError(
                f"latch-2: the origin is not reachable — the latched handle sits at "
                f"({h[0]:.4g}, {h[1]:.4g}), not (0, 0)"
            )
        check_anchored(self, theta)
        return theta

    def explicit(self, theta):
        q = np.asarray(self.axis_point(jnp.asarray(theta)))
        return {
            "axis_point": tuple(q),
            "axis_angle": float(theta[0]),
            "beta1_latch": float(theta[1]),
            "beta2_latch": float(theta[2]),
        }

    def locus(self, theta, n: int = 200) -> np.ndarray:
        a, b1, b2 = theta
        corners = [
            (b1 - self.travel, 0),
            (b1 + self.travel, 0),
            (b1 + self.travel, b2),
            (b1 - self.travel, b2),
            (b1 - self.travel, 0),
        ]
        return np.array(
            [np.asarray(self.handle(jnp.asarray(theta), jnp.array(c, float))) for c in corners]
        )

    def catch_polyline(self, theta) -> np.ndarray:
        a, b1, b2 = theta
        w, d = self.catch_width, self.catch_depth
        pts = [(b1 - w, b2 - d), (b1 - w, b2), (b1 + w, b2), (b1 + w, b2 - d)]
        u, v = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        q = np.asarray(self.axis_point(jnp.asarray(theta)))
        return np.array([q + c1 * u + c2 * v for c1, c2 in pts])


@functools.cache
def _traced_flow(kind: _Latch, controller):
    """``kind._flow`` for one (type, controller) behind one ``jax.jit``: traced once and then
    reused from JAX's trace cache by every step of a program (a bank's move, its predictive,
    the world...), where each call traced its own copy before. XLA inlines the call, so
    the compiled arithmetic and the results are the same bit for bit
    (``benchmarks/bench_latch_compile.py``, ``benchmarks/RESULTS.md``)."""
    if not hasattr(kind, "_batched_flow"):
        return jax.jit(lambda k, s: kind._flow(k, s, controller))

    def _spread(axis_size, batched, tree):
        """Every unbatched leaf of ``tree`` broadcast to the batch (``batched``: the
        flags of ``custom_vmap``, leaf for leaf)."""
        leaves, treedef = jax.tree.flatten(tree)
        flags = jax.tree.leaves(batched)
        out = [
            a if b else jnp.broadcast_to(a, (axis_size, *jnp.shape(a)))
            for a, b in zip(leaves, flags, strict=True)
        ]
        return jax.tree.unflatten(treedef, out)

    @custom_vmap
    def flat(k, s):  # leaves with one leading batch axis
        return kind._batched_flow(k, s, controller)

    @flat.def_vmap
    def _flat_rule(axis_size, in_batched, k, s):  # a second batch axis: merge it
        k, s = _spread(axis_size, in_batched, (k, s))
        k, s = jax.tree.map(lambda a: a.reshape((-1, *a.shape[2:])), (k, s))
        out = flat(k, s)
        out = jax.tree.map(lambda a: a.reshape((axis_size, -1, *a.shape[1:])), out)
        return out, jax.tree.map(lambda _: True, out)

    @custom_vmap
    def one(k, s):
        return kind._flow(k, s, controller)

    @one.def_vmap
    def _one_rule(axis_size, in_batched, k, s):
        out = flat(*_spread(axis_size, in_batched, (k, s)))
        return out, jax.tree.map(lambda _: True, out)

    return jax.jit(one)


def _rotate_toward(ux, uy, gx, gy, phi):
    """Unit vector (ux, uy) turned toward unit (gx, gy) by angle ``phi`` (≤ 1 rad), or
    (gx, gy) itself if it is nearer than that. Polynomial cos/sin (error < phi⁶/720)."""
    phi = jnp.minimum(phi, 1.0)  # arms shorter than 5 mm turn at most 1 rad a sub-step
    p2 = phi * phi
    c = 1.0 - p2 / 2 + p2 * p2 / 24 - p2 * p2 * p2 / 720
    s = phi * (1.0 - p2 / 6 + p2 * p2 / 120)
    s = jnp.where(ux * gy - uy * gx >= 0, s, -s)
    near = ux * gx + uy * gy >= c
    return jnp.where(near, gx, c * ux - s * uy), jnp.where(near, gy, s * ux + c * uy)
