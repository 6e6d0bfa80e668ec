"""Resampling at scale in float32: time and accuracy of each candidate design against the
former float CDF (the baseline, a private copy below), in the same run.

    python benchmarks/bench_resampling.py [--sizes 100000,1000000,10000000] [--reps 3]

For each N (M = n = N) and scheme, the best-of-``reps`` time of one jitted call after
compilation, on log-normal weights (log w ~ N(0, 3²), float32), and for the systematic
scheme's bins the accuracy: the largest error of a particle's expected number of copies
(its bin length in strata, n·w_i/Σw computed in float64 from the float32 weights), over
all particles and over those with n·w < 1e-3 (the light tail), in copies.

Candidates:

* ``baseline``: ``cumsum`` + ``cummax`` float32 CDF, float32 grid ``(k + u0)/n``.
* ``fixed``: the module's scheme (``mechppl.inference.resampling``): exact integer prefix
  sums in units of 2⁻²⁴ stratum (three 8-bit limbs), integer grid points (k, U).
* ``compensated``: a double-float (hi, lo) CDF by ``lax.associative_scan`` with Knuth's
  TwoSum (≈ 48-bit partial sums), searched on ``hi`` (the search's cost only: a full
  lexicographic search on (hi, lo) would cost more still). Timed for systematic only.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference import resampling as fixed


# ----------------------------------------------------------------- baseline (former code)
def _base_cdf(w):
    s = jnp.cumsum(w)
    c = jax.lax.cummax(jnp.where(w > 0, s, jnp.zeros((), w.dtype)))
    c = c / jnp.where(c[-1] > 0, c[-1], 1.0)
    return c.at[-1].set(1.0)


def _base_search(w, u):
    c = _base_cdf(w)
    u = jnp.clip(u, 0.0, jnp.nextafter(jnp.float32(1), jnp.float32(0)))
    return jnp.clip(jnp.searchsorted(c, u, side="right"), 0, w.shape[0] - 1).astype(jnp.int32)


def base_systematic(key, w, n):
    u0 = jax.random.uniform(key, (), w.dtype)
    return _base_search(w, (jnp.arange(n, dtype=w.dtype) + u0) / n)


def base_stratified(key, w, n):
    u = jax.random.uniform(key, (n,), w.dtype)
    return _base_search(w, (jnp.arange(n, dtype=w.dtype) + u) / n)


def base_multinomial(key, w, n):
    c = jnp.cumsum(jax.random.exponential(key, (n + 1,), dtype=w.dtype))
    return _base_search(w, c[:-1] / c[-1])


def base_residual(key, w, n):
    m = w.shape[0]
    nw = n * w
    counts = jnp.floor(nw).astype(jnp.int32)
    n_det = jnp.sum(counts)
    slots = jnp.arange(n, dtype=jnp.int32)
    det = jnp.clip(jnp.searchsorted(jnp.cumsum(counts), slots, side="right"), 0, m - 1)
    res = jnp.clip(nw - counts, 0.0, None)
    res = res / jnp.where(jnp.sum(res) > 0, jnp.sum(res), 1.0)
    rnd = _base_search(res, jax.random.uniform(key, (n,), dtype=w.dtype))
    return jnp.where(slots < n_det, det.astype(jnp.int32), rnd)


BASELINE = {
    "systematic": base_systematic,
    "stratified": base_stratified,
    "multinomial": base_multinomial,
    "residual": base_residual,
}


# ------------------------------------------------------------ compensated (double-float)
def _two_sum(a, b):
    (ah, al), (bh, bl) = a, b
    s = ah + bh
    bb = s - ah
    err = (ah - (s - bb)) + (bh - bb)
    lo = al + bl + err
    hi = s + lo
    return hi, lo - (hi - s)


def comp_cdf(w):
    return jax.lax.associative_scan(_two_sum, (w, jnp.zeros_like(w)))


def comp_systematic(key, w, n):
    hi, lo = comp_cdf(w * (n / jnp.sum(w)))
    u = jnp.arange(n, dtype=w.dtype) + jax.random.uniform(key, (), w.dtype)
    return jnp.clip(jnp.searchsorted(hi, u, side="right"), 0, w.shape[0] - 1).astype(jnp.int32)


# ---------------------------------------------------------------------------- measuring
def _time(f, *args, reps):
    jax.block_until_ready(f(*args))
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def _bins_error(w, n):
    """Largest |bin − n w/Σw| in copies (all, light tail n·w < 1e-3) per candidate."""
    wd = w.astype(np.float64)
    exact = n * wd / wd.sum()
    light = exact < 1e-3
    out = {}
    c = np.asarray(jax.jit(_base_cdf)(jnp.asarray(w)), np.float64) * n
    out["baseline"] = np.diff(c, prepend=0.0)
    h, lo = jax.jit(fixed._fixed_prefix, static_argnums=1)(jnp.asarray(w), n)
    d = np.asarray(h).astype(np.int64) * 2**24 + np.asarray(lo)
    out["fixed"] = np.diff(d, prepend=0) / 2.0**24
    hi, lo = jax.jit(comp_cdf)(jnp.asarray(w) * (n / jnp.sum(jnp.asarray(w))))
    cc = np.asarray(hi, np.float64) + np.asarray(lo, np.float64)
    out["compensated"] = np.diff(cc, prepend=0.0)
    return {
        k: (float(np.abs(v - exact).max()), float(np.abs(v - exact)[light].max()))
        for k, v in out.items()
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000,10000000")
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    load = os.getloadavg()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__} "
        f"{jax.devices()[0].platform}; {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; "
        f"load {load[0]:.1f}"
    )
    print("\n| N | scheme | baseline (float CDF) | fixed point | compensated scan | fixed / base |")
    print("|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for n in sizes:
        w = np.exp(3.0 * rng.standard_normal(n))
        w = (w / w.sum()).astype(np.float32)
        wj, key = jnp.asarray(w), jax.random.key(1)
        for name in fixed.RESAMPLERS:
            tb = _time(jax.jit(BASELINE[name], static_argnums=2), key, wj, n, reps=args.reps)
            tf = _time(
                jax.jit(fixed.RESAMPLERS[name], static_argnums=2), key, wj, n, reps=args.reps
            )
            tc = "—"
            if name == "systematic":
                comp = jax.jit(comp_systematic, static_argnums=2)
                tc = f"{1e3 * _time(comp, key, wj, n, reps=args.reps):.1f} ms"
            print(
                f"| {n:.0e} | {name} | {1e3 * tb:.1f} ms | {1e3 * tf:.1f} ms | {tc} "
                f"| {tf / tb:.2f} |",
                flush=True,
            )
    print("\nlargest error of a particle's expected copies (systematic bins), in copies:")
    print("| N | baseline all / light | fixed all / light | compensated all / light |")
    print("|---|---|---|---|")
    for n in sizes:
        w = np.exp(3.0 * rng.standard_normal(n))
        w = (w / w.sum()).astype(np.float32)
        e = _bins_error(w, n)
        row = " | ".join(
            f"{a:.2e} / {b:.2e}" for a, b in (e[k] for k in ("baseline", "fixed", "compensated"))
        )
        print(f"| {n:.0e} | {row} |", flush=True)
    print(f"\nload at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
