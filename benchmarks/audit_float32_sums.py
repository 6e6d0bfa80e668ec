"""Float32 sums over 10⁶–10⁷ values, against float64 (numpy), for every place the bank and
the grid filter sum, normalise or cumulate per-particle values.

    python benchmarks/audit_float32_sums.py [--sizes 1000000,10000000]

Two weight vectors per size: ``lognormal`` (log w ~ N(0, 3²)) and ``killing`` (a Gaussian
log-likelihood of a 10σ-wide cloud, log w = −(10 z)²/2: most weights underflow to exactly
0 in float32, as after a push that kills most particles). Columns, each the float32 code
path of the package evaluated on float32 inputs, its float64 reference computed in numpy
from the same float32 inputs:

* ``logsumexp``: the bank's evidence increment (``jax.scipy.special.logsumexp``), nats.
* ``Σ exp(normalised) − 1``: the total of the normalised weights ``exp(a − logsumexp(a))``.
* ``ESS rel``: ``smc._ess`` (1/Σw²) relative error.
* ``log_normalise``: the grid filter's ``x − logsumexp(x)`` (``grid.log_normalise``):
  its log Z error in nats (it normalises over at most Σ n_b² ≈ 5.7·10⁶ values at 10×
  cells, ``bench_grid.py``).
* ``cdf bin``: the resampler's largest error of an expected copy count (``n w`` bins of
  ``resampling._fixed_prefix`` vs exact) in copies, and relative to max(n w, 1); the
  same for the former float CDF.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.inference import resampling
from mechppl.inference.grid import log_normalise
from mechppl.inference.smc import _ess


def _lse64(a):
    a = a.astype(np.float64)
    m = a[np.isfinite(a)].max()
    return m + np.log(np.sum(np.exp(a - m)))


def _old_cdf(w):
    s = jnp.cumsum(w)
    c = jax.lax.cummax(jnp.where(w > 0, s, 0.0))
    return (c / c[-1]).at[-1].set(1.0)


def row(a):
    n = a.size
    aj = jnp.asarray(a)
    out = {}
    lse = float(jax.jit(logsumexp)(aj))
    ref = _lse64(a)
    out["logsumexp"] = abs(lse - ref)
    lw = jax.jit(lambda x: x - logsumexp(x))(aj)
    out["sum-1"] = abs(np.sum(np.exp(np.asarray(lw, np.float64))) - 1.0)
    w64 = np.exp(a.astype(np.float64) - ref)
    ess64 = 1.0 / np.sum(w64 * w64)
    out["ess"] = abs(float(jax.jit(_ess)(lw)) - ess64) / ess64
    _, lz = jax.jit(log_normalise)(aj)
    out["lognorm"] = abs(float(lz) - ref)
    w32 = jnp.exp(lw)
    w = np.asarray(w32, np.float64)
    exact = n * w / w.sum()
    h, lo = jax.jit(resampling._fixed_prefix, static_argnums=1)(w32, n)
    d = (np.asarray(h).astype(np.int64) * 2**24 + np.asarray(lo)) / 2.0**24
    err = np.abs(np.diff(d, prepend=0.0) - exact)
    out["bin"] = (err.max(), (err / np.maximum(exact, 1.0)).max())
    c = np.asarray(jax.jit(_old_cdf)(w32), np.float64) * n
    err = np.abs(np.diff(c, prepend=0.0) - exact)
    out["bin_old"] = (err.max(), (err / np.maximum(exact, 1.0)).max())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000000,10000000")
    args = ap.parse_args(argv)
    print(f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC, load {os.getloadavg()[0]:.1f}")
    print(
        "\n| N | weights | logsumexp (nats) | Σ exp(normalised) − 1 | ESS rel | "
        "log_normalise (nats) | cdf bin, fixed: copies / rel | former float CDF: copies / rel |"
    )
    print("|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for n in (int(float(s)) for s in args.sizes.split(",")):
        z = rng.standard_normal(n)
        for name, a in (("lognormal", 3.0 * z), ("killing", -0.5 * (10.0 * z) ** 2)):
            r = row(a.astype(np.float32))
            print(
                f"| {n:.0e} | {name} | {r['logsumexp']:.1e} | {r['sum-1']:.1e} | {r['ess']:.1e} "
                f"| {r['lognorm']:.1e} | {r['bin'][0]:.1e} / {r['bin'][1]:.1e} "
                f"| {r['bin_old'][0]:.1e} / {r['bin_old'][1]:.1e} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
