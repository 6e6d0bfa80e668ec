"""Resampling at scale in float32 (SPEC §5; docs/smc.md "Resampling at scale"): the
expected number of offspring of every group of particles equals n·w at 10⁵–10⁶ particles,
for all four schemes, including the weights far below ulp(1) that a float32 CDF quantised
(the lightest deciles were picked up to 25 se too often) and tiny non-zero weights that it
revived (about 0.5 picks of weights < 1e-12 per call at 10⁵, 33–51 at 10⁶).

The statistic: over K keys, the mean copy count of each weight decile (particles sorted by
weight) and of the lightest 50 % against ``n Σ_g w / Σ w`` computed in float64 from the
float32 weights, as z = (mean − E) / (sd / √K) with the sample sd. The threshold 4.5 is
a Bonferroni bound: ≤ 88 comparisons per run (2 vectors × 4 schemes × 11 groups) at a
family-wise false-alarm rate of 1e-3 need |z| < 4.39 two-sided. Each call is reduced to
its 11 group counts inside the jit (one compile per scheme, the weights an argument).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.inference.resampling import RESAMPLERS

Z_MAX = 4.5
SCHEMES = list(RESAMPLERS)


def _lognormal(rng, m, sigma=3.0):
    """log w ~ N(0, σ²), normalised, float32 (at σ = 3 the lightest half holds 0.13 %)."""
    w = np.exp(sigma * rng.standard_normal(m))
    return (w / w.sum()).astype(np.float32)


def _concentrated(rng, m):
    """99 % of the mass on 0.1 % of the particles; the rest log-normal (σ = 2) over the
    other 99.9 %, so the light weights span several decades below ulp(1)."""
    k = m // 1000
    idx = rng.permutation(m)
    w = np.empty(m)
    heavy = rng.uniform(0.5, 1.5, k)
    light = np.exp(2.0 * rng.standard_normal(m - k))
    w[idx[:k]] = 0.99 * heavy / heavy.sum()
    w[idx[k:]] = 0.01 * light / light.sum()
    return (w / w.sum()).astype(np.float32)


def _groups(w):
    """Group labels (M,) int32: deciles 0..9 of the particles sorted by weight."""
    g = np.empty(w.size, np.int32)
    g[np.argsort(w, kind="stable")] = np.minimum(np.arange(w.size) * 10 // w.size, 9)
    return g


@functools.cache
def _group_counts(name, n):
    """jit((keys (K,), w (M,), g (M,)) -> (K, 10) int32 copies per group), vmapped over keys."""
    f = RESAMPLERS[name]

    def one(key, w, g):
        return jnp.bincount(g[f(key, w, n)], length=10)

    return jax.jit(jax.vmap(one, in_axes=(0, None, None)))


def _counts(name, w, g, n_keys, seed, chunk):
    fn = _group_counts(name, w.size)
    keys = jax.random.split(jax.random.key(seed), n_keys)
    wj, gj = jnp.asarray(w), jnp.asarray(g)
    return np.concatenate(
        [np.asarray(fn(keys[i : i + chunk], wj, gj)) for i in range(0, n_keys, chunk)]
    )


def _z_scores(c, w, g):
    """z (11,) of the mean group counts (K, 10) against n Σ_g w (deciles, lightest 50 %)."""
    n = w.size
    wd = w.astype(np.float64) / w.astype(np.float64).sum()
    expect = np.bincount(g, weights=n * wd, minlength=10)
    c = np.concatenate([c, c[:, :5].sum(1, keepdims=True)], axis=1).astype(float)
    expect = np.append(expect, expect[:5].sum())
    k = c.shape[0]
    # se floors: the Poisson se of a group expected to get few copies (a sample sd of 0
    # over K keys is then likely), and the promised accuracy (2·2⁻²⁴ of a copy per
    # particle, 1e-6 relative)
    floor = np.sqrt(np.minimum(expect, 1.0) / k) + (n / 10) * 2.0**-23 + 1e-6 * expect
    se = c.std(axis=0, ddof=1) / np.sqrt(k)
    return (c.mean(0) - expect) / np.maximum(se, floor), expect


# ------------------------------------------------------------------ default: cheap cover
@pytest.fixture(scope="module")
def lognormal_1e6():
    w = _lognormal(np.random.default_rng(20), 1_000_000)
    return w, _groups(w)


def test_offspring_per_decile_at_1e6(lognormal_1e6):
    # the default scheme, 12 keys: the float32 CDF put the lightest deciles 13 and 16 se
    # high with 16 keys (stratified and multinomial 22 and 25); the slow test below has
    # 200 keys and all four schemes
    w, g = lognormal_1e6
    name = "systematic"
    z, expect = _z_scores(_counts(name, w, g, 12, seed=1, chunk=12), w, g)
    assert expect[0] > 5  # the lightest decile is expected to get copies at all
    assert np.all(np.abs(z) < Z_MAX), (name, np.round(z, 1))


def _near_dead(rng, m, alive=0.01, dead=(1e-14, 1e-13)):
    """1 % of m weights alive (uniform), the rest in ``dead`` (far below 1e-12)."""
    w = rng.uniform(*dead, m)
    idx = rng.choice(m, size=int(alive * m), replace=False)
    w[idx] = rng.uniform(0.5, 1.5, idx.size)
    w = w / w.sum()
    return w.astype(np.float32), np.isin(np.arange(m), idx, invert=True)


@functools.cache
def _dead_picks(name, n):
    f = RESAMPLERS[name]
    return jax.jit(jax.vmap(lambda k, w, d: jnp.sum(d[f(k, w, n)]), in_axes=(0, None, None)))


def _poisson_upper(lam, alpha=1e-3):
    """The smallest c with P(X > c) < alpha for X ~ Poisson(lam) (a one-sided bound)."""
    from scipy.stats import poisson

    return int(poisson.isf(alpha, lam))


@pytest.mark.parametrize(
    "name",
    # the default scheme by default; the other three (2-4 s each) in the slow set
    [n if n == "systematic" else pytest.param(n, marks=pytest.mark.slow) for n in SCHEMES],
)
def test_tiny_weights_not_revived_at_1e5(name):
    # the float32 CDF picked about 0.5 near-dead particles per systematic call (29 of
    # 64 calls), 13 in 32 here; the right expectation is n Σ w_dead ≈ 5e-7 per call
    m, k = 100_000, 32
    w, dead = _near_dead(np.random.default_rng(26), m)
    lam = k * m * w.astype(float)[dead].sum()
    keys = jax.random.split(jax.random.key(2), k)
    picks = np.asarray(_dead_picks(name, m)(keys, jnp.asarray(w), jnp.asarray(dead)))
    assert lam < 0.1 and picks.sum() <= _poisson_upper(lam), (name, picks.sum(), lam)


def test_fixed_prefix_exact_against_float64():
    # the prefix in units of 2⁻²⁴ stratum against n·cumsum(w)/Σw in float64: ends at n
    # exactly, monotone, flat at zeros; each length within 2 units (the rounding to a unit
    # and the spread remainder's floor) + 3e-7 relative (float32 n/Σw and n w/Σw)
    from mechppl.inference.resampling import _fixed_prefix

    rng = np.random.default_rng(7)
    m = 200_003
    w = np.exp(3.0 * rng.standard_normal(m))
    w[rng.random(m) < 0.3] = 0.0
    w = (w / w.sum()).astype(np.float32)
    h, lo = jax.jit(_fixed_prefix, static_argnums=1)(jnp.asarray(w), m)
    d = np.asarray(h).astype(np.int64) * 2**24 + np.asarray(lo)
    ref = np.cumsum(w.astype(np.float64)) / w.astype(np.float64).sum() * m * 2.0**24
    assert d[-1] == m * 2**24
    q, qr = np.diff(d, prepend=0), np.diff(ref, prepend=0.0)
    assert np.all(q >= 0) and np.all(q[w == 0] == 0)
    assert np.all(np.abs(q - qr) <= 2.0 + 3e-7 * qr)


# ---------------------------------------------------------------------- slow: full size
@pytest.mark.slow
@pytest.mark.parametrize("vector", ["lognormal", "concentrated"])
@pytest.mark.parametrize("name", SCHEMES)
def test_offspring_per_decile_at_1e6_200_keys(vector, name):
    rng = np.random.default_rng(20 if vector == "lognormal" else 21)
    w = (_lognormal if vector == "lognormal" else _concentrated)(rng, 1_000_000)
    g = _groups(w)
    z, _ = _z_scores(_counts(name, w, g, 200, seed=3, chunk=20), w, g)
    assert np.all(np.abs(z) < Z_MAX), (vector, name, np.round(z, 1))


@pytest.mark.slow
@pytest.mark.parametrize("name", SCHEMES)
def test_tiny_weights_not_revived_at_1e6(name):
    # issue 26: 33–51 near-dead picks per call at 10⁶ with the float32 CDF
    m, k = 1_000_000, 32
    w, dead = _near_dead(np.random.default_rng(27), m)
    lam = k * m * w.astype(float)[dead].sum()
    keys = jax.random.split(jax.random.key(4), k)
    fn = _dead_picks(name, m)
    picks = np.concatenate(
        [np.asarray(fn(keys[i : i + 16], jnp.asarray(w), jnp.asarray(dead))) for i in (0, 16)]
    )
    assert picks.sum() <= _poisson_upper(lam), (name, picks.sum(), lam)
