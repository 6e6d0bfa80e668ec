"""The benchmark scripts still run against the current API (tiny sizes; slow set).

They are measured, not tested, but a script broken by an API change (as bench_grid was
by the argument-order change of issue #9) should fail here, not at the next measurement.
"""

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.slow
@pytest.mark.parametrize(
    "script, args",
    [
        ("bench_grid.py", ["--repeat", "1"]),
        ("bench_smc.py", ["--sizes", "100", "--steps", "2", "--no-particles", "--selection", "50"]),
        ("bench_simulator.py", ["--sizes", "1e3", "--baseline-states", "5"]),
        ("bench_cli_start.py", ["--repeat", "1"]),
        ("bench_smc.py", ["--scale", "1000", "--scale-types", "prismatic", "--steps", "2"]),
        ("bench_resampling.py", ["--sizes", "100000", "--reps", "1"]),
        ("bench_latch_compile.py", ["--n", "300", "--programs", "step", "--types", "latch-2"]),
        ("latch_event_prototype.py", ["--n", "50"]),
    ],
)
def test_benchmark_script_runs(script, args):
    r = subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=BENCH.parent,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "ms" in r.stdout or "/s" in r.stdout
