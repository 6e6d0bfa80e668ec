"""Time per filter step of the five-type particle bank vs the `particles` library.

    python benchmarks/bench_smc.py [--sizes 1000,10000,50000,200000] [--steps 6]
                                   [--append-results] [--no-particles]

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
    args = ap.parse_args(argv)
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
    load_end = os.getloadavg()[0]
    print(f"load average at end {load_end:.2f}")
    if args.append_results:
        _append(rows, breakdown, sizes, load, load_end, args)
    return 0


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


if __name__ == "__main__":
    sys.exit(main())
