"""Execute examples/evidence_ratios.ipynb and examples/chapter3.ipynb (issue #12 item 6)
with the running interpreter's kernel: they run, print their numbers, and show their
figures as inline PNGs. Slow: a kernel start, the JAX import and one compile of the closed
loop each (about 20-40 s on 2 cores). Their default-suite cover: the functions they call
(runner.log_bayes_factors in tests/studies/test_config_study.py, run_study in
tests/studies/test_thesis_study.py)."""

import re
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

pytestmark = pytest.mark.slow


def _execute(execute_notebook, name):
    nb = execute_notebook(EXAMPLES / name)
    code = [c for c in nb.cells if c.cell_type == "code"]
    text = "".join(o.get("text", "") for c in code for o in c.get("outputs", []))
    images = sum("image/png" in o.get("data", {}) for c in code for o in c.get("outputs", []))
    return text, images


def test_evidence_ratios_notebook(execute_notebook):
    text, images = _execute(execute_notebook, "evidence_ratios.ipynb")
    assert images == 2
    m = re.search(r"mean final log K: random (-?[\d.]+), racing (-?[\d.]+)", text)
    assert m is not None, text
    assert float(m.group(1)) > 0 and float(m.group(2)) > 0
    assert "true revolute" in text and "± " in text


def test_chapter3_notebook(execute_notebook):
    text, images = _execute(execute_notebook, "chapter3.ipynb")
    assert images == 2
    assert "thesis-3.6: 1 trials x 10 true pairs x 10 actions" in text
    assert "| racing |" in text and "| random |" in text


def test_chapter5_notebook(execute_notebook):
    """examples/chapter5.ipynb (issue #12 item 6; the thesis-5.4 study at small size): the
    table beside the thesis's, the log Bayes factors of the true type, two figures. Its
    default-suite cover: tests/studies/test_chapter5.py (the summary and the CLI)."""
    text, images = _execute(execute_notebook, "chapter5.ipynb")
    assert images == 2
    assert "## random:" in text and "## racing:" in text and "(thesis)" in text
    assert text.count("true revolute") == 2 and "±" in text
