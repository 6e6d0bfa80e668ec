"""The 3-D bank's and the quadrature filter's prismatic-3d evidence against an oracle.

Run:  PYTHONPATH=. python benchmarks/audit_bank_3d_evidence.py

The log of ``tests/test_identify_3d.py`` (10 pushes on 3d/drawer, seed 5, σ_obs 1 cm,
targets uniform in ±0.12 m); the filter noise σ_trans 0.02 m, σ_obs 0.01 m. The reference
is the NumPy oracle's equal-area lattice sum over S² (``tests/oracles/
numpy_spatial_evidence.py``, 2¹⁷ points), which shares no code with mechppl. Prints the
quadrature filter's error at 2¹², 2¹⁴ and 2¹⁶ sphere cells, then the adapted bank's
(``identify``, seed 0) at several particle counts and replicates with its se and the
bank's unreliable flag (docs/spatial.md, "The quadrature filter in 3-D").
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "oracles"))
from numpy_spatial_evidence import prismatic_log_evidence  # noqa: E402

from mechppl.app.identify import identify, make_filter  # noqa: E402
from mechppl.inference.quadrature import QuadratureFilter, theta_grid  # noqa: E402
from mechppl.inference.run import run_filter  # noqa: E402
from mechppl.logs import RobotLog  # noqa: E402
from mechppl.metric import noise_free_handles  # noqa: E402
from mechppl.models import Noise  # noqa: E402
from mechppl.models.instances_3d import get_spatial_instance  # noqa: E402
from mechppl.models.spatial import PRISMATIC_3D  # noqa: E402

SIGMA = (0.02, 0.01)


def main() -> None:
    rng = np.random.default_rng(5)
    tg = np.round(rng.uniform(-0.12, 0.12, (10, 3)), 3)
    ob = noise_free_handles(get_spatial_instance("3d/drawer"), tg)
    ob = ob + rng.normal(0.0, 0.01, ob.shape)
    ref = prismatic_log_evidence(tg, ob, *SIGMA, 2**17)
    print(f"reference (oracle, 2^17 lattice points): {ref:.6f} nats")
    print("| route | log Z − reference | se | unreliable |\n|---|---|---|---|")
    for c in (2**12, 2**14, 2**16):
        grids = {"prismatic-3d": theta_grid(PRISMATIC_3D, (c,))}
        f = QuadratureFilter((PRISMATIC_3D,), noise=Noise(*SIGMA), grids=grids)
        st, _ = run_filter(f, jax.random.key(0), tg, ob)
        print(f"| quadrature, {c} cells | {float(f.log_evidence(st)[0]) - ref:+.2e} | 0 | — |")
    log = RobotLog(tg, ob, None, "drawer3d", None)
    for n, r in ((200, 2), (200, 8), (2000, 8), (20000, 4)):
        filt = make_filter(
            types=("fixed-3d", "prismatic-3d"), n_particles=n, noise=SIGMA,
            proposal="adapted", dim=3,
        )  # fmt: skip
        res = identify(log, filt, seed=0, replicates=r, check_top=0)
        d, se = res.log_evidence[1] - ref, res.log_evidence_se[1]
        print(f"| bank, {n} × {r} | {d:+.3f} | {se:.3f} | {bool(res.unreliable[1])} |")


if __name__ == "__main__":
    main()
