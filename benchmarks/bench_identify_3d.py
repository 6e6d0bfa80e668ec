"""``mechppl identify`` on a 24-push 3-D log, cold, against the planar 24-push log in the
same run (issue #23 item 7's must-show: "under 30 s cold on the 2-core machine").

Run:  PYTHONPATH=. python benchmarks/bench_identify_3d.py [--skip-warm] [--variants]

Two logs are written with ``mechppl simulate`` (thesis-ch5 noise, seed 1): the 3-D one of
``3d/lid`` (a hinge along +x, r = 0.2 m) on 24 fixed targets drawn uniformly in the box
(``numpy.random.default_rng(3)``, rounded to 1 mm), and the planar baseline of
``table-3.3/latch-2-1`` on ``eval24`` (the log of RESULTS.md's earlier identify timings).
Each command is a fresh process, ``python -m mechppl identify LOG --no-plot --quiet``
(the default bank: 2000 particles per type, 8 replicates, three model checks):

* **cold** — an empty persistent compilation cache (``MECHPPL_CACHE_DIR`` and
  ``XDG_CACHE_HOME`` new folders);
* **warm** — a second process on the cache the cold one filled.

With ``JAX_LOG_COMPILES=1`` each process's "Finished XLA compilation" lines are summed
(``XLA s``, and the three costliest functions). ``--variants`` adds cold 3-D runs with
``--check-top 1`` and without the latches (``--types free-3d,fixed-3d,revolute-3d,
prismatic-3d``), to say where the time goes. Prints one table; every figure is of this
run.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
_COMPILE = re.compile(r"Finished XLA compilation of (.+?) in ([0-9.eE+-]+) s")


def _targets_3d() -> str:
    t = np.round(np.random.default_rng(3).uniform(-0.12, 0.12, (24, 3)), 3)
    return ";".join(",".join(f"{v:g}" for v in row) for row in t)


def _mechppl(args, env, cwd) -> tuple[float, str, int]:
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-m", "mechppl", *args], cwd=cwd, env=env, capture_output=True, text=True
    )
    return time.perf_counter() - t0, p.stdout + p.stderr, p.returncode


def _env(cache: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_LOG_COMPILES="1")
    env |= {"MECHPPL_CACHE_DIR": str(cache / "jax"), "XDG_CACHE_HOME": str(cache / "xdg")}
    env.pop("MECHPPL_NO_CACHE", None)
    return env


def _xla(text: str) -> tuple[float, int, str]:
    per = defaultdict(float)
    n = 0
    for name, s in _COMPILE.findall(text):
        per[name] += float(s)
        n += 1
    top = sorted(per.items(), key=lambda kv: -kv[1])[:3]
    return sum(per.values()), n, ", ".join(f"{k} {v:.1f}" for k, v in top)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-warm", action="store_true", help="cold runs only")
    ap.add_argument("--variants", action="store_true", help="also --check-top 1, no latches")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-identify-3d-") as tmp:
        work = Path(tmp)
        env0 = dict(os.environ, PYTHONPATH=str(ROOT), MECHPPL_NO_CACHE="1")
        for inst, targets, log in (
            ("3d/lid", _targets_3d(), "lid3d.csv"),
            ("table-3.3/latch-2-1", "eval24", "latch.csv"),
        ):
            sim = ["simulate", inst, f"--targets={targets}", "--noise", "thesis-ch5"]
            _, out, rc = _mechppl([*sim, "--seed", "1", "--log", log], env0, work)
            assert rc == 0, out
        runs = [("3-D lid, default bank", ["lid3d.csv"]), ("2-D latch-2, default", ["latch.csv"])]
        if args.variants:
            runs += [
                ("3-D lid, --check-top 1", ["lid3d.csv", "--check-top", "1"]),
                (
                    "3-D lid, no latches",
                    ["lid3d.csv", "--types", "free-3d,fixed-3d,revolute-3d,prismatic-3d"],
                ),
            ]
        print(f"load average at start: {os.getloadavg()[0]:.1f} (1 min), {os.cpu_count()} CPUs")
        print("| log and options | cache | process s | XLA s | compiles | costliest XLA s |")
        print("|---|---|---|---|---|---|")
        for label, extra in runs:
            cache = Path(tempfile.mkdtemp(dir=work))
            for which in ("cold", "warm"):
                if which == "warm" and (args.skip_warm or extra[1:]):
                    continue
                cmd = ["identify", *extra, "--no-plot", "--quiet"]
                wall, out, rc = _mechppl(cmd, _env(cache), work)
                if rc != 0:
                    print(out[-2000:])
                    return rc
                xla, n, top = _xla(out)
                print(f"| {label} | {which} | {wall:.1f} | {xla:.1f} | {n} | {top} |")
        print(f"load average at end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
