"""Where the test suite's time goes: a pytest plugin that records every JAX compile event.

Run the suite with the plugin, then read the census:

    PYTHONPATH=$PWD:$PWD/benchmarks SUITE_PROFILE_DIR=/tmp/prof \\
        python -m pytest -q -n 2 --dist loadfile -p suite_compile_profile
    python benchmarks/suite_compile_profile.py /tmp/prof

Each pytest process (each xdist worker) writes ``prof-<worker>.json``: one row per
``jax.monitoring`` duration event under ``/jax/core/compile/`` (``jaxpr_trace_duration``,
``jaxpr_to_mlir_module_duration``, ``backend_compile_duration``) with the test it ran in
and the jitted function's name. The report sums the events, sorts the backend compiles by
function and by test, and bins them by duration (``docs/hardening.md`` reads one).
Numbers from a loaded machine are inflated, but their shares hold.
"""

from __future__ import annotations

import collections
import glob
import json
import os
import sys

_current = ["<collect>"]
_rows: list[tuple[str, str, str, float]] = []


def _listener(event, duration, **kw):
    if event.startswith("/jax/core/compile/"):
        _rows.append((_current[0], event.rsplit("/", 1)[-1], str(kw.get("fun_name", "")), duration))


def pytest_configure(config):
    import jax.monitoring

    jax.monitoring.register_event_duration_secs_listener(_listener)


def pytest_runtest_protocol(item, nextitem):
    _current[0] = item.nodeid  # the test the next events belong to


def pytest_unconfigure(config):
    out = os.environ.get("SUITE_PROFILE_DIR", ".")
    os.makedirs(out, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(os.path.join(out, f"prof-{worker}.json"), "w") as f:
        json.dump(_rows, f)


def report(folder: str, top: int = 30) -> None:
    rows = []
    for path in glob.glob(os.path.join(folder, "prof-*.json")):
        rows += json.load(open(path))
    totals = collections.Counter()
    for _, event, _, d in rows:
        totals[event] += d
    print("seconds per event:", {k: round(v, 1) for k, v in totals.items()})
    bc = [(test, fn, d) for test, event, fn, d in rows if event == "backend_compile_duration"]
    print(f"backend compiles: {len(bc)}, {sum(d for *_, d in bc):.1f} s")
    by_fn = collections.defaultdict(list)
    for test, fn, d in bc:
        by_fn[fn].append((d, test.split("::")[0]))
    print(f"\nthe {top} costliest functions (s, compiles, files):")
    for fn, items in sorted(by_fn.items(), key=lambda kv: -sum(d for d, _ in kv[1]))[:top]:
        files = collections.Counter(f for _, f in items)
        print(f"{sum(d for d, _ in items):8.1f} {len(items):5d}  {fn[:50]:50s} {len(files)} files")
    per_test = collections.Counter()
    for test, _, d in bc:
        per_test[test] += d
    print(f"\nthe {top} tests that compile most (s):")
    for test, d in per_test.most_common(top):
        print(f"{d:8.1f}  {test[:120]}")
    edges = (0.05, 0.2, 1.0, 3.0, 10.0, float("inf"))
    count, total = collections.Counter(), collections.Counter()
    for *_, d in bc:
        edge = next(e for e in edges if d <= e)
        count[edge] += 1
        total[edge] += d
    print("\ncompiles by duration (≤ edge s: count, s):")
    for e in edges:
        print(f"  ≤ {e:>5}: {count[e]:5d}, {total[e]:8.1f}")


if __name__ == "__main__":
    report(sys.argv[1] if len(sys.argv) > 1 else ".")
