"""The 3-D particle bank's step against the planar one (issue #23's must-show: "the 3-D bank
step at 10⁴ particles per type within 2× the 2-D step in the same run").

    PYTHONPATH=. python benchmarks/bench_bank_3d_step.py [--particles 10000] [--reps 15]
        [--proposal bootstrap] [--orientation-sigma-deg S]

Both banks hold the six types (planar: free … latch-2; 3-D: free-3d … latch-2-3d) at
``--particles`` per type, the chapter-5 noise, the same proposal. Each update is jitted
once (compile excluded), then timed alternately planar / 3-D for ``--reps`` rounds on a
fixed state and target (``block_until_ready``); the medians and their ratio are printed,
with the machine's load.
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

PLANAR = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
SPATIAL = tuple(f"{t}-3d" for t in PLANAR)


def _bank(types, particles, proposal, sigma_deg=None):
    from mechppl.inference.smc import ParticleBank
    from mechppl.models.noise import NOISE_PRESETS
    from mechppl.models.registry import get_type

    kw = {} if sigma_deg is None else {"orientation_sigma_deg": sigma_deg}
    return ParticleBank(
        tuple(get_type(t) for t in types),
        noise=NOISE_PRESETS["thesis-ch5"].filter,
        n_particles=particles,
        proposal=proposal,
        **kw,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--proposal", default="bootstrap", choices=("bootstrap", "adapted"))
    ap.add_argument("--orientation-sigma-deg", type=float, default=None)
    a = ap.parse_args(argv)
    print(
        f"{platform.machine()}, {os.cpu_count()} CPU cores, jax {jax.__version__}, python "
        f"{platform.python_version()}; {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; load "
        f"{os.getloadavg()[0]:.1f}; {a.particles} particles per type, {a.proposal}",
        flush=True,
    )
    cases = {}
    for name, types, target, obs in (
        ("planar", PLANAR, jnp.array([0.1, 0.05]), jnp.array([0.09, 0.04])),
        ("3-D", SPATIAL, jnp.array([0.1, 0.05, 0.03]), jnp.array([0.09, 0.04, 0.02])),
    ):
        sd = a.orientation_sigma_deg if name == "3-D" else None
        bank = _bank(types, a.particles, a.proposal, sd)
        if sd is not None:
            obs = jnp.concatenate([obs, jnp.array([1.0, 0.0, 0.0, 0.0])])
        state = bank.init(jax.random.key(0))
        step = jax.jit(bank.update)
        t0 = time.perf_counter()
        jax.block_until_ready(step(jax.random.key(1), state, target, obs))
        print(f"{name}: first call (compile + run) {time.perf_counter() - t0:.1f} s", flush=True)
        cases[name] = (step, state, target, obs, [])
    for r in range(a.reps):
        for step, state, target, obs, times in cases.values():
            t0 = time.perf_counter()
            jax.block_until_ready(step(jax.random.key(2 + r), state, target, obs))
            times.append(time.perf_counter() - t0)
    med = {n: 1e3 * float(np.median(c[4])) for n, c in cases.items()}
    for n, c in cases.items():
        q = 1e3 * np.quantile(c[4], [0.25, 0.75])
        print(f"{n}: step {med[n]:.1f} ms (median of {a.reps}; IQR {q[0]:.1f}–{q[1]:.1f})")
    print(f"3-D / planar: {med['3-D'] / med['planar']:.2f}x (target ≤ 2x)")
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
