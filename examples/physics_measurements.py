"""docs/physics.md's measurements (issue #13): the adequacy table (physics vs kinematics
on EVAL24, noise-free, every type and Table 3.3 instance, ideal and realistic settings)
and the mismatch sweep (misclassification, actuation error and the model check versus
friction / compliance, for three filter σ_trans).

    .venv/bin/python examples/physics_measurements.py            # both (~10 min, 2 cores)
    .venv/bin/python examples/physics_measurements.py adequacy   # the table only (~30 s)

Writes docs/figures/physics_adequacy.json, physics_sweep.nc, physics_sweep.png and prints
the markdown tables.
"""

import json
import sys
from pathlib import Path

import jax
import numpy as np

from mechppl.domain import EVAL24
from mechppl.io import write_text
from mechppl.metric import noise_free_handles
from mechppl.models import TABLE_3_2, TABLE_3_3, Noise
from mechppl.physics import PhysicsWorld
from mechppl.physics.quality import mismatch_sweep, plot_sweep, sweep_table

FIG = Path(__file__).resolve().parent.parent / "docs" / "figures"


def adequacy():
    rows, out = [], {}
    for m in [*TABLE_3_2, *TABLE_3_3[2:]]:  # Table 3.3's free and fixed are Table 3.2's
        kin = noise_free_handles(m, EVAL24)
        rec = {}
        for preset in ("ideal", "realistic"):
            run = PhysicsWorld(m, noise=Noise(0.0, 0.0), physics=preset).run(
                jax.random.PRNGKey(0), EVAL24
            )
            d = np.linalg.norm(run.handles[1:] - kin, axis=1)
            rec[preset] = d.tolist()
        out[m.name] = rec
        i, r = np.array(rec["ideal"]), np.array(rec["realistic"])
        rows.append(
            f"| {m.name} | {1000 * i.mean():.2f} | {1000 * i.max():.2f} | "
            f"{1000 * r.mean():.2f} | {1000 * r.max():.2f} |"
        )
    print("| mechanism | ideal mean [mm] | ideal max | realistic mean [mm] | realistic max |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))
    write_text(FIG / "physics_adequacy.json", json.dumps(out, indent=1) + "\n")


def sweep():
    ds = mismatch_sweep(jax.random.PRNGKey(0), progress=print)
    ds.to_netcdf(FIG / "physics_sweep.nc")
    plot_sweep(ds, FIG / "physics_sweep.png")
    print(sweep_table(ds))


if __name__ == "__main__":
    what = sys.argv[1:] or ["adequacy", "sweep"]
    if "adequacy" in what:
        adequacy()
    if "sweep" in what:
        sweep()
