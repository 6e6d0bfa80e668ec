"""The particle bank's kernels: how one type's particles move, and how θ is rejuvenated.

A :class:`~mechppl.inference.smc.ParticleBank` names its proposal and its rejuvenation by
string (hashable, a static ``jit`` argument, saved in configurations). :func:`type_kernel`
resolves the two names once per (bank, type) into a :class:`TypeKernel` of plain functions
— the proposal's move-and-reweight, its resampling rule, the rejuvenation move — which the
jitted update (:mod:`mechppl.inference.bank_core`) calls without reading a string again, as
blackjax passes its kernels in as functions. A proposal or a move is one builder function
and one :func:`register_proposal` / :func:`register_move` line; the built-ins are
registered the same way:

* proposals: ``"bootstrap"`` (the transition; weights are the observation likelihood) and
  ``"adapted"`` (the locally optimal proposal of a type with a closed form,
  :func:`~mechppl.inference.marginal.adapted_move`: importance sampling over θ with exact
  increments; a type without one moves by the transition);
* moves: ``"mh"`` (random-walk Metropolis–Hastings on θ whose target is the filter's own,
  for the types with an exact one; the others are jittered) and ``"jitter"`` (Liu–West
  shrinkage, biased, flagged) — :mod:`mechppl.inference.rejuvenation`.

Shapes: θ (n, n_params), x (n, n_config), target and obs (D,) [m] (D = ``kind.dim``, 2 or
3); n the bank's particles per type.
"""

from __future__ import annotations

import difflib
import functools
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from mechppl.inference.bank_pose import (
    exact_closed_form,
    fused_position,
    has_force,
    has_orientation,
    observation_log_lik,
    rotation_log_lik,
    split,
    turns,
)
from mechppl.inference.marginal import adapted_move, has_adapted
from mechppl.inference.rejuvenation import _exact_mh, _jitter, _mh_rejuvenate
from mechppl.models.noise import perturb
from mechppl.models.simulate import step_all

if TYPE_CHECKING:
    from mechppl.inference.bank_core import BankState, TypeParticles
    from mechppl.inference.smc import ParticleBank

#: Under ``proposal="adapted", rejuvenation="mh"`` a closed-form type resamples (then
#: moves θ by MH) only when its θ weights' ESS falls below this many particles (or below
#: ``ess_threshold · n`` if that is smaller), not at ``ess_threshold · n``: its weights
#: are importance weights with exact increments, and resample-move tracks a posterior that
#: narrows step by step but cannot follow one push that is a surprise of tens of nats,
#: where the prior's draws can (measured: prismatic on the audit's revolute world,
#: 10³ particles, −66 ± 0.9 nats when resampling at n/2, −0.03 ± 0.03 at this trigger;
#: ``docs/smc.md``).
ADAPTED_MH_ESS = 20.0


class Proposal(NamedTuple):
    """How one type's particles move at a step.

    Attributes:
        name: what the type moves with (``"adapted"``, ``"bootstrap"``, a registered name).
        importance: its weights are importance weights over θ with exact increments (the
            configuration carries nothing across steps), so the reliability floor is the
            importance one (:meth:`~mechppl.inference.smc.ParticleBank.reliable_floor`) and
            an MH move targets the θ-posterior with every step integrated out.
        propagate: ``(key, theta, x, target, obs) -> (x', log_incr, log_lik)``: the moved
            configurations (n, n_config), the log incremental weights (n,) and the
            observation's log-likelihood at each moved particle (n,) (the unexplained
            check), all in the bank's dtype.
        resample_when: ``(tp, state) -> ()`` bool: whether the type resamples (then
            rejuvenates) before it moves.
    """

    name: str
    importance: bool
    propagate: Callable
    resample_when: Callable


class Move(NamedTuple):
    """The rejuvenation of one type after it resamples.

    Attributes:
        name: what runs (``"none"``, ``"mh"``, ``"jitter"``, a registered name); a type
            that is jittered is flagged unreliable once it moved.
        rejuvenate: ``(key, tp, state, w_before) -> tp`` (``w_before``: the (n,) weights
            before resampling), or None.
    """

    name: str
    rejuvenate: Callable | None


class TypeKernel(NamedTuple):
    """One type's proposal and rejuvenation move, resolved (:func:`type_kernel`)."""

    proposal: Proposal
    move: Move


#: proposal name -> ``builder(bank, h) -> Proposal`` (:func:`register_proposal`)
PROPOSAL_BUILDERS: dict[str, Callable] = {}
#: rejuvenation name -> ``builder(bank, h) -> Move`` (:func:`register_move`)
MOVE_BUILDERS: dict[str, Callable] = {}


def register_proposal(name: str, builder: Callable) -> None:
    """Make ``ParticleBank(proposal=name)`` move each type with ``builder(bank, h)``, a
    :class:`Proposal` (which may fall back to another proposal's for a type it cannot
    serve, e.g. :func:`bootstrap_proposal`)."""
    PROPOSAL_BUILDERS[str(name)] = builder
    type_kernel.cache_clear()


def register_move(name: str, builder: Callable) -> None:
    """Make ``ParticleBank(rejuvenation=name)`` rejuvenate each type with
    ``builder(bank, h)``, a :class:`Move`."""
    MOVE_BUILDERS[str(name)] = builder
    type_kernel.cache_clear()


def _unknown(what: str, name, known) -> str:
    close = difflib.get_close_matches(str(name), [k for k in known if isinstance(k, str)], n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown {what} {name!r}{hint} (choose one of {', '.join(map(repr, known))})"


def check_proposal(name) -> None:
    """``ValueError`` (with the nearest name) unless ``name`` is a registered proposal."""
    if name not in PROPOSAL_BUILDERS:
        raise ValueError(_unknown("proposal", name, PROPOSAL_BUILDERS))


def check_move(name) -> None:
    """``ValueError`` (with the nearest name) unless ``name`` is None or a registered move."""
    if name is not None and name not in MOVE_BUILDERS:
        raise ValueError(_unknown("rejuvenation", name, [None, *MOVE_BUILDERS]))


def type_kernel(bank: ParticleBank, h: int) -> TypeKernel:
    """Type ``h``'s proposal and move under ``bank``'s options, built once per (bank, h)
    — or, for a bank whose noise is traced (a copy inside the ``vmap`` over noise levels
    of :class:`~mechppl.inference.noise_marginal.NoiseMarginal`, unhashable), built afresh
    inside that trace and not cached (its kernels read the traced σ)."""
    if getattr(bank, "_noise_traced", False):
        return _build_kernel(bank, h)
    return _cached_kernel(bank, h)


def _build_kernel(bank: ParticleBank, h: int) -> TypeKernel:
    proposal = PROPOSAL_BUILDERS[bank.proposal](bank, h)
    kind = bank.types[h]
    if bank.rejuvenation is None or kind.n_params == 0:
        move = Move("none", None)
    else:
        move = MOVE_BUILDERS[bank.rejuvenation](bank, h)
    return TypeKernel(proposal, move)


_cached_kernel = functools.lru_cache(maxsize=512)(_build_kernel)
type_kernel.cache_clear = _cached_kernel.cache_clear


# ------------------------------------------------------------------ the built-ins
def _observation_log_lik(bank: ParticleBank, kind, theta, x, obs, target):
    """log p(o | h(θ, x)[, R(θ, x)][, a]) (n,) of the moved particles under the bank's
    observation model (the orientation's and the force's terms too when they are observed,
    :func:`~mechppl.inference.bank_pose.observation_log_lik`), in x's dtype."""
    return observation_log_lik(bank, kind, theta, x, obs, target)


def bootstrap_proposal(bank: ParticleBank, h: int) -> Proposal:
    """The transition x' ~ p(x' | θ, x, a) (each type's simulator and noise); weights
    log p(o | h(θ, x')); resampling when the ESS falls below ``ess_threshold · n``."""
    kind = bank.types[h]
    n = bank.n_particles

    def propagate(key, theta, x, target, obs):
        dt = x.dtype
        if kind.n_config > 0:
            nominal = step_all(kind, bank.controller, theta, x, target)
            keys = jax.random.split(key, n)
            x = jax.vmap(lambda k, th, xx: perturb(kind, k, th, xx, bank.noise.sigma_trans))(
                keys, theta, nominal
            )
        x = x.astype(dt)
        ll = _observation_log_lik(bank, kind, theta, x, obs, target)
        return x, ll, ll

    def resample_when(tp, state):
        return tp.ess < bank.ess_threshold * n

    return Proposal("bootstrap", False, propagate, resample_when)


def adapted_proposal(bank: ParticleBank, h: int) -> Proposal:
    """The locally optimal proposal of a type with a closed form under the bank's
    observation model (``has_adapted(kind, bank.observation)``):
    x' ~ p(x' | θ, x, a, o) and the exact increment ℓ_t(θ); the other types move by the
    transition (:func:`bootstrap_proposal`).

    The increment depends on θ only (the configuration carries nothing across steps for
    these types), so resampling alone would only duplicate θ values and never create new
    ones: importance sampling over θ from the prior is the better estimator (measured in
    docs/smc.md: exact to 0.004 nats where resampling was 2–4 nats off), and the type does
    not resample — unless ``rejuvenation="mh"``: then a degenerate θ weight (ESS below
    :data:`ADAPTED_MH_ESS` particles) triggers resampling followed by exact MH moves on θ
    (resample-move) while the MH target covers every step so far (t ≤ history); not at
    ``ess_threshold · n``, where resample-move lost a surprising push's mass (docs/smc.md).
    """
    kind = bank.types[h]
    turning = has_orientation(bank) and turns(kind)  # no closed form integrates its turn
    if has_force(bank) and has_adapted(kind, bank.observation) and not turning:
        return fused_proposal(bank, h)
    if not has_adapted(kind, bank.observation) or not exact_closed_form(bank, kind):
        # a grasp that turns under an observed orientation: the transition (measured
        # against the position-adapted draw weighted by the orientation; bank_pose)
        return bootstrap_proposal(bank, h)
    n = bank.n_particles
    boot = bootstrap_proposal(bank, h)

    def propagate(key, theta, x, target, obs):
        if kind.n_config == 0:
            return boot.propagate(key, theta, x, target, obs)
        dt = x.dtype
        pos, q = split(bank, obs)
        x, incr_w = _adapted_draws(bank, kind, key, theta, x, target, pos, bank.observation)
        x = x.astype(dt)
        incr_w = incr_w.astype(dt)
        if q is not None:
            # the orientation of the proposed configuration: the identity here (a grasp
            # that does not turn), so a constant factor and the increment stays exact
            incr_w = incr_w + rotation_log_lik(bank, kind, theta, x, q)
        ll = _observation_log_lik(bank, kind, theta, x, obs, target)  # the unexplained check
        return x, incr_w, ll

    if bank.rejuvenation == "mh" and kind.n_params > 0:
        trigger = min(ADAPTED_MH_ESS, bank.ess_threshold * n)

        def resample_when(tp, state):
            return (tp.ess < trigger) & (state.t <= bank.history)
    else:
        resample_when = _never

    return Proposal("adapted", True, propagate, resample_when)


def _never(tp, state):
    """The adapted proposals' resampling rule without MH: importance weights over θ."""
    return jnp.zeros((), bool)


def _adapted_draws(bank: ParticleBank, kind, key, theta, x, target, pos, obs_model):
    """Every particle's draw from the closed form's locally optimal proposal for the
    position observation ``pos`` under ``obs_model``: ``(x' (n, n_config), log w (n,))``
    (:func:`~mechppl.inference.marginal.adapted_move` from each particle's nominal step)."""
    nominal = step_all(kind, bank.controller, theta, x, target)
    keys = jax.random.split(key, bank.n_particles)
    s_t = bank.noise.sigma_trans
    return jax.vmap(lambda k, th, nom: adapted_move(kind, k, th, nom, pos, s_t, obs_model))(
        keys, theta, nominal
    )


def fused_proposal(bank: ParticleBank, h: int) -> Proposal:
    """The adapted proposal under an observed force (``docs/physics_types.md``, "Force
    observations"): x' drawn from the closed form's locally optimal proposal for the fused
    position observation (ĥ, σ) of :func:`~mechppl.inference.bank_pose.fused_position`,
    weighted by p(o, o_F | x') / N(ĥ; h(x'), σ² I) — a valid importance weight, the exact
    increment wherever the gripper's force is below its cap (the ratio is then a constant).
    Importance weights over θ, no resampling (as the adapted proposal's); a type whose
    grasp turns under an observed orientation moves by the transition."""
    kind, n = bank.types[h], bank.n_particles
    boot = bootstrap_proposal(bank, h)

    def propagate(key, theta, x, target, obs):
        if kind.n_config == 0:
            return boot.propagate(key, theta, x, target, obs)
        dt = x.dtype
        hat, fused = fused_position(bank, obs, target)
        x, incr = _adapted_draws(bank, kind, key, theta, x, target, hat, fused)
        x = x.astype(dt)
        hs = jax.vmap(kind.handle)(theta, x).reshape(n, kind.dim).astype(dt)
        ll = _observation_log_lik(bank, kind, theta, x, obs, target)
        d2 = jnp.sum((hat.astype(dt) - hs) ** 2, axis=-1)
        s2 = (fused.variance * jnp.ones((), dt)).astype(dt)
        log_fused = -0.5 * d2 / s2 - 0.5 * kind.dim * jnp.log(2 * jnp.pi * s2)
        return x, (incr.astype(dt) + ll - log_fused).astype(dt), ll

    return Proposal("adapted", True, propagate, _never)


def jitter_move(bank: ParticleBank, h: int) -> Move:
    """Liu–West kernel shrinkage of θ (``jitter_shrink``; biased, so flagged)."""
    n = bank.n_particles

    def rejuvenate(key, tp: TypeParticles, state: BankState, w_before):
        th = _jitter(bank, h, key, tp.theta, w_before)
        return tp._replace(
            theta=th,
            n_accepted=tp.n_accepted + jnp.int32(n),
            n_proposed=tp.n_proposed + jnp.int32(n),
        )

    return Move("jitter", rejuvenate)


def mh_move(bank: ParticleBank, h: int) -> Move:
    """``mh_moves`` random-walk MH moves on θ whose target is the filter's own
    (:func:`~mechppl.inference.rejuvenation._mh_rejuvenate`), for a type with an exact one
    (:func:`~mechppl.inference.rejuvenation._exact_mh`: a closed-form per-step likelihood
    under the Gaussian observation model); the others are jittered (:func:`jitter_move`)."""
    if not _exact_mh(bank, bank.types[h]):
        return jitter_move(bank, h)
    importance = PROPOSAL_BUILDERS[bank.proposal](bank, h).importance

    def rejuvenate(key, tp: TypeParticles, state: BankState, w_before):
        return _mh_rejuvenate(bank, h, key, tp, state, importance=importance)

    return Move("mh", rejuvenate)


register_proposal("bootstrap", bootstrap_proposal)
register_proposal("adapted", adapted_proposal)
register_move("mh", mh_move)
register_move("jitter", jitter_move)
