"""Physics-world pushes per second per type, beside the kinematic world; the robot study
end to end (issue #13).

Run:  python benchmarks/bench_physics.py [--pushes 48] [--robot] [--robot-particles 10000]

One push = K = 100 controller sub-steps plus the settling time in MuJoCo (ideal settings,
``PhysicsWorld.step``). Measured per Table 3.2 type: single-threaded (one process), and
on two cores (two processes, each stepping its own runs: ``run_many(..., workers=2,
pool="process")``) and two threads; beside it, in the same run, the kinematic world's
``World.step`` (one jitted call per push, as the host loop makes them) and ``World.run``
(a whole jitted ``lax.scan`` of the same pushes, per push). ``--robot`` also times
``mechppl study thesis-5.4-robot`` end to end (target: <= 5 minutes).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor

import jax
import numpy as np

from mechppl.domain import EVAL24
from mechppl.models import TABLE_3_2, Noise, World
from mechppl.physics import PhysicsWorld, run_many


def _best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--pushes", type=int, default=48, help="pushes per measurement")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--robot", action="store_true", help="time the robot study end to end")
    ap.add_argument("--robot-particles", type=int, default=10_000)
    ap.add_argument("--robot-experiments", type=int, default=10)
    args = ap.parse_args(argv)
    n = int(args.pushes)
    targets = np.resize(EVAL24, (n, 2))
    key = jax.random.PRNGKey(0)
    half = targets[: n // 2]  # two runs of n/2 pushes on two workers
    keys = jax.random.split(key, 2)
    print(
        f"{platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} "
        f"CPUs; {n} pushes per measurement, best of {args.repeat}"
    )
    print(
        f"{'type':<10} {'physics 1 core':>15} {'2 processes':>12} {'2 threads':>10} "
        f"{'kinematic step':>15} {'kinematic run':>14}  [pushes/s]"
    )
    # two spawned worker processes (JAX does not survive a fork), started once
    procs = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))
    run_many([PhysicsWorld(TABLE_3_2[0])] * 2, keys, half[:1], executor=procs)
    for m in TABLE_3_2:
        pw = PhysicsWorld(m, noise=Noise(0.0, 0.01))
        kw = World(m, noise=Noise(0.0, 0.01))
        pw.run(key, targets[:2])
        one = _best(lambda pw=pw: pw.run(key, targets, check_workspace=False), args.repeat)
        run_many(pw, keys, half[:2], executor=procs)  # the workers build this model
        proc = _best(lambda pw=pw: run_many(pw, keys, half, executor=procs))
        thr = _best(lambda pw=pw: run_many(pw, keys, half, workers=2, pool="thread"))

        def kin_steps(kw=kw):
            x = kw.start()
            for t in targets:
                x, o = kw.step(key, x, t)
            o.block_until_ready()

        kin_steps()
        ks = _best(kin_steps, args.repeat)
        kw.run(key, targets, check_workspace=False)
        kr = _best(lambda kw=kw: kw.run(key, targets, check_workspace=False), args.repeat)
        print(
            f"{m.kind.name:<10} {n / one:>15.0f} {n / proc:>12.0f} {n / thr:>10.0f} "
            f"{n / ks:>15.0f} {n / kr:>14.0f}"
        )
    procs.shutdown()
    if args.robot:
        from mechppl.studies.robot import run_robot_study

        t = time.perf_counter()
        run_robot_study(
            experiments=args.robot_experiments,
            n_particles=args.robot_particles,
            verbose=False,
        )
        print(
            f"robot study ({args.robot_experiments} experiments per type, "
            f"{args.robot_particles} particles, random + racing): "
            f"{time.perf_counter() - t:.1f} s end to end"
        )


if __name__ == "__main__":
    main()
