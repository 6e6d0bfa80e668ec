"""The `mechppl` command line: output, files, and one-line errors with exit code 2."""

import json

import numpy as np
import pytest

from mechppl.cli import main


def test_simulate_prints_writes_json_and_plot(tmp_path, capsys):
    js, png = tmp_path / "o.json", tmp_path / "o.png"
    rc = main(["simulate", "table-3.2/latch-2", "--targets", "0.12,-0.12;0.12,0.12;-0.12,0.12",
               "--json", str(js), "--plot", str(png)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "0.1200" in out and "-0.1000" in out
    data = json.loads(js.read_text())
    pos = np.array(data["positions"])
    assert pos.shape == (3, 2)
    # SPEC §3 Latch 2 behaviours, noise-free by default
    np.testing.assert_allclose(pos, [[0.12, -0.10], [0.12, 0.0], [0.02, 0.0]], atol=5e-3)
    assert png.stat().st_size > 10_000


def test_simulate_eval24_with_noise(tmp_path):
    js = tmp_path / "o.json"
    assert main(["simulate", "table-3.3/free", "--targets", "eval24", "--noise", "thesis-ch3",
                 "--seed", "3", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    pos, true = np.array(data["positions"]), np.array(data["true_handles"])
    assert pos.shape == (24, 2)
    assert 0.003 < np.std(pos - true) < 0.02  # observation noise 0.01 m


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "table-3.2/latch-3", "--targets", "0.1,0"], "unknown instance"),
        (["simulate", "table-3.2/free", "--targets", "0.3,0"], "outside the workspace"),
        (["simulate", "table-3.2/free", "--targets", "0.1;0"], "malformed target"),
        (["simulate", "table-3.2/free", "--targets", "nan,0"], "malformed target"),
        (["simulate", "table-3.2/free", "--targets", "0,0", "--noise", "x"], "unknown noise"),
        (["simulate", "table-3.2/free", "--targets", "0,0", "--seed", "a"], "invalid int"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert message in err and "\n" not in err and "Traceback" not in err
