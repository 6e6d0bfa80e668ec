"""Three routes to log p(o | m) side by side (issue #14): the exact reference (the
quadrature filter for free, fixed, revolute, prismatic; defensive kernel-density
importance sampling for the latches), the particle bank (10^4 particles, 4 replicates,
bootstrap and adapted proposals) and nested sampling (mechppl.inference.nested; the
collapsed programs, and latches through the fixed-θ particle filter).

Data sets: the issue's 8 pushes and noise Noise(0.02, 0.01), simulated through World
(seed 3) from table-3.3/revolute-1, table-3.3/prismatic-1 and table-3.3/latch-1-2.

Reference for a latch: importance sampling with a defensive kernel-density proposal
(``defensive_kde_is`` in ``tests/inference/latch_oracle.py``): 80 % a KDE of the
bootstrap bank's θ cloud (its first replicate; wrapped on the angles), 20 % the prior;
``--is-draws`` draws, one fresh 1024-particle fixed-θ filter estimate p̂(o | θ) each;
unbiased for any proposal, its ESS reported (the prior-draw IS² it replaces had ESS 2–4
on the revolute-1 world and read low).

    python examples/evidence_routes.py [--no-latch-ns] [--latch-live 50] [--latch-keys 4]
        [--is-draws 2048] [--json docs/figures/evidence_routes.json]

Latch nested sampling pools ``--latch-keys`` common-random-number keys (default 4, at
least 2: one key integrates one fixed likelihood field, and six keys' integrals on
revolute-1/latch-2 spread from 15.1 to 21.4); its error bar includes the key-to-key
spread. About 25 min per key on 2 idle cores for the three worlds.

Prints a markdown table (log Z ± se per route) for docs/analysis.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np

from mechppl.inference import ParticleBank, QuadratureFilter, run_filter
from mechppl.inference.evidence import evidence_from_replicates
from mechppl.inference.nested import log_evidence
from mechppl.models import Noise, World, get_instance

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "inference"))
from latch_oracle import defensive_kde_is  # noqa: E402

TARGETS = np.array(
    [(0.12, 0), (0.12, 0.12), (0, 0.12), (-0.12, 0.12), (-0.12, 0), (0, -0.12), (0.12, -0.12)]
    + [(0.06, 0)]
)
NOISE = Noise(0.02, 0.01)
WORLDS = ("table-3.3/revolute-1", "table-3.3/prismatic-1", "table-3.3/latch-1-2")
TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
SIMPLE = TYPES[:4]


def latch_reference(kind, theta, weights, obs, m, seed):
    """(log Ẑ, se, ESS): defensive kernel-density importance sampling (latch_oracle)."""
    r = defensive_kde_is(kind, TARGETS, obs, NOISE, theta, weights, seed=seed, m=m)
    return r["log_z"], r["log_z_se"], r["ess"]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-latch-ns", action="store_true", help="skip nested sampling of latches")
    ap.add_argument("--is-draws", type=int, default=2048)
    ap.add_argument("--latch-live", type=int, default=50)
    ap.add_argument("--latch-keys", type=int, default=4, help="nested sampling's CRN keys")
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
        ests, clouds = {}, {}
        for proposal in ("bootstrap", "adapted"):
            bank = ParticleBank(types=TYPES, n_particles=10_000, noise=NOISE, proposal=proposal)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                states, _ = bank.run_replicates(jax.random.PRNGKey(10 + w), TARGETS, obs, 4)
                ests[proposal] = evidence_from_replicates(bank, states)
            if proposal == "bootstrap":
                for h, kind in enumerate(TYPES):
                    tp = states.types[h]
                    clouds[kind] = (np.asarray(tp.theta[0]), np.exp(np.asarray(tp.log_w[0])))
        for h, kind in enumerate(TYPES):
            row = {"world": world, "type": kind}
            for p, est in ests.items():
                row[f"bank_{p}"], row[f"bank_{p}_se"] = float(est.log_z[h]), float(est.se[h])
            t0 = time.perf_counter()
            if kind in SIMPLE:
                row["reference"], row["reference_se"] = float(lz_q[SIMPLE.index(kind)]), 0.0
                row["reference_method"] = "quadrature"
            else:
                z, se, ess = latch_reference(kind, *clouds[kind], obs, args.is_draws, 20 + w)
                row["reference"], row["reference_se"], row["reference_method"] = z, se, "KDE-IS"
                row["reference_ess"] = ess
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
        if r["reference_method"] != "quadrature":
            q += f" ± {r['reference_se']:.2f} (KDE-IS, ESS {r['reference_ess']:.0f})"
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
