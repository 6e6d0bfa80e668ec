"""``mechppl demo`` and the Latch 2 single trial (thesis §3.5.1, Fig. 3-3)."""

import sys
import types

import numpy as np
import pytest

from mechppl.models import TABLE_3_3
from mechppl.studies.demo import run_demo


@pytest.mark.parametrize(
    "hypotheses",
    [
        # by default three of Table 3.3's pairs (fixed, revolute-1, prismatic-1): the same
        # demo, loop and figure without the latches' compiles; the demo's own ten pairs slow
        pytest.param(tuple(TABLE_3_3[i] for i in (1, 2, 4)), id="three-pairs"),
        pytest.param("table-3.3", id="table-3.3", marks=pytest.mark.slow),
    ],
)
def test_demo_identifies_fixed(tmp_path, capsys, hypotheses):
    out = tmp_path / "demo.png"
    r = run_demo(instance="table-3.3/fixed", seed=1, steps=4, out=str(out), hypotheses=hypotheses)
    assert out.exists()
    assert r["identified"] == "table-3.3/fixed" and r["correct"]
    assert r["targets"].shape == (4, 2) and np.all(np.abs(r["targets"]) <= 0.15 + 1e-6)
    assert r["posterior"].sum() == pytest.approx(1.0, abs=1e-5)
    text = capsys.readouterr().out
    assert text.count("step ") == 4 and "identified: table-3.3/fixed" in text


def test_demo_dispatches_particle_filter(monkeypatch):
    calls = {}
    mod = types.ModuleType("mechppl.studies.particle_demo")
    mod.run_particle_demo = lambda **kw: calls.update(kw) or {"ok": True}
    monkeypatch.setitem(sys.modules, "mechppl.studies.particle_demo", mod)
    assert run_demo(
        instance="table-3.3/free", seed=4, steps=2, filter="particle", out=None, n_particles=10
    ) == {"ok": True}
    assert calls == {
        "instance": "table-3.3/free",
        "seed": 4,
        "steps": 2,
        "out": None,
        "n_particles": 10,
    }


def test_demo_bad_input():
    with pytest.raises(ValueError, match="filter"):
        run_demo(filter="kalman")
    with pytest.raises(ValueError, match="unknown instance"):
        run_demo(instance="table-3.3/door")
    with pytest.raises(ValueError, match="steps"):
        run_demo(steps=0)


def test_demo_checks_figure_path_before_work(tmp_path, capsys):
    from mechppl.io import OutputPathError

    with pytest.raises(OutputPathError, match="unknown image format"):
        run_demo(instance="table-3.3/fixed", steps=1, out=str(tmp_path / "demo.docx"))
    with pytest.raises(OutputPathError, match="folder"):
        run_demo(instance="table-3.3/fixed", steps=1, out=str(tmp_path))
    assert capsys.readouterr().out == "" and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_latch2_single_trial_example(tmp_path):
    """Entropy selection moves the handle out of the catch and identifies Latch 2."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "latch2_single_trial.py"
    spec = importlib.util.spec_from_file_location("latch2_single_trial", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    r = ex.main(seed=0, out=str(tmp_path / "fig.png"))
    assert r["identified"] == "table-3.2/latch-2" and r["posterior"].max() > 0.9
    assert r["left_catch_at"] is not None and r["left_catch_at"] <= 3


def test_demo_says_when_no_hypothesis_explains_the_data(capsys):
    # issue #8 item 6: a free object pushed 12 cm against a fixed-only hypothesis space with
    # σ_obs = 5 mm (the floor is 5.26 σ_obs = 2.6 cm) — the filter is "certain" of the only
    # pair it has, and the demo must say that nothing explains the data
    import warnings

    from mechppl.inference.base import NoHypothesisExplainsData
    from mechppl.models import TABLE_3_2, Noise
    from mechppl.studies.demo import run_demo

    fixed = [m for m in TABLE_3_2 if m.kind.name == "fixed"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoHypothesisExplainsData)
        res = run_demo(
            instance="table-3.3/free",
            hypotheses=fixed,
            strategy="random",
            steps=3,
            out=None,
            noise=Noise(0.01, 0.005),
        )
    assert res["explained"] is False
    assert float(res["posterior"][0]) == 1.0
    assert "no hypothesis explains the data" in capsys.readouterr().out
