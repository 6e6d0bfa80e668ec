"""Which ``--proposal`` / ``--rejuvenation`` gives ``mechppl identify`` the tightest honest
error bars on the logs its documentation uses (README, docs/logs.md).

    python benchmarks/bench_identify_options.py [--particles 2000] [--replicates 8]
                                                [--seeds 0,1] [--logs door,latch,l]

The logs are made as the docs make them (``mechppl simulate ... --targets eval24 --noise
thesis-ch5 --log``): ``latch`` = table-3.3/latch-2-1 seed 0 (README's ``latch.csv``),
``l`` = the same with seed 2 (docs/logs.md's ``l.json``), ``door`` = table-3.3/revolute-1
seed 0 (docs/logs.md's ``door.csv``), ``drawer`` = table-3.3/prismatic-1 seed 0. Each
combination of proposal (bootstrap, adapted) and rejuvenation (none, mh, jitter) runs the
six-type bank at ``--particles`` per type and ``--replicates`` replicates, with every
identify seed of ``--seeds`` (``identify``'s key use: ``run_log`` on ``split(key)[0]``).
Per log, combination and seed it prints the true type's pooled posterior and its 90 %
interval (``evidence_from_replicates``: the bootstrap over replicates of the pooled
estimate), the leading type, the types flagged unreliable, and the wall time of the run
(compile excluded: each combination's chunk function is compiled on a warm-up run first).

*Honest* here: no type flagged unreliable, and the intervals of different seeds overlap
(a seed's interval that excludes another seed's estimate is an error bar too small).
*Tightest*: the smallest mean interval width of the true type over logs and seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import os
import platform
import time

import jax
import numpy as np

LOGS = {
    "latch": ("table-3.3/latch-2-1", 0, "latch-2"),
    "l": ("table-3.3/latch-2-1", 2, "latch-2"),
    "door": ("table-3.3/revolute-1", 0, "revolute"),
    "drawer": ("table-3.3/prismatic-1", 0, "prismatic"),
}
COMBOS = [
    ("bootstrap", None),
    ("bootstrap", "mh"),
    ("bootstrap", "jitter"),
    ("adapted", None),
    ("adapted", "mh"),
    ("adapted", "jitter"),
]


def make_log(instance: str, seed: int):
    """The log ``mechppl simulate INSTANCE --targets eval24 --noise thesis-ch5 --seed S
    --log FILE`` writes, read back."""
    import contextlib
    import io
    import tempfile

    from mechppl.cli import main as cli
    from mechppl.logs import read_log

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, f"{instance.replace('/', '_')}-{seed}.csv")
        argv = ["simulate", instance, "--targets", "eval24", "--noise", "thesis-ch5"]
        with contextlib.redirect_stdout(io.StringIO()):
            rc = cli([*argv, "--seed", str(seed), "--log", path])
        assert rc == 0, rc
        return read_log(path)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--replicates", type=int, default=8)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--logs", default="door,drawer,latch,l")
    a = ap.parse_args(argv)
    from mechppl.app.identify import make_filter, run_log
    from mechppl.inference.evidence import evidence_from_replicates

    seeds = [int(s) for s in a.seeds.split(",")]
    logs = {k: (LOGS[k], make_log(*LOGS[k][:2])) for k in a.logs.split(",")}
    print(
        f"# {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
        f"{os.cpu_count()} cores, jax {jax.__version__} {jax.devices()[0].platform}; "
        f"load {os.getloadavg()[0]:.2f}; {a.particles} particles/type, "
        f"{a.replicates} replicates"
    )
    print(
        "| proposal | rejuvenation | log | seed | p(true) | 90% interval | width | leading "
        "| unreliable | run s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    summary = []
    for proposal, rejuv in COMBOS:
        base = make_filter("particle", n_particles=a.particles)
        filt = dataclasses.replace(base, proposal=proposal, rejuvenation=rejuv, history=24)
        t0 = time.perf_counter()
        first = next(iter(logs.values()))[1]
        run_log(filt, jax.random.PRNGKey(99), first.targets, first.observations, a.replicates)
        compile_s = time.perf_counter() - t0
        widths, flagged, overlap_ok, secs = [], 0, True, []
        for name, ((_, _, true), log) in logs.items():
            per_seed = []
            for seed in seeds:
                k_run, _ = jax.random.split(jax.random.PRNGKey(seed))
                t0 = time.perf_counter()
                run = run_log(filt, k_run, log.targets, log.observations, a.replicates)
                est = evidence_from_replicates(filt, run.states)
                secs.append(time.perf_counter() - t0)
                h = filt.hypothesis_names.index(true)
                p, lo, hi = est.posterior[h], est.posterior_lo[h], est.posterior_hi[h]
                bad = [filt.hypothesis_names[i] for i in np.flatnonzero(est.unreliable)]
                flagged += len(bad)
                widths.append(hi - lo)
                per_seed.append((p, lo, hi))
                lead = filt.hypothesis_names[int(np.argmax(est.posterior))]
                print(
                    f"| {proposal} | {rejuv or 'none'} | {name} | {seed} | {p:.4f} | "
                    f"[{lo:.4f}, {hi:.4f}] | {hi - lo:.4f} | {lead} | "
                    f"{', '.join(bad) or '—'} | {secs[-1]:.1f} |",
                    flush=True,
                )
            for p, _, _ in per_seed:
                for _, lo, hi in per_seed:
                    if not lo - 1e-9 <= p <= hi + 1e-9:
                        overlap_ok = False
        summary.append(
            (
                proposal,
                rejuv,
                float(np.mean(widths)),
                flagged,
                overlap_ok,
                compile_s,
                float(np.mean(secs)),
            )
        )
    print()
    print(
        "| proposal | rejuvenation | mean width (true type) | unreliable flags "
        "| seeds agree | compile+first run s | run s (mean) |"
    )
    print("|---|---|---|---|---|---|---|")
    for pr, rj, w, f, ok, c, s in summary:
        print(
            f"| {pr} | {rj or 'none'} | {w:.4f} | {f} | {'yes' if ok else 'NO'} "
            f"| {c:.0f} | {s:.1f} |"
        )


if __name__ == "__main__":
    main()
