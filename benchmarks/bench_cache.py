"""Cold process against warm compilation cache: ``mechppl identify`` and ``mechppl demo``.

Run:  python benchmarks/bench_cache.py [--repeat 2] [--uncached 1] [--quick]
      [--commands identify,demo,identify-learned]

Each run is a fresh process (``python -m mechppl ...``, wall clock). *cold*: an empty
cache folder (``MECHPPL_CACHE_DIR``, a new one per run), so the process compiles every
program and writes it; *warm*: the folder the first cold run filled, so the process reads
its programs back (tracing and lowering still run: JAX caches only XLA's compile);
*uncached*: ``--no-cache`` (the cost of writing the entries, against cold). The ratio is
cold / warm, medians, in the same run. ``identify`` runs on a 24-push log made by
``mechppl simulate table-3.3/latch-2-1 --targets eval24 --noise thesis-ch5`` with its
defaults (the particle bank, six types, 2000 particles, 8 replicates) and ``--json -``;
``demo`` with its defaults (the grid filter, racing, 10 steps). Every warm run's output
is checked equal to the cold one's but for identify's wall clock, ``"seconds"`` (the
cache changes no number). ``--commands`` picks which (default ``identify,demo``);
``identify-learned`` is the same ``identify`` with ``--noise learned`` (σ_trans × σ_obs
over 3 × 9 levels, issue #24 item 4): its cost against the default, cold and warm, in the
same run. ``--quick``: tiny sizes, to check that the script runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(argv, cwd: Path, cache: Path | None) -> tuple[float, str]:
    env = {k: v for k, v in os.environ.items() if k != "MECHPPL_NO_CACHE"}
    env["MPLBACKEND"] = "Agg"
    if cache is not None:
        env["MECHPPL_CACHE_DIR"] = str(cache)
    else:
        argv = [*argv, "--no-cache"]
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "mechppl", *argv], cwd=cwd, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"mechppl {' '.join(argv)} exited {r.returncode}:\n{r.stderr[-3000:]}")
    return wall, r.stdout


def _numbers(out: str) -> str:
    """The output without its wall clock (``identify --json``'s ``"seconds"``)."""
    try:
        payload = json.loads(out)
    except ValueError:
        return out
    payload.pop("seconds", None)
    return json.dumps(payload, sort_keys=True)


def _size(folder: Path) -> tuple[int, int]:
    files = list(folder.glob("*-cache"))
    return len(files), sum(f.stat().st_size for f in files)


def _ms(xs) -> str:
    return f"median {statistics.median(xs) * 1000:8.0f} ms  best {min(xs) * 1000:8.0f} ms"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=2, help="cold and warm runs each (default 2)")
    ap.add_argument("--uncached", type=int, default=1, help="--no-cache runs (default 1)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes: check the script runs")
    ap.add_argument(
        "--commands",
        default="identify,demo",
        help="which of identify, demo, identify-learned (default identify,demo)",
    )
    args = ap.parse_args(argv)
    small_id = ["--particles", "10", "--replicates", "2", "--check-top", "0"]
    ident = ["identify", "latch.csv", "--json", "-", *(small_id if args.quick else [])]
    known = {
        "identify": ident,
        "demo": ["demo", "--out", "demo.png", *(["--steps", "1"] if args.quick else [])],
        "identify-learned": [*ident, "--noise", "learned"],
    }
    picked = args.commands.split(",")
    unknown = [c for c in picked if c not in known]
    if unknown:
        raise SystemExit(f"unknown --commands {unknown}; choose from {', '.join(known)}")
    commands = {c: known[c] for c in picked}
    print(
        f"python {sys.version.split()[0]}; {os.cpu_count()} cores; load average "
        + " ".join(f"{x:.2f}" for x in os.getloadavg())
        + f"; repeat {args.repeat}, uncached {args.uncached}"
    )
    with tempfile.TemporaryDirectory(prefix="mechppl-bench-cache-") as tmp:
        cwd = Path(tmp)
        _run(
            ["simulate", "table-3.3/latch-2-1", "--targets", "eval24", "--noise", "thesis-ch5"]
            + ["--log", "latch.csv"],
            cwd,
            None,
        )
        for name, cmd in commands.items():
            cold, warm, plain = [], [], []
            first = cwd / f"cache-{name}-0"
            for i in range(args.repeat):
                t, out = _run(cmd, cwd, cwd / f"cache-{name}-{i}")
                out = _numbers(out)
                cold.append(t)
                if i == 0:
                    reference = out
                elif out != reference:
                    raise SystemExit(f"{name}: two cold runs printed different output")
            entries, size = _size(first)
            for _ in range(args.repeat):
                t, out = _run(cmd, cwd, first)
                out = _numbers(out)
                warm.append(t)
                if out != reference:
                    raise SystemExit(f"{name}: a warm run printed other output than the cold")
            if _size(first) != (entries, size):
                raise SystemExit(f"{name}: a warm run wrote new cache entries")
            for _ in range(args.uncached):
                t, out = _run(cmd, cwd, None)
                out = _numbers(out)
                plain.append(t)
                if out != reference:
                    raise SystemExit(f"{name}: --no-cache printed other output than the cold")
            ratio = statistics.median(cold) / statistics.median(warm)
            print(f"{name}: {' '.join(cmd)}")
            print(f"  cold (empty cache)   {_ms(cold)}")
            print(f"  warm cache           {_ms(warm)}   cold/warm {ratio:.2f}x")
            if plain:
                print(f"  --no-cache           {_ms(plain)}")
            print(f"  cache: {entries} entries, {size / 1e6:.2f} MB; output equal cold/warm")
    print(
        "load average after "
        + " ".join(f"{x:.2f}" for x in os.getloadavg())
        + f"; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
