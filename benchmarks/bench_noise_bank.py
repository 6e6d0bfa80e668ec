# ruff: noqa: E501  (the child script is a string)
"""Compile time of learned noise over particle banks: one traced step over the noise levels
against the loop of K banks (issues #22 item 2, #24 item 4).

Run:  python benchmarks/bench_noise_bank.py [--particles 2000] [--cases fixed,b9,b27,l9]

Every case runs in its own fresh Python process (persistent compilation cache off), on
``identify``'s bank (the six thesis types, ``proposal="adapted"``, float32), and times
one ``update`` by stage (:mod:`jax.stages`: trace, lower, XLA compile) and its steady call
(median of 5, ms):

* ``fixed`` — one bank (the baseline: K = 1, thesis-ch5 noise), ``bank_core._update``;
* ``bK`` — the ``NoiseMarginal`` of K banks equal but for (σ_trans, σ_obs), run as one
  ``vmap`` over the noise levels (K = 9: 3 σ_trans × 3 σ_obs; K = 27: 3 × 9,
  :data:`mechppl.noise_presets.LEARNED_SIGMA_TRANS` × the σ_obs grid);
* ``lK`` — the same marginal with ``batch=False``: every component's own ``update``, K
  programs (the figures are the sums over the K);
* ``gfixed``, ``g9``, ``g27`` — the grid filter (Table 3.3, thesis-ch3 noise) alone, and
  learned over 1 × 9 (σ_obs only, one group) and 3 × 9 levels (one group per σ_trans:
  the grid's σ_trans is baked into its transition table), one update under an outer
  ``jit``.

Prints one table; the baseline (``fixed``) is measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

CHILD = r"""
import json, os, statistics, sys, time
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_compilation_cache", False)
from mechppl.inference import ParticleBank, bank_core
from mechppl.inference.noise_marginal import NoiseMarginal, _JITTED, learned_noise
from mechppl.models.registry import THESIS_TYPES
case, n = sys.argv[1], int(sys.argv[2])
ST = (0.01, 0.03, 0.1)
SO9 = (0.005, 0.0079, 0.0126, 0.02, 0.0317, 0.0502, 0.0796, 0.126, 0.2)
SO3 = (0.01, 0.0317, 0.1)
mk = lambda nz: ParticleBank(types=THESIS_TYPES, n_particles=n, noise=nz, proposal="adapted")
tg, ob = jnp.asarray([0.12, 0.0], jnp.float32), jnp.asarray([0.1, 0.01], jnp.float32)
key = jax.random.key(1)

def steady(f):
    jax.block_until_ready(f()); ts = []
    for _ in range(5):
        t = time.perf_counter(); jax.block_until_ready(f()); ts.append(time.perf_counter() - t)
    return 1e3 * statistics.median(ts)

t_setup = time.perf_counter()
if case.startswith("g"):  # the grid filter (thesis-ch3, Table 3.3): one update under jit
    from mechppl.inference import GridFilter
    from mechppl.models import TABLE_3_3, Noise
    if case == "gfixed":
        m, k = GridFilter(TABLE_3_3, noise=Noise(0.01, 0.10)), 1
    else:
        k = int(case[1:])
        st = (0.01,) if k == 9 else ST
        m = learned_noise(lambda nz: GridFilter(TABLE_3_3, noise=nz), sigma_obs=SO9, sigma_trans=st)
    s = m.init(jax.random.key(0))
    t_setup = time.perf_counter() - t_setup
    tg64, ob64 = jnp.asarray([0.12, 0.0]), jnp.asarray([0.1, 0.01])
    f = jax.jit(lambda s, tg, ob: m.update(key, s, tg, ob))
    t0 = time.perf_counter(); tr = f.trace(s, tg64, ob64); t1 = time.perf_counter()
    lo = tr.lower(); t2 = time.perf_counter(); ex = lo.compile(); t3 = time.perf_counter()
    stages = [t1 - t0, t2 - t1, t3 - t2]
    ms = steady(lambda: ex(s, tg64, ob64))
elif case == "fixed":
    b = mk(ParticleBank().noise)
    s = b.init(jax.random.key(0))
    t_setup = time.perf_counter() - t_setup
    t0 = time.perf_counter(); tr = bank_core._update.trace(b, key, s, tg, ob); t1 = time.perf_counter()
    lo = tr.lower(); t2 = time.perf_counter(); ex = lo.compile(); t3 = time.perf_counter()
    stages = [t1 - t0, t2 - t1, t3 - t2]
    ms = steady(lambda: ex(key, s, tg, ob))
    k = 1
else:
    k = int(case[1:])
    so = SO3 if k == 9 else SO9
    m = learned_noise(mk, sigma_obs=so, sigma_trans=ST)
    if case[0] == "l":
        m = NoiseMarginal(m.components, m.log_weights, m.labels, batch=False)
    s = m.init(jax.random.key(0))
    t_setup = time.perf_counter() - t_setup
    keys = jax.random.split(key, k)
    if case[0] == "b":
        assert m.groups == (tuple(range(k)),)
        f = _JITTED["update"]
        t0 = time.perf_counter(); tr = f.trace(m, 0, keys, s.parts[0], tg, ob); t1 = time.perf_counter()
        lo = tr.lower(); t2 = time.perf_counter(); ex = lo.compile(); t3 = time.perf_counter()
        stages = [t1 - t0, t2 - t1, t3 - t2]
        ms = steady(lambda: ex(keys, s.parts[0], tg, ob))
    else:
        stages, exs = [0.0, 0.0, 0.0], []
        for c, kk, sc in zip(m.components, keys, m.component_states(s)):
            t0 = time.perf_counter(); tr = bank_core._update.trace(c, kk, sc, tg, ob); t1 = time.perf_counter()
            lo = tr.lower(); t2 = time.perf_counter(); ex = lo.compile(); t3 = time.perf_counter()
            stages = [a + b for a, b in zip(stages, (t1 - t0, t2 - t1, t3 - t2))]
            exs.append((ex, kk, sc))
        ms = steady(lambda: [e(kk, sc, tg, ob) for e, kk, sc in exs])
print(json.dumps({"case": case, "K": k, "setup": t_setup, "trace": stages[0],
                  "lower": stages[1], "compile": stages[2], "steady_ms": ms}))
"""


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--cases", default="fixed,b9,l9,b27,gfixed,g9,g27")
    a = ap.parse_args(argv)
    env = dict(os.environ, PYTHONPATH=os.getcwd(), MECHPPL_NO_CACHE="1")
    rows = []
    for case in a.cases.split(","):
        load = os.getloadavg()[0]
        t = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", CHILD, case, str(a.particles)],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        r = json.loads(out.strip().splitlines()[-1])
        r |= {"process": time.perf_counter() - t, "load": load}
        rows.append(r)
        print(json.dumps(r), flush=True)
    base = next((r for r in rows if r["case"] == "fixed"), None)
    print(
        f"\n{platform.node()} {platform.processor() or platform.machine()}, "
        f"{a.particles} particles per type, six types, adapted proposal\n"
    )
    print(
        "| case | K | setup s | trace s | lower s | compile s | trace+lower+compile "
        "vs fixed | steady ms | process s | load |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        tot = r["trace"] + r["lower"] + r["compile"]
        rel = (
            ""
            if base is None
            else (f"{tot / (base['trace'] + base['lower'] + base['compile']):.2f}×")
        )
        print(
            f"| {r['case']} | {r['K']} | {r['setup']:.1f} | {r['trace']:.2f} | "
            f"{r['lower']:.2f} | {r['compile']:.2f} | {rel} | {r['steady_ms']:.1f} | "
            f"{r['process']:.1f} | {r['load']:.1f} |"
        )


if __name__ == "__main__":
    main()
