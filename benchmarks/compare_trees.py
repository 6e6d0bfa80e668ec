"""The same benchmarks on two source trees, alternated in one run (A B A B ...).

    python benchmarks/compare_trees.py BASELINE_TREE [--rounds 2] [--only grid,smc,...]

For a refactoring that must leave the speed alone: each probe runs the benchmark script of
its own tree (``BASELINE_TREE/benchmarks/...`` with ``PYTHONPATH=BASELINE_TREE``, then this
tree's), in a fresh process, ``--rounds`` times alternated so that the host's load drifts
over both alike; the spread of a tree's own rounds is the yardstick of "unchanged". Probes
(small sizes, a few minutes in all on the 2-core machine):

* ``grid``: ``bench_grid.py --repeat 10`` — ms per grid filter step and per selection step;
* ``smc``: ``bench_smc.py --sizes 10000 --steps 6 --no-particles`` — ms per bank step;
* ``simulator``: ``bench_simulator.py --sizes 1e4,1e5`` — state-steps/s per type;
* ``identify``: the wall time of ``mechppl identify LOG --json`` in a fresh process on the
  README's 24-push latch log (compile included: what a user waits for).

It prints each probe's timing lines for both trees and every round, then, for the probes
whose lines it can read, a table of the medians and their ratio (this tree / baseline).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

PROBES = {
    "grid": ["benchmarks/bench_grid.py", "--repeat", "10"],
    "smc": ["benchmarks/bench_smc.py", "--sizes", "10000", "--steps", "6", "--no-particles"],
    "simulator": ["benchmarks/bench_simulator.py", "--sizes", "1e4,1e5"],
    "identify": None,  # a command, timed from outside
}
#: a timing line: a label followed by a number and a unit
NUMBER = re.compile(r"([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)\s*(ms|s|µs|us)\b")


def _run(tree: Path, argv: list[str], env_extra=None) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": str(tree), "MPLBACKEND": "Agg", **(env_extra or {})}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, *argv], cwd=tree, env=env, capture_output=True, text=True, timeout=1800
    )
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(argv)} failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return wall, r.stdout


def _log(tree: Path, folder: Path) -> Path:
    """The README's latch log, simulated by the tree itself."""
    out = folder / f"latch-{abs(hash(str(tree)))}.csv"
    if not out.exists():
        _run(
            tree,
            [
                "-m", "mechppl", "simulate", "table-3.3/latch-2-1", "--targets", "eval24",
                "--noise", "thesis-ch5", "--log", str(out),
            ],
        )  # fmt: skip
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("baseline", type=Path, help="the baseline source tree (a git worktree)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--only", default=",".join(PROBES))
    args = ap.parse_args(argv)
    trees = {"baseline": args.baseline.resolve(), "this": HERE}
    probes = [p.strip() for p in args.only.split(",") if p.strip()]
    unknown = sorted(set(probes) - set(PROBES))
    if unknown:
        ap.error(f"unknown probes {unknown}; known: {', '.join(PROBES)}")
    print(f"load average at start: {os.getloadavg()}")
    walls: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(args.rounds):
            for probe in probes:
                for label, tree in trees.items():
                    if PROBES[probe] is None:
                        log = _log(tree, Path(tmp))
                        argv_ = ["-m", "mechppl", "identify", str(log), "--json"]
                        wall, _ = _run(tree, argv_)
                        walls.setdefault((probe, label), []).append(wall)
                        print(f"[{probe} {label} round {rnd + 1}] wall {wall:.1f} s", flush=True)
                        continue
                    wall, out = _run(tree, PROBES[probe])
                    lines = [ln for ln in out.splitlines() if NUMBER.search(ln)]
                    print(f"[{probe} {label} round {rnd + 1}] ({wall:.0f} s)", flush=True)
                    for ln in lines[:40]:
                        print("    " + ln)
    if walls:
        print("\n| probe | baseline (median) | this tree (median) | ratio |")
        print("|---|---|---|---|")
        for probe in probes:
            a, b = walls.get((probe, "baseline")), walls.get((probe, "this"))
            if a and b:
                ma, mb = statistics.median(a), statistics.median(b)
                print(f"| {probe} wall | {ma:.1f} s | {mb:.1f} s | {mb / ma:.2f} |")
    print(f"load average at end: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
