"""Exact log evidence of the closed-form types by quadrature (SPEC §5; NumPy/SciPy only).

For free, fixed, prismatic and revolute the nominal next configuration does not depend
on the previous one (the controller reaches the locus point nearest the target whenever
the handle starts within reach, which holds everywhere the likelihood is not negligible),
so the program's evidence factorises given θ:

    p(o_1:T | m) = ∫ p(θ) Π_t ∫ N(x; g_t(θ), S(θ)) N(o_t; h(θ, x), σ_o² I) dx dθ.

* free: x ~ N(target, σ_t² I), so o_t ~ N(target, (σ_t² + σ_o²) I) — closed form.
* fixed: o_t ~ N(0, σ_o² I).
* prismatic: along the axis N(o·u; target·u, σ_t² + σ_o²), across it N(o·u⊥; 0, σ_o²);
  φ ~ U(0, π) by periodic trapezoid quadrature.
* revolute: with o − p = R e(ψ), the observation term is
  exp(κ cos(α − ψ)) up to constants, κ = R r / σ_o², and the α-integral against the
  Gaussian N(g, s²), s = σ_t / r, is the Fourier series
  e^κ [I0e(κ) + 2 Σ_n Ine(κ) e^(−n² s²/2) cos(n (g − ψ))], exact up to truncation;
  θ = (r, α0) ~ U(0.05, 0.8) × U(−π, π) by a two-level trapezoid grid.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ive, logsumexp

#: The 8 pushes of issues #11 and #14 (table-3.3/revolute-1 through World, seed 3): the
#: data set on which the bank's evidence for badly fitting types was measured.
ISSUE_TARGETS = np.array(
    [
        (0.12, 0),
        (0.12, 0.12),
        (0, 0.12),
        (-0.12, 0.12),
        (-0.12, 0),
        (0, -0.12),
        (0.12, -0.12),
        (0.06, 0),
    ]
)
ISSUE_TARGETS.setflags(write=False)


def _log_n2(d2, var):
    return -0.5 * d2 / var - math.log(2 * math.pi * var)


def free_log_z(targets, obs, st, so):
    d2 = np.sum((np.asarray(obs) - np.asarray(targets)) ** 2, axis=1)
    return float(np.sum(_log_n2(d2, st**2 + so**2)))


def fixed_log_z(targets, obs, st, so):
    return float(np.sum(_log_n2(np.sum(np.asarray(obs) ** 2, axis=1), so**2)))


def prismatic_log_z(targets, obs, st, so, n=200_000):
    phi = np.linspace(0.0, np.pi, n, endpoint=False)
    u = np.stack([np.cos(phi), np.sin(phi)], 1)
    v = np.stack([-np.sin(phi), np.cos(phi)], 1)
    tot = np.zeros(n)
    for tg, ob in zip(targets, obs, strict=True):
        a, p, g = u @ ob, v @ ob, u @ tg
        tot += (
            -0.5 * p**2 / so**2
            - 0.5 * math.log(2 * math.pi * so**2)
            - 0.5 * (a - g) ** 2 / (st**2 + so**2)
            - 0.5 * math.log(2 * math.pi * (st**2 + so**2))
        )
    return float(logsumexp(tot) - math.log(n))  # mean over the uniform prior


def _revolute_log_integrand(r, a0, targets, obs, st, so, n_terms=100):
    """log Π_t p(o_t | θ) on arrays r, a0 (same shape)."""
    shape = r.shape
    r, a0 = r.ravel(), a0.ravel()
    p = -r[:, None] * np.stack([np.cos(a0), np.sin(a0)], 1)
    nn = np.arange(1, n_terms + 1)
    tot = np.zeros(r.shape)
    s = st / r
    damp = np.exp(-0.5 * np.outer(s**2, nn**2))  # (M, n)
    for tg, ob in zip(targets, obs, strict=True):
        dt = tg - p
        g = np.arctan2(dt[:, 1], dt[:, 0])
        do = ob - p
        big_r = np.hypot(do[:, 0], do[:, 1])
        psi = np.arctan2(do[:, 1], do[:, 0])
        kappa = big_r * r / so**2
        series = ive(0, kappa) + 2 * np.sum(
            ive(nn[None, :], kappa[:, None]) * damp * np.cos(np.outer(g - psi, nn)), axis=1
        )
        tot += (
            -math.log(2 * math.pi * so**2)
            - (big_r**2 + r**2) / (2 * so**2)
            + kappa
            + np.log(np.maximum(series, 1e-300))
        )
    return tot.reshape(shape)


def revolute_log_z(targets, obs, st, so, r_lo=0.05, r_hi=0.8, coarse=(80, 160), fine=(200, 200)):
    targets, obs = np.asarray(targets, float), np.asarray(obs, float)
    # level 1: coarse grid over the whole prior box, to find where the mass is
    rr = np.linspace(r_lo, r_hi, coarse[0])
    aa = np.linspace(-np.pi, np.pi, coarse[1], endpoint=False)
    R, A = np.meshgrid(rr, aa, indexing="ij")
    li = _revolute_log_integrand(R, A, targets, obs, st, so)
    keep = li > li.max() - 40.0
    ir, ia = np.nonzero(keep)
    dr, da = rr[1] - rr[0], aa[1] - aa[0]
    # level 2: fine trapezoid grid over the bounding box of that region (plus a cell),
    # the rest contributes < e^-40 relative; α0 box taken without wrapping if compact
    r0, r1 = max(r_lo, rr[ir.min()] - dr), min(r_hi, rr[ir.max()] + dr)
    a_sorted = np.sort(aa[np.unique(ia)])
    gaps = np.diff(np.concatenate([a_sorted, a_sorted[:1] + 2 * np.pi]))
    j = int(np.argmax(gaps))  # the largest empty arc is outside the box
    a0_ = a_sorted[(j + 1) % len(a_sorted)] - da
    a1_ = a_sorted[j] + da
    if a1_ < a0_:
        a1_ += 2 * np.pi
    rf = np.linspace(r0, r1, fine[0])
    af = np.linspace(a0_, a1_, fine[1])
    R, A = np.meshgrid(rf, af, indexing="ij")
    lf = _revolute_log_integrand(R, A, targets, obs, st, so)
    wr = np.full(fine[0], rf[1] - rf[0])
    wr[[0, -1]] *= 0.5
    wa = np.full(fine[1], af[1] - af[0])
    wa[[0, -1]] *= 0.5
    logw = np.log(wr)[:, None] + np.log(wa)[None, :]
    prior = 1.0 / ((r_hi - r_lo) * 2 * np.pi)
    return float(logsumexp(lf + logw) + math.log(prior))


# ----------------------------------------------------------------- cached oracle values
# The revolute oracle costs ~6 s per data set; the default suite reads its values from
# oracle_cache.json, written by `python tests/inference/make_oracle_cache.py` (issue #8
# item 13). A lookup matches targets, observations and noise exactly (to 1e-9); anything
# else — new data, a JAX version whose PRNG gives other observations — is computed afresh,
# so the cache can make a test faster but never change what it compares against. The slow
# test `test_oracle_cache_is_current_and_converged` recomputes every cached value and a
# refined-grid value beside it.

import json  # noqa: E402
from pathlib import Path  # noqa: E402

CACHE_PATH = Path(__file__).with_name("oracle_cache.json")


def _cache_entries():
    if not CACHE_PATH.exists():
        return []
    return json.loads(CACHE_PATH.read_text())["revolute_log_z"]


def _matches(e, targets, obs, st, so):
    t, o = np.asarray(targets, float), np.asarray(obs, float)
    return (
        np.shape(e["targets"]) == t.shape
        and np.shape(e["obs"]) == o.shape
        and np.allclose(e["targets"], t, rtol=0, atol=1e-9)
        and np.allclose(e["obs"], o, rtol=0, atol=1e-9)
        and abs(e["st"] - st) < 1e-12
        and abs(e["so"] - so) < 1e-12
    )


def cached_revolute_log_z(targets, obs, st, so):
    """:func:`revolute_log_z` (default grids), read from the cache when it holds this case."""
    for e in _cache_entries():
        if _matches(e, targets, obs, st, so):
            return float(e["value"])
    return revolute_log_z(targets, obs, st, so)
