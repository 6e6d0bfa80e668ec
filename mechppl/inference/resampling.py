"""Resampling schemes as pure functions ``(key, weights, n) -> ancestors`` (SPEC §5).

Every scheme takes normalised weights ``weights`` (M,) — non-negative, summing to one up
to rounding — and returns ``n`` ancestor indices (n,) int32 in ``[0, M)``. All four are
unbiased: the expected number of copies of particle i is ``n * weights[i]``.

* ``multinomial``: n independent draws from the categorical distribution.
* ``stratified``: one uniform draw in each of the n strata ``[k/n, (k+1)/n)``.
* ``systematic``: one uniform draw shared by all strata, ``(k + u)/n``.
* ``residual``: ``floor(n w_i)`` deterministic copies, the rest multinomial on the
  residual weights.

**Exact at scale, in float32.** A float32 CDF ``C`` has a resolution of ulp(1) ≈ 6·10⁻⁸
near one; at M = 10⁶ the mean weight is 10⁻⁶ ≈ 16 ulp, so every bin near the top was
quantised to sixteenths of its mean size and weights below an ulp got a bin of 0 or 1 ulp
by the rounding of their neighbours (the float32 bootstrap bank's log Ẑ was +7 nats high
at 10⁶ particles; weights of 10⁻¹² were picked 33–51 times per call, ``docs/smc.md``).
The schemes therefore work in **fixed point, in units of one stratum**:

    D_i = n · Σ_{j ≤ i} w_j / Σ w   as   (H_i, L_i):  D_i = H_i + L_i · 2⁻²⁴,

``H`` an int32 stratum index, ``L`` an int32 fraction in [0, 2²⁴). Each particle's length
``v_i = n w_i / Σw`` is split into ``floor(v_i)`` and its fraction rounded to 2⁻²⁴, and the
prefix sums are taken in integers (:func:`_fixed_prefix`: three 8-bit limbs of the
fraction summed by ``cumsum`` in uint32, then carried), so they are exact — any blocking
of the sum gives the same numbers, the prefix is monotone and **flat at every zero
weight**. The float32 normalisation leaves the total ``D_M`` off ``n`` by about n·10⁻⁷ strata;
that remainder δ is spread over the particles in proportion to the prefix (``floor(δ p_i)``
added to ``D_i``, p_i = D_i / D_M, which telescopes to δ at the end and to 0 over a zero
weight), so ``D_M = n`` exactly. A grid point is (k, U): stratum k and a 24-bit uniform
integer U (systematic: one U; stratified: one per stratum). Particle i then holds exactly
``Q_i = 2²⁴ (D_i − D_{i−1})`` of the 2²⁴ n equally likely positions, so its expected
number of copies is ``Q_i · 2⁻²⁴ = n w_i / Σw`` to float32 accuracy *relative to its own
weight* (2·10⁻⁷, two float32 roundings), plus at most 2·2⁻²⁴ of a copy (a length's
rounding to a unit and the spread remainder; weights below 2⁻²⁵ / n get an empty bin),
at every size up to ``EXACT_MAX`` (1.6·10⁷), without x64. Systematic and stratified
count the grid points below each D_i as ``F(D) = H + [L > U_H]`` (elementwise) and search
the int32 counts; multinomial and residual's remainder search iid grid points
(K, U) lexicographically (:func:`_lex_search`).

**A zero-weight particle is never selected** (docs/hardening.md), whatever the dtype and size:
its bin is empty by construction (D_i = D_{i−1} exactly), and every search returns an
index i with D_{i−1} ≤ g < D_i (binary searches whose invariant holds on any array).
Indices are in range and the same key gives the same result.

Above ``EXACT_MAX`` particles or draws the schemes fall back to the float CDF
:func:`_cdf` (the former scheme: ``C_i = max_{j ≤ i, w_j > 0} cumsum(w)_j``, monotone
and flat at zeros, ending at exactly 1, float64 when ``jax_enable_x64`` is on), which keeps
the zero-weight guarantee but not the precision.
"""

from __future__ import annotations

import difflib
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

Resampler = Callable[[jax.Array, jax.Array, int], jax.Array]

_BITS = 24
_UNIT = 1 << _BITS  # one stratum, in fixed-point units
_MASK = _UNIT - 1
#: The largest M and n resampled in fixed point (uint32 limb sums: 257 · M < 2³², and a
#: length n · w below 2²⁴ so that its fraction is exact); larger ones use :func:`_cdf`.
EXACT_MAX = 16_000_000


# ------------------------------------------------------------------- fixed-point prefix
def _limb_prefix(a, q):
    """Exact prefix sums of ``a + q · 2⁻²⁴`` ((M,) int32 each, a ≥ 0, 0 ≤ q ≤ 2²⁴) as
    ``(H, L)`` (M,) int32, ``L`` in [0, 2²⁴): q in three 8-bit limbs, each summed in
    uint32 (at most 257 M < 2³²), then carried."""
    u = jnp.uint32
    q = q.astype(u)
    c0 = jnp.cumsum(q & u(255), dtype=u)
    c1 = jnp.cumsum((q >> u(8)) & u(255), dtype=u)
    c2 = jnp.cumsum(q >> u(16), dtype=u)
    t1 = c1 + (c0 >> u(8))
    t2 = c2 + (t1 >> u(8))
    low = (c0 & u(255)) | ((t1 & u(255)) << u(8)) | ((t2 & u(255)) << u(16))
    high = jnp.cumsum(a.astype(jnp.int32), dtype=jnp.int32) + (t2 >> u(8)).astype(jnp.int32)
    return high, low.astype(jnp.int32)


def _fixed_prefix(weights, n: int):
    """The fixed-point prefix ``(H, L)`` (M,) int32 of ``n w / Σw``, ending at exactly
    ``(n, 0)``, monotone and flat at zero weights (module docstring)."""
    w = jnp.asarray(weights)
    w = jnp.where(w > 0, w, jnp.zeros((), w.dtype))  # also maps NaN to 0
    s = jnp.sum(w)
    v = w * (n / jnp.where(s > 0, s, jnp.ones((), w.dtype)))
    a = jnp.floor(v)
    q = jnp.round((v - a) * _UNIT).astype(jnp.int32)  # exact scaling: v < 2²⁴
    high, low = _limb_prefix(a.astype(jnp.int32), q)
    # spread the remainder δ = n·2²⁴ − D_M (a few units) in proportion to the prefix
    delta = (n - high[-1]) * _UNIT - low[-1]  # int32: |n − H_M| is a few strata at most
    f = jnp.float32
    pos = high.astype(f) + low.astype(f) * f(2.0**-_BITS)
    p = pos / jnp.where(pos[-1] > 0, pos[-1], f(1.0))
    corr = jnp.floor(delta.astype(f) * p).astype(jnp.int32)
    corr = jnp.clip(corr, jnp.minimum(delta, 0), jnp.maximum(delta, 0))
    # all of δ from the last positive weight on (XLA may divide by a reciprocal: p_M < 1)
    at_end = (high == high[-1]) & (low == low[-1])
    corr = jnp.where(at_end, delta, corr)
    low = low + corr
    return high + jnp.floor_divide(low, _UNIT), jnp.mod(low, _UNIT)


def _lex_search(high, low, k, u):
    """For each grid point (k, u) (n,) int32, the index i (n,) int32 with
    ``D_{i−1} ≤ (k, u) < D_i`` lexicographically (D_{−1} = −∞), given ``D_{M−1} > (k, u)``.

    A binary search keeping ``D_hi > g`` and ``D_{lo−1} ≤ g``; the invariant holds on any
    array, so the index returned always has a non-empty bin (D_i ≠ D_{i−1}).
    """
    m = high.shape[0]
    lo = jnp.zeros(k.shape, jnp.int32)
    hi = jnp.full(k.shape, m - 1, jnp.int32)

    def body(_, lh):
        lo, hi = lh
        mid = (lo + hi) // 2
        hm, lm = high[mid], low[mid]
        above = (hm > k) | ((hm == k) & (lm > u))
        return jnp.where(above, lo, mid + 1), jnp.where(above, mid, hi)

    lo, hi = jax.lax.fori_loop(0, max(1, m.bit_length()), body, (lo, hi))
    return hi


def _uniform_units(key, shape):
    """Uniform int32 in [0, 2²⁴): the position within a stratum, in fixed-point units."""
    return (jax.random.bits(key, shape, jnp.uint32) >> jnp.uint32(32 - _BITS)).astype(jnp.int32)


def _grid_search(weights, n: int, u):
    """Ancestors (n,) int32 of the grid points (k, u_k), k = 0..n−1 (``u`` () or (n,)
    int32 in [0, 2²⁴)): ``F(D_i) = H_i + [L_i > u_{H_i}]`` counts the points below D_i,
    so the ancestor of point k is the first i with F(D_i) > k."""
    high, low = _fixed_prefix(weights, n)
    u = jnp.asarray(u, jnp.int32)
    uh = u if u.ndim == 0 else u[jnp.clip(high, 0, n - 1)]
    below = jax.lax.cummax(high + (low > uh).astype(jnp.int32))  # flat at zeros anyway
    idx = jnp.searchsorted(below, jnp.arange(n, dtype=jnp.int32), side="right")
    return jnp.clip(idx, 0, weights.shape[0] - 1).astype(jnp.int32)


def _exact(weights, n: int) -> bool:
    return weights.shape[0] <= EXACT_MAX and n <= EXACT_MAX


# ------------------------------------------------------------------ float CDF (fallback)
def _cdf(weights):
    """Monotone CDF (M,) of ``weights`` (M,), flat at every zero weight, ending at exactly 1.

    ``C_i = max_{j ≤ i, w_j > 0} cumsum(w)_j`` divided by its last entry (module docstring).
    Float64 when x64 is enabled, else the weights' dtype. If every weight is zero the
    result is NaN-free but meaningless (callers pass weights with a positive sum). Used
    above :data:`EXACT_MAX` only: its bins are quantised at ulp(1) (module docstring).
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
    """Indices (n,) int32 of the bins of ``_cdf(weights)`` holding the uniforms ``u`` (n,)
    (the float fallback). Every index returned has positive weight."""
    c = _cdf(weights)
    idx = jnp.searchsorted(c, _below_one(u, c.dtype), side="right")
    return jnp.clip(idx, 0, weights.shape[0] - 1).astype(jnp.int32)


# ------------------------------------------------------------------------------ schemes
#: each scheme compiled once per (n, M, dtype): called eagerly (tests, notebooks), the
#: fixed-point arithmetic is some 40 small ops, each dispatched on its own; inside a jitted
#: filter step the jit is inlined
_jit_n = functools.partial(jax.jit, static_argnames="n")


@_jit_n
def systematic_from_uniform(u0, weights, n: int):
    """Systematic resampling from a given uniform ``u0`` in [0, 1) (exposed for tests);
    ``u0`` is taken to 24 bits (its fixed-point position within the stratum)."""
    if not _exact(weights, n):
        u = (jnp.arange(n, dtype=weights.dtype) + u0) / n
        return _sorted_search(weights, u)
    u = jnp.floor(jnp.asarray(u0, jnp.float32) * _UNIT).astype(jnp.int32)
    return _grid_search(weights, n, jnp.clip(u, 0, _MASK))


@_jit_n
def systematic(key, weights, n: int):
    """Systematic resampling: strata share one uniform draw."""
    if not _exact(weights, n):
        u0 = jax.random.uniform(key, (), dtype=weights.dtype)
        return systematic_from_uniform(u0, weights, n)
    return _grid_search(weights, n, _uniform_units(key, ()))


@_jit_n
def stratified(key, weights, n: int):
    """Stratified resampling: one independent uniform in each stratum [k/n, (k+1)/n)."""
    if not _exact(weights, n):
        u = jax.random.uniform(key, (n,), weights.dtype)
        return _sorted_search(weights, (jnp.arange(n, dtype=weights.dtype) + u) / n)
    return _grid_search(weights, n, _uniform_units(key, (n,)))


@_jit_n
def multinomial(key, weights, n: int):
    """Multinomial resampling: n iid categorical draws (in draw order, not sorted).

    Each draw is a uniform grid point (K, U): a stratum K uniform in [0, n) and a 24-bit
    position U, searched lexicographically in the fixed-point prefix.
    """
    if not _exact(weights, n):
        e = jax.random.exponential(key, (n + 1,), dtype=weights.dtype)
        c = jnp.cumsum(e)
        return _sorted_search(weights, c[:-1] / c[-1])
    k_k, k_u = jax.random.split(key)
    high, low = _fixed_prefix(weights, n)
    k = jax.random.randint(k_k, (n,), 0, n, dtype=jnp.int32)
    return _lex_search(high, low, k, _uniform_units(k_u, (n,)))


@_jit_n
def residual(key, weights, n: int):
    """Residual resampling: ``floor(n w)`` copies, the remainder multinomial on residuals.

    In fixed point: particle i's length Q_i = D_i − D_{i−1} splits exactly into
    ``a_i = floor(Q_i)`` deterministic copies and a fraction q_i whose prefix sums to
    exactly ``R = n − Σ a`` strata; the R random slots are iid grid points in [0, R).
    The deterministic slots search the int32 cumulative counts, which are exact and
    monotone, so a particle with count 0 gets no slot, and a zero weight has Q_i = 0.
    """
    m = weights.shape[0]
    slots = jnp.arange(n, dtype=jnp.int32)
    if not _exact(weights, n):
        nw = n * weights
        counts = jnp.floor(nw).astype(jnp.int32)
        res = jnp.clip(nw - counts, 0.0, None)
        total = jnp.sum(res)
        res = jnp.where(total > 0, res / jnp.where(total > 0, total, 1.0), weights)
        rnd = _sorted_search(res, jax.random.uniform(key, (n,), dtype=weights.dtype))
    else:
        high, low = _fixed_prefix(weights, n)
        dh = jnp.diff(high, prepend=jnp.zeros((1,), jnp.int32))
        dl = jnp.diff(low, prepend=jnp.zeros((1,), jnp.int32))
        borrow = (dl < 0).astype(jnp.int32)
        counts = jnp.maximum(dh - borrow, 0)
        frac = dl + borrow * _UNIT
        rh, rl = _limb_prefix(jnp.zeros_like(frac), frac)
        n_rest = jnp.maximum(n - jnp.sum(counts), 1)
        k_k, k_u = jax.random.split(key)
        k = jax.random.randint(k_k, (n,), 0, n_rest, dtype=jnp.int32)
        rnd = _lex_search(rh, rl, k, _uniform_units(k_u, (n,)))
    n_det = jnp.sum(counts)
    # deterministic part: slot j < n_det goes to the particle whose count range holds j
    ccum = jnp.cumsum(counts)
    det = jnp.clip(jnp.searchsorted(ccum, slots, side="right"), 0, m - 1).astype(jnp.int32)
    # the random part (iid, unsorted) fills the slots from n_det on: an unbiased sample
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
