"""Execute examples/chapter4.ipynb with the running interpreter's kernel (SPEC §8): it runs,
prints the thesis's numbers, and shows its figures (inline PNGs, not a silent backend)."""

from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parents[2] / "examples" / "chapter4.ipynb"
#: the calls that make a figure (each shown once: Occam and projection panels called twice,
#: the posterior maps, the hinge)
FIGURES = ("F.occam_figure(", "F.projection_figure(", "F.posterior_maps_figure(", "F.hinge_figure(")


@pytest.mark.slow  # the figures it shows are tested one by one in tests/test_figures.py
def test_chapter4_notebook_runs_and_shows_figures(execute_notebook):
    nb = execute_notebook(NOTEBOOK)
    # the kernel's own backend, as a user's: the notebook must not pick one itself
    assert not any("matplotlib.use" in c.source for c in nb.cells if c.cell_type == "code")
    code = [c for c in nb.cells if c.cell_type == "code"]
    text = "".join(o.get("text", "") for c in code for o in c.get("outputs", []))
    assert "0.058" in text or "0.0578" in text
    assert "mode at alpha0" in text

    def images(cell):
        return sum("image/png" in o.get("data", {}) for o in cell.get("outputs", []))

    expected = {}
    for i, c in enumerate(code):
        n = sum(c.source.count(call) for call in FIGURES)
        if n:
            expected[i] = n
    assert len(expected) == 4  # the figure cells are where we think
    shown = {i: images(code[i]) for i in expected}
    assert shown == expected
    assert sum(images(c) for c in code) == sum(expected.values()) == 6
