"""Start-up time of ``mechppl --version`` against ``python -c pass`` (issue #25 item 9).

Run:  python benchmarks/bench_cli_start.py [--repeat 10]

Each command runs ``--repeat`` times in a fresh process (wall clock, median and best);
the baseline, a bare interpreter (``python -c pass``), is measured in the same run. The
console script (``mechppl``, from the virtual environment's ``bin``), ``python -m
mechppl`` and, for comparison, a full ``import mechppl.cli; build_parser()`` (which imports
JAX) are timed. Also printed: whether ``--version`` imported JAX. Target: ``--version``
under 1 s.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import time


def _time(cmd: list[str], repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=10)
    args = ap.parse_args(argv)
    py = sys.executable
    script = shutil.which("mechppl", path=os.path.dirname(py)) or shutil.which("mechppl")
    cases = [("python -c pass (baseline)", [py, "-c", "pass"])]
    if script:
        cases.append(("mechppl --version", [script, "--version"]))
    cases += [
        ("python -m mechppl --version", [py, "-m", "mechppl", "--version"]),
        (
            "python -c 'build_parser()' (imports JAX)",
            [py, "-c", "from mechppl.cli import build_parser; build_parser()"],
        ),
    ]
    load = os.getloadavg()[0]
    print(f"python {sys.version.split()[0]}; load average {load:.2f}; repeat {args.repeat}")
    base = None
    for name, cmd in cases:
        med, best = _time(cmd, args.repeat)
        base = med if base is None else base
        print(
            f"{name:<44} median {med * 1000:7.1f} ms  best {best * 1000:7.1f} ms  "
            f"({med / base:5.1f}x the baseline)"
        )
    probe = (
        "import sys; from mechppl.cli import main; main(['--version']); print('jax' in sys.modules)"
    )
    r = subprocess.run([py, "-c", probe], capture_output=True, text=True, check=True)
    print(f"--version imported JAX: {r.stdout.split()[-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
