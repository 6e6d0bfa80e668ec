"""Resampling schemes (SPEC §5): unbiased copy counts, low-variance properties, the
float32 end-of-cumsum guard, and the registry."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.inference.resampling import (
    RESAMPLERS,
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
