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
        ("bench_grid.py", ["--repeat", "1", "--scan-steps", "0"]),
        ("bench_grid.py", ["--parts-only", "--repeat", "1", "--scan-steps", "8", "--rounds", "1"]),
        ("bench_smc.py", ["--sizes", "100", "--steps", "2", "--no-particles", "--selection", "50"]),
        ("bench_simulator.py", ["--sizes", "1e3", "--baseline-states", "5"]),
        ("bench_cli_start.py", ["--repeat", "1"]),
        ("bench_cache.py", ["--quick", "--repeat", "1", "--uncached", "0"]),
        (
            "calibrate_verdict.py",
            ["--part", "calibrate", "--logs", "2", "--batch", "2", "--types", "fixed"]
            + ["--worlds", "0", "--noise", "learned", "--particles", "10", "--right-type", "2"],
        ),
        ("bench_smc.py", ["--scale", "1000", "--scale-types", "prismatic", "--steps", "2"]),
        ("bench_resampling.py", ["--sizes", "100000", "--reps", "1"]),
        ("bench_latch_compile.py", ["--n", "300", "--programs", "step", "--types", "latch-2"]),
        ("latch_event_prototype.py", ["--n", "50"]),
    ],
)
def test_benchmark_script_runs(script, args):
    out = _run(script, args)
    assert "ms" in out or "/s" in out


def _run(script, args) -> str:
    """A benchmark script run in a fresh process from the repository root: its stdout
    (the test fails with its stderr's tail when it exits non-zero)."""
    r = subprocess.run(
        [sys.executable, str(BENCH / script), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=BENCH.parent,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    "script, args, printed",
    [
        ("bench_force.py", ["--pushes", "3", "--particles", "100", "--reps", "2"], "log BF"),
        ("bench_force_proposal.py", ["--particles", "100", "--reps", "2"], "log Z"),
    ],
)
def test_accuracy_script_runs(script, args, printed):
    """The scripts that measure accuracy, not time (issue #24's force benchmarks)."""
    assert printed in _run(script, args)


def _bench_compile():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_compile", BENCH / "bench_compile.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_compile_arguments(capsys, tmp_path):
    """``--list`` names every probe; an unknown probe or a baseline tree without a
    ``mechppl/`` package is an argparse error (exit 2) before any process starts."""
    bc = _bench_compile()
    assert bc.main(["--list"]) == 0
    listed = [ln.split()[0] for ln in capsys.readouterr().out.splitlines()]
    assert listed == list(bc.PROBES)
    assert set(bc.CHILD) | {"identify-cli", "study-3.6", "study-5.4"} == set(bc.PROBES)
    for bad in (["--only", "grid-update,nope"], ["--baseline-tree", str(tmp_path)]):
        with pytest.raises(SystemExit) as e:
            bc.main(bad)
        assert e.value.code == 2


def test_bench_compile_log_parsing():
    """The compile log lines JAX writes under ``jax_log_compiles`` are counted by kind."""
    log = _bench_compile()._CompileLog()
    for line in (
        "Finished tracing + transforming f for pjit in 0.5 sec",
        "Finished jaxpr to MLIR module conversion jit(f) in 0.25 sec",
        "Persistent compilation cache hit for 'jit_f' with key 'abc'",
        "Finished XLA compilation of jit(f) in 1.5 sec",
        "Finished XLA compilation of jit(f) in 2.0 sec",
        "Finished XLA compilation of jit(g) in 0.125 sec",
        "an unrelated line",
    ):
        log.feed(line)
    s = log.summary()
    assert (s["compiles"], s["hits"], s["xla_s"]) == (3, 1, 3.625)
    assert s["repeated"] == {"jit(f)": 2}


@pytest.mark.slow
def test_bench_compile_tiny_probe():
    """One cheap probe (the fixed type's bank, cold and warm) runs end to end: the warm
    process loads the update from the persistent cache the cold one filled."""
    out = _run("bench_compile.py", ["--only", "bank-fixed"])
    rows = [ln for ln in out.splitlines() if ln.startswith("| bank-fixed |")]
    assert [row.split("|")[2].strip() for row in rows] == ["cold", "warm"]
    warm = rows[1].split("|")
    head = next(ln for ln in out.splitlines() if ln.startswith("| probe |")).split("|")
    compiles = warm[[c.strip() for c in head].index("compiles (hits)")].strip()
    n, hits = compiles.replace("(", " ").replace(")", " ").split()
    assert int(n) >= 1 and hits == n  # every executable of the warm process came from the cache
