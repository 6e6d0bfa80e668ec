"""A grid study from a TOML config, end to end: in-process against ``--dask local``.

Issue #12's benchmark: the same config (Table 3.3's ten pairs, random and racing, relative
actions, 10 steps) run by ``mechppl study CONFIG --out DIR`` in-process and with
``--dask local --workers W``, each in a fresh process (import, compile, run, write), timed
from outside. It prints both wall times, their ratio, and where the Dask run's overhead
goes (the cluster's start, one compile per worker, the transfer of the batches), and checks
that the two datasets are identical.

    python benchmarks/bench_study_dask.py                  # 1000 trials per pair and strategy
    python benchmarks/bench_study_dask.py --trials 20      # a quick look

The in-process run is the baseline, measured in the same run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIG = """\
strategies = ["random", "racing"]

[study]
name = "bench-dask"

[hypotheses]
instances = [
    "table-3.3/free", "table-3.3/fixed", "table-3.3/revolute-1", "table-3.3/revolute-2",
    "table-3.3/prismatic-1", "table-3.3/prismatic-2", "table-3.3/latch-1-1",
    "table-3.3/latch-1-2", "table-3.3/latch-2-1", "table-3.3/latch-2-2",
]

[filter]
kind = "grid"

[truth]
instances = [
    "table-3.3/free", "table-3.3/fixed", "table-3.3/revolute-1", "table-3.3/revolute-2",
    "table-3.3/prismatic-1", "table-3.3/prismatic-2", "table-3.3/latch-1-1",
    "table-3.3/latch-1-2", "table-3.3/latch-2-1", "table-3.3/latch-2-2",
]

[run]
trials = {trials}
steps = 10
batch_trials = {batch}
seed = 0
"""


def _run(argv: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"failed: {' '.join(argv)}\n{r.stderr}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=50, help="trials per batch")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    import xarray as xr

    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "bench.toml"
        cfg.write_text(CONFIG.format(trials=args.trials, batch=min(args.batch, args.trials)))
        cmd = [sys.executable, "-m", "mechppl", "study", str(cfg), "--quiet"]
        t_imp = _run([sys.executable, "-c", "import mechppl.studies.runner, distributed"])
        t_in = _run([*cmd, "--out", f"{d}/inproc"])
        t_dk = _run([*cmd, "--out", f"{d}/dask", "--dask", "local", "--workers", str(args.workers)])
        a = xr.load_dataset(f"{d}/inproc/results.nc")
        b = xr.load_dataset(f"{d}/dask/results.nc")
        xr.testing.assert_identical(a, b)
        s_in = json.loads(Path(f"{d}/inproc/summary.json").read_text())
        s_dk = json.loads(Path(f"{d}/dask/summary.json").read_text())
    runs = 2 * 10 * args.trials
    batches = s_in["batches"]
    busy_in = sum(v["batch_seconds"] for v in s_in["strategies"].values())
    busy_dk = sum(v["batch_seconds"] for v in s_dk["strategies"].values())
    print(
        f"machine: {platform.machine()}, {platform.python_version()}; "
        f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC"
    )
    print(f"study: {runs} runs x 10 steps in {batches} batches of {args.batch} trials")
    print(f"import of mechppl + distributed alone: {t_imp:.1f} s")
    print(
        f"in-process (baseline): {t_in:.1f} s end to end; batches {busy_in:.1f} s "
        f"(first batch includes the compile)"
    )
    print(
        f"--dask local --workers {args.workers}: {t_dk:.1f} s end to end; the workers' "
        f"batches {busy_dk:.1f} s of worker time (each worker's first includes a compile)"
    )
    print(f"ratio dask / in-process: {t_dk / t_in:.2f}")
    over = t_dk - (busy_dk / args.workers) - (t_in - busy_in)
    print(
        f"dask overhead beyond the in-process run's fixed costs and the work split over "
        f"workers: {over:.1f} s (cluster start, worker imports, transfers)"
    )
    print("datasets identical: yes")


if __name__ == "__main__":
    main()
