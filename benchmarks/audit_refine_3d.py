"""revolute-3d refined against the bank on kinematic 3-D logs (issue #23; docs/spatial.md,
"revolute-3d refined").

Run:  PYTHONPATH=. python benchmarks/audit_refine_3d.py [--pushes 20] [--seeds 3]

Logs from the kinematic model itself (so revolute-3d is the true model): the lid
(``3d/lid``, a horizontal hinge, r = 0.2 m), the oven door (``3d/oven-door``) and a hinge
with its axis 40° from vertical (r = 0.4 m), ``--pushes`` targets uniform in ±0.15 m,
σ_trans = σ_obs = 1 cm, one log per seed. Each is identified over revolute-3d and
prismatic-3d by

* the bank as identify builds it (2,000 particles × 4 replicates, adapted), ``refine=False``;
* the same bank with the refinement (``refine=True``, identify's default);
* the baseline, in the same run: a bank of 20,000 × 4 with MH rejuvenation, ``refine=False``.

Prints per log and route: revolute-3d's log Z ± se, its flag, the estimate's axis error [°]
(posterior mean axis, a line) and radius error [cm] (posterior mean), the verdict's first
word, and the seconds.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings

import numpy as np

from mechppl.app.identify import identify, make_filter
from mechppl.logs import RobotLog
from mechppl.metric import noise_free_handles
from mechppl.models import Mechanism, get_type
from mechppl.models.instances_3d import get_spatial_instance


def _tilted():
    kind = get_type("revolute-3d")
    n = np.array([math.sin(math.radians(40)), 0.0, math.cos(math.radians(40))])
    p = np.cross(n, [0.0, 1.0, 0.0])
    p = 0.4 * p / np.linalg.norm(p)
    return Mechanism(kind, tuple(kind.from_explicit(pivot=p, axis=n)), label="tilted-40")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pushes", type=int, default=20)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    mechs = [get_spatial_instance("3d/lid"), get_spatial_instance("3d/oven-door"), _tilted()]
    routes = {
        "bank 2000×4": (dict(n_particles=2000, proposal="adapted"), False),
        "bank 2000×4 + refine": (dict(n_particles=2000, proposal="adapted"), True),
        "baseline: bank 20000×4 + MH": (
            dict(n_particles=20000, proposal="adapted", rejuvenation="mh"),
            False,
        ),
    }
    print(f"{args.pushes} pushes, σ 1 cm, types revolute-3d and prismatic-3d, seeds {args.seeds}")
    print("| log | route | log Z ± se | flagged | axis err [°] | r err [cm] | verdict | s |")
    print("|---|---|---|---|---|---|---|---|")
    for mech in mechs:
        kind = mech.kind
        ex = kind.explicit(np.asarray(mech.theta))
        n_true, r_true = np.asarray(ex["axis"]), ex["radius"]
        for seed in range(args.seeds):
            rng = np.random.default_rng(100 + seed)
            tg = np.round(rng.uniform(-0.15, 0.15, (args.pushes, 3)), 3)
            ob = noise_free_handles(mech, tg) + rng.normal(0, 0.01, tg.shape)
            log = RobotLog(tg, ob, None, f"{mech.label}#{seed}")
            for route, (opts, refine) in routes.items():
                filt = make_filter(
                    types=("revolute-3d", "prismatic-3d"), noise=(0.01, 0.01), dim=3, **opts
                )
                t0 = time.perf_counter()
                r = identify(log, filt, seed=seed, replicates=4, check_top=1, refine=refine)
                secs = time.perf_counter() - t0
                k = r.types.index("revolute-3d")
                est = next(e for e in r.estimates if e.type == "revolute-3d")
                s = est.summary
                axis = np.array([s[f"axis_{c}"]["mean"] for c in "xyz"])
                err = math.degrees(math.acos(min(1.0, abs(axis @ n_true) / np.linalg.norm(axis))))
                r_err = 100 * abs(s["r"]["mean"] - r_true)
                print(
                    f"| {log.source} | {route} | {r.log_evidence[k]:.3f} ± "
                    f"{r.log_evidence_se[k]:.3f} | {bool(r.unreliable[k])} | {err:.1f} | "
                    f"{r_err:.2f} | {r.verdict.split(':')[0]} | {secs:.0f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
