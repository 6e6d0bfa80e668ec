"""Execute examples/numpyro_inference.ipynb (issue #14 item 6) with the running
interpreter's kernel: NUTS converged, the bank and nested sampling within their error bars
of the exact quadrature filter, and its two figures present. Slow: a kernel start, the
JAX import and the compiles of NUTS, the bank and the nested sampler. Its default-suite
cover: tests/inference/test_mcmc.py, test_nested.py, test_bank_arviz.py."""

import re
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

pytestmark = pytest.mark.slow


def test_numpyro_inference_notebook(execute_notebook):
    nb = execute_notebook(EXAMPLES / "numpyro_inference.ipynb")
    code = [c for c in nb.cells if c.cell_type == "code"]
    outs = [o for c in code for o in c.get("outputs", [])]
    text = "".join(o.get("text", "") for o in outs)
    assert sum("image/png" in o.get("data", {}) for o in outs) == 2
    m = re.search(r"r_hat max ([\d.]+), bulk ESS min (\d+).*converged (\w+)", text)
    assert m is not None, text
    assert float(m.group(1)) <= 1.01 and int(m.group(2)) >= 400 and m.group(3) == "True"
    lz = {
        k: (float(v), float(s))
        for k, v, s in re.findall(r"(\w[\w ]+): log Z = (-?[\d.]+) ± ([\d.]+)", text)
    }
    assert set(lz) == {"quadrature filter", "particle bank", "nested sampling"}, text
    q = lz["quadrature filter"][0]
    for route in ("particle bank", "nested sampling"):
        v, se = lz[route]
        assert abs(v - q) < 4 * se + 0.05, (route, v, se, q)
    r = re.search(r"bank: r ([\d.]+) \(NUTS ([\d.]+)\)", text)
    assert r is not None and abs(float(r.group(1)) - float(r.group(2))) < 0.05
