"""The pose observation model: a handle position and, optionally, the gripper's orientation.

:class:`Pose` composes a position model (an isotropic :class:`~mechppl.models.observation.
Gaussian` in ``dim`` 2 or 3, or any model of :mod:`mechppl.models.observation`) with an
optional orientation part, an isotropic Gaussian in the tangent space of SO(3):

    R_obs = R_true Exp(ε),   ε ~ N(0, σ_rot² I₃),

R_true (3, 3) the grasp's orientation that the mechanism predicts
(:meth:`~mechppl.models.base.MechanismType.orientation`). σ_rot is given in degrees and
stored in radians. The density of R_obs given R_true is taken with respect to the
Riemannian volume of SO(3) — the Haar measure, scaled to total mass 8π² rad³ so that it is
the tangent space's Lebesgue measure at the identity:

    log p(R_obs | R_true) = log N(v; 0, σ_rot² I₃) − log |det J_r(v)|,
    v = Log(R_trueᵀ R_obs),   |det J_r(v)| = 2(1 − cos θ)/θ²,  θ = ‖v‖ ∈ [0, π],

J_r the right Jacobian of the exponential map. It is the exact density of the law above
but for the wrap: ε with ‖ε‖ > π reaches R_obs again (Exp is 2π-periodic along every
axis), a mass P(σ_rot χ₃ > π) that is dropped — 7.5e-8 at the largest σ_rot allowed,
:data:`MAX_SIGMA_DEG` = 30°, 1.9e-17 at 20°. Leaving out the Jacobian (the tangent-space
"wrapped" Gaussian, a density for the Lebesgue measure of the tangent space at R_true,
a measure that moves with R_true) errs by log J(θ) ≈ −θ²/12: E ≈ −σ_rot²/4 = −1.9e-3 nats
per observation at 5°, −0.030 at 20°, which biases every comparison of two hypotheses
that predict different orientations (``docs/spatial.md``, "The pose observation model",
with the command that measures it).

An observation is one flat array: the position (…, D) [m], then, when the orientation is
observed, the unit quaternion (w, x, y, z) of R_obs — (…, D + 4), the columns
``obs_x, obs_y[, obs_z], obs_qw, obs_qx, obs_qy, obs_qz`` of a log. q and −q are the same
rotation; a quaternion must be of unit length within :data:`QUAT_TOL` and is normalised.
Concrete inputs are checked (shapes, NaN, the unit length) and refused with a message;
inside a trace only the shapes are.

With the orientation off, ``Pose(model)`` is ``model``: every method returns what the
position model returns, bit for bit.

**Force** (#24 item 2; ``docs/physics_types.md``, "Force observations"). ``Pose(position,
force=GripperForce(k_g, F_cap, σ_F))`` also observes the force the compliant gripper's
spring exerts at rest, F(q, h) = min(k_g L, F_cap) (q − h) / L (:mod:`mechppl.models.force`),
a function of the handle and the push's target q: the force columns (…, D) [N] come last,
``obs_x, obs_y[, obs_z][, obs_q*], force_x, force_y[, force_z]``, and ``log_prob``,
``sample`` and ``distribution`` take ``target=`` (required then). The log density is the
sum of the parts' (independent noises). Without force everything is as before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
from numpyro.distributions import constraints

from mechppl.models.force import GripperForce, positive_number
from mechppl.models.observation import Disc, Gaussian, unexplained_log_lik_3d
from mechppl.models.rotation import (
    log_det_jacobian,
    matrix_to_quat,
    quat_canonical,
    quat_conjugate,
    quat_exp,
    quat_log,
    quat_multiply,
)

#: the largest orientation noise [°]: the wrap mass P(σ χ₃ > π) the density drops is
#: 7.5e-8 there (it grows to 1.1e-3 at 45°)
MAX_SIGMA_DEG = 30.0
#: | ‖q‖ − 1 | allowed of an observed quaternion (a log's 3-4 printed decimals), which is
#: then normalised
QUAT_TOL = 1e-3


def _sigma_deg(v) -> float:
    s = positive_number(v, "sigma_deg", "degrees")
    if s > MAX_SIGMA_DEG:
        raise ValueError(
            f"sigma_deg = {s:g}° is above {MAX_SIGMA_DEG:g}°: the tangent-space Gaussian then "
            "wraps round SO(3) (P(σ χ₃ > π) > 7.5e-8) and its density is no longer the one "
            "given; an orientation that uncertain is better left unobserved (sigma_deg=None)"
        )
    return math.radians(s)


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


@dataclass(frozen=True, init=False, repr=False)
class Pose:
    """The pose observation model: position, and optionally orientation (module docstring).

    Args:
        position: the position model — a :class:`Gaussian` (isotropic in ``dim`` 2 or 3),
            a :class:`Disc` (planar), or a number σ [m] meaning ``Gaussian(σ)``.
        sigma_deg: σ_rot [°] of the orientation noise, 0 < σ_rot ≤ :data:`MAX_SIGMA_DEG`;
            ``None`` (default): the orientation is not observed.
        force: a :class:`~mechppl.models.force.GripperForce`: the gripper's force is
            observed too (module docstring); ``None`` (default): it is not.

    Attributes:
        orientation: whether the orientation is observed.
        sigma_rot: σ_rot [rad] (``ValueError`` when the orientation is off).

    Raises:
        ValueError: a position that is no observation model, a σ_rot that is not a
        positive finite number of degrees or is above the maximum.
    """

    position: Gaussian | Disc
    _sigma_rot: float | None
    force: GripperForce | None

    def __init__(self, position, sigma_deg=None, force=None):
        if isinstance(position, int | float) and not isinstance(position, bool):
            position = Gaussian(position)
        if not isinstance(position, Gaussian | Disc):
            raise ValueError(
                "Pose's position must be an observation model, Gaussian(sigma) or "
                f"Disc(radius) from mechppl.models.observation, or a sigma [m]; got {position!r}"
            )
        if force is not None and not isinstance(force, GripperForce):
            raise ValueError(
                "Pose's force must be a GripperForce(stiffness, force_limit, sigma_force) "
                f"from mechppl.models.force, or None; got {force!r}"
            )
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "_sigma_rot", None if sigma_deg is None else _sigma_deg(sigma_deg))
        object.__setattr__(self, "force", force)

    # ---------------------------------------------------------------- description
    @property
    def orientation(self) -> bool:
        return self._sigma_rot is not None

    @property
    def sigma_rot(self):
        """σ_rot [rad]."""
        if self._sigma_rot is None:
            raise ValueError("this Pose does not observe the orientation: it has no sigma_rot")
        return self._sigma_rot

    @property
    def sigma_deg(self) -> float:
        """σ_rot [°]."""
        return math.degrees(self.sigma_rot)

    @property
    def observes_force(self) -> bool:
        return self.force is not None

    @property
    def alone(self) -> bool:
        """Whether the position is all this model observes (no orientation, no force)."""
        return not self.orientation and self.force is None

    @property
    def name(self) -> str:
        return self.position.name if self.alone else "pose"

    @property
    def isotropic(self) -> bool:
        """Whether this is an isotropic Gaussian position model and nothing else (the rule
        of :func:`~mechppl.models.observation.has_convolution`)."""
        return self.alone and bool(getattr(self.position, "isotropic", False))

    @property
    def bounded(self) -> bool:
        """Whether the density is zero outside a bounded set (the position model's)."""
        return self.position.bounded

    def describe(self) -> str:
        """``"gaussian (sigma_obs = 0.01 m)"`` (orientation off: the position model's), or
        ``"pose: gaussian (sigma_obs = 0.01 m); orientation sigma_rot = 5°"``."""
        if self.alone:
            return self.position.describe()
        out = f"pose: {self.position.describe()}"
        if self.orientation:
            out += f"; orientation sigma_rot = {self.sigma_deg:g}°"
        return out + (f"; {self.force.describe()}" if self.force is not None else "")

    def floor_note(self, tail: bool = True) -> str:
        note = self.position.floor_note(tail)
        if self.orientation:
            note += f"; sigma_rot = {self.sigma_deg:g}°"
        return note + (f"; sigma_F = {self.force.sigma_force:g} N" if self.force else "")

    def __str__(self) -> str:
        return self.describe()

    def __repr__(self) -> str:
        rot = f", sigma_deg={self.sigma_deg!r}" if self.orientation else ""
        force = f", force={self.force!r}" if self.force is not None else ""
        return f"Pose({self.position!r}{rot}{force})"

    # ---------------------------------------------------------------- layout
    @staticmethod
    def pack(position, quaternion=None):
        """One observation (…, D [+ 4]) from a position (…, D) [m] and a quaternion
        (…, 4) (w, x, y, z), or the position alone."""
        p = jnp.asarray(position)
        if quaternion is None:
            return p
        q = jnp.asarray(quaternion, p.dtype)
        batch = jnp.broadcast_shapes(p.shape[:-1], q.shape[:-1])
        return jnp.concatenate(
            [jnp.broadcast_to(p, batch + p.shape[-1:]), jnp.broadcast_to(q, batch + (4,))], -1
        )

    def width(self, dim: int) -> int:
        """The width of one observation of a ``dim``-D handle: dim [+ 4] [+ dim]."""
        return dim + (4 if self.orientation else 0) + (dim if self.force is not None else 0)

    def parts(self, obs, dim: int):
        """(position (…, dim), quaternion (…, 4) or None, force (…, dim) [N] or None)."""
        obs = jnp.asarray(obs)
        if obs.shape[-1:] != (self.width(dim),):
            raise ValueError(self._layout_message(obs.shape, dim))
        if self.alone:
            return obs, None, None
        r = dim + (4 if self.orientation else 0)
        q = obs[..., dim:r] if self.orientation else None
        f = obs[..., r:] if self.force is not None else None
        return obs[..., :dim], q, f

    def split(self, obs, dim: int):
        """(position (…, dim), quaternion (…, 4) or None) of an observation."""
        pos, q, _ = self.parts(obs, dim)
        return pos, q

    def _layout_message(self, shape, dim: int) -> str:
        if self.force is not None:
            rot = "the unit quaternion (w, x, y, z), " if self.orientation else ""
            return (
                f"an observation of a {dim}-D handle with the gripper's force is "
                f"(…, {self.width(dim)}): the position [m], {rot}then the force (…, {dim}) "
                f"[N]; got shape {tuple(shape)}"
            )
        if self.orientation:
            return (
                f"a pose observation of a {dim}-D handle is (…, {dim + 4}): the position, "
                f"then the unit quaternion (w, x, y, z); got shape {tuple(shape)}"
            )
        return (
            f"this Pose does not observe the orientation: an observation of a {dim}-D "
            f"handle is its position (…, {dim}); got shape {tuple(shape)} (give sigma_deg "
            "to observe the orientation)"
        )

    def _dim(self, handle) -> int:
        h = jnp.asarray(handle)
        if h.ndim == 0 or h.shape[-1] not in (2, 3):
            raise ValueError(
                f"handle must be a position (…, 2) or (…, 3) [m]; got shape {tuple(h.shape)}"
            )
        return int(h.shape[-1])

    def _rotation(self, orientation):
        if orientation is None:
            raise ValueError(
                "this Pose observes the orientation: give the predicted orientation (…, 3, 3) "
                "(MechanismType.orientation(theta, x)) after the handle"
            )
        R = jnp.asarray(orientation)
        if R.shape[-2:] != (3, 3):
            raise ValueError(
                f"orientation must be rotation matrices (…, 3, 3); got shape {tuple(R.shape)}"
            )
        return R

    def check(self, obs, dim: int) -> None:
        """Refuse a concrete observation (…, D [+ 4] [+ D]) with NaN or infinite entries,
        or a quaternion whose length is off 1 by more than :data:`QUAT_TOL`."""
        _, q = self.split(obs, dim)
        a = np.asarray(obs, dtype=float)
        bad = ~np.isfinite(a)
        if bad.any():
            at = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"the observation contains NaN or infinite values (first at {at})")
        if q is not None:
            n = np.linalg.norm(np.asarray(q, dtype=float), axis=-1)
            off = np.abs(n - 1.0)
            if (off > QUAT_TOL).any():
                i = np.unravel_index(int(np.argmax(off)), off.shape)
                raise ValueError(
                    f"the observed quaternion (w, x, y, z) at {tuple(int(j) for j in i)} is "
                    f"not of unit length: ‖q‖ = {float(n[i]):.6g} (tolerance {QUAT_TOL:g}); "
                    "give a rotation as a unit quaternion"
                )

    # ---------------------------------------------------------------- JAX
    def log_prob_rotation(self, quaternion, orientation):
        """log p(R_obs | R_true) [nats] (…,) of observed quaternions (…, 4) given predicted
        rotation matrices (…, 3, 3): log N(v; 0, σ_rot² I₃) − log |det J_r(v)|,
        v = Log(R_trueᵀ R_obs) (module docstring); density per unit Riemannian volume
        [rad⁻³]. The quaternion is normalised; traceable in σ_rot."""
        q = jnp.asarray(quaternion)
        q = q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))
        R = self._rotation(orientation)
        v = quat_log(quat_multiply(quat_conjugate(matrix_to_quat(R.astype(q.dtype))), q))
        s2 = jnp.asarray(self.sigma_rot, q.dtype) ** 2
        return -0.5 * jnp.sum(v * v, -1) / s2 - 1.5 * jnp.log(2 * jnp.pi * s2) - log_det_jacobian(v)

    def _target(self, target):
        if target is None:
            raise ValueError(
                "this Pose observes the gripper's force, a function of the handle and the "
                "push's target: give target= (…, D) [m]"
            )
        return jnp.asarray(target)

    def log_prob(self, obs, handle, orientation=None, target=None):
        """log p(obs | handle[, orientation][, target]) [nats], (…,), broadcasting over
        leading axes.

        ``obs`` (…, D [+ 4] [+ D]), ``handle`` (…, D) [m], ``orientation`` (…, 3, 3) the
        predicted grasp rotation (required when the orientation is observed, ignored
        when it is not), ``target`` (…, D) [m] the push's target (required when the force
        is observed). Position alone: exactly ``position.log_prob(obs, handle)``.
        Otherwise the position's log density plus :meth:`log_prob_rotation` and the
        force's :meth:`~mechppl.models.force.GripperForce.log_prob` (independent noises)."""
        dim = self._dim(handle)
        pos, q, f = self.parts(obs, dim)
        if _concrete(obs):
            self.check(obs, dim)
        if self.alone:
            return self.position.log_prob(obs, handle)
        out = self.position.log_prob(pos, handle)
        if q is not None:
            out = out + self.log_prob_rotation(q, orientation)
        if f is not None:
            out = out + self.force.log_prob(f, handle, self._target(target)).astype(out.dtype)
        return out

    def sample(self, key, handle, orientation=None, target=None):
        """One observation (…, D [+ 4] [+ D]) of a handle (…, D) [and orientation
        (…, 3, 3)] [and the push's target (…, D), required with the force].

        Position alone: exactly ``position.sample(key, handle)``. Orientation on: the
        position drawn with ``key`` (the same draw as the position model's with that key,
        the handle broadcast to the common batch shape) and R_obs = R_true Exp(ε),
        ε ~ N(0, σ_rot² I₃) drawn with ``fold_in(key, 1)``, as the unit quaternion with
        w ≥ 0. Force on: F(q, h) + ε_F drawn with ``fold_in(key, 2)``, appended."""
        if self.force is None:
            return self._sample_pose(key, handle, orientation)
        q = self._target(target)
        h = jnp.asarray(handle)
        batch = jnp.broadcast_shapes(h.shape[:-1], q.shape[:-1])
        hb = jnp.broadcast_to(h, batch + h.shape[-1:])
        rest = self._sample_pose(key, hb, orientation)
        f = self.force.sample(jax.random.fold_in(key, 2), hb, q).astype(rest.dtype)
        batch = jnp.broadcast_shapes(rest.shape[:-1], f.shape[:-1])
        return jnp.concatenate(
            [
                jnp.broadcast_to(rest, batch + rest.shape[-1:]),
                jnp.broadcast_to(f, batch + f.shape[-1:]),
            ],
            -1,
        )

    def _sample_pose(self, key, handle, orientation=None):
        if not self.orientation:
            return self.position.sample(key, handle)
        h = jnp.asarray(handle)
        dim = self._dim(h)
        R = self._rotation(orientation)
        batch = jnp.broadcast_shapes(h.shape[:-1], R.shape[:-2])
        pos = self.position.sample(key, jnp.broadcast_to(h, batch + (dim,)))
        eps = self.sigma_rot * jax.random.normal(
            jax.random.fold_in(key, 1), batch + (3,), pos.dtype
        )
        q_true = matrix_to_quat(jnp.broadcast_to(R.astype(pos.dtype), batch + (3, 3)))
        q = quat_canonical(quat_multiply(q_true, quat_exp(eps)))
        return jnp.concatenate([pos, q], axis=-1)

    def unexplained_floor(self) -> float:
        """Orientation off: the position model's. On: the position's floor plus the
        orientation's — the log density at the angle whose χ²(3) tail is
        :data:`UNEXPLAINED_TAIL`, −q/2 − (3/2) log 2πσ_rot² (the Jacobian, ≥ 0 nats, left
        out) — so a step is unexplained when the pair is, a floor at most as high as
        either part's. A Python float."""
        if self.alone:
            return self.position.unexplained_floor()
        out = self.position.unexplained_floor()
        if self.orientation:
            out += unexplained_log_lik_3d(self.sigma_rot)
        if self.force is not None:
            out += self.force.unexplained_floor(2)
        return out

    def position_only(self, who: str):
        """The position model, for ``who`` that observes positions only (the grid and
        quadrature filters, the NumPyro program: :func:`position_only`); ``ValueError``
        when the orientation is observed."""
        return position_only(self, who)

    # ------------------------------------------------- the position model's, when alone
    def _alone(self, what: str):
        if self.force is not None:
            raise ValueError(
                f"{what} is the position model's alone; this Pose also observes the "
                "gripper's force, which no closed form, NumPyro program or NumPy density "
                "takes (the particle bank and the grid filter do: "
                'docs/physics_types.md, "Force observations")'
            )
        if self.orientation:
            raise ValueError(
                f"{what} is the position model's alone; this Pose also observes the "
                "orientation, which no closed form, NumPyro program or NumPy density "
                "takes yet (docs/spatial.md, the next slices)"
            )
        return self.position

    @property
    def variance(self):
        return self._alone("variance").variance

    def log_prob_sq(self, d2, var=None):
        return self._alone("log_prob_sq").log_prob_sq(d2, var)

    def log_prob_convolved(self, obs, mean, var=None):
        return self._alone("log_prob_convolved").log_prob_convolved(obs, mean, var)

    def axis_cdf(self, d, var=None):
        return self._alone("axis_cdf").axis_cdf(d, var)

    def distribution(self, handle, orientation=None):
        """NumPyro distribution of one observation: the position model's given ``handle``
        (…, D) with the orientation off; with it on, :class:`PoseDistribution` of the
        handle and the predicted grasp rotation ``orientation`` (…, 3, 3) (event shape
        (D + 4,): the position, then the unit quaternion w, x, y, z)."""
        if self.force is not None:
            self._alone("distribution")  # raises: no NumPyro program takes the force
        if not self.orientation:
            return self.position.distribution(handle)
        if orientation is None:
            raise ValueError(
                "this Pose observes the orientation: its distribution needs the predicted "
                "grasp rotation (orientation (…, 3, 3))"
            )
        return PoseDistribution(handle, orientation, self)

    def logpdf(self, obs, handle):
        return self._alone("logpdf").logpdf(obs, handle)


class PoseDistribution(dist.Distribution):
    """NumPyro form of an orientation-observing :class:`Pose`: o = (position, quaternion),
    the position from the position model about ``loc``, the rotation R_obs = R Exp(ε),
    ε ~ N(0, σ_rot² I₃), as :meth:`Pose.sample` draws it; ``log_prob`` is
    :meth:`Pose.log_prob` (the position's log density plus the rotation's per unit
    Riemannian volume of SO(3)).

    Args:
        loc: the handle (…, D) [m]; batch shape ``loc.shape[:-1]``, event shape (D + 4,).
        rotation: the predicted grasp rotation (…, 3, 3).
        model: the :class:`Pose` (orientation on).
    """

    arg_constraints = {"loc": constraints.real_vector}
    support = constraints.real_vector
    pytree_data_fields = ("loc", "rotation")
    pytree_aux_fields = ("model",)

    def __init__(self, loc, rotation, model: Pose, *, validate_args=None):
        self.loc = jnp.asarray(loc)
        self.rotation = jnp.asarray(rotation)
        self.model = model
        batch = jnp.broadcast_shapes(jnp.shape(self.loc)[:-1], jnp.shape(self.rotation)[:-2])
        d = jnp.shape(self.loc)[-1]
        super().__init__(batch_shape=batch, event_shape=(d + 4,), validate_args=validate_args)

    def sample(self, key, sample_shape=()):
        shape = tuple(sample_shape) + self.batch_shape
        loc = jnp.broadcast_to(self.loc, shape + self.loc.shape[-1:])
        rot = jnp.broadcast_to(self.rotation, shape + (3, 3))
        return self.model.sample(key, loc, rot)

    def log_prob(self, value):
        return self.model.log_prob(value, self.loc, self.rotation)


def position_only(observation, who: str):
    """A :class:`Pose` without an observed orientation is its position model (anything
    else is returned as is); one with it is refused (``ValueError``), naming ``who``: what
    calls :func:`~mechppl.models.observation.resolve_observation` observes positions (the
    grid and quadrature filters, the NumPyro program); the particle bank and the worlds
    take the orientation before they call it."""
    if not isinstance(observation, Pose):
        return observation
    if observation.force is not None:
        raise ValueError(
            f"{who} observes handle positions only: it does not take the gripper's force "
            f"({observation!r}); the particle bank and the grid "
            "filter do (observation=Pose(position, force=GripperForce(...))), or leave "
            "force out to observe the position alone"
        )
    if observation.orientation:
        raise ValueError(
            f"{who} observes handle positions only: it does not take an observed "
            f"orientation ({observation!r}); the particle bank does "
            "(ParticleBank(orientation_sigma_deg=...) or observation=Pose(...)), or leave "
            "sigma_deg out to observe the position alone"
        )
    return observation.position


def _flatten(p: Pose):
    tree = isinstance(p.position, Gaussian)
    kids = ((p.position,) if tree else ()) + ((p._sigma_rot,) if p.orientation else ())
    return kids, (None if tree else p.position, p.orientation, p.force)


def _unflatten(aux, kids) -> Pose:
    static, has_rot, force = aux
    p = object.__new__(Pose)
    kids = list(kids)
    object.__setattr__(p, "position", kids.pop(0) if static is None else static)
    object.__setattr__(p, "_sigma_rot", kids.pop(0) if has_rot else None)
    object.__setattr__(p, "force", force)
    return p


# A pytree like Gaussian: its leaves are the position's σ (a Gaussian's) and σ_rot [rad],
# so a function jitted over the noise takes the model itself; a planar Disc travels as
# the static part.
jax.tree_util.register_pytree_node(Pose, _flatten, _unflatten)


__all__ = ["MAX_SIGMA_DEG", "QUAT_TOL", "Pose", "position_only"]
