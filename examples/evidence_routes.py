"""Three routes to log p(o | m) side by side (issue #14): the quadrature filter (exact on
a grid; free, fixed, revolute, prismatic), the particle bank (10^4 particles, replicates
with their error bar; every type) and nested sampling (mechppl.inference.nested; the
collapsed programs, and latches through the fixed-θ particle filter with --latch-ns).

Data sets: the issue's 8 pushes and noise Noise(0.02, 0.01), simulated through World
(seed 3) from table-3.3/revolute-1, table-3.3/prismatic-1 and table-3.3/latch-1-2.

    python examples/evidence_routes.py [--latch-ns] [--json docs/figures/evidence_routes.json]

Prints a markdown table (log Z ± se per route) for docs/analysis.md.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import jax
import numpy as np

from mechppl.inference import ParticleBank, QuadratureFilter, run_filter
from mechppl.inference.evidence import replicate_evidence
from mechppl.inference.nested import log_evidence
from mechppl.models import Noise, World, get_instance

TARGETS = np.array(
    [(0.12, 0), (0.12, 0.12), (0, 0.12), (-0.12, 0.12), (-0.12, 0), (0, -0.12), (0.12, -0.12)]
    + [(0.06, 0)]
)
NOISE = Noise(0.02, 0.01)
WORLDS = ("table-3.3/revolute-1", "table-3.3/prismatic-1", "table-3.3/latch-1-2")
TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
SIMPLE = TYPES[:4]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--latch-ns", action="store_true", help="nested sampling of the latches too")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows = []
    for w, world in enumerate(WORLDS):
        obs = np.asarray(
            World(get_instance(world), noise=NOISE).run(jax.random.PRNGKey(3), TARGETS).observations
        )
        qf = QuadratureFilter(SIMPLE, noise=NOISE)
        st, _ = run_filter(qf, jax.random.PRNGKey(0), TARGETS, obs)
        lz_q = np.asarray(qf.log_evidence(st), float)
        bank = ParticleBank(types=TYPES, n_particles=10_000, noise=NOISE)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = replicate_evidence(bank, jax.random.PRNGKey(10 + w), TARGETS, obs, 4)
        for h, kind in enumerate(TYPES):
            row = {"world": world, "type": kind, "bank": float(est.log_z[h])}
            row["bank_se"] = float(est.se[h])
            if kind in SIMPLE:
                row["quadrature"] = float(lz_q[SIMPLE.index(kind)])
            if kind in SIMPLE or args.latch_ns:
                t0 = time.perf_counter()
                opts = {"n_live": 200} if kind in SIMPLE else {"n_live": 50, "n_particles": 64}
                ns = log_evidence(kind, TARGETS, obs, NOISE, key=jax.random.PRNGKey(w), **opts)
                row.update(nested=ns.log_z, nested_se=ns.se, nested_s=time.perf_counter() - t0)
            rows.append(row)
            print(row, flush=True)
    print("\n| world | type | quadrature | bank (10⁴ × 4) | nested sampling |")
    print("|---|---|---|---|---|")
    for r in rows:
        q = f"{r['quadrature']:.2f}" if "quadrature" in r else "—"
        b = f"{r['bank']:.2f} ± {r['bank_se']:.2f}"
        n = f"{r['nested']:.2f} ± {r['nested_se']:.2f}" if "nested" in r else "not run"
        print(f"| {r['world'].split('/')[1]} | {r['type']} | {q} | {b} | {n} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
