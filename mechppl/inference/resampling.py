"""Resampling schemes as pure functions ``(key, weights, n) -> ancestors`` (SPEC §5).

Every scheme takes normalised weights ``weights`` (M,) — non-negative, summing to one up
to rounding — and returns ``n`` ancestor indices (n,) int32 in ``[0, M)``. All four are
unbiased: the expected number of copies of particle i is ``n * weights[i]``.

* ``multinomial``: n independent draws from the categorical distribution.
* ``stratified``: one uniform draw in each of the n strata ``[k/n, (k+1)/n)``.
* ``systematic``: one uniform draw shared by all strata, ``(k + u)/n``.
* ``residual``: ``floor(n w_i)`` deterministic copies, the rest multinomial on the
  residual weights.

Float32 guard: the cumulative sum of float32 weights can end slightly below one, so a
uniform near one would fall past the last bin and index ``M``. Each scheme divides the
cumulative sum by its last entry, pins the last entry to exactly one and clips the
indices to ``M - 1`` (cf. blackjax's ``tests/smc/test_resampling.py``).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable

import jax
import jax.numpy as jnp

Resampler = Callable[[jax.Array, jax.Array, int], jax.Array]


def _cdf(weights):
    """Cumulative sum of ``weights`` (M,) normalised to end at exactly 1."""
    c = jnp.cumsum(weights)
    c = c / c[-1]
    return c.at[-1].set(1.0)


def _sorted_search(weights, u):
    """Indices of the bins of ``_cdf(weights)`` containing the uniforms ``u``."""
    idx = jnp.searchsorted(_cdf(weights), u, side="right")
    return jnp.clip(idx, 0, weights.shape[0] - 1).astype(jnp.int32)


def systematic_from_uniform(u0, weights, n: int):
    """Systematic resampling from a given uniform ``u0`` in [0, 1) (exposed for tests)."""
    u = (jnp.arange(n, dtype=weights.dtype) + u0) / n
    return _sorted_search(weights, u)


def systematic(key, weights, n: int):
    """Systematic resampling: strata share one uniform draw."""
    u0 = jax.random.uniform(key, (), dtype=weights.dtype)
    return systematic_from_uniform(u0, weights, n)


def stratified(key, weights, n: int):
    """Stratified resampling: one independent uniform in each stratum [k/n, (k+1)/n)."""
    u = (jnp.arange(n, dtype=weights.dtype) + jax.random.uniform(key, (n,), weights.dtype)) / n
    return _sorted_search(weights, u)


def multinomial(key, weights, n: int):
    """Multinomial resampling: n iid categorical draws (returned sorted).

    The n sorted uniforms come in O(n) from normalised exponential spacings.
    """
    e = jax.random.exponential(key, (n + 1,), dtype=weights.dtype)
    c = jnp.cumsum(e)
    u = c[:-1] / c[-1]
    return _sorted_search(weights, u)


def residual(key, weights, n: int):
    """Residual resampling: ``floor(n w)`` copies, the remainder multinomial on residuals."""
    m = weights.shape[0]
    nw = n * weights
    counts = jnp.floor(nw).astype(jnp.int32)
    n_det = jnp.sum(counts)
    # deterministic part: slot j < n_det goes to the particle whose count range holds j
    ccum = jnp.cumsum(counts)
    slots = jnp.arange(n, dtype=jnp.int32)
    det = jnp.clip(jnp.searchsorted(ccum, slots, side="right"), 0, m - 1).astype(jnp.int32)
    # random part for the remaining n - n_det slots
    res = jnp.clip(nw - counts, 0.0, None)
    total = jnp.sum(res)
    res = jnp.where(total > 0, res / jnp.where(total > 0, total, 1.0), weights)
    # iid (unsorted) draws, so that the slots from n_det on are an unbiased sample
    rnd = _sorted_search(res, jax.random.uniform(key, (n,), dtype=weights.dtype))
    return jnp.where(slots < n_det, det, rnd)


#: The registry of resampling schemes by name.
RESAMPLERS: dict[str, Resampler] = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
    "residual": residual,
}


def get_resampler(name: str | Resampler) -> Resampler:
    """A resampling scheme by name (or a callable, returned unchanged).

    Raises:
        ValueError: unknown name, with the closest known one.
    """
    if callable(name):
        return name
    key = str(name).strip().lower()
    if key in RESAMPLERS:
        return RESAMPLERS[key]
    close = difflib.get_close_matches(key, list(RESAMPLERS), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(
        f"unknown resampling scheme {name!r}{hint} (known: {', '.join(RESAMPLERS)})"
    )
