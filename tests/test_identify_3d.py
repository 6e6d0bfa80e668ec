"""``identify`` and ``mechppl simulate``/``identify`` on 3-D logs (issue #23 item 7;
docs/logs.md "3-D logs"). One small bank (fixed-3d and prismatic-3d, 200 particles per
type, 2 replicates) is compiled once and shared by the Python and the command-line runs."""

import json

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from mechppl.app.identify import (
    ORIENTATION_NOTE,
    format_report,
    identify,
    identify_figure,
    make_filter,
    to_json,
)
from mechppl.cli import main
from mechppl.logs import RobotLog, read_log, write_log
from mechppl.metric import noise_free_handles
from mechppl.models.instances_3d import get_spatial_instance, lift

SIGMA = (0.02, 0.01)  # the filter's (σ_trans, σ_obs) [m]
TYPES = ("fixed-3d", "prismatic-3d")
TYPES_Q = ("free-3d", "fixed-3d", "prismatic-3d")  # the quadrature filter's 3-D types
N_PARTICLES = 200
DRAWER = np.array([0.8, 0.6, 0.0])  # 3d/drawer's direction


@pytest.fixture(scope="module")
def drawer_log():
    """10 pushes on 3d/drawer, noise-free path + N(0, 1 cm²) observation noise (seed 5),
    with orientations: a turn of 0–20° about z, as (w, x, y, z)."""
    rng = np.random.default_rng(5)
    tg = np.round(rng.uniform(-0.12, 0.12, (10, 3)), 3)
    path = noise_free_handles(get_spatial_instance("3d/drawer"), tg)
    ob = path + rng.normal(0.0, 0.01, path.shape)
    half = np.radians(np.linspace(0, 20, 10)) / 2
    q = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=1)
    return RobotLog(tg, ob, None, "drawer3d", q)


@pytest.fixture(scope="module")
def ident(drawer_log):
    filt = make_filter(types=TYPES, n_particles=N_PARTICLES, noise=SIGMA, proposal="adapted", dim=3)
    return identify(drawer_log, filt, seed=0, replicates=2, check_top=0)  # (no check: time)


def test_identify_names_the_drawer_and_its_axis(ident, drawer_log):
    assert ident.types == TYPES
    post = dict(zip(ident.types, ident.posterior, strict=True))
    assert post["prismatic-3d"] > 0.999, post
    # the fixed body's evidence is closed-form: every observation N(0, σ_obs² I₃) (the bank
    # carries the exact increment, docs/spatial.md); an independent SciPy sum
    exact = sum(
        multivariate_normal(np.zeros(3), SIGMA[1] ** 2 * np.eye(3)).logpdf(o)
        for o in drawer_log.observations
    )
    k = ident.types.index("fixed-3d")
    assert abs(ident.log_evidence[k] - exact) < 1e-3 * abs(exact), (ident.log_evidence[k], exact)
    # both types by the exact quadrature route in place of the bank's (docs/spatial.md,
    # "revolute-3d refined"); prismatic-3d against the NumPy oracle's own S² lattice sum
    from numpy_spatial_evidence import prismatic_log_evidence

    assert {r.type for r in ident.refined} == set(TYPES) and ident.log_evidence_se.max() == 0
    ref = prismatic_log_evidence(drawer_log.targets, drawer_log.observations, *SIGMA, 2**17)
    assert ident.log_evidence[ident.types.index("prismatic-3d")] == pytest.approx(ref, abs=1e-3)
    est = ident.estimates[0]
    assert est.type == "prismatic-3d" and est.predicted.shape == (10, 3)
    axis = np.array([est.summary[f"axis_{c}"]["mean"] for c in "xyz"])
    angle = np.degrees(np.arccos(min(1.0, abs(axis @ DRAWER) / np.linalg.norm(axis))))
    spread = est.summary["spread_deg"]["mean"]  # the posterior's RMS angle [deg]
    assert angle < 4 * spread, (axis, angle, spread)  # the axis as a vector, up to sign
    assert est.summary["tilt_deg"]["unit"] == "deg"


def test_the_report_and_json_say_3d_and_that_orientations_are_not_used(ident, tmp_path):
    text = format_report(ident)
    note = ORIENTATION_NOTE.format(n=10)
    assert text.splitlines()[0] == "log: drawer3d, 10 pushes, 3-D"
    assert text.count(note) == 1 and "not used" in note
    out = to_json(ident)
    assert out["log"]["dim"] == 3 and out["log"]["orientation"] == note
    json.dumps(out)
    fig = identify_figure(ident)  # the top view: draws without a planar locus
    assert "top view" in fig.axes[0].get_title()


def test_the_dimensions_are_checked(drawer_log):
    with pytest.raises(ValueError, match="grid filter works in the plane.*--filter particle"):
        make_filter("grid", dim=3)
    assert make_filter("quadrature", dim=3).hypothesis_names == TYPES_Q
    with pytest.raises(ValueError, match="covers free-3d, fixed-3d, prismatic-3d only; got rev"):
        make_filter("quadrature", dim=3, types=("revolute-3d", "fixed-3d"))
    planar = make_filter(types=("fixed", "prismatic"), n_particles=10)
    with pytest.raises(ValueError, match="drawer3d is a 3-D log but the filter .* is 2-D; use 3-D"):
        identify(drawer_log, planar, replicates=2)
    flat = RobotLog(drawer_log.targets[:, :2], drawer_log.observations[:, :2], None, "flat")
    spatial = make_filter(types=TYPES, n_particles=10, dim=3)
    with pytest.raises(ValueError, match="flat is a 2-D log but the filter .* is 3-D"):
        identify(flat, spatial, replicates=2)


def test_the_command_line_identifies_a_3d_log_with_orientations(drawer_log, tmp_path, capsys):
    path = write_log(tmp_path / "d.csv", drawer_log)
    argv = ["identify", str(path), "--types", ",".join(TYPES), "--particles", str(N_PARTICLES)]
    argv += ["--replicates", "2", "--check-top", "0", "--no-plot"]
    argv += ["--sigma-trans", str(SIGMA[0]), "--sigma-obs", str(SIGMA[1])]
    assert main([*argv, "--json", str(tmp_path / "o.json")]) == 0
    out = capsys.readouterr().out
    assert ORIENTATION_NOTE.format(n=10) in out and "prismatic-3d" in out
    saved = json.loads((tmp_path / "o.json").read_text())
    assert saved["log"]["dim"] == 3 and saved["best"] == "prismatic-3d"
    # the grid filter on a 3-D log: refused before any work, one line
    assert main(["identify", str(path), "--filter", "grid", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "--filter grid works in the plane" in err and "3-D log" in err
    # planar types on a 3-D log
    assert main(["identify", str(path), "--types", "fixed,prismatic", "--no-plot"]) == 2
    assert "is a 3-D log but the filter" in capsys.readouterr().err


def test_the_quadrature_filter_identifies_a_3d_log(drawer_log, tmp_path, monkeypatch):
    """``mechppl identify --filter quadrature`` on a 3-D log: the exact filter over the
    three 3-D types it covers, on 2¹⁴ sphere cells (the default 2¹⁶ agrees to 1e-5 nats
    on the drawer, docs/spatial.md), against a SciPy sum (the fixed body) and the NumPy
    oracle's lattice sum (prismatic-3d)."""
    from numpy_spatial_evidence import prismatic_log_evidence

    from mechppl.inference import quadrature

    monkeypatch.setattr(quadrature, "SPHERE_CELLS", 2**14)
    path = write_log(tmp_path / "d.csv", drawer_log)
    argv = ["identify", str(path), "--filter", "quadrature", "--no-plot", "--check-top", "1"]
    argv += ["--sigma-trans", str(SIGMA[0]), "--sigma-obs", str(SIGMA[1])]
    assert main([*argv, "--json", str(tmp_path / "q.json")]) == 0
    q = json.loads((tmp_path / "q.json").read_text())
    assert q["log"]["dim"] == 3 and q["best"] == "prismatic-3d", q["best"]
    lz = q["posterior"]
    assert q["types"] == list(TYPES_Q) and all(r["log_evidence_se"] == 0 for r in lz.values())
    exact = sum(
        multivariate_normal(np.zeros(3), SIGMA[1] ** 2 * np.eye(3)).logpdf(o)
        for o in drawer_log.observations
    )
    assert abs(lz["fixed-3d"]["log_evidence"] - exact) < 1e-4 * abs(exact)
    # the oracle's own lattice sum over S² (2¹⁷ points); 2¹⁴ cells: measured 4e-8 nats off
    ref = prismatic_log_evidence(drawer_log.targets, drawer_log.observations, *SIGMA, 2**17)
    assert lz["prismatic-3d"]["log_evidence"] == pytest.approx(ref, abs=1e-3)
    assert q["checks"]["prismatic-3d"]["reading"] == "fits", q["checks"]


def test_the_lift_is_the_planar_mechanism_in_the_plane_z_0():
    """simulate --dim 3: each thesis type in the horizontal plane moves as the planar one
    (docs/spatial.md's special case), 1e-6 m on 8 pushes, z = 0. The latches' θ is the
    chart (0, 0) before the planar θ, whose motion tests/models/test_spatial_latch.py
    holds to the planar latch's bit for bit (their flows compile for 10 s: not again here)."""
    from mechppl.models import get_instance

    rng = np.random.default_rng(1)
    tg = rng.uniform(-0.12, 0.12, (8, 2))
    tg3 = np.pad(tg, ((0, 0), (0, 1)))
    for name in ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2"):
        m = get_instance(f"table-3.2/{name}")
        lifted = lift(m)
        assert lifted.kind.name == f"{name}-3d"
        if name.startswith("latch"):
            assert tuple(lifted.theta) == (0.0, 0.0, *map(float, m.theta))
            continue
        h2, h3 = noise_free_handles(m, tg), noise_free_handles(lifted, tg3)
        assert np.max(np.abs(h3[:, :2] - h2)) < 1e-6 and np.max(np.abs(h3[:, 2])) < 1e-6, name
    with pytest.raises(ValueError, match="already a 3-D type"):
        lift(lifted)


def test_simulate_writes_a_3d_log_that_identify_reads(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    targets = "--targets=0.1,0.05,0;0.12,0.08,0.02;-0.05,-0.03,0"
    argv = ["simulate", "3d/drawer", targets, "--noise", "thesis-ch5", "--seed", "2"]
    assert main([*argv, "--log", "d.json", "--json", "s.json"]) == 0
    out = capsys.readouterr().out
    assert "target z" in out and "prismatic-3d" in out
    log, sim = read_log("d.json"), json.loads(open("s.json").read())
    assert log.dim == 3 and sim["dim"] == 3 and sim["type"] == "prismatic-3d"
    np.testing.assert_array_equal(log.observations, sim["positions"])
    # a planar instance lifted with --dim 3; its provenance line says so
    assert (
        main(
            ["simulate", "table-3.2/prismatic", "--dim", "3", "--targets", "eval24"]
            + ["--log", "p.csv"]
        )
        == 0
    )
    assert "(lifted to 3-D)" in capsys.readouterr().out
    assert "--dim 3" in open("p.csv").readline() and read_log("p.csv").dim == 3
    for bad, needle in [
        (["3d/lid", "--dim", "2", "--targets", "eval24"], "is a 3-D instance"),
        (["3d/lid", "--targets", "eval24", "--plot", "a.png"], "the figure is planar"),
        (["3d/lidd", "--targets", "eval24"], "did you mean '3d/lid'"),
        (["3d/lid", "--targets", "0.1,0"], "three numbers"),
    ]:
        assert main(["simulate", *bad]) == 2
        assert needle in capsys.readouterr().err


def test_identify_refines_revolute_3d_on_a_lid(tmp_path):
    """On a 3-D log a bank's revolute-3d evidence and estimate come from the importance
    sampler (``refine=True``, the default): the report says so with the bank's own number,
    the JSON carries it, the estimate's axis is the lid's (+x, within 3°) and its radius
    within 2 cm; ``refine=False`` keeps the bank's, flagged. 16 pushes, σ 1 cm."""
    rng = np.random.default_rng(3)
    tg = np.round(rng.uniform(-0.15, 0.15, (16, 3)), 3)
    ob = noise_free_handles(get_spatial_instance("3d/lid"), tg) + rng.normal(0, 0.01, (16, 3))
    log = RobotLog(tg, ob, None, "lid3d")
    filt = make_filter(
        types=("revolute-3d",), n_particles=500, noise=(0.01, 0.01), dim=3, proposal="adapted"
    )
    plain = identify(log, filt, seed=0, replicates=2, check_top=0, refine=False)
    ref = identify(log, filt, seed=0, replicates=2, check_top=0)
    assert plain.refined == () and ref.refined[0].type == "revolute-3d"
    r = ref.refined[0]
    assert r.bank_log_z == pytest.approx(plain.log_evidence[0])
    assert ref.log_evidence[0] == pytest.approx(r.refined.log_z) and not ref.unreliable[0]
    assert ref.log_evidence[0] > plain.log_evidence[0]  # the bank's prior draws: low
    text = format_report(ref)
    assert "revolute-3d's log Z by importance sampling" in text and "in place of the bank" in text
    out = to_json(ref)["refined"]["revolute-3d"]
    assert out["pareto_k"] < 0.7 and out["bank_log_evidence"] == pytest.approx(r.bank_log_z)
    s = ref.estimates[0].summary
    axis = np.array([s[f"axis_{c}"]["mean"] for c in "xyz"])
    assert np.degrees(np.arccos(abs(axis[0]) / np.linalg.norm(axis))) < 3.0, axis
    assert abs(s["r"]["mean"] - 0.2) < 0.02, s["r"]
    # the command line's --no-refine: the bank's number (the same filter and seed), no note
    argv = ["identify", str(write_log(tmp_path / "lid.csv", log)), "--types", "revolute-3d"]
    argv += ["--particles", "500", "--replicates", "2", "--check-top", "0", "--no-plot"]
    argv += ["--sigma-trans", "0.01", "--sigma-obs", "0.01", "--json", str(tmp_path / "o.json")]
    assert main([*argv, "--no-refine"]) == 0
    cli = json.loads((tmp_path / "o.json").read_text())
    assert cli["refined"] == {}
    lz = cli["posterior"]["revolute-3d"]["log_evidence"]
    assert lz == pytest.approx(plain.log_evidence[0], rel=1e-6)
