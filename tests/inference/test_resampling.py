"""Resampling schemes (SPEC §5): unbiased copy counts, low-variance properties, the
float32 end-of-cumsum guard, the registry, and (issue #8) that a particle of weight exactly
zero is never selected — at 1e6 float32 weights and in a property test."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechppl.inference.resampling import (
    RESAMPLERS,
    _cdf,
    get_resampler,
    systematic_from_uniform,
)

N = 64
WEIGHTS = np.random.default_rng(3).dirichlet(np.full(N, 0.7)).astype(np.float32)
REPS = 4000


@pytest.fixture(scope="module")
def counts():
    """Copy counts (REPS, N) of every scheme over REPS keys, vmapped."""
    out = {}
    w = jnp.asarray(WEIGHTS)
    keys = jax.random.split(jax.random.key(0), REPS)
    for name, f in RESAMPLERS.items():
        anc = jax.jit(jax.vmap(lambda k, f=f: f(k, w, N)))(keys)
        out[name] = np.asarray(jax.vmap(lambda a: jnp.bincount(a, length=N))(anc))
    return out


@pytest.mark.parametrize("name", list(RESAMPLERS))
def test_unbiased_counts(counts, name):
    # E[count_i] = n w_i; the standard error of the mean over REPS runs is at most
    # sqrt(n w_i (1 - w_i) / REPS) (multinomial is the worst case), 5 se tolerance
    c = counts[name]
    assert c.shape == (REPS, N) and np.all(c.sum(axis=1) == N)
    expect = N * WEIGHTS
    se = np.sqrt(N * WEIGHTS * (1 - WEIGHTS) / REPS) + 1e-3
    assert np.all(np.abs(c.mean(axis=0) - expect) < 5 * se)


@pytest.mark.parametrize("name", ["systematic", "residual"])
def test_low_variance_floor(counts, name):
    # systematic: counts in {floor(nw), ceil(nw)}; residual: at least floor(nw)
    c = counts[name]
    lo = np.floor(N * WEIGHTS - 1e-4)
    assert np.all(c >= lo)
    if name == "systematic":
        assert np.all(c <= np.ceil(N * WEIGHTS + 1e-4))


def test_stratified_variance_below_multinomial(counts):
    assert counts["stratified"].var(axis=0).sum() < 0.8 * counts["multinomial"].var(axis=0).sum()


def test_float32_cumsum_guard():
    # float32 uniform weights whose cumsum ends below one; u0 just below one would
    # index past the end without the guard (cf. blackjax tests/smc/test_resampling.py)
    n = 100_003
    w = jnp.full((n,), 1.0 / n, dtype=jnp.float32)
    assert float(jnp.cumsum(w)[-1]) != 1.0
    u0 = jnp.float32(1.0 - 2.0**-24)
    idx = np.asarray(systematic_from_uniform(u0, w, n))
    assert idx.max() == n - 1 and idx.min() >= 0
    # and every scheme stays in range on such weights
    for f in RESAMPLERS.values():
        a = np.asarray(jax.jit(f, static_argnums=2)(jax.random.key(1), w, n))
        assert a.min() >= 0 and a.max() < n


def test_degenerate_weight_goes_everywhere():
    w = jnp.zeros(10).at[7].set(1.0)
    for f in RESAMPLERS.values():
        assert np.all(np.asarray(f(jax.random.key(2), w, 25)) == 7)


def test_registry():
    assert get_resampler("Systematic") is RESAMPLERS["systematic"]
    with pytest.raises(ValueError, match="did you mean 'stratified'"):
        get_resampler("stratifed")


# ---------------------------------------------------------------- zero weights (issue #8)
def _sparse_weights(rng, m, alive_frac, dtype=np.float32, blocky=False):
    """(m,) normalised weights: a fraction ``alive_frac`` random positive, the rest exactly 0.

    ``blocky``: the live particles form a few contiguous runs (as after sorted systematic
    resampling) rather than scattered ones.
    """
    k = max(1, int(round(alive_frac * m)))
    w = np.zeros(m)
    if blocky:
        starts = np.sort(rng.choice(m, size=max(1, k // 50), replace=False))
        idx = np.unique(np.concatenate([np.arange(s, min(m, s + 50)) for s in starts]))[:k]
    else:
        idx = rng.choice(m, size=k, replace=False)
    w[idx] = rng.random(idx.size) + 1e-3
    return (w / w.sum()).astype(dtype)


@pytest.fixture(scope="module")
def sparse_1e6():
    """1e6 float32 weights, 99 % exactly zero (the regime of a bank killed by its data)."""
    return _sparse_weights(np.random.default_rng(0), 1_000_000, 0.01)


def test_cdf_is_monotone_and_flat_at_zeros(sparse_1e6):
    # float32 jnp.cumsum is a blocked parallel sum: it decreased at ~1,100 places on these
    # weights before the fix. The CDF must be non-decreasing, end at 1, and not move where
    # the weight is zero (so those particles have empty bins)
    from mechppl.inference.resampling import _cdf

    w = sparse_1e6
    c = np.asarray(jax.jit(_cdf)(jnp.asarray(w)))
    assert c.dtype == np.float32 and c[-1] == 1.0
    d = np.diff(c)
    assert np.count_nonzero(d < 0) == 0
    assert np.all(d[w[1:] == 0] == 0)
    assert c[0] == 0.0 if w[0] == 0 else c[0] > 0


@pytest.mark.parametrize("name", list(RESAMPLERS))
def test_no_zero_weight_ancestor_at_1e6(sparse_1e6, name):
    # issue #8: before the fix each call returned ~45 dead ancestors (systematic,
    # stratified, multinomial) and ~0.3 (residual) at this size; now none, over K keys:
    # 8 see the first three's ~45 per call many times over; residual keeps 20 (~6 expected
    # before the fix, P(missed) ~ e^-6; 8 keys would miss it with P ~ e^-2.4). Each key is
    # a 1e6-particle resampling, so K is most of this test's time
    w = jnp.asarray(sparse_1e6)
    m = w.shape[0]
    f = RESAMPLERS[name]
    K = 20 if name == "residual" else 8
    keys = jax.random.split(jax.random.key(11), K)
    anc = np.asarray(jax.jit(jax.vmap(lambda k, ww: f(k, ww, m), in_axes=(0, None)))(keys, w))
    assert anc.shape == (K, m) and anc.min() >= 0 and anc.max() < m
    assert np.count_nonzero(sparse_1e6[anc] == 0) == 0
    # and the live particles still get their share: copies of the heaviest 100 within
    # 5 Poisson se of n w (all four schemes are at most as variable as multinomial); the
    # se of the mean over K keys is sqrt(n w / K)
    top = np.argsort(sparse_1e6)[-100:]
    cnt = np.stack([np.bincount(a, minlength=m)[top] for a in anc])
    expect = m * sparse_1e6[top].astype(float)
    assert np.all(np.abs(cnt.mean(0) - expect) < 5 * np.sqrt(expect / K) + 0.5)


def test_uniform_rounding_up_to_one_takes_a_live_particle():
    # float32 (k + u0)/n with u0 = 1 − 2^-24 rounds to exactly 1.0 for the last stratum
    # at n = 1e5; the old clip to M − 1 then returned the last particle, here of weight 0
    n = 100_000
    w = np.zeros(n, np.float32)
    w[: n // 2] = 2.0 / n
    u0 = jnp.float32(1.0 - 2.0**-24)
    assert float((jnp.float32(n - 1) + u0) / n) == 1.0
    idx = np.asarray(jax.jit(systematic_from_uniform, static_argnums=2)(u0, jnp.asarray(w), n))
    assert idx.max() == n // 2 - 1 and np.all(w[idx] > 0)


def test_x64_accumulates_in_float64():
    # with x64 on, the CDF of float32 weights is accumulated in float64 (more accurate
    # bins); the zero-weight guarantee holds as well. The context restores the flag.
    w = _sparse_weights(np.random.default_rng(5), 20_000, 0.02, blocky=True)
    with jax.enable_x64(True):
        c = np.asarray(jax.jit(_cdf)(jnp.asarray(w)))
        anc = np.asarray(
            jax.jit(RESAMPLERS["systematic"], static_argnums=2)(
                jax.random.key(0), jnp.asarray(w), w.size
            )
        )
    assert not jax.config.jax_enable_x64
    assert c.dtype == np.float64 and np.all(np.diff(c) >= 0)
    np.testing.assert_allclose(c, np.cumsum(w.astype(float)) / w.astype(float).sum(), atol=1e-12)
    assert np.all(w[anc] > 0)


# Shapes (M, n) the property test draws from: a fixed few, so each compiles once.
_SHAPES = [(1, 1), (2, 5), (64, 100), (4099, 4099)]


@functools.cache
def _jit_resample(name, n):
    return jax.jit(lambda k, w: RESAMPLERS[name](k, w, n))


@functools.cache
def _jit_systematic_u(n):
    return jax.jit(lambda u0, w: systematic_from_uniform(u0, w, n))


_jit_cdf = jax.jit(_cdf)


# 20 examples (was 40): every new (scheme, shape) pair is a compile, most of the time here;
# the extreme cases stay deterministic above (1e6 weights 99 % zero, the float32 cumsum
# end, u0 rounding up to 1), and derandomize keeps the drawn examples fixed
@settings(
    max_examples=20, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    shape=st.sampled_from(_SHAPES),
    seed=st.integers(0, 2**31 - 1),
    alive=st.sampled_from([0.0, 0.001, 0.01, 0.3, 1.0]),
    blocky=st.booleans(),
    spread=st.sampled_from([0.0, 20.0, 80.0]),
    name=st.sampled_from(list(RESAMPLERS)),
)
def test_property_zero_weights_never_selected(shape, seed, alive, blocky, spread, name):
    """Random float32 weight vectors with exact zeros (at least one live particle, live
    weights spread over up to 80 nats): every scheme returns indices in range and of
    positive weight only; the CDF is monotone, flat at the zeros and ends at 1."""
    m, n = shape
    rng = np.random.default_rng(seed)
    w = _sparse_weights(rng, m, alive, blocky=blocky).astype(float)
    w = np.where(w > 0, w * np.exp(-spread * rng.random(m)), 0.0)
    w = (w / w.sum()).astype(np.float32)
    c = np.asarray(_jit_cdf(jnp.asarray(w)))
    assert c[-1] == 1.0 and np.all(np.diff(c) >= 0) and np.all(np.diff(c)[w[1:] == 0] == 0)
    anc = np.asarray(_jit_resample(name, n)(jax.random.key(seed % 1000), jnp.asarray(w)))
    assert anc.shape == (n,) and anc.min() >= 0 and anc.max() < m
    assert np.all(w[anc] > 0), (name, m, n, np.flatnonzero(w[anc] == 0)[:5])
    # the systematic comb at its extreme offsets (float32 (n − 1 + u0)/n rounds up to 1)
    for u0 in (0.0, 1.0 - 2.0**-24):
        a = np.asarray(_jit_systematic_u(n)(jnp.float32(u0), jnp.asarray(w)))
        assert np.all(w[a] > 0), (u0, m, n)
