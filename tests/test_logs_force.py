"""Force columns in logs and ``mechppl identify --force-sigma`` (#24 item 2; docs/logs.md).

Round trips of ``force_x, force_y[, force_z]`` [N] in CSV and JSON, the refusals of bad
force columns, and the command line's refusals (all before any filter runs); the end-to-end
run with the option is in the extended tier."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mechppl.cli import main
from mechppl.logs import RobotLog, log_columns, parse_csv, parse_json, read_log, write_log

PHI = math.pi / 4


def _log(n=6, seed=0, k=2000.0, cap=20.0):
    """A prismatic at 45° pushed to n random targets (kinematic), with σ_o 1 cm and σ_F
    0.5 N noise on the force the gripper's spring exerts at rest."""
    rng = np.random.default_rng(seed)
    u = np.array([math.cos(PHI), math.sin(PHI)])
    tg = rng.uniform(-0.14, 0.14, (n, 2))
    h = (tg @ u)[:, None] * u
    d = tg - h
    L = np.linalg.norm(d, axis=-1, keepdims=True)
    f = np.minimum(k * L, cap) * d / L
    ob = h + 0.01 * rng.normal(size=h.shape)
    return RobotLog(tg, ob, None, "force", None, f + 0.5 * rng.normal(size=f.shape))


@pytest.mark.parametrize("ext", ["csv", "json"])
def test_force_columns_round_trip_exactly(tmp_path, ext):
    log = _log()
    back = read_log(write_log(tmp_path / f"f.{ext}", log))
    np.testing.assert_array_equal(back.forces, log.forces)
    np.testing.assert_array_equal(back.observations, log.observations)
    assert log_columns(2, force=True)[-2:] == ("force_x", "force_y")
    assert log_columns(3, True, True, True)[-4:] == ("force_x", "force_y", "force_z", "t")
    # a 2-D log without them is unchanged: no forces
    assert read_log(write_log(tmp_path / f"g.{ext}", log._replace(forces=None))).forces is None


@pytest.mark.parametrize(
    "text, match",
    [
        ("target_x,target_y,obs_x,obs_y,force_x\n0.1,0,0.1,0,1\n", "all or none"),
        ("target_x,target_y,obs_x,obs_y,force_x,force_y,force_z\n0.1,0,0.1,0,1,1,1\n", "2-D"),
        ("target_x,target_y,obs_x,obs_y,force_x,force_y\n0.1,0,0.1,0,1,nan\n", "force_y"),
        ("target_x,target_y,obs_x,obs_y,force_x,force_y\n0.1,0,0.1,0,2e4,0\n", "newtons"),
        ("target_x,target_y,obs_x,obs_y,force_q\n0.1,0,0.1,0,1\n", "force_x, force_y"),
    ],
)
def test_bad_force_columns_are_refused(text, match):
    with pytest.raises(ValueError, match=match):
        parse_csv(text, "bad.csv")


def test_json_force_in_every_row_or_none():
    rows = '[{"target_x":0.1,"target_y":0,"obs_x":0.1,"obs_y":0,"force_x":1,"force_y":0},'
    rows += '{"target_x":0.1,"target_y":0,"obs_x":0.1,"obs_y":0}]'
    with pytest.raises(ValueError, match="every row or in none"):
        parse_json(rows, "bad.json")


def test_the_command_line_refusals(tmp_path, capsys):
    """--force-sigma on a log without force columns, with the quadrature filter or learned
    noise, a bad σ_F, and --gripper-stiffness alone: exit 2, a
    message naming the way out, before any filter runs."""
    path = write_log(tmp_path / "f.csv", _log())
    bare = write_log(tmp_path / "bare.csv", _log()._replace(forces=None))
    base = ["identify", str(path), "--no-plot", "--no-cache"]
    for argv, msg in (
        (["identify", str(bare), "--no-plot", "--force-sigma", "0.5"], "no force columns"),
        ([*base, "--force-sigma", "0.5", "--filter", "quadrature"], "grid filter do"),
        ([*base, "--force-sigma", "0.5", "--noise", "learned"], "learned noise"),
        ([*base, "--force-sigma", "-1"], "positive"),
        ([*base, "--gripper-stiffness", "300"], "needs --force-sigma"),
    ):
        assert main(argv) == 2, argv
        assert msg in capsys.readouterr().err, argv


def test_identify_with_force_end_to_end(tmp_path, capsys):
    """``mechppl identify --force-sigma 0.5`` on a prismatic log (k_g 300 N/m): the bank
    observes the force (the report's filter line says so) and ranks the prismatic first;
    the grid filter takes it too. Extended tier (compiles a bank and a grid)."""
    path = write_log(tmp_path / "f.csv", _log(8, 1, k=300.0))
    common = ["--no-plot", "--no-cache", "--check-top", "0", "--force-sigma", "0.5"]
    argv = ["identify", str(path), "--types", "prismatic,revolute,free", "--particles", "2000"]
    argv += ["--replicates", "2", "--gripper-stiffness", "300", "--sigma-trans", "0.02"]
    assert main([*argv, *common]) == 0
    out = capsys.readouterr().out
    assert "force sigma_F = 0.5 N (gripper 300 N/m, cap 20 N)" in out
    assert out.index("prismatic") < out.index("revolute")
    grid = ["identify", str(path), "--filter", "grid", "--gripper-stiffness", "300"]
    assert main([*grid, *common]) == 0
    assert "grid filter over" in capsys.readouterr().out


def test_simulate_records_the_physics_force(tmp_path, capsys):
    """``mechppl simulate --world physics --force-sigma 0.5 --log``: a log with force
    columns within 2 N of the capped spring at the true handle (σ_F 0.5 N; the world's
    observations are noise-free here), the command line in its header; refused without
    --world physics."""
    path = tmp_path / "s.csv"
    argv = ["simulate", "table-3.2/prismatic", "--targets=0.1,0.05;0.12,-0.1;0.01,0.005"]
    assert main([*argv, "--world", "physics", "--force-sigma", "0.5", "--log", str(path)]) == 0
    log = read_log(path)
    assert log.forces.shape == (3, 2)
    u = np.array([math.cos(PHI), math.sin(PHI)])
    h = (log.targets @ u)[:, None] * u  # the ideal drawer's rest: the projection
    d = log.targets - h
    L = np.linalg.norm(d, axis=-1, keepdims=True)
    want = np.minimum(2000.0 * L, 20.0) * d / L
    assert np.abs(log.forces - want).max() < 2.0
    assert "--force-sigma 0.5" in path.read_text().splitlines()[0]
    capsys.readouterr()
    assert main([*argv, "--force-sigma", "0.5", "--log", str(tmp_path / "k.csv")]) == 2
    assert "--world physics" in capsys.readouterr().err
