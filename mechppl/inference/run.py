"""The one run function for every filter.

``run_filter(filt, key, targets, observations)`` filters a recorded action/observation
sequence from the prior with one ``lax.scan`` of ``filt.update``, for any
:class:`~mechppl.inference.base.BeliefFilter` — the grid filter, the particle bank, the
quadrature filter, or a filter of your own. It is jitted with the filter as a static
argument (filters are hashable descriptions), so a second equal filter does not recompile.

**Keys.** ``k_init, k_steps = split(key)``; the prior is ``filt.init(k_init)`` and step t
uses ``split(k_steps, T)[t]`` — the convention of :meth:`ParticleBank.run`, so
``run_filter(bank, key, ...)`` and ``bank.run(key, ...)`` reach the same final state. The
exact filters ignore the keys.

**Many runs.** There is no batch function: ``jax.vmap`` this one, e.g. ::

    states, trace = jax.vmap(run_filter, in_axes=(None, 0, 0, 0))(filt, keys, tg, ob)
    filt.warn_if_unexplained(states)  # vmap's result is traced inside: warn afterwards

(``trace.log_evidence`` is then (R, T+1, H)).

**Filter-specific traces.** :class:`FilterTrace` holds what every filter has. The particle
bank's per-step extras (ESS, resampling flags, best per-particle log-likelihood — what the
single-run evidence error bars of :mod:`mechppl.inference.evidence` need) come from
:meth:`ParticleBank.run` / :meth:`ParticleBank.run_replicates`, which produce a
``BankTrace`` with the same key convention.

**Warnings.** When the result is concrete (not under an outer ``jit``/``vmap``) and the
filter reports ``n_unexplained`` (grid filter, particle bank), a final state with
``n_unexplained > 0`` warns :class:`~mechppl.inference.base.NoHypothesisExplainsData`
through the filter's ``warn_if_unexplained``.

**Long logs, replicated.** :func:`run_log` runs ``filt`` over a recorded sequence R times
side by side (one ``vmap``), as a ``lax.scan`` in chunks of :data:`CHUNK` steps (one
compile serves every chunk; a progress bar between chunks). Replicate r runs on
``split(key, R)[r]`` with :func:`run_filter`'s key convention, so it reaches the states of
``run_filter`` and of :meth:`ParticleBank.run_replicates`.
"""

from __future__ import annotations

import contextlib
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.base import CountsUnexplained
from mechppl.inference.smc import ParticleBank

State = object


class FilterTrace(NamedTuple):
    """Per-step record of :func:`run_filter` (T steps, H hypotheses; row 0 = the prior).

    Attributes:
        log_evidence: (T+1, H) running log p(o_1:t | hypothesis) [nats]; row 0 is the
            prior's (zeros for the filters here).
        posterior: (T+1, H) posterior over hypotheses after each step; row 0 the prior.
        n_unexplained: (T+1,) int32 running count of observations no hypothesis explains
            (``state.n_unexplained``), or ``None`` for a filter whose state has none
            (the quadrature filter).
    """

    log_evidence: jax.Array
    posterior: jax.Array
    n_unexplained: jax.Array | None


def _record(filt, state) -> FilterTrace:
    n = getattr(state, "n_unexplained", None)
    return FilterTrace(
        jnp.asarray(filt.log_evidence(state)),
        jnp.asarray(filt.posterior(state)),
        None if n is None else jnp.asarray(n, jnp.int32),
    )


def _run_impl(filt, key, targets, observations):
    k0, ks = jax.random.split(key)
    state = filt.init(k0)
    keys = jax.random.split(ks, targets.shape[0])

    def body(s, inp):
        k, tg, ob = inp
        s = filt.update(k, s, tg, ob)
        return s, _record(filt, s)

    final, rows = jax.lax.scan(body, state, (keys, targets, observations))
    first = _record(filt, state)
    trace = jax.tree_util.tree_map(
        lambda a, b: jnp.concatenate([a[None], b.astype(a.dtype)]), first, rows
    )
    return final, trace


_run = jax.jit(_run_impl, static_argnums=0)


def _dtype(filt):
    dt = getattr(filt, "dtype", None)
    return jnp.dtype(dt) if dt is not None else jnp.result_type(float)


def _check(filt, targets, observations, dtype):
    """(T, D) targets and (T, D') observations as ``dtype`` arrays: D the filter's
    :func:`~mechppl.inference.base.filter_dim`, D' its ``obs_dim`` (D + 4 for a bank that
    observes the grasp's orientation) or D."""
    from mechppl.inference.base import filter_dim

    D = filter_dim(filt)
    W = int(getattr(filt, "obs_dim", D))
    targets = jnp.asarray(targets, dtype=dtype)
    observations = jnp.asarray(observations, dtype=dtype)
    if targets.ndim != 2 or targets.shape[-1] != D or observations.shape != (targets.shape[0], W):
        raise ValueError(
            f"targets and observations must have shapes (T, {D}) and (T, {W}) for this "
            f"filter; got {targets.shape} and {observations.shape}"
        )
    for name, arr in (("targets", targets), ("observations", observations)):
        if not isinstance(arr, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(arr))):
            raise ValueError(f"{name} contain NaN or infinite values")
    return targets, observations


def run_filter(filt, key, targets, observations) -> tuple[State, FilterTrace]:
    """Filter a whole recorded sequence from the prior with one jitted ``lax.scan``.

    Args:
        filt: any :class:`~mechppl.inference.base.BeliefFilter` (hashable).
        key: PRNG key; the init and every step's key derive from it (see the module
            docstring).
        targets: (T, D) absolute targets [m] (D: the filter's dimension, 2 or 3);
            observations: (T, D) [m], or (T, D + 4) for a bank that observes the grasp's
            orientation (``obs_dim``: the position, then the unit quaternion w, x, y, z).

    Returns:
        ``(final_state, FilterTrace)`` with (T+1, H) ``log_evidence`` and ``posterior``
        (row 0 = the prior). Warns ``NoHypothesisExplainsData`` on a concrete result whose
        final ``n_unexplained`` is positive.

    Raises:
        ValueError: shapes other than those, or NaN/inf (concrete inputs).
    """
    targets, observations = _check(filt, targets, observations, _dtype(filt))
    out = _run(filt, key, targets, observations)
    if isinstance(filt, CountsUnexplained) and getattr(out[0], "n_unexplained", None) is not None:
        filt.warn_if_unexplained(out[0], stacklevel=2)
    return out


# ------------------------------------------------------------- long logs, replicated
#: Steps per jitted chunk of :func:`run_log` (and of the sampled predictive check).
CHUNK = 128


#: The fewest steps of a compiled chunk (:func:`chunk_size`).
MIN_CHUNK = 8


def chunk_size(n_steps: int, chunk: int = CHUNK) -> int:
    """Steps per compiled chunk for a log of ``n_steps``: at most ``chunk``, and for a
    shorter log the smallest power of two ≥ ``n_steps`` (at least :data:`MIN_CHUNK`), the
    rest masked — so logs of 17 to 32 pushes share one compiled program (in this process
    and in the on-disk cache) instead of compiling one per length. A masked step keeps its
    state and key, so the numbers are those of an unpadded run."""
    n, c = int(n_steps), int(chunk)
    if n >= c:
        return c
    return min(c, max(MIN_CHUNK, 1 << max(n - 1, 0).bit_length()))


def keep(mask, new, old):
    """``new`` where ``mask`` else ``old``, leaf by leaf (a masked step keeps its state)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(mask, a, b), new, old)


def _run_chunk(filt, keys, state, targets, observations, mask):
    """One replicate: ``filt.update`` over a chunk; masked steps keep the state. Per step:
    the posterior over hypotheses and (the bank) each type's log Ẑ."""
    with_evidence = _replicated_evidence(filt)

    def body(s, inp):
        k, tg, ob, m = inp
        s2 = keep(m, filt.update(k, s, tg, ob), s)
        le = filt.log_evidence(s2) if with_evidence else jnp.zeros(())
        return s2, (filt.posterior(s2), le)

    return jax.lax.scan(body, state, (keys, targets, observations, mask))


def _replicated_evidence(filt) -> bool:
    """Whether :func:`run_log` records each step's log evidence: the particle bank, and
    learned noise over particle banks (whose replicates pool it)."""
    from mechppl.inference.noise_marginal import NoiseMarginal  # lazy: it imports the bank

    if isinstance(filt, NoiseMarginal):
        return isinstance(filt.components[0], ParticleBank)
    return isinstance(filt, ParticleBank)


@functools.partial(jax.jit, static_argnums=0)
def _run_chunks(filt, keys, states, targets, observations, mask):
    """:func:`_run_chunk` vmapped over replicates (keys and states (R, ...))."""
    one = functools.partial(_run_chunk, filt)
    return jax.vmap(one, in_axes=(0, 0, None, None, None))(
        keys, states, targets, observations, mask
    )


@functools.partial(jax.jit, static_argnums=(0, 2))
def _start(filt, key, replicates: int):
    """The start of :func:`run_log` as one program: replicate r's key ``split(key, R)[r]``,
    its ``k_init, k_steps = split(key_r)``, the prior ``filt.init(k_init)`` and the prior's
    posterior (R, H); returns ``(states, k_steps (R, 2), posterior)``. One compile per
    filter and R (not per log length) instead of one eager program per operation and
    shape."""
    keys = jax.random.split(key, replicates)
    k0, ks = jax.vmap(jax.random.split, out_axes=1)(keys)
    states = jax.vmap(filt.init)(k0)
    return states, ks, jax.vmap(filt.posterior)(states)


def chunks(n: int, chunk: int):
    """(start, stop) of each chunk of ``n`` steps; the last is padded to ``chunk`` by
    :func:`pad`."""
    return [(a, min(a + chunk, n)) for a in range(0, n, chunk)]


def pad(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` (n, ...) padded with zeros to (size, ...)."""
    if a.shape[0] == size:
        return a
    fill = np.zeros((size - a.shape[0],) + a.shape[1:], dtype=a.dtype)
    return np.concatenate([a, fill])


def advance(bar, n: int, *, compiled: bool) -> None:
    """Advance the progress ``bar`` by ``n`` steps. The first chunk of a phase includes
    its compile (seconds to a minute): those steps are counted but not timed, and the bar's
    rate restarts after them, so its ETA is the steady rate's, not hours."""
    if bar is None:
        return
    if not compiled:
        bar.update(n)
        return
    bar.n += n
    with contextlib.suppress(AttributeError, ImportError):  # tqdm's rate: its EMAs
        from tqdm.std import EMA  # tqdm is optional here: only a caller's bar needs it

        bar.last_print_n = bar.n
        bar.last_print_t = bar._time()
        bar._ema_dn, bar._ema_dt = EMA(bar.smoothing), EMA(bar.smoothing)


class ReplicatedRun(NamedTuple):
    """What :func:`run_log` returns.

    Attributes:
        states: the final states, batched (R, ...).
        posterior: (R, T+1, H) posterior over hypotheses, row 0 the prior.
        log_evidence: (R, T+1, H) each type's log Ẑ after each step (the bank, and
            learned noise over banks; row 0 is 0), ``None`` for the exact filters.
    """

    states: object
    posterior: np.ndarray
    log_evidence: np.ndarray | None = None


def run_log(
    filt, key, targets, observations, replicates: int = 1, *, chunk=CHUNK, bar=None, skip=()
) -> ReplicatedRun:
    """Run ``filt`` over a recorded sequence, ``replicates`` times (vmapped), in chunks.

    Replicate r uses ``split(key, replicates)[r]`` as :func:`run_filter`'s key
    (``k_init, k_steps = split(key_r)``; step t on ``split(k_steps, T)[t]``), so it
    reaches the states of ``run_filter`` (and of ``ParticleBank.run_replicates``).

    Args:
        filt: any filter (a hashable ``BeliefFilter``).
        key: PRNG key.
        targets, observations: (T, 2) [m].
        replicates: R ≥ 1.
        chunk: the most steps per jitted call (static: one compile serves every chunk;
            a shorter log is padded to a power of two, :func:`chunk_size`).
        bar: optional ``tqdm`` bar advanced by the steps done.
        skip: 0-based rows whose update is skipped (the state kept; the same keys and
            compiled shapes as the full run: the posterior without those rows).

    Returns:
        :class:`ReplicatedRun`.
    """
    dt = _dtype(filt)
    tg = np.asarray(targets, dtype=dt)
    ob = np.asarray(observations, dtype=dt)
    T = tg.shape[0]
    c = chunk_size(T, chunk)
    states, ks, first = _start(filt, key, int(replicates))
    step_keys = np.asarray(jax.vmap(lambda k: jax.random.split(k, T))(ks))  # (R, T, 2)
    first = np.asarray(first)[:, None]
    posts, evs = [first], [np.zeros(first.shape)]
    use = np.ones(T, bool)
    use[list(skip)] = False
    for a, b in chunks(T, c):
        states, (p, le) = _run_chunks(
            filt,
            jax.device_put(np.stack([pad(k[a:b], c) for k in step_keys])),
            states,
            jax.device_put(pad(tg[a:b], c)),  # device_put: no program (jnp.asarray runs one)
            jax.device_put(pad(ob[a:b], c)),
            jax.device_put(pad(use[a:b], c)),
        )
        posts.append(np.asarray(p)[:, : b - a])
        evs.append(np.asarray(le, dtype=float)[:, : b - a])
        advance(bar, b - a, compiled=a == 0)
    ev = np.concatenate(evs, axis=1) if _replicated_evidence(filt) else None
    return ReplicatedRun(states, np.concatenate(posts, axis=1).astype(float), ev)


__all__ = ["CHUNK", "FilterTrace", "chunk_size", "ReplicatedRun", "run_filter", "run_log"]
