"""Is learned noise calibrated enough to become ``identify``'s default? (issue #24 item 4)

Run:  python benchmarks/calibrate_learned_noise.py [--budget 900] [--steps 12]
      [--particles 200] [--replicates 2] [--check-top 1] [--out FILE.json]

Logs simulated in the kinematic world (:class:`~mechppl.models.World`) from each of the six
thesis types' priors (θ ~ the type's default prior, 12 absolute targets drawn from the
thesis's 3 × 3 grid, ±0.12 m), at three world noise levels (σ_trans, σ_obs) [m]:
(0, 0.01) the ch. 3 world, (0.025, 0.01) the ch. 5 world, (0.01, 0.03) a noisier sensor.
Each log is identified twice, with the same bank (the six types, ``--particles`` per type,
``--replicates`` replicates, identify's adapted proposal, the model check of the
``--check-top`` leading types, default 1):

* **fixed** — identify's default filter noise (thesis-ch5: σ_trans 0.10 m, σ_obs 0.01 m);
* **learned** — ``--noise learned``: σ_trans × σ_obs over 3 × 9 levels, marginalised.

Per (world noise, filter) it reports: the *right-type rate* (the most probable type is the
true one), the *false-alarm rate* of the model check (the true type was checked and
flagged, χ² or PIT p < 0.01 — every log here comes from a correct model, so every flag is
false) and how often the true type was not checked (not among the leading), and, for
learned noise, the mean posterior on the world's σ_obs level nearest the truth. Logs are
drawn round-robin over (world, type) until ``--budget`` seconds of wall time are spent
(compiles included; one process, so on the 2-core machine about one core), so every cell
gets about the same number.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
import warnings

import jax
import numpy as np

WORLDS = ((0.0, 0.01), (0.025, 0.01), (0.01, 0.03))
GRID = np.array([[x, y] for x in (-0.12, 0.0, 0.12) for y in (-0.12, 0.0, 0.12)])


def simulate(kind, key, world, steps):
    from mechppl.logs import RobotLog
    from mechppl.models import Mechanism, Noise, World

    k_th, k_tg, k_run = jax.random.split(key, 3)
    theta = ()
    if kind.n_params:
        theta = tuple(float(v) for v in np.asarray(kind.default_prior().sample(k_th)))
    mech = Mechanism(kind, theta)
    idx = np.asarray(jax.random.randint(k_tg, (steps,), 0, len(GRID)))
    targets = GRID[idx]
    run = World(mech, Noise(*world)).run(k_run, targets)
    return RobotLog(targets, np.asarray(run.observations, float), None, f"{kind.name}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--budget", type=float, default=900.0, help="wall seconds (default 900)")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--particles", type=int, default=200)
    ap.add_argument("--replicates", type=int, default=2)
    ap.add_argument("--check-top", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write every log's figures as JSON")
    a = ap.parse_args(argv)

    from mechppl.app.identify import DEFAULT_PROPOSAL, identify, make_filter
    from mechppl.inference.base import NoHypothesisExplainsData
    from mechppl.models.registry import THESIS_TYPES

    opts = dict(n_particles=a.particles, proposal=DEFAULT_PROPOSAL)
    filters = {"fixed": make_filter(**opts), "learned": make_filter(**opts, learned=True)}
    t0 = time.perf_counter()
    rows, i = [], 0
    key = jax.random.key(a.seed)
    cells = [(w, kind) for kind in THESIS_TYPES for w in WORLDS]  # the world cycles fastest
    while time.perf_counter() - t0 < a.budget:
        world, kind = cells[i % len(cells)]
        log = simulate(kind, jax.random.fold_in(key, i), world, a.steps)
        for name, filt in filters.items():
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", NoHypothesisExplainsData)
                ident = identify(log, filt, seed=i, replicates=a.replicates, check_top=a.check_top)
            best = ident.types[int(np.argmax(ident.posterior))]
            chk = ident.checks.get(kind.name)
            row = {
                "i": i,
                "world": list(world),
                "type": kind.name,
                "filter": name,
                "best": best,
                "p_true": float(ident.posterior[list(ident.types).index(kind.name)]),
                "checked": chk is not None,
                "flagged": bool(chk.flagged) if chk is not None else None,
                "explained": bool(ident.explained),
                "identified": bool(ident.identified),
                "seconds": time.perf_counter() - t,
            }
            if ident.noise is not None:
                so = ident.noise["sigma_obs"]
                near = min(so, key=lambda v: abs(np.log(v) - np.log(world[1])))
                row |= {"p_sigma_obs_near_world": so[near], "map_noise": list(ident.noise["map"])}
            rows.append(row)
            print(json.dumps(row), flush=True)
        i += 1
    wall = time.perf_counter() - t0
    print(
        f"\n{i} logs in {wall:.0f} s on {platform.node()} ({os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.1f}); {a.steps} pushes, {a.particles} particles per "
        f"type, {a.replicates} replicates\n"
    )
    print(
        "| world (σ_trans, σ_obs) m | filter | logs | right type | false alarms "
        "(true type flagged) | true type not checked | P(σ_obs ≈ world) |"
    )
    print("|---|---|---|---|---|---|---|")
    for w in WORLDS:
        for name in filters:
            rs = [r for r in rows if tuple(r["world"]) == w and r["filter"] == name]
            if not rs:
                continue
            n = len(rs)
            right = sum(r["best"] == r["type"] for r in rs)
            checked = [r for r in rs if r["checked"]]
            fa = sum(r["flagged"] for r in checked)
            pn = [r["p_sigma_obs_near_world"] for r in rs if "p_sigma_obs_near_world" in r]
            pcol = f"{np.mean(pn):.2f}" if pn else "—"
            print(
                f"| ({w[0]:g}, {w[1]:g}) | {name} | {n} | {right}/{n} | "
                f"{fa}/{len(checked)} | {n - len(checked)} | {pcol} |"
            )
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"rows": rows, "wall_s": wall, "args": vars(a)}, f, indent=1)


if __name__ == "__main__":
    main()
