"""Nominal steps per second of the batched controller, per type and batch size.

Run:  python benchmarks/bench_simulator.py [--sizes 1e4,1e5,1e6] [--baseline-states 200]

For each mechanism type: the jitted, vmapped nominal step (after warm-up, best of 3) at
10^4, 10^5 and 10^6 states, against the plain NumPy one-state-at-a-time sub-stepped
controller (`reference_step` of the test oracle `tests/oracles/numpy_kinematics.py`, loaded
by path) measured in the same run on a subset of states.
Targets (issue #2): >= 1e7 state-steps/s for the closed-form types, >= 1e6 for latches.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

from mechppl.models import THESIS_TYPES, batch_step

# The NumPy oracle lives with the tests, not in the package: load it by file path.
_ORACLE = Path(__file__).resolve().parent.parent / "tests" / "oracles" / "numpy_kinematics.py"
_spec = importlib.util.spec_from_file_location("numpy_kinematics", _ORACLE)
_nk = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_nk)
reference_step = _nk.reference_step


def _states(kind, n, key):
    k1, k2 = jax.random.split(key)
    prior = kind.default_prior()
    theta = prior.sample(k1, (n,)) if prior is not None else jax.numpy.zeros((n, 0))
    x = jax.vmap(kind.start)(theta)
    targets = jax.random.uniform(k2, (n, 2), minval=-0.15, maxval=0.15)
    return theta, x, targets


def _time_jax(fn, *args, repeats=3):
    fn(*args).block_until_ready()  # compile + warm-up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1e4,1e5,1e6")
    ap.add_argument("--baseline-states", type=int, default=200)
    args = ap.parse_args(argv)
    sizes = [int(float(s)) for s in args.sizes.split(",")]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} on {jax.default_backend()}"
    )
    print(
        f"{'type':<10} {'N':>9} {'jax s':>9} {'jax steps/s':>12} {'numpy steps/s':>14} "
        f"{'speed-up':>9}"
    )
    key = jax.random.PRNGKey(0)
    rows = []
    for kind in THESIS_TYPES:
        fn = batch_step(kind)
        th, x, tg = _states(kind, args.baseline_states, key)
        th, x, tg = np.asarray(th), np.asarray(x), np.asarray(tg)
        t0 = time.perf_counter()
        for i in range(len(tg)):
            reference_step(kind.name, th[i], x[i], tg[i])
        np_rate = len(tg) / (time.perf_counter() - t0)
        for n in sizes:
            args_ = _states(kind, n, jax.random.fold_in(key, n))
            sec = _time_jax(fn, *args_)
            rate = n / sec
            rows.append((kind.name, n, sec, rate, np_rate))
            print(
                f"{kind.name:<10} {n:>9d} {sec:>9.4f} {rate:>12.3e} {np_rate:>14.3e} "
                f"{rate / np_rate:>9.0f}x",
                flush=True,
            )
    return rows


if __name__ == "__main__":
    main()
