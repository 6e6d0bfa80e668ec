"""Measurements behind docs/smc.md "Rejuvenation" (issue #11): what each option of the
particle bank does to the evidence and to the parameter estimate.

    python examples/smc_rejuvenation_measurements.py [--particles 10000] [--replicates 8]

1. Evidence against the exact quadrature oracles (tests/inference/smc_oracles.py) on the
   issue's revolute data (table-3.3/revolute-1 through World, seed 3, 8 pushes), at
   σ_trans 0.02 / σ_obs 0.01 and at the chapter-5 noise 0.10 / 0.01: for each
   (proposal, rejuvenation), log Ẑ − exact, its se, and the reliability flag.
2. The latch (no oracle beyond T = 1 in the default suite): Latch 1's log Ẑ on Latch 1
   data (table-3.2/latch-1, chapter-5 world, 8 pushes) with and without jitter, against
   the bootstrap bank at 10x the particles (unbiased; the reference).
3. The estimate: the handle error of the highest-weight particle along EVAL24 (the
   actuation error, cm) on the revolute and latch data, per option.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "inference"))
import smc_oracles as oracle  # noqa: E402

from mechppl.inference.evidence import evidence_from_replicates  # noqa: E402
from mechppl.inference.smc import ParticleBank  # noqa: E402
from mechppl.metric import actuation_error  # noqa: E402
from mechppl.models import Noise, get_instance, get_noise  # noqa: E402
from mechppl.models.registry import FIXED, FREE, LATCH1, PRISMATIC, REVOLUTE  # noqa: E402
from mechppl.models.world import World  # noqa: E402

TARGETS = oracle.ISSUE_TARGETS
OPTIONS = [
    ("bootstrap", None),
    ("adapted", None),
    ("bootstrap", "mh"),
    ("adapted", "mh"),
    ("bootstrap", "jitter"),
]


def evidence_rows(n, reps):
    rows = []
    for noise in (Noise(0.02, 0.01), Noise(0.10, 0.01)):
        true = get_instance("table-3.3/revolute-1")
        ob = np.asarray(World(true, noise=noise).run(jax.random.PRNGKey(3), TARGETS).observations)
        exact = {
            "free": oracle.free_log_z(TARGETS, ob, *noise),
            "fixed": oracle.fixed_log_z(TARGETS, ob, *noise),
            "prismatic": oracle.prismatic_log_z(TARGETS, ob, *noise),
            "revolute": oracle.cached_revolute_log_z(TARGETS, ob, *noise),
        }
        for prop, rj in OPTIONS:
            bank = ParticleBank(
                types=(FREE, FIXED, PRISMATIC, REVOLUTE),
                n_particles=n,
                noise=noise,
                proposal=prop,
                rejuvenation=rj,
                history=len(TARGETS),
            )
            t0 = time.perf_counter()
            states, _ = bank.run_replicates(jax.random.PRNGKey(0), TARGETS, ob, reps)
            est = evidence_from_replicates(bank, states)
            first = jax.tree_util.tree_map(lambda a: a[0], states)
            h = list(bank.hypothesis_names).index("revolute")
            tp = first.types[h]
            i = int(np.argmax(np.asarray(tp.log_w)))
            from mechppl.models.base import Mechanism

            mech = Mechanism(REVOLUTE, tuple(np.asarray(tp.theta[i], float)))
            row = {
                "noise": list(noise),
                "proposal": prop,
                "rejuvenation": rj,
                "seconds": time.perf_counter() - t0,
                "revolute_actuation_error_cm": 100 * actuation_error(mech, true),
                "types": {
                    name: {
                        "error": float(est.log_z[j] - exact[name]),
                        "se": float(est.se[j]),
                        "unreliable": bool(est.unreliable[j]),
                    }
                    for j, name in enumerate(est.names)
                },
            }
            rows.append(row)
            print(
                f"noise {noise.sigma_trans}/{noise.sigma_obs} {prop:9s} {str(rj):6s} "
                + "  ".join(
                    f"{k} {v['error']:+.2f}±{v['se']:.2f}{'U' if v['unreliable'] else ''}"
                    for k, v in row["types"].items()
                )
                + f"  revolute MAP error {row['revolute_actuation_error_cm']:.2f} cm",
                flush=True,
            )
    return rows


def latch_rows(n, reps):
    noise = get_noise("thesis-ch5")
    true = get_instance("table-3.2/latch-1")
    ob = np.asarray(World(true, noise=noise.world).run(jax.random.PRNGKey(4), TARGETS).observations)
    ref_bank = ParticleBank(types=(LATCH1,), n_particles=10 * n, noise=noise.filter)
    st, _ = ref_bank.run_replicates(jax.random.PRNGKey(1), TARGETS, ob, reps)
    ref = evidence_from_replicates(ref_bank, st)
    print(f"latch-1 reference (bootstrap, {10 * n}/type): {ref.log_z[0]:.3f} ± {ref.se[0]:.3f}")
    rows = []
    for rj in (None, "jitter"):
        bank = ParticleBank(types=(LATCH1,), n_particles=n, noise=noise.filter, rejuvenation=rj)
        states, _ = bank.run_replicates(jax.random.PRNGKey(0), TARGETS, ob, reps)
        est = evidence_from_replicates(bank, states)
        errs = []
        for r in range(reps):
            s1 = jax.tree_util.tree_map(lambda a, r=r: a[r], states)
            mech, _, _ = bank.map_particle(s1)
            errs.append(100 * actuation_error(mech, true))
        row = {
            "rejuvenation": rj,
            "log_z_minus_reference": float(est.log_z[0] - ref.log_z[0]),
            "se": float(est.se[0]),
            "reference_se": float(ref.se[0]),
            "actuation_error_cm_mean": float(np.mean(errs)),
            "actuation_error_cm_sd": float(np.std(errs, ddof=1)),
        }
        rows.append(row)
        print(
            f"latch-1 {str(rj):6s}: log Z − ref {row['log_z_minus_reference']:+.3f} ± "
            f"{row['se']:.3f}; MAP actuation error {row['actuation_error_cm_mean']:.2f} "
            f"({row['actuation_error_cm_sd']:.2f}) cm",
            flush=True,
        )
    return {"reference": float(ref.log_z[0]), "rows": rows}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--replicates", type=int, default=8)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out = {
        "evidence": evidence_rows(a.particles, a.replicates),
        "latch": latch_rows(a.particles, a.replicates),
    }
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
