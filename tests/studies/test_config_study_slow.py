"""Config studies, the slow checks (issue #12 items 1-3): a study process killed with
SIGKILL and resumed, a two-worker Dask ``LocalCluster``, and the bundled thesis config
against ``run_study``. Their cheap default-suite twins are in ``test_config_study.py``
(resume from a hand-made partial folder; the thesis key scheme)."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from mechppl.studies import runner
from mechppl.studies.config import load_config, parse_config

pytestmark = pytest.mark.slow

TWO = """\
strategies = ["random", "racing"]

[study]
name = "two"

[hypotheses]
instances = ["table-3.2/fixed", "table-3.2/prismatic"]

[filter]
kind = "grid"
resolution = 0.05

[truth]
instances = ["table-3.2/fixed", "table-3.2/prismatic"]

[run]
trials = 6
steps = 4
batch_trials = 1
seed = 11
"""

#: a study process that sleeps 0.4 s after each batch, so a kill lands mid-run
_SLOW_CHILD = """
import sys, time
from mechppl.studies.config import load_config
from mechppl.studies.runner import run_config_study
cfg, text = load_config(sys.argv[1])
run_config_study(cfg, sys.argv[2], config_text=text, progress=False, figures=False,
                 on_batch=lambda b: time.sleep(0.4))
"""


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted in-process study."""
    base = tmp_path_factory.mktemp("two")
    path = base / "two.toml"
    path.write_text(TWO)
    out = base / "ref"
    runner.run_config_study(parse_config(TWO), out, config_text=TWO, progress=False, figures=False)
    return path, xr.load_dataset(out / "results.nc")


def test_sigkill_mid_run_then_resume_gives_the_uninterrupted_dataset(reference, tmp_path):
    path, ref = reference
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_CHILD, str(path), str(out)])
    try:
        deadline = time.time() + 240
        while time.time() < deadline:
            done = list((out / "batches").glob("s*.npz")) if (out / "batches").exists() else []
            if len(done) >= 3:
                break
            assert proc.poll() is None, "the study ended before it was killed"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    finished = sorted(p.name for p in (out / "batches").glob("s*.npz"))
    assert 3 <= len(finished) < 12  # killed mid-run
    assert not (out / "results.nc").exists() and not (out / "summary.json").exists()
    # the resumed run, as a user would: the command line, a fresh process
    r = subprocess.run(
        [sys.executable, "-m", "mechppl", "study", str(path), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    xr.testing.assert_identical(xr.load_dataset(out / "results.nc"), ref)
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["batches_resumed"] == len(finished) and s["batches_run"] == 12 - len(finished)


def test_dask_local_cluster_gives_the_in_process_dataset(reference, tmp_path):
    pytest.importorskip("distributed")
    path, ref = reference
    out = tmp_path / "dask"
    s = runner.run_config_study(
        parse_config(TWO),
        out,
        config_text=TWO,
        dask="local",
        workers=2,
        progress=False,
        figures=False,
    )
    assert s["batches_run"] == 12 and s["dask"] == "local"
    xr.testing.assert_identical(xr.load_dataset(out / "results.nc"), ref)


def test_the_bundled_thesis_config_is_run_study(tmp_path):
    """thesis-3.5.toml through the generic runner = ``run_study("thesis-3.5")`` (both
    strategies; one trial per true pair to keep it small): the same posteriors, P(true)
    and errors."""
    from mechppl.studies.thesis import run_study

    cfg, text = load_config("thesis-3.5.toml")
    cfg = cfg.model_copy(
        update={"run": cfg.run.model_copy(update={"trials": 2, "batch_trials": 2, "seed": 5})}
    )
    s = runner.run_config_study(
        cfg, tmp_path / "cfg", config_text=text, progress=False, figures=False
    )
    ds = xr.load_dataset(tmp_path / "cfg" / "results.nc")
    ref = run_study(
        "thesis-3.5",
        seed=5,
        trials=2,
        steps=10,
        k=10,
        out=tmp_path / "ref",
        progress=False,
        verbose=False,
        figures=False,
    )
    old = xr.load_dataset(tmp_path / "ref" / "results.nc")
    np.testing.assert_allclose(ds.posterior.values, old.posterior.values, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(ds.action.values, old.action.values)
    for st in cfg.strategies:
        a, b = s["strategies"][st], ref["strategies"][st]
        assert a["p_true_after_5"] == pytest.approx(b["p_true_after_5"], abs=1e-6)
        assert a["p_true_after_10"] == pytest.approx(b["p_true_after_10"], abs=1e-6)
        assert a["errors"] == b["errors"]
