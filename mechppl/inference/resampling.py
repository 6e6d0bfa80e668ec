"""Resampling schemes as pure functions ``(key, weights, n) -> ancestors`` (SPEC §5).

Every scheme takes normalised weights ``weights`` (M,) — non-negative, summing to one up
to rounding — and returns ``n`` ancestor indices (n,) int32 in ``[0, M)``. All four are
unbiased: the expected number of copies of particle i is ``n * weights[i]``.

* ``multinomial``: n independent draws from the categorical distribution.
* ``stratified``: one uniform draw in each of the n strata ``[k/n, (k+1)/n)``.
* ``systematic``: one uniform draw shared by all strata, ``(k + u)/n``.
* ``residual``: ``floor(n w_i)`` deterministic copies, the rest multinomial on the
  residual weights.

**A zero-weight particle is never selected** (issue #8), whatever the dtype and size.
``jnp.cumsum`` is a blocked parallel sum on CPU (and GPU): in float32 its partial sums are
not monotone — over 1e6 weights with 99 % exact zeros it decreased at ~1,100 places, so
particles of weight exactly zero got CDF steps of an ulp or so and came back (~45 dead
ancestors per systematic call at 1e6). :func:`_cdf` therefore builds the CDF as

    C_i = max_{j ≤ i, w_j > 0} S_j   (0 if no such j),   S = cumsum(w),

i.e. the running maximum (``lax.cummax``) of the cumulative sum taken only at
positive-weight particles. C is monotone non-decreasing and, by construction,
C_i = C_{i-1} wherever w_i = 0. The search returns the index i with
C_{i-1} ≤ u < C_i (``side="right"``), an empty interval when w_i = 0; with C normalised so
that C_{M-1} = 1 exactly and every uniform clamped into [0, 1) (a float32 ``(k + u)/n`` can
round up to 1), every returned index has C_i > C_{i-1} and so w_i > 0. The sum
accumulates in float64 when ``jax_enable_x64`` is on (more accurate bins; the guarantee
holds in either precision).

Float32 guard: the cumulative sum of float32 weights can end slightly below one, so a
uniform near one would fall past the last bin and index ``M``. The CDF is divided by its
last entry and pinned to exactly one there, uniforms are clamped below one and the
indices clipped to ``M - 1`` (cf. blackjax's ``tests/smc/test_resampling.py``).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable

import jax
import jax.numpy as jnp

Resampler = Callable[[jax.Array, jax.Array, int], jax.Array]


def _cdf(weights):
    """Monotone CDF (M,) of ``weights`` (M,), flat at every zero weight, ending at exactly 1.

    ``C_i = max_{j ≤ i, w_j > 0} cumsum(w)_j`` divided by its last entry (module docstring).
    Float64 when x64 is enabled, else the weights' dtype. If every weight is zero the
    result is NaN-free but meaningless (callers pass weights with a positive sum).
    """
    acc = jnp.float64 if jax.config.jax_enable_x64 else weights.dtype
    w = weights.astype(acc)
    s = jnp.cumsum(w)
    c = jax.lax.cummax(jnp.where(w > 0, s, jnp.zeros((), acc)))
    total = c[-1]
    c = c / jnp.where(total > 0, total, jnp.ones((), acc))
    return c.at[-1].set(1.0)


def _below_one(u, dtype):
    """``u`` cast to ``dtype`` and clamped into [0, 1): the largest value is 1 − ulp."""
    u = jnp.asarray(u).astype(dtype)
    return jnp.clip(
        u, jnp.zeros((), dtype), jnp.nextafter(jnp.ones((), dtype), jnp.zeros((), dtype))
    )


def _sorted_search(weights, u):
    """Indices (n,) int32 of the bins of ``_cdf(weights)`` holding the uniforms ``u`` (n,).

    Every index returned has positive weight (module docstring), provided the weights have
    a positive sum.
    """
    c = _cdf(weights)
    idx = jnp.searchsorted(c, _below_one(u, c.dtype), side="right")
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
    """Residual resampling: ``floor(n w)`` copies, the remainder multinomial on residuals.

    The deterministic slots search the int32 cumulative counts, which are exact and
    monotone, so a particle with count 0 gets no slot; a zero weight has count 0 and
    residual 0, so the multinomial part (:func:`_sorted_search`) never takes it either.
    """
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
    raise ValueError(f"unknown resampling scheme {name!r}{hint} (known: {', '.join(RESAMPLERS)})")
