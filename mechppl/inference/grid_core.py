"""The grid filter's state and its pure step: prediction, update and the predictive.

:class:`~mechppl.inference.grid.GridFilter` (the public class, a static ``jit`` argument)
is passed first to every function here; its state is a :class:`GridState` pytree. The
prediction (:func:`_predict_impl`) spreads each cell's mass over the cells of its pair by
the block-diagonal transition (:func:`_predict_group_impl`, a batched ``(G, n, n)``
log-sum-exp per type group), the update (:func:`_update_impl`) adds the observation model's
log-likelihood and accumulates each pair's log evidence and the step's counters, and
:func:`_predictive_impl` is the exact one-step predictive. Every normalisation is
:func:`log_normalise` (max first). :func:`dense_transition` writes the transition out as a
dense matrix (tests and benchmarks only).

Shapes: H pairs; per type group g, (G_g, n_g) log beliefs and (G_g, n_g, 2) handles.
Units: metres; log quantities in nats.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.inference.base import UNEXPLAINED_TAIL, Predictive
from mechppl.inference.grid_cells import _Group

if TYPE_CHECKING:
    from mechppl.inference.grid import GridFilter

# log of the smallest normal float32: below this a linear-space likelihood underflows
_LOG_TINY = float(np.log(np.finfo(np.float32).tiny))
_NEG_INF = -jnp.inf


class GridState(NamedTuple):
    """The grid filter's belief (a pytree; every field is an array).

    Attributes:
        log_belief: tuple over type groups of ``(G_g, n_g)`` arrays: normalised
            log p(x = cell | pair, o_1:t); padding cells hold −inf.
        log_evidence: (H,) running log p(o_1:t | pair, a_0:t-1) per pair [nats].
        t: () int32, number of updates so far.
        n_underflow: () int32, updates whose observation would underflow in linear
            arithmetic under every cell (handled exactly in log space; an exactly zero
            likelihood under the disc model is not underflow).
        n_impossible: () int32, updates with a non-finite log-likelihood under some pair
            (those pairs kept their prediction). Under the disc model a pair with zero
            likelihood in every cell is ruled out instead (log evidence −inf), not counted.
        n_unexplained: () int32, updates whose observation no hypothesis explains: the
            best log-likelihood over every pair's predicted cells (mass ≥ tail / n) is below
            the observation model's ``unexplained_floor()`` (see the module docstring).
    """

    log_belief: tuple
    log_evidence: jax.Array
    t: jax.Array
    n_underflow: jax.Array
    n_impossible: jax.Array
    n_unexplained: jax.Array


def log_normalise(x, axis: int = -1):
    """``x − logsumexp(x)`` along ``axis`` without float32 ties at large |x|.

    Computed as ``z − log Σ exp(z)`` with ``z = x − max(x)``: the maximum itself maps to
    exactly ``−log Σ exp(z)`` (a small number), so ties at |x| ~ 1e9 no longer each round to
    log 1 (which made a posterior sum to 2, 3, ...). Entries of −inf stay −inf; a slice with
    no finite maximum gives NaN (callers guard that case).

    Args:
        x: array of log weights (any shape).
        axis: the axis to normalise over.

    Returns:
        ``(log_p, log_z)``: ``log_p`` of x's shape with ``logsumexp(log_p, axis) = 0``, and
        ``log_z = logsumexp(x, axis)`` with ``axis`` removed (the same value as
        ``jax.scipy.special.logsumexp``).
    """
    m = jax.lax.stop_gradient(jnp.max(x, axis=axis, keepdims=True))
    m = jnp.where(jnp.isfinite(m), m, 0.0)
    z = x - m
    ls = jnp.log(jnp.sum(jnp.exp(z), axis=axis, keepdims=True))
    return z - ls, jnp.squeeze(ls + m, axis=axis)


def _nominal_handles_impl(filt: GridFilter, g: _Group, target):
    """Handles (G, n, 2) of every cell's nominal next configuration toward ``target``."""
    kind, ctrl = g.kind, filt.controller
    theta, x = jnp.asarray(g.theta), jnp.asarray(g.configs)
    x = jax.vmap(jax.vmap(lambda th, xc: kind.step(th, xc, target, ctrl), in_axes=(None, 0)))(
        theta, x
    )
    return jax.vmap(jax.vmap(kind.handle, in_axes=(None, 0)))(theta, x)


#: Most (pair, source, destination) entries per piece of :func:`_transition_log_weights`
_PIECE = 1 << 14
#: Fewest entries XLA's CPU backend sums in its library kernel (plain float32 rounding);
#: below this it compiles the one-piece sum itself, squares fused into the adds
_LIBRARY_MIN = 2048


def _one_piece_log_weights(filt: GridFilter, nh, hc):
    """The log weights (G, src, dst) with ‖·‖² summed over a trailing axis of 2."""
    d2 = jnp.sum((nh[:, :, None, :] - hc[:, None, :, :]) ** 2, axis=-1)
    return -0.5 * d2 / filt.noise.sigma_trans**2


def _transition_log_weights(filt: GridFilter, nh, hc):
    """Unmasked log weights ``−‖ĥ_i − h_j‖² / (2 σ_trans²)`` (G, src, dst) between nominal
    next handles ``nh`` (G, n, 2) and cell handles ``hc`` (G, n, 2) [m].

    The numbers of :func:`_one_piece_log_weights`, computed faster: from
    :data:`_LIBRARY_MIN` entries on, ‖·‖² is summed over a middle axis of 2 (each square
    rounded, then added, as the one-piece form is there) in near-equal pieces of at most
    :data:`_PIECE` entries along the source axis. XLA's CPU backend takes a slow path for
    the trailing-axis sum: 0.5–0.9 ms for Table 3.3's 169² free-body block, ~0.1 ms for
    each latch block, against ~0.03 ms in this form (``benchmarks/RESULTS.md``). Smaller
    groups keep the one-piece form, which the backend compiles with fused multiply-adds.
    """
    G, n = nh.shape[0], nh.shape[1]
    if G * n * n < _LIBRARY_MIN:
        return _one_piece_log_weights(filt, nh, hc)
    b = jnp.swapaxes(hc, -1, -2)[:, None, :, :]  # (G, 1, 2, dst)
    k = -(-n // max(1, _PIECE // (G * n)))  # pieces of at most _PIECE entries
    cuts = [n * i // k for i in range(k + 1)]  # near-equal, so none is small
    pieces = [
        -0.5 * jnp.sum((nh[:, i:j, :, None] - b) ** 2, axis=2) / filt.noise.sigma_trans**2
        for i, j in zip(cuts[:-1], cuts[1:], strict=True)
    ]
    return pieces[0] if k == 1 else jnp.concatenate(pieces, axis=1)


def _predict_group_impl(filt: GridFilter, g: _Group, lb, target, pieces: bool = True):
    """Block-diagonal prediction of one type group: (G, n) -> (G, n), Σ_b n_b² work.

    ``pieces``: the log weights by :func:`_transition_log_weights` (the filter step); False:
    by :func:`_one_piece_log_weights` (the predictive, batched over actions, compiled as
    before).
    """
    nh = _nominal_handles_impl(filt, g, target)  # (G, n, 2)
    weights = _transition_log_weights if pieces else _one_piece_log_weights
    logw = weights(filt, nh, jnp.asarray(g.handles))  # (G, src, dst)
    logw = jnp.where(jnp.asarray(g.mask)[:, None, :], logw, _NEG_INF)
    if filt.transition == "normalised":
        logw, _ = log_normalise(logw, axis=-1)  # normalised per source
    return logsumexp(lb[:, :, None] + logw, axis=1)  # (G, dst)


def _predict_impl(filt: GridFilter, state: GridState, target) -> tuple:
    """Predicted per-pair log beliefs after commanding ``target`` (2,): a tuple over type
    groups of (G_g, n_g) arrays."""
    return tuple(
        _predict_group_impl(filt, g, lb, target)
        for g, lb in zip(filt.groups, state.log_belief, strict=True)
    )


def _predictive_impl(filt: GridFilter, key, state: GridState, targets) -> Predictive:
    """The exact one-step predictive for each of ``targets`` (A, 2) over every cell
    (P = Σ_g G_g n_g; ``key`` unused)."""
    lp = filt.log_posterior(state)
    hs, lws, hyp = [], [], []
    for g, lb in zip(filt.groups, state.log_belief, strict=True):
        pred = jax.vmap(lambda tg, g=g, lb=lb: _predict_group_impl(filt, g, lb, tg, False))(targets)
        pairs = np.asarray(g.pairs)
        joint = pred + lp[pairs][None, :, None]  # (A, G, n)
        joint = jnp.where(jnp.asarray(g.mask)[None], joint, _NEG_INF)
        a = targets.shape[0]
        lws.append(joint.reshape(a, -1))
        hc = jnp.asarray(g.handles).reshape(-1, 2)
        hs.append(jnp.broadcast_to(hc, (a,) + hc.shape))
        hyp.append(np.repeat(pairs, g.handles.shape[1]))
    return Predictive(
        jnp.concatenate(hs, axis=1),
        jnp.concatenate(lws, axis=1),
        jnp.asarray(np.concatenate(hyp), jnp.int32),
    )


def _loglik_impl(filt: GridFilter, g: _Group, obs, target=None):
    """log p(obs | cell handle) (G, n) under the observation model; padding −inf. With the
    gripper's force observed (``filt.force``), obs is (4,), the position then the force
    [N], and the force's log density at each handle and ``target`` (2,) is added."""
    hs = jnp.asarray(g.handles)
    force = getattr(filt, "force", None)
    if force is None:
        ll = filt.observation.log_prob(obs, hs)
    else:
        ll = filt.observation.log_prob(obs[:2], hs)
        ll = ll + force.log_prob(obs[2:], hs, jnp.asarray(target, hs.dtype)).astype(ll.dtype)
    return jnp.where(jnp.asarray(g.mask), ll, _NEG_INF)


def _update_impl(filt: GridFilter, key, state: GridState, target, obs) -> GridState:
    """One step: predict with ``target`` (2,), add ``log p(obs | cell)``, renormalise each
    pair (its log normaliser is added to its evidence) and count the step's underflow,
    impossible and unexplained flags (``key`` unused)."""
    pred = _predict_impl(filt, state, target)
    new_lb, incs, max_ll, best_ll, bad = [], [], [], [], []
    for g, lp in zip(filt.groups, pred, strict=True):
        mask = jnp.asarray(g.mask)
        ll = _loglik_impl(filt, g, obs, target)
        post = lp + ll
        norm, inc = log_normalise(post, axis=-1)  # (G, n), (G,)
        ok = jnp.isfinite(inc)
        norm = jnp.where(ok[:, None], norm, lp)
        norm = jnp.where(mask, norm, _NEG_INF)
        new_lb.append(norm)
        if filt.observation.bounded:
            # zero likelihood under every cell of a pair is an outcome of a bounded
            # model, not a numerical failure: the pair is ruled out (evidence −inf)
            zero = inc == _NEG_INF
            incs.append(jnp.where(ok, inc, jnp.where(zero, _NEG_INF, 0.0)))
            ok = ok | zero
        else:
            incs.append(jnp.where(ok, inc, 0.0))
        max_ll.append(jnp.max(jnp.where(mask, ll, _NEG_INF)))
        # cells the prediction gives non-negligible mass: ≥ tail / n each, so the cells
        # left out hold at most `tail` of each pair's predicted mass
        live = mask & (lp >= math.log(UNEXPLAINED_TAIL / mask.shape[1]))
        best_ll.append(jnp.max(jnp.where(live, ll, _NEG_INF)))
        bad.append(jnp.any(~ok))
    inc = jnp.concatenate(incs)[filt._inv]
    top = jnp.max(jnp.stack(max_ll))
    underflow = top < _LOG_TINY
    if filt.observation.bounded:
        underflow = underflow & jnp.isfinite(top)  # zero likelihood is not underflow
    impossible = jnp.any(jnp.stack(bad))
    unexplained = ~(jnp.max(jnp.stack(best_ll)) >= filt.unexplained_floor)
    return GridState(
        tuple(new_lb),
        state.log_evidence + inc,
        state.t + 1,
        state.n_underflow + underflow.astype(jnp.int32),
        state.n_impossible + impossible.astype(jnp.int32),
        state.n_unexplained + unexplained.astype(jnp.int32),
    )


@functools.partial(jax.jit, static_argnums=(0, 1))
def _nominal_handles_jit(filt: GridFilter, gi: int, target):
    return _nominal_handles_impl(filt, filt.groups[gi], target)


def dense_transition(filt: GridFilter, target) -> np.ndarray:
    """The block-diagonal transition as a dense (n, n) row-stochastic NumPy matrix over all
    cells in hypothesis order (for tests/benchmarks only: O(n²) memory)."""
    n = filt.n_cells
    offs = np.concatenate([[0], np.cumsum(filt.sizes)])
    T = np.zeros((n, n))
    for gi, g in enumerate(filt.groups):
        nh = np.asarray(_nominal_handles_jit(filt, gi, jnp.asarray(target, dtype=float)))
        for r, i in enumerate(g.pairs):
            m = int(filt.sizes[i])
            d2 = np.sum((nh[r, :m, None, :] - g.handles[r, None, :m, :]) ** 2, axis=-1)
            lw = -0.5 * d2 / filt.noise.sigma_trans**2
            lw -= lw.max(axis=1, keepdims=True)
            w = np.exp(lw)
            T[offs[i] : offs[i] + m, offs[i] : offs[i] + m] = w / w.sum(axis=1, keepdims=True)
    return T
