"""``mechppl identify`` on a long log: wall time, steady rate and the ETA it shows.

Run:  python benchmarks/bench_identify_long_log.py [--rows 50000] [--baseline-rows 5000]
      [--particles 100] [--replicates 2] [--check-top 1]

Writes a log of a free handle (targets uniform in the workspace, observations the target
plus 0.01 m noise; seed 0) of ``--rows`` rows and one of ``--baseline-rows`` rows (the
baseline, measured in the same run: time should be linear in the rows beyond the
compiles), runs ``mechppl identify LOG --no-plot`` with the bank options on each in a
fresh process, and prints the wall time and, for each progress bar (one per phase: the
filter, then each check), the ETA it first showed after its first chunk beside the time
the phase then actually took (issue #25 item 9).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

from mechppl.logs import RobotLog, write_log


def _log(path, rows: int) -> None:
    rng = np.random.default_rng(0)
    tg = rng.uniform(-0.12, 0.12, size=(rows, 2))
    ob = tg + rng.normal(0, 0.01, size=(rows, 2))
    ob[0] = 0.1 * tg[0] + rng.normal(0, 0.005, 2)  # the first push starts near the origin
    write_log(path, RobotLog(tg, ob))


def _seconds(text: str) -> float:
    parts = [int(x) for x in text.split(":")]
    return float(sum(v * 60**i for i, v in enumerate(reversed(parts))))


def _run(log, opts) -> dict:
    """Wall time, and per progress bar (one per phase: the filter, each check) the ETA it
    first showed after its first chunk and the time that phase actually took from then."""
    cmd = [sys.executable, "-m", "mechppl", "identify", log, "--no-plot", *opts]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    line = re.compile(r"(identify: [^|]*?):\s+\d+%\|[^|]*\| (\d+)/(\d+) \[([\d:]+)<([\d:?]+)")
    phases: dict[str, list] = {}
    for m in line.finditer(r.stderr.replace("\r", "\n")):
        desc, n, _, elapsed, left = m.groups()
        if int(n) > 0 and "?" not in left:
            phases.setdefault(desc, []).append((_seconds(elapsed), _seconds(left)))
    out = {"wall": wall, "phases": {}}
    for desc, seen in phases.items():
        (e0, eta), (e1, _) = seen[0], seen[-1]
        out["phases"][desc] = (eta, e1 - e0)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=50_000)
    ap.add_argument("--baseline-rows", type=int, default=5_000)
    ap.add_argument("--particles", default="100")
    ap.add_argument("--replicates", default="2")
    ap.add_argument("--check-top", default="1")
    a = ap.parse_args(argv)
    opts = ["--particles", a.particles, "--replicates", a.replicates, "--check-top", a.check_top]
    print(f"load average {os.getloadavg()[0]:.2f}; identify {' '.join(opts)} --no-plot")
    with tempfile.TemporaryDirectory() as tmp:
        for rows in (a.baseline_rows, a.rows):
            path = os.path.join(tmp, f"free{rows}.csv")
            _log(path, rows)
            r = _run(path, opts)
            print(f"{rows:>7} rows: {r['wall']:7.1f} s wall ({rows / r['wall']:7.1f} rows/s)")
            for desc, (eta, took) in r["phases"].items():
                print(f"    {desc:<32} first ETA shown {eta:6.0f} s; it then took {took:6.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
