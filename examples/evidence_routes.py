"""Three routes to log p(o | m) side by side (issue #14): the exact reference (the
quadrature filter for free, fixed, revolute, prismatic; IS² for the latches), the particle
bank (10^4 particles, 4 replicates, bootstrap and adapted proposals) and nested sampling
(mechppl.inference.nested; the collapsed programs, and latches through the fixed-θ
particle filter).

Data sets: the issue's 8 pushes and noise Noise(0.02, 0.01), simulated through World
(seed 3) from table-3.3/revolute-1, table-3.3/prismatic-1 and table-3.3/latch-1-2.

IS² for a latch: ``--is2-draws`` prior draws θ_i, one fresh 1024-particle fixed-θ filter
estimate p̂(o | θ_i) each; log mean p̂ is unbiased for Z in the mean of p̂ and its se is the
delta method's (sd of the normalised estimates / √M).

    python examples/evidence_routes.py [--no-latch-ns] [--latch-live 50] [--latch-keys 1]
        [--is2-draws 4096] [--json docs/figures/evidence_routes.json]

Latch nested sampling with one key: its error bar is the prior-volume error alone (the
key-to-key spread needs ≥ 2 keys, twice the time). About 25 min on 2 idle cores.

Prints a markdown table (log Z ± se per route) for docs/analysis.md.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference import ParticleBank, QuadratureFilter, run_filter
from mechppl.inference.evidence import replicate_evidence
from mechppl.inference.nested import log_evidence
from mechppl.models import Noise, World, get_instance
from mechppl.models.collapsed import fixed_theta_log_lik, prior_box

TARGETS = np.array(
    [(0.12, 0), (0.12, 0.12), (0, 0.12), (-0.12, 0.12), (-0.12, 0), (0, -0.12), (0.12, -0.12)]
    + [(0.06, 0)]
)
NOISE = Noise(0.02, 0.01)
WORLDS = ("table-3.3/revolute-1", "table-3.3/prismatic-1", "table-3.3/latch-1-2")
TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
SIMPLE = TYPES[:4]


def is2_log_z(kind, key, obs, m, n_particles=1024):
    """(log Ẑ, se): prior importance sampling with an unbiased filter likelihood per draw."""
    lo, hi = prior_box(kind)
    k_th, k_ll = jax.random.split(key)
    th = lo + (hi - lo) * np.asarray(jax.random.uniform(k_th, (m, len(lo))))
    f = jax.jit(
        lambda ks, ts: jax.lax.map(
            lambda kt: fixed_theta_log_lik(
                kind, kt[0], kt[1], TARGETS, obs, NOISE, n_particles=n_particles
            ).sum(),
            (ks, ts),
            batch_size=128,
        )
    )
    ll = np.asarray(f(jax.random.split(k_ll, m), jnp.asarray(th)), float)
    ll = np.where(np.isfinite(ll), ll, -np.inf)
    r = np.exp(ll - ll.max())
    return float(np.log(r.mean()) + ll.max()), float(r.std() / r.mean() / math.sqrt(m))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-latch-ns", action="store_true", help="skip nested sampling of latches")
    ap.add_argument("--is2-draws", type=int, default=4096)
    ap.add_argument("--latch-live", type=int, default=50)
    ap.add_argument("--latch-keys", type=int, default=1, help="nested sampling's CRN keys")
    ap.add_argument("--worlds", default=",".join(w.split("/")[1] for w in WORLDS))
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows = []
    chosen = [f"table-3.3/{n}" for n in args.worlds.split(",")]
    for w, world in enumerate(WORLDS):
        if world not in chosen:
            continue
        obs = np.asarray(
            World(get_instance(world), noise=NOISE).run(jax.random.PRNGKey(3), TARGETS).observations
        )
        qf = QuadratureFilter(SIMPLE, noise=NOISE)
        st, _ = run_filter(qf, jax.random.PRNGKey(0), TARGETS, obs)
        lz_q = np.asarray(qf.log_evidence(st), float)
        ests = {}
        for proposal in ("bootstrap", "adapted"):
            bank = ParticleBank(types=TYPES, n_particles=10_000, noise=NOISE, proposal=proposal)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ests[proposal] = replicate_evidence(
                    bank, jax.random.PRNGKey(10 + w), TARGETS, obs, 4
                )
        for h, kind in enumerate(TYPES):
            row = {"world": world, "type": kind}
            for p, est in ests.items():
                row[f"bank_{p}"], row[f"bank_{p}_se"] = float(est.log_z[h]), float(est.se[h])
            t0 = time.perf_counter()
            if kind in SIMPLE:
                row["reference"], row["reference_se"] = float(lz_q[SIMPLE.index(kind)]), 0.0
                row["reference_method"] = "quadrature"
            else:
                z, se = is2_log_z(kind, jax.random.PRNGKey(20 + w), obs, args.is2_draws)
                row["reference"], row["reference_se"], row["reference_method"] = z, se, "IS²"
            row["reference_s"] = time.perf_counter() - t0
            if kind in SIMPLE or not args.no_latch_ns:
                t0 = time.perf_counter()
                opts = {"n_live": 200}
                if kind not in SIMPLE:
                    opts = {"n_live": args.latch_live, "n_keys": args.latch_keys}
                ns = log_evidence(kind, TARGETS, obs, NOISE, key=jax.random.PRNGKey(w), **opts)
                row.update(nested=ns.log_z, nested_se=ns.se, nested_s=time.perf_counter() - t0)
                row["nested_method"], row["nested_live"] = ns.method, opts["n_live"]
            rows.append(row)
            print(row, flush=True)
    print(
        "\n| world | type | reference | bank, bootstrap (10⁴ × 4) | bank, adapted (10⁴ × 4) "
        "| nested sampling |"
    )
    print("|---|---|---|---|---|---|")
    for r in rows:
        q = f"{r['reference']:.2f}"
        q += "" if r["reference_method"] == "quadrature" else f" ± {r['reference_se']:.2f} (IS²)"
        b = f"{r['bank_bootstrap']:.2f} ± {r['bank_bootstrap_se']:.2f}"
        a = f"{r['bank_adapted']:.2f} ± {r['bank_adapted_se']:.2f}"
        if "nested" not in r:
            n = "not run"
        elif r["nested_method"] == "exact":
            n = f"{r['nested']:.2f} (exact)"
        else:
            n = f"{r['nested']:.2f} ± {r['nested_se']:.2f}"
        print(f"| {r['world'].split('/')[1]} | {r['type']} | {q} | {b} | {a} | {n} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
