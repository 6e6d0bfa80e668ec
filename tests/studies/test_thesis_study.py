"""The chapter-3 studies (SPEC §9; thesis §3.5, §3.6.3) and their outputs."""

import dataclasses
import json

import numpy as np
import pytest

from mechppl.models import TABLE_3_3
from mechppl.studies.thesis import STUDIES, THESIS_3_6, run_study

#: the default suite's study: thesis-3.6 with three of its ten pairs (fixed, revolute-1,
#: prismatic-1), through the same run_study; the ten pairs (both latches in the filter and
#: the world: ~3x the compile) are the slow "full" variant of the same tests
MINI_PAIRS = tuple(TABLE_3_3[i] for i in (1, 2, 4))
EXPECT = {"mini": {"pairs": 3, "cells": 34}, "full": {"pairs": 10, "cells": 448}}


@pytest.fixture(scope="module", params=["mini", pytest.param("full", marks=pytest.mark.slow)])
def small36(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("study36")
    with pytest.MonkeyPatch.context() as mp:
        if request.param == "mini":
            spec = dataclasses.replace(STUDIES["thesis-3.6"], pairs=MINI_PAIRS)
            mp.setitem(STUDIES, "thesis-3.6", spec)
        # random and racing: entropy's selection is most of the compile, and the full study
        # (all three) runs in the slow set; a subset keeps each strategy's own keys
        s = run_study(
            "thesis-3.6",
            seed=3,
            trials=1,
            k=4,
            out=out,
            progress=False,
            verbose=False,
            strategies=("random", "racing"),
        )
    return s, out, EXPECT[request.param]


def test_small_study_outputs_structure_and_numbers(small36):
    xr = pytest.importorskip("xarray")
    s, out, exp = small36
    P = exp["pairs"]
    files = [
        "posterior_racing.png",
        "posterior_random.png",
        "reliability.png",
        "results.nc",
        "strategies.png",
        "summary.json",
        "table.md",
    ]
    assert s["files"] == files
    # no temporary files left; .mechppl.lock: the run that owns the folder (docs/hardening.md);
    # the engine's bookkeeping: the config, the manifest and the finished batches
    book = [".mechppl.lock", "batches", "config.toml", "manifest.json"]
    assert sorted(p.name for p in out.iterdir()) == sorted([*book, *files])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cells"] == exp["cells"] and summary["action_set"] == "relative"
    ds = xr.open_dataset(out / "results.nc", engine="h5netcdf")
    assert dict(ds.sizes) == {
        "strategy": 2,
        "true_mechanism": P,
        "trial": 1,
        "push": 10,
        "step": 11,
        "hypothesis": P,
        "type": 3,
        "xy": 2,
        "action_index": 8,
    }
    post = ds.posterior.values
    np.testing.assert_allclose(post.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(post[:, :, :, 0], 1 / P, atol=1e-6)  # uniform prior
    # every chosen relative action kept its target in the workspace (SPEC §2)
    assert np.all(np.abs(ds.target.values) <= 0.15 + 1e-6)
    chosen_valid = np.take_along_axis(ds.valid.values, ds.action.values[..., None], -1)
    assert chosen_valid.all()
    for si, name in enumerate(ds.strategy.values):
        v = summary["strategies"][name]
        assert set(v) >= {"p_true_after_5", "p_true_after_10", "errors", "runs", "seconds_per_step"}
        assert v["runs"] == P
        pt = ds.p_true.values[si]  # (pair, trial, step)
        assert v["p_true_after_5"] == pytest.approx(pt[:, :, 5].mean(), abs=1e-6)
        assert v["p_true_after_10"] == pytest.approx(pt[:, :, 10].mean(), abs=1e-6)
        wrong = ds.map_hypothesis.values[si, :, :, -1] != np.arange(P)[:, None]
        assert v["errors"] == int(wrong.sum())
        assert 0 < v["seconds_per_step"] < 1.0
        # P(MAP), the thesis's Table 3.4 metric, from the stored posteriors
        pm = ds.p_map.values[si]
        assert v["p_map_after_5"] == pytest.approx(pm[:, :, 5].mean(), abs=1e-6)
        assert v["p_map_after_10"] >= v["p_true_after_10"] - 1e-9  # P(MAP) >= P(true)
        assert v["p_true_type_after_10"] >= v["p_true_after_10"] - 1e-9
        # calibration recomputed from results.nc: every entry of steps 1..T a forecast
        from mechppl.analysis.calibration import log_score, reliability

        fc = ds.posterior.values[si][:, :, 1:].reshape(-1, P)  # (pair*trial*T, H)
        truth = np.repeat(np.arange(P), 10)  # trial = 1, T = 10: rows pair-major, then step
        assert v["ece"] == pytest.approx(reliability(fc, truth).ece, abs=1e-6)
        assert v["log_score"] == pytest.approx(log_score(fc, truth), rel=1e-5)
        assert len(v["calibration"]["log_score_by_step"]) == 11
    assert summary["noise"]["name"] == "thesis-ch3"
    assert summary["noise"]["filter"] == {"sigma_trans_m": 0.01, "sigma_obs_m": 0.1}
    table = (out / "table.md").read_text()
    assert "| racing |" in table and "(0.99)" in table


def test_results_follow_cf_conventions(small36):
    """Every variable and coordinate of results.nc has a long_name and (numeric ones) CF
    units; the global attributes hold the run's settings."""

    xr = pytest.importorskip("xarray")
    s, out, _ = small36
    ds = xr.open_dataset(out / "results.nc", engine="h5netcdf")
    names = list(ds.data_vars) + list(ds.coords)
    assert {"posterior", "p_true", "step", "push", "strategy"} <= set(names)
    for name in names:
        attrs = ds[name].attrs
        assert attrs.get("long_name"), name
        if ds[name].dtype.kind not in "USO":  # CF: no units on string labels
            assert attrs.get("units"), name
    assert ds.target.units == ds.observation.units == ds.true_handle.units == "m"
    assert ds.posterior.units == "1"
    assert ds.step.long_name.startswith("number of actions taken")
    assert list(ds.step.values) == list(range(11)) and list(ds.push.values) == list(range(1, 11))
    a = ds.attrs  # the one engine's attributes (mechppl.studies.dataset.to_dataset)
    assert a["Conventions"] == "CF-1.10"
    assert (a["study"], a["seed"], a["trials"], a["steps"]) == ("thesis-3.6", 3, 1, 10)
    assert a["strategies"] == "random, racing" and a["action_set"] == "relative"
    assert a["world_sigma_obs_m"] == 0.01 and a["filter_sigma_obs_m"] == 0.10
    assert a["world_sigma_trans_m"] == 0.0 and a["filter_sigma_trans_m"] == 0.01
    assert 'reporter = "thesis-3"' in a["config"] and "k = 4" in a["config"]
    from mechppl.io import package_version

    assert a["mechppl_version"] == package_version() == s["mechppl_version"]
    assert a["mechppl_version"] in a["source"]


def test_study_writers_leave_no_partial_file(small36, tmp_path, monkeypatch):
    """A writer that fails half-way leaves neither a partial file nor a temporary one, and
    an earlier complete file untouched (the one engine's writer, the thesis reporter's
    table and figures)."""
    xr = pytest.importorskip("xarray")
    from matplotlib.figure import Figure

    from mechppl.studies import runner, thesis

    s, out, _ = small36
    ds = xr.load_dataset(out / "results.nc", engine="h5netcdf")
    summary = json.loads((out / "summary.json").read_text())
    run = runner.StudyRun(None, None, {}, ds, {})

    def write_outputs(folder, figures=True):
        folder.mkdir(exist_ok=True)
        return runner.write_outputs(folder, run, dict(summary), thesis.REPORTER, figures=figures)

    def half_netcdf(self, path=None, *a, **k):
        if path is not None:  # a writer to the disk: half a file
            with open(path, "wb") as fh:
                fh.write(b"\x89HDF\r\n partial")
        raise OSError("disk full")  # mechppl.io.write_netcdf builds the file in memory

    with monkeypatch.context() as m:
        m.setattr(xr.Dataset, "to_netcdf", half_netcdf)
        with pytest.raises(OSError, match="disk full"):
            write_outputs(tmp_path / "a")
    assert list((tmp_path / "a").iterdir()) == []

    def half_png(self, fname, **k):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG partial")
        raise OSError("disk full")

    done = tmp_path / "b"
    write_outputs(done, figures=False)
    before = {p.name: p.read_bytes() for p in done.iterdir()}
    with monkeypatch.context() as m:
        m.setattr(Figure, "savefig", half_png)
        with pytest.raises(OSError, match="disk full"):
            write_outputs(done)
    # the data files were rewritten completely; no figure, partial or temporary, is left
    after = {p.name: p.read_bytes() for p in done.iterdir()}
    assert sorted(after) == sorted(before) == ["results.nc", "summary.json", "table.md"]
    assert after["summary.json"] == before["summary.json"]
    assert xr.load_dataset(done / "results.nc", engine="h5netcdf").identical(ds)


def test_bad_study_input():
    with pytest.raises(ValueError, match="unknown study"):
        run_study("thesis-4.1")
    with pytest.raises(ValueError, match="trials"):
        run_study("thesis-3.6", trials=0)


@pytest.mark.slow
@pytest.mark.parametrize("small36", ["full"], indirect=True)
def test_a_strategy_subset_is_those_strategies_of_the_full_study(small36):
    """strategies=(...) runs exactly the full study's runs of those strategies (same keys)."""
    s, _, _ = small36
    full = run_study("thesis-3.6", seed=3, trials=1, k=4, progress=False, verbose=False)
    for name in ("random", "racing"):
        a, b = s["strategies"][name], full["strategies"][name]
        assert a["p_true_by_step"] == pytest.approx(b["p_true_by_step"], abs=1e-6)
        assert a["errors"] == b["errors"]
    with pytest.raises(ValueError, match="subset"):
        run_study("thesis-3.6", strategies=("greedy",))


@pytest.mark.slow
def test_thesis_36_full_reproduces_qualitative_findings(tmp_path):
    """300 runs: racing and entropy beat random after 5 and 10 actions; misclassifications
    at most the thesis's 4 / 3 / 0 per 100 (Tables 3.4 and 3.6)."""
    s = run_study(
        "thesis-3.6", seed=0, trials=10, out=tmp_path, progress=False, verbose=False, figures=False
    )
    st = s["strategies"]
    for n in ("entropy", "racing"):
        assert st[n]["p_true_after_5"] > st["random"]["p_true_after_5"]
        assert st[n]["p_true_after_10"] > st["random"]["p_true_after_10"]
    for n, v in st.items():
        assert v["runs"] == 100
        assert v["errors"] <= THESIS_3_6[n]["errors"]


@pytest.mark.slow
def test_thesis_35_full(tmp_path):
    """§3.5.2: at most 1 of 120 misclassified; entropy reaches random's final confidence
    in fewer actions."""
    s = run_study(
        "thesis-3.5", seed=0, trials=10, out=tmp_path, progress=False, verbose=False, figures=False
    )
    st = s["strategies"]
    assert st["random"]["errors"] + st["entropy"]["errors"] <= 1
    assert st["entropy"]["steps_to_random_final_confidence"] < 10
