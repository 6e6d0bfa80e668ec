"""The collapsed per-step likelihood and the adapted proposal (mechppl.inference.marginal)
against the independent NumPy/SciPy oracles of ``smc_oracles.py`` (SPEC §5)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from smc_oracles import _revolute_log_integrand  # tests/inference is on sys.path

from mechppl.inference.marginal import adapted_move, has_marginal, step_log_lik
from mechppl.models.observation import Gaussian
from mechppl.models.registry import FIXED, FREE, LATCH1, PRISMATIC, REVOLUTE

NOISES = [(0.10, 0.01), (0.02, 0.01), (0.05, 0.05)]


@pytest.fixture(scope="module")
def rev_ll():
    return jax.jit(
        jax.vmap(
            lambda th, a, o, st, om: step_log_lik(REVOLUTE, th, a, o, st, om),
            in_axes=(0, 0, 0, None, None),
        )
    )


def _brute_revolute(r, a0, tg, ob, st, so, n=40_001):
    """log ∫ N(α; g, (σ_t/r)²) N(o; p + r u(α), σ_o² I) dα by a fine trapezoid over
    g ± (12 σ_t/r + π) (unwrapped on the real line: the observation factor is 2π-periodic,
    so this is exactly the integral of the wrapped transition on the circle), NumPy
    float64."""
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    d = tg - piv
    g = math.atan2(d[1], d[0])
    s = st / r
    al = np.linspace(g - 12 * s - np.pi, g + 12 * s + np.pi, n)
    h = piv[None] + r * np.stack([np.cos(al), np.sin(al)], 1)
    lf = (
        -0.5 * ((al - g) / s) ** 2
        - 0.5 * math.log(2 * math.pi)
        - math.log(s)
        - 0.5 * np.sum((ob - h) ** 2, 1) / so**2
        - math.log(2 * math.pi * so**2)
    )
    w = np.full(n, al[1] - al[0])
    w[[0, -1]] *= 0.5
    return float(np.log(np.sum(w * np.exp(lf - lf.max()))) + lf.max())


def _brute_revolute_circle(r, a0, tg, ob, st, so, n=20_000, images=40):
    """The same integral on the circle: a periodic trapezoid over [−π, π) of the wrapped
    normal (an explicit sum of 2·images + 1 Gaussian images) times the observation density,
    NumPy float64 — the wrapped transition written out, independently of the code."""
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    d = tg - piv
    g = math.atan2(d[1], d[0])
    s = st / r
    al = -np.pi + 2 * np.pi * np.arange(n) / n
    k = 2 * np.pi * np.arange(-images, images + 1)
    wn = np.exp(-0.5 * ((al[:, None] - g + k[None]) / s) ** 2).sum(1) / (s * math.sqrt(2 * np.pi))
    h = piv[None] + r * np.stack([np.cos(al), np.sin(al)], 1)
    lo = -0.5 * np.sum((ob - h) ** 2, 1) / so**2 - math.log(2 * math.pi * so**2)
    m = lo.max()
    return float(np.log(np.sum(wn * np.exp(lo - m)) * 2 * np.pi / n) + m)


def _revolute_cases(rng, m, st):
    """θ across the whole prior r ∈ (0.05, 0.8), a quarter at its lower end r = 0.05 m
    (σ_t/r = 20 σ_t there), targets in the workspace, observations near and far."""
    r = np.concatenate([np.full(m // 4, 0.05), rng.uniform(0.05, 0.8, m - m // 4)])
    a0 = rng.uniform(-np.pi, np.pi, m)
    tg = rng.uniform(-0.15, 0.15, (m, 2))
    ob = tg + rng.normal(0, 0.06, (m, 2))
    return r, a0, tg, ob


@pytest.mark.parametrize("st,so", NOISES)
def test_revolute_step_log_lik_matches_brute_force_and_fourier(rev_ll, st, so):
    """Random θ across the prior (r from 0.05 m: σ_trans/r up to 2 at the chapter-5 noise,
    where the transition's wrap-around matters), targets in the workspace, observations
    near and far from the circle: agreement with a 4e4-node NumPy trapezoid to 2e-3 nats
    (float32 arithmetic: |o − h|² by the cosine form cancels to ~3e-8 m², 3e-4 nats at
    σ_obs = 0.01 m), and with the exact von Mises × Gaussian Fourier series of
    ``smc_oracles`` where that series is accurate.

    Noticed: the series needs ~1/s terms, s = σ_trans / r (with its default 100 terms it is
    off by up to 680 nats at σ_trans = 0.02 m, r ≈ 0.75 m), and it cancels catastrophically
    far in the tails; so it is compared only where 0.1 ≤ s ≤ 0.5 (it is an unwrapped
    series) and ℓ > −100 nats, with 400 terms."""
    rng = np.random.default_rng(0)
    m = 120
    r, a0, tg, ob = _revolute_cases(rng, m, st)
    got = np.asarray(
        rev_ll(jnp.stack([r, a0], 1), jnp.asarray(tg), jnp.asarray(ob), st, Gaussian(so))
    )
    brute = np.array([_brute_revolute(r[i], a0[i], tg[i], ob[i], st, so) for i in range(m)])
    # float32 at |ℓ| ~ 1e3 nats rounds at ~1e-4 relative
    np.testing.assert_allclose(got, brute, atol=2e-3, rtol=1e-5)
    near = (brute > -100) & (st / r >= 0.1) & (st / r <= 0.5)
    assert near.sum() >= 3
    series = np.array(
        [
            _revolute_log_integrand(
                r[i : i + 1], a0[i : i + 1], tg[i : i + 1], ob[i : i + 1], st, so, n_terms=400
            )[0]
            for i in np.flatnonzero(near)
        ]
    )
    np.testing.assert_allclose(got[near], series, atol=1e-2)  # the series's own error


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("st,so", [(0.10, 0.01), (0.25, 0.01)])
def test_revolute_wrapped_transition_small_radius(dtype, st, so):
    """The wrapped transition at the prior's lower end (SPEC §4: angles wrapped): with
    σ_trans/r from 0.3 up to 5 (r from 0.05 m), ℓ_t(θ) equals both brute-force integrals —
    on the real line and on the circle with explicit images — to 1e-6 nats in float64 and
    2e-3 in float32. The single-branch integral it replaces was 0.05–0.9 nats low here
    (up to 0.69 at the chapter-5 noise, r = 0.05 m)."""
    rng = np.random.default_rng(7)
    m = 24
    r = np.concatenate([np.full(8, 0.05), rng.uniform(0.05, min(0.8, st / 0.3), m - 8)])
    a0 = rng.uniform(-np.pi, np.pi, m)
    tg = rng.uniform(-0.15, 0.15, (m, 2))
    ob = tg + rng.normal(0, 0.04, (m, 2))
    line = np.array([_brute_revolute(r[i], a0[i], tg[i], ob[i], st, so) for i in range(m)])
    circ = np.array([_brute_revolute_circle(r[i], a0[i], tg[i], ob[i], st, so) for i in range(m)])
    np.testing.assert_allclose(line, circ, atol=1e-8)  # the two oracles agree
    with jax.enable_x64(dtype == "float64"):
        f = jax.jit(jax.vmap(lambda th, a, o: step_log_lik(REVOLUTE, th, a, o, st, Gaussian(so))))
        got = np.asarray(
            f(
                jnp.asarray(np.stack([r, a0], 1), dtype),
                jnp.asarray(tg, dtype),
                jnp.asarray(ob, dtype),
            ),
            float,
        )
    np.testing.assert_allclose(got, line, atol=1e-6 if dtype == "float64" else 2e-3, rtol=0)
    assert (st / r).max() >= (5.0 if st == 0.25 else 2.0) - 1e-9
    # (σ_obs = 0.05 at σ_trans/r = 5 agreed to 1.5e-5 nats in float32, 2.5e-7 in float64)


def test_free_prismatic_fixed_closed_forms():
    st, so = 0.1, 0.01
    tg = jnp.array([0.1, -0.05])
    ob = jnp.array([0.08, -0.02])
    v = st**2 + so**2
    d2 = float(jnp.sum((ob - tg) ** 2))
    ref_free = -0.5 * d2 / v - math.log(2 * math.pi * v)
    assert float(step_log_lik(FREE, jnp.zeros(0), tg, ob, st, Gaussian(so))) == pytest.approx(
        ref_free, abs=1e-5
    )
    ref_fixed = -0.5 * float(jnp.sum(ob**2)) / so**2 - math.log(2 * math.pi * so**2)
    assert float(step_log_lik(FIXED, jnp.zeros(0), tg, ob, st, Gaussian(so))) == pytest.approx(
        ref_fixed, abs=1e-4
    )
    phi = 0.7
    u = np.array([math.cos(phi), math.sin(phi)])
    w = np.array([-u[1], u[0]])
    a, p, g = u @ np.asarray(ob), w @ np.asarray(ob), u @ np.asarray(tg)
    ref_pr = (
        -0.5 * p**2 / so**2
        - 0.5 * math.log(2 * math.pi * so**2)
        - 0.5 * (a - g) ** 2 / v
        - 0.5 * math.log(2 * math.pi * v)
    )
    got = float(step_log_lik(PRISMATIC, jnp.array([phi]), tg, ob, st, Gaussian(so)))
    assert got == pytest.approx(ref_pr, abs=1e-4)


def test_types_without_marginal_are_refused():
    assert not has_marginal(LATCH1)
    with pytest.raises(ValueError, match="no closed-form per-step likelihood"):
        step_log_lik(LATCH1, jnp.zeros(5), jnp.zeros(2), jnp.zeros(2), 0.1, Gaussian(0.01))


def test_adapted_weights_exact_for_gaussian_types_unbiased_for_revolute():
    """free/prismatic: every draw's weight is exactly ℓ_t(θ); revolute: the mean of the
    weights over 8000 draws is exp ℓ_t(θ) within 4 Monte Carlo se, and the draws follow the
    exact conditional (the weighted mean angle matches a 2e4-node NumPy integral)."""
    st, so = 0.1, 0.01
    tg = jnp.array([0.1, 0.05])
    ob = jnp.array([0.07, 0.09])
    keys = jax.random.split(jax.random.PRNGKey(0), 8000)

    def draws(kind, th, nom, ks):
        f = jax.jit(jax.vmap(lambda k: adapted_move(kind, k, th, nom, ob, st, Gaussian(so))))
        return f(ks)

    for kind, th in ((FREE, jnp.zeros(0)), (PRISMATIC, jnp.array([0.9]))):
        nom = kind.step(th, kind.start(th), tg)
        _, lw = draws(kind, th, nom, keys[:50])
        ref = float(step_log_lik(kind, th, tg, ob, st, Gaussian(so)))
        np.testing.assert_allclose(np.asarray(lw), ref, atol=1e-4)
    th = jnp.array([0.3, -2.0])
    nom = REVOLUTE.step(th, REVOLUTE.start(th), tg)
    xs, lw = draws(REVOLUTE, th, nom, keys)
    w = np.exp(np.asarray(lw, float) - float(np.max(lw)))
    est = float(np.log(w.mean()) + float(np.max(lw)))
    se = w.std() / w.mean() / math.sqrt(len(w))
    ref = float(step_log_lik(REVOLUTE, th, tg, ob, st, Gaussian(so)))
    assert abs(est - ref) < 4 * se + 1e-4
    # the proposal is close to the exact conditional: the weights' coefficient of variation
    # is that of a piecewise-constant fit on cells 0.8 Laplace widths wide (~0.25)
    assert w.std() / w.mean() < 0.35
    # exact conditional mean of α by brute force
    r, a0 = 0.3, -2.0
    piv = -r * np.array([math.cos(a0), math.sin(a0)])
    g = float(nom[0])
    al = np.linspace(g - 8 * st / r, g + 8 * st / r, 20_001)
    h = piv[None] + r * np.stack([np.cos(al), np.sin(al)], 1)
    lf = -0.5 * ((al - g) / (st / r)) ** 2 - 0.5 * np.sum((np.asarray(ob) - h) ** 2, 1) / so**2
    f = np.exp(lf - lf.max())
    mean_ref = np.sum(al * f) / np.sum(f)
    a = np.asarray(xs[:, 0], float)
    a = g + (a - g + np.pi) % (2 * np.pi) - np.pi
    mean_is = np.sum(w * a) / np.sum(w)
    assert mean_is == pytest.approx(mean_ref, abs=2e-3)


def test_adapted_revolute_weights_unbiased_on_the_full_circle():
    """r = 0.05 m at the chapter-5 noise (σ_α = 2 rad): the nodes cover the whole circle
    (half cells at its two ends, so q integrates to one there); the mean of 8000 one-draw
    weights is the brute-force integral within 4 Monte Carlo se + 1e-3."""
    st, so = 0.1, 0.01
    r, a0 = 0.05, 1.0
    th = jnp.array([r, a0])
    tg = jnp.array([0.06, -0.02])
    ob = jnp.array([0.01, 0.03])
    nom = REVOLUTE.step(th, REVOLUTE.start(th), tg)
    keys = jax.random.split(jax.random.PRNGKey(3), 8000)
    _, lw = jax.jit(jax.vmap(lambda k: adapted_move(REVOLUTE, k, th, nom, ob, st, Gaussian(so))))(
        keys
    )
    lw = np.asarray(lw, float)
    w = np.exp(lw - lw.max())
    est = float(np.log(w.mean()) + lw.max())
    se = w.std() / w.mean() / math.sqrt(len(w))
    ref = _brute_revolute(r, a0, np.asarray(tg), np.asarray(ob), st, so)
    assert abs(est - ref) < 4 * se + 1e-3, (est, ref, se)
    assert se < 0.01  # the proposal is close to the conditional (CV ≲ 0.9)
