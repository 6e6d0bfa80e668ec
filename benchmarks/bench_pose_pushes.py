"""How many pushes to identify a 3-D mechanism, position only vs position + orientation
(issue #23's must-show: "with orientation, the number of pushes to reach P(true type) ≥
0.95 measured against position only").

Truths: ``--runs`` revolute-3d (axis uniform on S², r ~ U(0.1, 0.4) m) and as many
prismatic-3d (direction uniform on S²), drawn with a fixed seed; the kinematic world at
σ_T = σ_O = 1 cm, with the grasp's orientation reported at σ_rot (default 5°) in the second
arm; the bootstrap bank over fixed-3d, prismatic-3d, revolute-3d at ``--particles`` per
type (revolute radius prior U(0.05, 0.5) m); the closed loop on ``relative-3d`` for
``--steps`` pushes with one strategy. Both arms use the same keys, worlds and bank size;
the baseline is the position-only arm of the same run. Prints, per type and arm, the
median and mean pushes to the first P(true) ≥ 0.95 (runs that never reach it count as
steps + 1 and are counted), and P(true) after 4 pushes.

    PYTHONPATH=. python benchmarks/bench_pose_pushes.py [--runs 16] [--steps 10] \\
        [--particles 1000] [--strategy random] [--sigma-deg 5]
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=16, help="runs per true type")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--particles", type=int, default=1000)
    ap.add_argument("--strategy", default="random")
    ap.add_argument("--sigma-deg", type=float, default=5.0)
    args = ap.parse_args(argv)

    from mechppl.inference.smc import ParticleBank
    from mechppl.models import Mechanism
    from mechppl.models.noise import Noise
    from mechppl.models.pose import Pose
    from mechppl.models.spatial import FIXED_3D, PRISMATIC_3D, REVOLUTE_3D
    from mechppl.models.world import World
    from mechppl.simulation.loop import make_closed_loop

    noise = Noise(0.01, 0.01)
    k_rev, k_pri, k_run = jax.random.split(jax.random.key(2026), 3)
    rev = np.asarray(REVOLUTE_3D.prior(r=(0.1, 0.4)).sample(k_rev, (args.runs,)))
    pri = np.asarray(PRISMATIC_3D.prior().sample(k_pri, (args.runs,)))
    truths = [Mechanism(REVOLUTE_3D, tuple(t)) for t in rev] + [
        Mechanism(PRISMATIC_3D, tuple(t)) for t in pri
    ]
    types = (FIXED_3D, PRISMATIC_3D, REVOLUTE_3D)
    true_h = np.array([2] * args.runs + [1] * args.runs)
    keys = jax.random.split(k_run, len(truths))
    idx = np.arange(len(truths))
    res = {}
    for sd in (None, args.sigma_deg):
        obs = None if sd is None else Pose(noise.sigma_obs, sigma_deg=sd)
        worlds = [World(m, noise=noise, observation=obs) for m in truths]
        bank = ParticleBank(
            types,
            args.particles,
            noise=noise,
            priors=(None, None, REVOLUTE_3D.prior(r=(0.05, 0.5))),
            orientation_sigma_deg=sd,
        )
        loop = make_closed_loop(
            bank, worlds, strategy=args.strategy, action_set="relative-3d", steps=args.steps
        )
        run = jax.jit(jax.vmap(loop, in_axes=(0, 0)))
        t0 = time.perf_counter()
        rec = run(keys, idx)
        post = np.asarray(rec.posterior, float)  # (R, steps + 1, H)
        dt = time.perf_counter() - t0
        p_true = post[np.arange(len(truths)), :, true_h]  # (R, steps + 1)
        hit = p_true >= 0.95
        first = np.where(hit.any(1), hit.argmax(1), args.steps + 1)
        res[sd] = (first, p_true, dt)

    print(
        f"{args.runs} runs per type, {args.steps} pushes of relative-3d, strategy "
        f"{args.strategy}, bootstrap bank {args.particles} particles/type, σ_T = σ_O = 1 cm"
    )
    print(
        "| truth | observation | pushes to P(true) ≥ 0.95: median | mean | never | "
        "P(true) after 4, median | wrong type leads at the end | s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, sel in (("revolute-3d", true_h == 2), ("prismatic-3d", true_h == 1)):
        for sd in (None, args.sigma_deg):
            first, p_true, dt = res[sd]
            f = first[sel]
            wrong = int(np.sum(p_true[sel, -1] < 0.5))
            label = "position only" if sd is None else f"+ orientation {sd:g}°"
            print(
                f"| {name} | {label} | {np.median(f):.1f} | {f.mean():.2f} | "
                f"{int(np.sum(f > args.steps))}/{int(sel.sum())} | "
                f"{np.median(p_true[sel, min(4, args.steps)]):.3f} | {wrong} | {dt:.0f} |"
            )


if __name__ == "__main__":
    main()
