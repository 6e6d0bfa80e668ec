"""The particle bank's state and its pure jitted core: init, update and run.

:class:`~mechppl.inference.smc.ParticleBank` (the public class, a static ``jit`` argument)
is passed first to every function here; its state is a :class:`BankState` pytree of one
:class:`TypeParticles` per type, and :func:`_run_impl` records a :class:`BankTrace`. One
update (:func:`_update_impl`) runs each type's kernel
(:mod:`mechppl.inference.bank_kernels`): it resamples the type when its proposal's rule
says so (then rejuvenates θ), moves its particles with the proposal and reweights them; a
run is a ``lax.scan`` of updates, replicates a ``vmap`` of runs.

Shapes: H types; per type θ (n, n_params), x (n, n_config); targets and observations
(D,), D the types' ``dim`` (2 planar, 3 spatial). Units: metres and radians.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import logsumexp

from mechppl.inference.bank_checks import bank_dim, unexplained_floor
from mechppl.inference.bank_kernels import ADAPTED_MH_ESS, type_kernel  # noqa: F401
from mechppl.inference.bank_pose import obs_dim
from mechppl.inference.resampling import get_resampler

if TYPE_CHECKING:
    from mechppl.inference.smc import ParticleBank


class TypeParticles(NamedTuple):
    """The particles of one type.

    Attributes:
        theta: (n, n_params) parameters.
        x: (n, n_config) configurations.
        log_w: (n,) normalised log weights (logsumexp = 0 unless the type is dead).
        log_z: () running log evidence log Ẑ_m (−∞ once every particle had zero likelihood).
        eve: (n,) int32 index of each particle's initial ancestor.
        n_resampled: () int32 number of resampling events so far.
        ess: () effective sample size 1 / Σ W² of the current weights.
        resampled: () bool, whether the latest update began by resampling.
        min_ess: () the smallest ESS after any update's reweighting so far (n before the
            first update) — the reliability diagnostic (:meth:`ParticleBank.unreliable`).
        n_accepted / n_proposed: () int32 rejuvenation moves accepted / proposed (MH;
            jitter counts every move as accepted).
    """

    theta: jax.Array
    x: jax.Array
    log_w: jax.Array
    log_z: jax.Array
    eve: jax.Array
    n_resampled: jax.Array
    ess: jax.Array
    resampled: jax.Array
    min_ess: jax.Array
    n_accepted: jax.Array
    n_proposed: jax.Array


class BankState(NamedTuple):
    """State of the bank.

    Attributes:
        types: one :class:`TypeParticles` per type.
        t: () int32 number of updates so far.
        n_unexplained: () int32 number of updates whose best per-particle log-likelihood
            over every type and particle fell below :meth:`ParticleBank.unexplained_floor`
            (no hypothesis explains that observation).
        targets_hist, obs_hist: (L, D) and (L, D') the first L = ``bank.history`` targets
            and observations [m] (D' = ``bank.obs_dim``: D + 4 with the orientation
            observed; zeros beyond ``t``), what the MH rejuvenation move's
            full-history likelihood needs.
    """

    types: tuple[TypeParticles, ...]
    t: jax.Array
    n_unexplained: jax.Array
    targets_hist: jax.Array
    obs_hist: jax.Array


class BankTrace(NamedTuple):
    """Per-step record of a run (T steps, H types).

    Attributes:
        log_evidence: (T, H) running log evidence after each step.
        ess: (T, H) ESS after each step's reweighting.
        resampled: (T, H) whether each step began by resampling.
        best_log_lik: (T,) best per-particle log p(o_t | x_t,i) over every type and
            particle [nats].
        unexplained: (T,) bool, ``best_log_lik`` below the bank's unexplained floor.
    """

    log_evidence: jax.Array
    ess: jax.Array
    resampled: jax.Array
    best_log_lik: jax.Array
    unexplained: jax.Array


@jax.jit  # one program per shape, not one per operation when read out on the host
def _posterior_from_log_z(log_prior, log_z):
    """p(m | o) ∝ p(m) Ẑ_m (H,) from the log prior and log Ẑ (H,); the prior when every
    type is dead (all −∞)."""
    lp = log_prior + log_z
    m = jnp.max(lp)
    alive = jnp.isfinite(m)
    p = jnp.exp(lp - jnp.where(alive, m, 0.0))
    p = p / jnp.where(alive, jnp.sum(p), 1.0)
    return jnp.where(alive, p, jnp.exp(log_prior))


def _ess(log_w):
    w = jnp.exp(log_w)
    return 1.0 / jnp.sum(w * w)


def _init_type(bank: ParticleBank, h: int, key) -> TypeParticles:
    kind = bank.types[h]
    n = bank.n_particles
    dt = jnp.dtype(bank.dtype)
    if kind.n_params:
        theta = jnp.asarray(bank.prior_of(h).sample(key, (n,)), dt).reshape(n, kind.n_params)
    else:
        theta = jnp.zeros((n, 0), dt)
    x = jax.vmap(kind.start)(theta).astype(dt).reshape(n, kind.n_config)
    log_w = jnp.full((n,), -math.log(n), dt)
    zero = jnp.zeros((), jnp.int32)
    return TypeParticles(
        theta,
        x,
        log_w,
        jnp.zeros((), dt),
        jnp.arange(n, dtype=jnp.int32),
        zero,
        jnp.asarray(float(n), dt),
        jnp.zeros((), bool),
        jnp.asarray(float(n), dt),
        zero,
        zero,
    )


def _init_impl(bank: ParticleBank, key) -> BankState:
    keys = jax.random.split(key, bank.n_types)
    hist = jnp.zeros((bank.history, bank_dim(bank)), jnp.dtype(bank.dtype))
    o_hist = jnp.zeros((bank.history, obs_dim(bank)), jnp.dtype(bank.dtype))
    return BankState(
        tuple(_init_type(bank, h, keys[h]) for h in range(bank.n_types)),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
        hist,
        o_hist,
    )


_init = jax.jit(_init_impl, static_argnums=0)


def _update_type(bank: ParticleBank, h: int, tp: TypeParticles, key, target, obs, state: BankState):
    """Type ``h``'s update with its kernel (:func:`~mechppl.inference.bank_kernels.type_kernel`):
    resample (then rejuvenate) if its proposal's rule says so, move, reweight; also the best
    per-particle log-likelihood () of the observation."""
    kind = bank.types[h]
    kernel = type_kernel(bank, h)
    n = bank.n_particles
    k_res, k_mv, k_rj = jax.random.split(key, 3)
    resampler = get_resampler(bank.resampling)
    do_res = kernel.proposal.resample_when(tp, state)

    def res(tp):
        w = jnp.exp(tp.log_w)
        anc = resampler(k_res, w, n)
        out = tp._replace(
            theta=tp.theta[anc],
            x=tp.x[anc],
            eve=tp.eve[anc],
            log_w=jnp.full_like(tp.log_w, -math.log(n)),
            n_resampled=tp.n_resampled + 1,
        )
        if kernel.move.rejuvenate is not None:
            out = kernel.move.rejuvenate(k_rj, out, state, w)
        return out

    if kind.n_params == 0 and kind.n_config == 0:
        # identical particles: resampling is the identity on them, so lineages (eve) are
        # kept — the type's evidence is exact and its single-run error bar stays 0
        tp = jax.lax.cond(
            do_res,
            lambda t: t._replace(
                log_w=jnp.full_like(t.log_w, -math.log(n)), n_resampled=t.n_resampled + 1
            ),
            lambda t: t,
            tp,
        )
    else:
        tp = jax.lax.cond(do_res, res, lambda t: t, tp)
    x, lw_incr, ll = kernel.proposal.propagate(k_mv, tp.theta, tp.x, target, obs)
    a = tp.log_w + lw_incr
    incr = logsumexp(a)
    ok = jnp.isfinite(incr)
    log_w = jnp.where(ok, a - jnp.where(ok, incr, 0.0), tp.log_w)
    log_z = jnp.where(ok, tp.log_z + incr, -jnp.inf).astype(tp.log_z.dtype)
    ess = _ess(log_w).astype(tp.ess.dtype)
    tp = tp._replace(
        x=x,
        log_w=log_w,
        log_z=log_z,
        ess=ess,
        resampled=do_res,
        min_ess=jnp.minimum(tp.min_ess, jnp.where(ok, ess, 0.0)).astype(tp.min_ess.dtype),
    )
    return tp, jnp.max(ll)


def _step(bank: ParticleBank, key, state: BankState, target, obs):
    """One update; also the step's best per-particle log-likelihood () over all types."""
    keys = jax.random.split(key, bank.n_types)
    out = [
        _update_type(bank, h, tp, keys[h], target, obs, state) for h, tp in enumerate(state.types)
    ]
    best = jnp.max(jnp.stack([b for _, b in out]))
    # NaN counts as unexplained too: only a best at or above the floor explains o_t
    unexplained = ~(best >= unexplained_floor(bank))
    i = jnp.minimum(state.t, bank.history - 1)
    keep = state.t < bank.history
    tg_h = jnp.where(keep, state.targets_hist.at[i].set(target), state.targets_hist)
    ob_h = jnp.where(keep, state.obs_hist.at[i].set(obs), state.obs_hist)
    new = BankState(
        tuple(tp for tp, _ in out),
        state.t + 1,
        state.n_unexplained + unexplained.astype(jnp.int32),
        tg_h.astype(state.targets_hist.dtype),
        ob_h.astype(state.obs_hist.dtype),
    )
    return new, best, unexplained


def _update_impl(bank: ParticleBank, key, state: BankState, target, obs) -> BankState:
    return _step(bank, key, state, target, obs)[0]


_update = jax.jit(_update_impl, static_argnums=0)


def _run_impl(bank: ParticleBank, key, targets, observations):
    k0, ks = jax.random.split(key)
    state = _init_impl(bank, k0)
    keys = jax.random.split(ks, targets.shape[0])

    def body(s, inp):
        k, tg, ob = inp
        s, best, unexplained = _step(bank, k, s, tg, ob)
        rec = BankTrace(
            jnp.stack([tp.log_z for tp in s.types]),
            jnp.stack([tp.ess for tp in s.types]),
            jnp.stack([tp.resampled for tp in s.types]),
            best,
            unexplained,
        )
        return s, rec

    return jax.lax.scan(body, state, (keys, targets, observations))


_run = jax.jit(_run_impl, static_argnums=0)
_run_many = jax.jit(jax.vmap(_run_impl, in_axes=(None, 0, None, None)), static_argnums=0)
