"""Validation before work (docs/studies.md "Schema reference"): what a config's combination
implies is checked before any computation or file — the filter's types, the memory a grid
resolution implies, duplicate hypotheses. Each error is one line naming the key, exit 2,
and ``--out`` stays empty (no ``config.toml``, no ``manifest.json``)."""

import re
import time
from pathlib import Path

import pytest

from mechppl.cli import main
from mechppl.studies import build as C
from mechppl.studies.config import ConfigError, build_study, parse_config

DOC = (Path(__file__).resolve().parents[2] / "docs" / "studies.md").read_text()
EXAMPLE = re.search(r"```toml\n(.*?)```", DOC, re.S).group(1)

QUADRATURE_LATCH = """\
strategies = ["random"]
[hypotheses]
types = ["revolute", "latch-1"]
[filter]
kind = "quadrature"
[truth]
instances = ["table-3.3/revolute-1"]
[run]
trials = 1
steps = 2
"""


def _refused(tmp_path, capsys, text, *words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert main(["study", str(path), "--out", str(out), "--quiet"]) == 2
    took = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert err.startswith("mechppl: error:") and len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists() or not any(out.iterdir())  # no config.toml, no manifest.json
    assert took < 5.0  # before any work (the 1e-6 m grid took 68 s to fail)
    return err


def test_the_quadrature_filter_refuses_a_type_without_a_closed_form(tmp_path, capsys):
    """latch-1 has no closed-form transition (``MechanismType.closed_form``): refused at
    once (today: accepted, then a traceback once the batches run)."""
    err = _refused(tmp_path, capsys, QUADRATURE_LATCH, "hypotheses.types", "'latch-1'")
    assert "particle" in err  # says which filter takes it
    ok = parse_config(QUADRATURE_LATCH.replace('"latch-1"', '"prismatic"'))
    assert build_study(ok).hypothesis_names == ("revolute", "prismatic")


def test_a_resolution_whose_grid_exceeds_the_memory_budget_is_refused(tmp_path, capsys):
    """resolution 1e-6 m (inside the documented (0, 0.1]) on docs/studies.md's example:
    about 3.6e5 cells per 1-D pair, so the (G, n, n) float32 transition of the 4 pairs
    for the batch's 5 x 10 runs is 4 * 50 * (3 + 1) * (0.36 / 1e-6 + 1)^2 bytes."""
    text = EXAMPLE.replace("sigma_obs = 0.05", "sigma_obs = 0.05\nresolution = 1e-6")
    err = _refused(tmp_path, capsys, text, "filter.resolution", "GiB", "batch_trials")
    expect = 4 * 50 * 4 * (0.36 / 1e-6 + 1) ** 2
    got = float(re.search(r"about ([0-9.e+]+) bytes", err).group(1))
    assert got == pytest.approx(expect, rel=1e-2)
    assert expect > C.GRID_MEMORY_BUDGET


def test_the_memory_check_counts_the_built_cells_exactly():
    """Above the estimate's threshold the built grid is checked exactly: (G, n) per type
    group from the built cells, here forced by a tiny budget."""
    cfg = parse_config(EXAMPLE)
    built = build_study(cfg)
    pairs = C._mechanisms(cfg.hypotheses, "hypotheses")
    shapes = [(g.configs.shape[0], g.configs.shape[1]) for g in built.filt.groups]
    need = C.grid_memory_bytes(shapes, 50)
    assert need == 4 * 50 * sum(g * n * n for g, n in shapes)
    old = C.GRID_MEMORY_BUDGET
    try:
        C.GRID_MEMORY_BUDGET = need - 1  # the estimate (0.36/0.03+1 = 13 cells) is below
        estimate = C.grid_memory_bytes(C._grid_shapes(pairs, 0.03, 0.03), 50)
        assert estimate == 4 * 50 * 4 * 13**2 < need - 1
        with pytest.raises(ConfigError, match=re.escape(f"implies {need:.3g} bytes")):
            build_study(cfg)
    finally:
        C.GRID_MEMORY_BUDGET = old


@pytest.mark.parametrize(
    "extra, words",
    [
        # an instance given twice: twice the prior, then 'name#i' names
        (
            'instances = ["table-3.3/fixed", "table-3.3/revolute-1", "table-3.3/fixed"]',
            ["'table-3.3/fixed' (hypothesis 3) is 'table-3.3/fixed' (hypothesis 1)"],
        ),
        # the same mechanism given twice, explicitly
        (
            'instances = []\nmechanisms = [{type = "fixed"}, {type = "fixed", name = "again"}]',
            ["'again' (hypothesis 2) is 'fixed' (hypothesis 1)"],
        ),
        # two different mechanisms of one name
        (
            'instances = []\nmechanisms = [{type = "revolute", name = "door", theta = [0.3, 1.0]},'
            ' {type = "revolute", name = "door", theta = [0.4, 1.0]}]',
            ["two hypotheses are named 'door'"],
        ),
    ],
)
def test_duplicate_hypotheses_are_refused_naming_the_duplicate(tmp_path, capsys, extra, words):
    text = f"""\
strategies = ["random"]
[hypotheses]
{extra}
[filter]
kind = "grid"
[truth]
instances = ["table-3.3/revolute-1"]
[run]
trials = 1
steps = 2
"""
    _refused(tmp_path, capsys, text, "hypotheses:", *words)
