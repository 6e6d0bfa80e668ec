"""Time per filter step of the five-type particle bank vs the `particles` library.

    python benchmarks/bench_smc.py [--sizes 1000,10000,50000,200000] [--steps 6]
                                   [--append-results] [--no-particles]
                                   [--selection N] [--study RUNS]

``--selection N`` (issue #11): at N particles per type, the time of one selection step of
every strategy (random, entropy, racing, infogain; k = 10) and of one filter step with each
rejuvenation/proposal option, each as a ratio to one plain filter step measured in the same
run (targets: selection <= 10x; rejuvenation reported). ``--study RUNS``: the thesis-5.4
study end to end (RUNS runs per true type, 10 actions, N = 10,000) for random and for
infogain (target for the 250-run random study: <= 10 minutes on the 2-core CPU).

``--scale 1000000,4000000 [--scale-types free,prismatic,...]``: one row per type and size
(float32, a bank of that type alone, the same data), each in its own subprocess so that
its peak memory (``ru_maxrss``) is its own: ms per step (best of 2 after compiling) and
log Ẑ with the fixed-point resampler (``after``) and with the former float32 CDF
resampler (``before``: the private copy in ``bench_resampling.py``), in the same run.

The bank (free, fixed, revolute, prismatic, latch-1; thesis §5.4.2) filters the same data
(a Table 3.2 revolute pushed with 6 absolute targets, chapter-5 noise) at each N per type:
one jitted ``lax.scan`` over the steps, timed after compilation (best of 3), divided by
the number of steps; plus a per-type breakdown at 1e4. The baseline, in the same run, is
the same bootstrap filter (systematic resampling, ESS threshold 0.5) written for Chopin's
``particles`` with the NumPy model code of ``tests/oracles/numpy_kinematics.py``; ``particles``
pins NumPy < 2, so it runs in ``benchmarks/.venv-particles``, created here on first use
(git-ignored through .git/info/exclude). Targets: <= 10 ms per step at 1e4 per type and
>= 10x faster than ``particles`` at equal N.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mechppl.inference.smc import ParticleBank
from mechppl.models import World, get_instance, get_noise, get_type

HERE = Path(__file__).resolve().parent
VENV = HERE / ".venv-particles"
TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1")
TARGETS = np.array(
    [[0.12, 0.0], [0.12, -0.12], [0.0, -0.12], [-0.12, 0.12], [0.0, 0.12], [-0.12, 0.0]]
)


def _venv_python() -> Path:
    py = VENV / "bin" / "python"
    if not py.exists():
        print(f"creating {VENV} and installing particles (NumPy < 2) ...", flush=True)
        base = getattr(sys, "_base_executable", sys.executable)
        subprocess.run([base, "-m", "venv", str(VENV)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "particles"], check=True)
        excl = HERE.parent / ".git" / "info" / "exclude"
        if excl.parent.exists():
            text = excl.read_text() if excl.exists() else ""
            if "benchmarks/.venv-particles/" not in text:
                excl.write_text(text + "benchmarks/.venv-particles/\n")
    return py


def _time_bank(n: int, targets, obs, types=TYPES, reps: int = 3) -> tuple[float, np.ndarray]:
    bank = ParticleBank(types=tuple(get_type(t) for t in types), n_particles=n)
    state, tr = bank.run(jax.random.key(0), targets, obs)  # compile
    jax.block_until_ready(tr)
    best = np.inf
    for r in range(reps):
        t0 = time.perf_counter()
        state, tr = bank.run(jax.random.key(r + 1), targets, obs)
        jax.block_until_ready(tr)
        best = min(best, time.perf_counter() - t0)
    return best / len(targets), np.asarray(tr.log_evidence[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,50000,200000")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument(
        "--append-results",
        action="store_true",
        help="append a ## bench_smc section to benchmarks/RESULTS.md",
    )
    ap.add_argument("--no-particles", action="store_true", help="skip the particles baseline")
    ap.add_argument("--selection", type=int, default=0, metavar="N", help="time selection")
    ap.add_argument("--study", type=int, default=0, metavar="RUNS", help="time the study")
    ap.add_argument("--study-strategies", default="random,infogain", metavar="LIST")
    ap.add_argument("--scale", default="", metavar="SIZES", help="per-type rows at scale")
    ap.add_argument("--scale-types", default=",".join(TYPES), metavar="LIST")
    ap.add_argument("--scale-child", nargs=3, metavar=("TYPE", "N", "WHICH"), help="internal")
    args = ap.parse_args(argv)
    if args.scale_child:
        return _scale_child(*args.scale_child, steps=args.steps)
    if args.scale:
        return _scale(args)
    sizes = [int(s) for s in args.sizes.split(",")]
    noise = get_noise("thesis-ch5")
    targets = TARGETS[: args.steps]
    obs = (
        World(get_instance("table-3.2/revolute"), noise=noise.world)
        .run(jax.random.key(7), targets)
        .observations
    )
    load = os.getloadavg()[0]

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPU(s), "
        f"{jax.device_count()} JAX device(s) {jax.default_backend()}, jax {jax.__version__}; "
        f"load average at start {load:.2f}"
    )
    rows = {}
    for n in sizes:
        sec, lz = _time_bank(n, targets, obs)
        rows[n] = {"jax": sec, "jax_log_z": lz}
        print(
            f"mechppl bank  N={n:>7d}/type: {1e3 * sec:9.2f} ms/step  log Z "
            f"{np.array2string(lz, precision=2)}",
            flush=True,
        )
    breakdown = {}
    if 10_000 in sizes:
        for t in TYPES:
            breakdown[t] = _time_bank(10_000, targets, obs, types=(t,))[0]
        print(
            "per type at 1e4 [ms/step]: "
            + ", ".join(f"{t} {1e3 * s:.2f}" for t, s in breakdown.items())
        )
    if not args.no_particles:
        py = _venv_python()
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "data.npz"
            np.savez(
                path,
                targets=targets,
                observations=obs,
                sigma_trans=noise.filter.sigma_trans,
                sigma_obs=noise.filter.sigma_obs,
                types=np.array(TYPES),
            )
            res = subprocess.run(
                [str(py), str(HERE / "_bench_smc_particles.py"), str(path)]
                + [str(n) for n in sizes],
                check=True,
                capture_output=True,
                text=True,
            )
        for line in res.stdout.splitlines():
            d = json.loads(line)
            r = rows[d["n"]]
            r["particles"] = r.get("particles", 0.0) + d["s_per_step"]
            r.setdefault("particles_types", {})[d["type"]] = d["s_per_step"]
            r.setdefault("particles_log_z", {})[d["type"]] = d["log_z"]
        for n in sizes:
            r = rows[n]
            print(
                f"particles     N={n:>7d}/type: {1e3 * r['particles']:9.2f} ms/step  "
                f"speed-up {r['particles'] / r['jax']:.2f}x  log Z "
                f"{[round(r['particles_log_z'][t], 2) for t in TYPES]}",
                flush=True,
            )
            print(
                "   particles per type [ms/step]: "
                + ", ".join(f"{t} {1e3 * r['particles_types'][t]:.2f}" for t in TYPES)
            )
    if args.selection:
        _bench_selection(args.selection, targets, obs)
    if args.study:
        _bench_study(args.study, tuple(args.study_strategies.split(",")))
    load_end = os.getloadavg()[0]
    print(f"load average at end {load_end:.2f}")
    if args.append_results:
        _append(rows, breakdown, sizes, load, load_end, args)
    return 0


def _best_of(f, reps=3):
    jax.block_until_ready(f())  # compile
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        best = min(best, time.perf_counter() - t0)
    return best


def _bench_selection(n: int, targets, obs) -> dict:
    """Selection and rejuvenation cost at n particles per type, as ratios to one step."""
    from mechppl.actions import candidate_targets, make_selector

    out = {}
    base = ParticleBank(types=tuple(get_type(t) for t in TYPES), n_particles=n)
    st = base.run(jax.random.key(0), targets[:-1], obs[:-1])[0]
    upd = jax.jit(base.update)
    t_step = _best_of(lambda: upd(jax.random.key(1), st, targets[-1], obs[-1]))
    print(f"selection at N={n}/type: one filter step {1e3 * t_step:.2f} ms (the baseline)")
    tg, va = candidate_targets("absolute", obs[-2])
    for strategy in ("random", "entropy", "racing", "infogain"):
        sel = make_selector(base, strategy, k=10)
        t = _best_of(lambda sel=sel: sel(jax.random.key(2), st, tg, va))
        out[strategy] = t / t_step
        print(f"  {strategy:9s} {1e3 * t:9.2f} ms  = {t / t_step:6.2f} x one filter step")
    for prop, rj in (
        ("adapted", None),
        ("bootstrap", "mh"),
        ("adapted", "mh"),
        ("bootstrap", "jitter"),
    ):
        bank = ParticleBank(
            types=tuple(get_type(t) for t in TYPES),
            n_particles=n,
            proposal=prop,
            rejuvenation=rj,
            history=len(targets),
            ess_threshold=1.0,
        )
        st2 = bank.run(jax.random.key(0), targets[:-1], obs[:-1])[0]
        u2 = jax.jit(bank.update)
        t = _best_of(lambda u2=u2, st2=st2: u2(jax.random.key(1), st2, targets[-1], obs[-1]))
        out[f"{prop}+{rj}"] = t / t_step
        print(
            f"  step with proposal={prop}, rejuvenation={rj} (resampling every step): "
            f"{1e3 * t:.2f} ms = {t / t_step:.2f} x"
        )
    return out


def _bench_study(runs: int, strategies=("random", "infogain")) -> dict:
    from mechppl.studies.chapter5 import run_chapter5_study

    out = {}
    for strategy in strategies:
        t0 = time.perf_counter()
        s = run_chapter5_study(runs=runs, strategies=(strategy,), progress=False, verbose=False)
        total = time.perf_counter() - t0
        tm = s["strategies"][strategy]["timing"]
        out[strategy] = total
        print(
            f"thesis-5.4 {strategy}: {5 * runs} runs x 10 actions at 1e4/type end to end "
            f"{total:.1f} s (compile {tm['compile_seconds']:.1f} s, run {tm['run_seconds']:.1f} s"
            f", {1e3 * tm['seconds_per_step']:.1f} ms per run-step)"
        )
    return out


def _append(rows, breakdown, sizes, load, load_end, args):
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "",
        "## bench_smc",
        "",
        f"`python benchmarks/bench_smc.py --append-results` ({args.steps} steps, data "
        "from table-3.2/revolute, chapter-5 noise).",
        "",
        f"machine: {platform.machine()}, {os.cpu_count()} CPU cores shared with other "
        f"engineers (load average {load:.2f} at start, {load_end:.2f} at end), "
        f"jax {jax.__version__} CPU, float32; {now}",
        "",
        "| N per type (5 types) | mechppl bank [ms/step] | particles [ms/step] | speed-up |",
        "|---|---|---|---|",
    ]
    for n in sizes:
        r = rows[n]
        p = r.get("particles")
        lines.append(
            f"| {n:,} | {1e3 * r['jax']:.2f} | "
            + (f"{1e3 * p:.2f} | {p / r['jax']:.2f}x |" if p else "— | — |")
        )
    if breakdown:
        lines += [
            "",
            "Per type at 1e4 particles [ms/step], mechppl / particles: "
            + ", ".join(
                f"{t} {1e3 * breakdown[t]:.2f} / "
                + (
                    f"{1e3 * rows[10_000]['particles_types'][t]:.2f}"
                    if "particles_types" in rows[10_000]
                    else "—"
                )
                for t in TYPES
            )
            + ".",
        ]
    lines += ["", "Targets: <= 10 ms/step at 1e4 per type; >= 10x faster than particles.", ""]
    path = HERE / "RESULTS.md"
    text = path.read_text() if path.exists() else "# Benchmark results\n"
    if "## bench_smc" in text:  # replace our own section only
        head, _, rest = text.partition("## bench_smc")
        nxt = rest.find("\n## ")
        tail = rest[nxt:] if nxt >= 0 else ""
        text = head.rstrip("\n") + "\n" + "\n".join(lines[1:]) + tail
    else:
        text = text.rstrip("\n") + "\n" + "\n".join(lines)
    path.write_text(text)
    print(f"appended to {path}")


def _scale_child(kind: str, n: str, which: str, steps: int) -> int:
    """One --scale row in this process: print JSON (ms/step, log Ẑ, peak RSS in MiB)."""
    import resource

    if which == "before":
        sys.path.insert(0, str(HERE))
        from bench_resampling import BASELINE

        from mechppl.inference import resampling

        resampling.RESAMPLERS.update(BASELINE)
    noise = get_noise("thesis-ch5")
    targets = TARGETS[:steps]
    obs = World(get_instance("table-3.2/revolute"), noise=noise.world).run(
        jax.random.key(7), targets
    )
    sec, lz = _time_bank(int(n), targets, obs.observations, types=(kind,), reps=2)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"ms": 1e3 * sec, "log_z": float(lz[0]), "rss_mib": rss}))
    return 0


def _scale(args) -> int:
    sizes = [int(float(s)) for s in args.scale.split(",")]
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPU(s), jax {jax.__version__}; "
        f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; load {os.getloadavg()[0]:.1f}"
    )
    print("\n| type | N | before: ms/step | log Ẑ | peak MiB | after: ms/step | log Ẑ | peak MiB |")
    print("|---|---|---|---|---|---|---|---|")
    for kind in args.scale_types.split(","):
        for n in sizes:
            res = {}
            for which in ("before", "after"):
                out = subprocess.run(
                    [sys.executable, __file__, "--steps", str(args.steps), "--scale-child"]
                    + [kind, str(n), which],
                    capture_output=True,
                    text=True,
                )
                if out.returncode:
                    print(out.stderr[-2000:], file=sys.stderr)
                    return out.returncode
                res[which] = json.loads(out.stdout.strip().splitlines()[-1])
            b, a = res["before"], res["after"]
            print(
                f"| {kind} | {n:.0e} | {b['ms']:.1f} | {b['log_z']:.2f} | {b['rss_mib']:.0f} "
                f"| {a['ms']:.1f} | {a['log_z']:.2f} | {a['rss_mib']:.0f} |",
                flush=True,
            )
    print(f"\nload at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
