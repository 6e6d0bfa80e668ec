"""The 3-D bank's evidence by proposal and move, on a drawer and a lid (docs/spatial.md,
"The adapted proposal, exact MH and axis summaries in 3-D").

    PYTHONPATH=. python examples/spatial_evidence_measurements.py

The data are tests/inference/test_bank_3d_exact.py's (the types' own step, σ_T = 2 cm,
σ_O = 1 cm, 10 pushes in [−0.2, 0.2]³; drawer at a heading of 0.6 rad, seed 22; lid about
+x through (0, 0.3, 0), seed 21). The drawer's reference is the Fibonacci quadrature over
S² (tests/oracles/numpy_spatial_evidence.py, 2¹⁹ points); the lid has none (4-D), so the
banks are compared with one another. Each bank row: 8 runs of 1000 particles per type
(keys split from key(3)), pooled log Ẑ ± se; the bootstrap reference for the lid: one run
at 10⁴, Lee–Whiteley se. Prints one line per row.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests" / "oracles"), str(ROOT / "tests" / "inference")]

from numpy_spatial_evidence import prismatic_log_evidence  # noqa: E402
from test_bank_3d_exact import (  # noqa: E402
    DRAWER,
    LID,
    NOISE,
    SIGMA_O,
    TARGETS,
    _observations,
    _runs,
)

from mechppl.inference.evidence import evidence_from_replicates, single_run_evidence  # noqa: E402
from mechppl.inference.smc import ParticleBank  # noqa: E402
from mechppl.models.spatial import PRISMATIC_3D, REVOLUTE_3D  # noqa: E402


def _row(name, kind, obs, proposal, rejuvenation, exact=None):
    bank = ParticleBank(
        types=(kind,), n_particles=1000, noise=NOISE, proposal=proposal, rejuvenation=rejuvenation
    )
    lz, state = _runs(bank, obs, 3, 8)
    est = evidence_from_replicates(bank, lz)
    acc = float(bank.acceptance(state)[0]) if rejuvenation == "mh" else float("nan")
    s = bank.axis_summary(state)
    ref = "" if exact is None else f"  − exact {est.log_z[0] - exact:+.3f}"
    print(
        f"{name:<7} {proposal:<9} {str(rejuvenation):<5} log Z {est.log_z[0]:8.3f} ± "
        f"{est.se[0]:.3f}{ref}  MH acceptance {acc:.3f}  axis {np.round(s.axis, 3)} "
        f"spread {s.spread_deg:.2f}°"
    )
    return bank, state


def main():
    obs = _observations(PRISMATIC_3D, DRAWER, 22)
    exact = prismatic_log_evidence(TARGETS, obs, NOISE.sigma_trans, SIGMA_O, 2**19)
    print(f"drawer  quadrature over S² (2^19 points): log Z {exact:.3f}")
    truth = np.array([math.cos(0.6), math.sin(0.6), 0.0])
    for prop, rej in (("adapted", None), ("adapted", "mh"), ("bootstrap", None)):
        bank, state = _row("drawer", PRISMATIC_3D, obs, prop, rej, exact)
        err = math.degrees(
            math.acos(min(1.0, abs(float(np.dot(bank.axis_summary(state).axis, truth)))))
        )
        print(f"        axis error {err:.2f}° (the last run's mean axis, n ~ −n)")
    obs = _observations(REVOLUTE_3D, LID, 21)
    for prop, rej in (("adapted", None), ("adapted", "mh"), ("bootstrap", None)):
        _row("lid", REVOLUTE_3D, obs, prop, rej)
    boot = ParticleBank(types=(REVOLUTE_3D,), n_particles=10_000, noise=NOISE)
    ref = single_run_evidence(boot, boot.run(jax.random.key(6), TARGETS, obs)[0], warn=False)
    print(f"lid     bootstrap 10^4, one run: log Z {ref.log_z[0]:.3f} ± {ref.se[0]:.3f}")


if __name__ == "__main__":
    main()
