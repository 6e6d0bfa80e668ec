"""The chapter-3 studies (SPEC §9; thesis §3.5, §3.6.3) and their outputs."""

import argparse
import json

import numpy as np
import pytest

from mechppl.studies.thesis import THESIS_3_6, run_study


@pytest.fixture(scope="module")
def small36(tmp_path_factory):
    out = tmp_path_factory.mktemp("study36")
    s = run_study("thesis-3.6", seed=3, trials=1, k=4, out=out, progress=False, verbose=False)
    return s, out


def test_small_study_outputs_structure_and_numbers(small36):
    xr = pytest.importorskip("xarray")
    s, out = small36
    for f in ("results.nc", "summary.json", "table.md", "posterior_random.png",
              "posterior_entropy.png", "posterior_racing.png"):
        assert (out / f).exists(), f
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cells"] == 448 and summary["action_set"] == "relative"
    ds = xr.open_dataset(out / "results.nc", engine="h5netcdf")
    assert dict(ds.sizes) == {"strategy": 3, "true_pair": 10, "trial": 1, "step": 10,
                              "time": 11, "hypothesis": 10, "xy": 2, "action_index": 8}
    post = ds.posterior.values
    np.testing.assert_allclose(post.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(post[:, :, :, 0], 0.1, atol=1e-6)  # uniform prior
    # every chosen relative action kept its target in the workspace (SPEC §2)
    assert np.all(np.abs(ds.target.values) <= 0.15 + 1e-6)
    chosen_valid = np.take_along_axis(ds.valid.values, ds.action.values[..., None], -1)
    assert chosen_valid.all()
    for si, name in enumerate(ds.strategy.values):
        v = summary["strategies"][name]
        assert set(v) >= {"p_true_after_5", "p_true_after_10", "errors", "runs",
                          "seconds_per_step"}
        assert v["runs"] == 10
        pt = ds.p_true.values[si]                                  # (pair, trial, time)
        assert v["p_true_after_5"] == pytest.approx(pt[:, :, 5].mean(), abs=1e-6)
        assert v["p_true_after_10"] == pytest.approx(pt[:, :, 10].mean(), abs=1e-6)
        wrong = ds.map_pair.values[si, :, :, -1] != np.arange(10)[:, None]
        assert v["errors"] == int(wrong.sum())
        assert 0 < v["seconds_per_step"] < 1.0
    table = (out / "table.md").read_text()
    assert "| racing |" in table and "(0.99)" in table


def test_cli_parses():
    from mechppl import cli_demo, cli_study

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers()
    cli_study.add_parser(sub)
    cli_demo.add_parser(sub)
    a = ap.parse_args(["study", "thesis-3.6", "--seed", "2", "--trials", "3", "--out", "x"])
    assert (a.name, a.seed, a.trials, a.out) == ("thesis-3.6", 2, 3, "x") and callable(a.func)
    d = ap.parse_args(["demo", "--instance", "table-3.3/fixed", "--filter", "particle"])
    assert d.instance == "table-3.3/fixed" and d.filter == "particle" and d.steps == 10
    with pytest.raises(SystemExit):
        ap.parse_args(["study", "thesis-9.9"])


def test_bad_study_input():
    with pytest.raises(ValueError, match="unknown study"):
        run_study("thesis-4.1")
    with pytest.raises(ValueError, match="trials"):
        run_study("thesis-3.6", trials=0)


@pytest.mark.slow
def test_thesis_36_full_reproduces_qualitative_findings(tmp_path):
    """300 runs: racing and entropy beat random after 5 and 10 actions; misclassifications
    at most the thesis's 4 / 3 / 0 per 100 (Tables 3.4 and 3.6)."""
    s = run_study("thesis-3.6", seed=0, trials=10, out=tmp_path, progress=False,
                  verbose=False, figures=False)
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
    s = run_study("thesis-3.5", seed=0, trials=10, out=tmp_path, progress=False,
                  verbose=False, figures=False)
    st = s["strategies"]
    assert st["random"]["errors"] + st["entropy"]["errors"] <= 1
    assert st["entropy"]["steps_to_random_final_confidence"] < 10
