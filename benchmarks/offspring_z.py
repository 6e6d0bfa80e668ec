"""The slow resampling-at-scale tests' statistics, printed, for the resampler and for the
former float32 CDF resampler (the private copy in ``bench_resampling.py``), in one run.

    python benchmarks/offspring_z.py [--keys 200] [--which after,before]

For each scheme and weight vector of ``tests/inference/test_resampling_scale.py::
test_offspring_per_decile_at_1e6_200_keys`` (10⁶ particles, log-normal σ = 3 and 99 % of
the mass on 0.1 %; the same seeds and keys): the largest |z| over the 10 deciles and the
lightest 50 % (the test's bound: |z| < 4.5, family-wise 1e-3) and the lightest decile's z;
then ``test_tiny_weights_not_revived_at_1e6``: near-dead picks over 32 calls against the
Poisson 1e-3 bound of their expectation. Fills the table in ``docs/smc.md``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "inference"))
sys.path.insert(0, str(HERE))

import test_resampling_scale as t  # noqa: E402
from bench_resampling import BASELINE  # noqa: E402

from mechppl.inference import resampling  # noqa: E402

FIXED = dict(resampling.RESAMPLERS)


def _run(which: str, n_keys: int) -> None:
    resampling.RESAMPLERS.update(BASELINE if which == "before" else FIXED)
    t._group_counts.cache_clear()
    t._dead_picks.cache_clear()
    print(f"\n{which}: | scheme | vector | max abs z | lightest decile z | lightest 50 % z |")
    for vector in ("lognormal", "concentrated"):
        rng = np.random.default_rng(20 if vector == "lognormal" else 21)
        w = (t._lognormal if vector == "lognormal" else t._concentrated)(rng, 1_000_000)
        g = t._groups(w)
        for name in t.SCHEMES:
            z, _ = t._z_scores(t._counts(name, w, g, n_keys, seed=3, chunk=20), w, g)
            ok = "pass" if np.all(np.abs(z) < t.Z_MAX) else "FAIL"
            zmax = np.abs(z).max()
            print(f"| {name} | {vector} | {zmax:.1f} ({ok}) | {z[0]:+.1f} | {z[10]:+.1f} |")
    m, k = 1_000_000, 32
    w, dead = t._near_dead(np.random.default_rng(27), m)
    lam = k * m * w.astype(float)[dead].sum()
    keys = jax.random.split(jax.random.key(4), k)
    for name in t.SCHEMES:
        fn = t._dead_picks(name, m)
        picks = np.concatenate(
            [np.asarray(fn(keys[i : i + 16], jnp.asarray(w), jnp.asarray(dead))) for i in (0, 16)]
        )
        print(
            f"near-dead at 1e6, {name}: {picks.sum()} picks in {k} calls "
            f"(expected {lam:.1e}, bound {t._poisson_upper(lam)})",
            flush=True,
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keys", type=int, default=200)
    ap.add_argument("--which", default="after,before")
    args = ap.parse_args(argv)
    print(
        f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} CPU(s), "
        f"jax {jax.__version__}, load {os.getloadavg()[0]:.1f}"
    )
    for which in args.which.split(","):
        _run(which, args.keys)
    print(f"\nload at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
