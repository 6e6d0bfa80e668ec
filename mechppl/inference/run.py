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
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mechppl.inference.base import CountsUnexplained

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


def _check(targets, observations, dtype):
    targets = jnp.asarray(targets, dtype=dtype)
    observations = jnp.asarray(observations, dtype=dtype)
    if targets.ndim != 2 or targets.shape[-1] != 2 or observations.shape != targets.shape:
        raise ValueError(
            f"targets and observations must both have shape (T, 2); got {targets.shape} "
            f"and {observations.shape}"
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
        targets: (T, 2) absolute targets [m]; observations: (T, 2) [m].

    Returns:
        ``(final_state, FilterTrace)`` with (T+1, H) ``log_evidence`` and ``posterior``
        (row 0 = the prior). Warns ``NoHypothesisExplainsData`` on a concrete result whose
        final ``n_unexplained`` is positive.

    Raises:
        ValueError: shapes other than two matching (T, 2), or NaN/inf (concrete inputs).
    """
    targets, observations = _check(targets, observations, _dtype(filt))
    out = _run(filt, key, targets, observations)
    if isinstance(filt, CountsUnexplained) and getattr(out[0], "n_unexplained", None) is not None:
        filt.warn_if_unexplained(out[0], stacklevel=2)
    return out


__all__ = ["FilterTrace", "run_filter"]
