"""``mechppl identify`` on a long log: wall time, steady rate and the ETA it shows.

Run:  python benchmarks/bench_identify_long_log.py [--rows 50000] [--baseline-rows 5000]
      [--particles 100] [--replicates 2] [--check-top 1]

Writes a log of a free handle (targets uniform in the workspace, observations the target
plus 0.01 m noise; seed 0) of ``--rows`` rows and one of ``--baseline-rows`` rows (the
baseline, measured in the same run: time should be linear in the rows beyond the
compiles), runs ``mechppl identify LOG --no-plot`` with the bank options on each in a
fresh process, and prints the wall time and the progress bar's ETA as first shown after
the first chunk beside the time that was actually left then (issue #25 item 9).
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
    cmd = [sys.executable, "-m", "mechppl", "identify", log, "--no-plot", *opts]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    bars = re.findall(r"(\d+)/(\d+) \[(\d[\d:]*)<(\d[\d:]*)", r.stderr.replace("\r", "\n"))
    first = next(((e, l) for n, _, e, l in bars if int(n) > 0), None)
    out = {"wall": wall}
    if first is not None:
        elapsed, left = _seconds(first[0]), _seconds(first[1])
        out["first_eta"] = left
        out["left_then"] = max(0.0, wall - elapsed - 1.0)  # ~1 s of start-up before the bar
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
            eta = (
                f"first ETA shown {r['first_eta']:.0f} s, {r['left_then']:.0f} s actually left"
                if "first_eta" in r
                else "no bar"
            )
            print(
                f"{rows:>7} rows: {r['wall']:7.1f} s wall ({rows / r['wall']:7.1f} rows/s); {eta}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
