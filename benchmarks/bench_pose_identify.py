"""Pushes to P(true type) ≥ 0.95 through ``identify`` on 3-D lid logs, position only
against position + orientation (issue #23: observed orientation through identify;
docs/spatial.md, "Orientation through identify and the Identifier").

Each log: ``--logs`` lids (3d/lid: axis +x through (0, 0.2, 0)) pushed ``--steps`` times to
random targets in the box (seeded), the kinematic world at σ_T = σ_O = 1 cm reporting the
grasp's orientation with σ_rot = 5° (``World(..., observation=Pose(0.01, 5))``), written and
read back as a CSV log with ``obs_qw..obs_qz``. Both arms run ``identify`` on the same log,
the same seed and the same bank (fixed-3d, prismatic-3d, revolute-3d; ``--particles`` per
type, ``--replicates``, the adapted proposal, σ_trans = σ_obs = 1 cm); the second with
``orientation_sigma_deg=5``. Read: the first push after which the pooled posterior of
revolute-3d stays ≥ 0.95 (``Identification.trace``; never: steps + 1), the final P, and
the true type's model-quality check (χ² p, PIT p, flagged). The baseline (position only)
is measured in the same run.

    PYTHONPATH=. python benchmarks/bench_pose_identify.py --logs 3 --steps 10
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mechppl.app.identify import identify, make_filter
from mechppl.logs import RobotLog, read_log, write_log
from mechppl.models.instances_3d import get_spatial_instance
from mechppl.models.noise import Noise
from mechppl.models.pose import Pose
from mechppl.models.world import World

TYPES = ("fixed-3d", "prismatic-3d", "revolute-3d")


def pushes_to(trace, k, level=0.95):
    """The first push t ≥ 1 after which trace[:, k] stays ≥ level (T + 1 if never)."""
    ok = np.asarray(trace)[:, k] >= level
    T = ok.shape[0] - 1
    for t in range(1, T + 1):
        if ok[t:].all():
            return t
    return T + 1


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=3)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--particles", type=int, default=500)
    ap.add_argument("--replicates", type=int, default=4)
    ap.add_argument("--sigma-deg", type=float, default=5.0)
    args = ap.parse_args(argv)
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}; "
          f"jax {jax.__version__} on {jax.default_backend()}")  # fmt: skip
    lid = get_spatial_instance("3d/lid")
    noise = Noise(0.01, 0.01)
    world = World(lid, noise=noise, observation=Pose(0.01, sigma_deg=args.sigma_deg))
    opts = dict(types=TYPES, n_particles=args.particles, noise=noise, proposal="adapted", dim=3)
    arms = {"position only": make_filter(**opts)}
    arms[f"+ orientation {args.sigma_deg:g}°"] = make_filter(
        **opts, orientation_sigma_deg=args.sigma_deg
    )
    rows = {a: [] for a in arms}
    tmp = Path(tempfile.mkdtemp())
    for i in range(args.logs):
        tg = np.random.default_rng(100 + i).uniform(-0.12, 0.12, (args.steps, 3))
        ob = np.asarray(world.run(jax.random.key(i), tg).observations, float)
        path = write_log(tmp / f"lid{i}.csv", RobotLog(tg, ob[:, :3], None, f"lid{i}", ob[:, 3:]))
        log = read_log(path)
        for arm, filt in arms.items():
            t0 = time.perf_counter()
            ident = identify(log, filt, seed=i, replicates=args.replicates, check_top=1)
            k = ident.types.index("revolute-3d")
            c = ident.checks.get("revolute-3d")
            rows[arm].append(
                (
                    pushes_to(ident.trace, k),
                    float(ident.posterior[k]),
                    None if c is None else (c.p_value, c.pit_p_value, c.flagged, c.dof),
                    time.perf_counter() - t0,
                )
            )
            r = rows[arm][-1]
            chk = "not checked (not leading)" if c is None else (
                f"chi2 p {c.p_value:.3g}, PIT p {c.pit_p_value:.3g}, dof {c.dof}, "
                f"{'flagged' if c.flagged else 'passes'}"
            )  # fmt: skip
            print(f"log {i} {arm:<22} pushes to P>=0.95: {r[0]:>2}  final P {r[1]:.3f}  "
                  f"revolute-3d check: {chk}  ({r[3]:.1f} s)")  # fmt: skip
    print()
    print("| observation | pushes to P(revolute-3d) ≥ 0.95, median | mean | never | "
          "final P, median | true type's check flagged |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for arm, rs in rows.items():
        p = np.array([r[0] for r in rs])
        never = int(np.sum(p > args.steps))
        flagged = sum(1 for r in rs if r[2] is not None and r[2][2])
        checked = sum(1 for r in rs if r[2] is not None)
        print(f"| {arm} | {np.median(p):.1f} | {p.mean():.2f} | {never}/{len(rs)} | "
              f"{np.median([r[1] for r in rs]):.3f} | {flagged}/{checked} |")  # fmt: skip


if __name__ == "__main__":
    main()
