"""The particle bank under pose observations: a position and, optionally, the orientation.

With ``ParticleBank(orientation_sigma_deg=σ_rot)`` (or ``observation=Pose(position,
sigma_deg=σ_rot)``, which the bank splits into the two) an observation is (D + 4,): the
handle's position (D,) [m], then the unit quaternion (w, x, y, z) of the grasp's
orientation relative to its start (:class:`~mechppl.models.pose.Pose`). Each particle's
log-likelihood is the position's plus log p(q | R(θ, x)), R = ``kind.orientation(θ, x)``.
``bank.observation`` stays the *position* model: the strategies' predictive, the closed
forms and every planar number read it exactly as before; :func:`pose_model` composes the
two. With the orientation off nothing here runs (every function returns the position
model's own number), so the bank's programs are the ones of before.

**What the closed forms still give** (``docs/spatial.md``, "Orientation in the bank"). A
type whose grasp does not turn (:func:`turns` is false: fixed, free, prismatic, latch-2,
their 3-D versions) predicts R = I whatever θ and x, so its orientation factor is a
known constant per step: its closed-form ℓ_t(θ) (the position's plus that constant), its
adapted proposal and its exact MH move stay exact. A type whose grasp turns with its
configuration (revolute, revolute-3d, latch-1, latch-1-3d) has no closed form that
integrates the orientation: under ``proposal="adapted"`` it moves by the transition
(bootstrap), and under ``rejuvenation="mh"`` it is jittered and flagged, as the latches
are. The alternative — keep the position-adapted draw x ~ q(x) ∝ p(x | θ, ·) p(o_pos | x)
and multiply its weight by p(q | R(θ, x)) of the drawn x, unbiased since
E_q[Ẑ_pos p(q | R)] = ∫ p(x | ·) p(o | x) dx — was measured and lost:
``benchmarks/bench_pose_proposal.py``, replicate SD of log Ẑ 2.06 nats against the
bootstrap's 0.50 at 1000 particles (a lid, σ_rot = 5°; position only the adapted wins,
0.14 against 0.25).

**Force** (``ParticleBank(force=GripperForce(...))``, #24 item 2): the gripper's force at
rest (D,) [N] is appended to each observation (after the quaternion, if any); each
particle's log-likelihood gains log N(o_F; F(q, h(θ, x)), σ_F² I), q the step's target
(:mod:`mechppl.models.force`). Under ``proposal="adapted"`` a type with a closed form
draws from the fused position (:func:`fused_position`; ``bank_kernels.fused_proposal``);
no closed form takes the force itself, so :func:`exact_closed_form` is false and an MH
move jitters.

Shapes: θ (n, n_params), x (n, n_config), obs (D [+ 4] [+ D],). Units: metres, radians,
newtons, nats.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from mechppl.models.base import MechanismType
from mechppl.models.observation import unexplained_log_lik_3d
from mechppl.models.pose import Pose

if TYPE_CHECKING:
    from mechppl.inference.smc import ParticleBank


def orientation_sigma(filt) -> float | None:
    """σ_rot [°] of the grasp orientation a filter observes — a particle bank's
    ``orientation_sigma_deg``, or that of a noise marginal's components — or ``None``
    (positions only; every other filter)."""
    return getattr(getattr(filt, "components", (filt,))[0], "orientation_sigma_deg", None)


def has_orientation(bank: ParticleBank) -> bool:
    """Whether the bank observes the grasp's orientation (``orientation_sigma_deg`` set)."""
    return getattr(bank, "orientation_sigma_deg", None) is not None


def has_force(bank: ParticleBank) -> bool:
    """Whether the bank observes the gripper's force (``force`` set)."""
    return getattr(bank, "force", None) is not None


def pose_model(bank: ParticleBank) -> Pose:
    """The bank's whole observation model: ``Pose(bank.observation, orientation_sigma_deg,
    force)`` (with both off, a ``Pose`` that is the position model, bit for bit)."""
    return Pose(
        bank.observation, getattr(bank, "orientation_sigma_deg", None), getattr(bank, "force", None)
    )


def obs_dim(bank: ParticleBank) -> int:
    """The width of one observation: D, + 4 with the orientation, + D with the force."""
    d = int(getattr(bank.types[0], "dim", 2))
    return d + (4 if has_orientation(bank) else 0) + (d if has_force(bank) else 0)


def turns(kind: MechanismType) -> bool:
    """Whether ``kind``'s grasp orientation can depend on θ or x: its class overrides
    :meth:`~mechppl.models.base.MechanismType.orientation` (the identity by default), or,
    for a type lifted into a plane (``spatial_latch.InPlane``), its base does."""
    base = getattr(kind, "base", None)
    if isinstance(base, MechanismType) and type(kind).__name__ == "InPlane":
        return turns(base)
    return type(kind).orientation is not MechanismType.orientation


def split(bank: ParticleBank, obs):
    """(position (…, D), quaternion (…, 4) or None) of observations (…, D [+ 4] [+ D])."""
    d = int(getattr(bank.types[0], "dim", 2))
    if not has_orientation(bank) and not has_force(bank):
        return obs, None
    return obs[..., :d], (obs[..., d : d + 4] if has_orientation(bank) else None)


def force_part(bank: ParticleBank, obs):
    """The force columns (…, D) [N] of observations, or None (force not observed)."""
    if not has_force(bank):
        return None
    return obs[..., obs.shape[-1] - int(getattr(bank.types[0], "dim", 2)) :]


def rotation_log_lik(bank: ParticleBank, kind, theta, x, q):
    """log p(q | R(θ_i, x_i)) (n,) [nats] of one observed quaternion q (4,) at each
    particle (θ (n, p), x (n, c)), in x's dtype (:meth:`Pose.log_prob_rotation`)."""
    dt = x.dtype
    R = jax.vmap(kind.orientation)(theta, x).reshape(theta.shape[0], 3, 3).astype(dt)
    return pose_model(bank).log_prob_rotation(q.astype(dt), R).astype(dt)


def observation_log_lik(bank: ParticleBank, kind, theta, x, obs, target=None):
    """log p(o | θ_i, x_i[, a]) (n,) of the particles under the bank's whole observation
    model: the position model at the handles, plus the orientation's when it is observed,
    plus the force's at the handles and the step's ``target`` (D,) [m] when it is."""
    dt = x.dtype
    hs = jax.vmap(kind.handle)(theta, x).reshape(theta.shape[0], kind.dim).astype(dt)
    pos, q = split(bank, obs)
    ll = bank.observation.log_prob(pos, hs).astype(dt)
    if q is not None:
        ll = ll + rotation_log_lik(bank, kind, theta, x, q)
    f = force_part(bank, obs)
    if f is not None:
        if target is None:
            raise ValueError("a bank that observes the force needs the step's target")
        ll = ll + bank.force.log_prob(f.astype(dt), hs, jnp.asarray(target, dt)).astype(dt)
    return ll


def one_log_lik(bank: ParticleBank, kind, theta, x, obs, target=None):
    """log p(o | θ, x[, a]) () of one particle (θ (p,), x (c,)): :func:`observation_log_lik`."""
    return observation_log_lik(bank, kind, theta[None], x[None], obs, target)[0]


#: A step's force counts as at the cap when |o_F| > F_cap − this many σ_F (the fused
#: proposal is then the position's alone: at the cap the force says nothing of L)
CAP_MARGIN_SIGMAS = 3.0


def fused_position(bank: ParticleBank, obs, target):
    """The proposal's observation under force (the adapted proposal, ``bank_kernels``):
    ``(ĥ (D,), Gaussian(σ))`` — below the cap the pair (position, force) is the position
    observation ĥ of σ = (σ_o⁻² + k_g² σ_F⁻²)^(−1/2) times a constant
    (:meth:`~mechppl.models.force.GripperForce.fused_position`); at it (|o_F| > F_cap −
    :data:`CAP_MARGIN_SIGMAS` σ_F) the position o of σ_o. The choice reads the data only,
    so the proposal stays valid; σ is a traced leaf of the Gaussian pytree."""
    from mechppl.models.observation import Gaussian

    pos, f = split(bank, obs)[0], force_part(bank, obs)
    gf, s_o = bank.force, bank.observation.sigma
    capped = jnp.sqrt(jnp.sum(f * f)) > gf.force_limit - CAP_MARGIN_SIGMAS * gf.sigma_force
    h_f = gf.fused_position(pos, f, jnp.asarray(target, pos.dtype), s_o)
    hat = jnp.where(capped, pos, h_f)
    sigma = jnp.where(capped, s_o, gf.fused_sigma(s_o)).astype(pos.dtype)
    tree = jax.tree_util.tree_structure(Gaussian(1.0))
    return hat, jax.tree_util.tree_unflatten(tree, [sigma])


def constant_rotation_log_lik(bank: ParticleBank, obs):
    """log p(q | I) () of an observation's quaternion: the orientation factor of a type
    whose grasp does not turn (:func:`turns` false), the same for every θ and x; 0 with
    the orientation off."""
    _, q = split(bank, obs)
    if q is None:
        return jnp.zeros((), obs.dtype)
    return pose_model(bank).log_prob_rotation(q, jnp.eye(3, dtype=obs.dtype))


def exact_closed_form(bank: ParticleBank, kind) -> bool:
    """Whether the orientation leaves ``kind``'s closed forms exact: it is not observed, or
    the grasp does not turn (its factor is :func:`constant_rotation_log_lik`); never with
    the force observed (no closed form takes it)."""
    if has_force(bank):
        return False
    return not has_orientation(bank) or not turns(kind)


def unexplained_floor(bank: ParticleBank) -> float:
    """The bank's unexplained-data floor [nats], a Python float: the position model's
    (planar χ²(2), or χ²(3) for a 3-D bank) plus, with the orientation observed, the
    orientation's χ²(3) floor at σ_rot (:meth:`Pose.unexplained_floor`: the Jacobian,
    ≥ 0 nats, left out) — a step is unexplained when the pair is."""
    d = int(getattr(bank.types[0], "dim", 2))
    pos = bank.observation
    floor = pos.unexplained_floor() if d == 2 else pos.unexplained_floor(dim=d)
    if has_force(bank):
        floor += bank.force.unexplained_floor(d)
    if not has_orientation(bank):
        return floor
    return floor + unexplained_log_lik_3d(pose_model(bank).sigma_rot)


__all__ = [
    "constant_rotation_log_lik",
    "exact_closed_form",
    "force_part",
    "fused_position",
    "has_force",
    "has_orientation",
    "orientation_sigma",
    "obs_dim",
    "observation_log_lik",
    "one_log_lik",
    "pose_model",
    "rotation_log_lik",
    "split",
    "turns",
    "unexplained_floor",
]
