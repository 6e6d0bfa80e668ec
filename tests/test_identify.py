"""``mechppl identify LOG`` and ``mechppl simulate --log`` (issue #12 item 4).

The default suite runs one small real identification (a simulated door, a two-type bank
of 100 particles, 2 replicates, the model check of the leading type) and refuses bad input
(Hypothesis-fuzzed logs) with exit code 2 and one line before any work. Slow: the chunked
runner against ``ParticleBank.run_replicates`` and the scanned model check against
``filter_predictive_check`` (one-type bank), and the six-type and exact-filter round trips.
"""

import contextlib
import io
import json
import os
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mechppl.cli import main
from mechppl.identify import identify, make_filter, run_log, sampled_check
from mechppl.inference import ParticleBank
from mechppl.logs import COLUMNS, RobotLog, parse_csv, read_log

SMALL = ["--types", "free,revolute", "--particles", "100", "--replicates", "2"]
TARGETS = "0.12,0;0.06,0;0.12,0;0.12,-0.12;0.06,-0.06;0.12,-0.12;0,-0.12;0,-0.06"


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def door(tmp_path_factory):
    """A simulated Table 3.3 door's log, identified once through the CLI."""
    d = tmp_path_factory.mktemp("identify")
    log = d / "door.csv"
    rc, out, err = _run(
        [
            "simulate",
            "table-3.3/revolute-1",
            "--targets",
            TARGETS,
            "--noise",
            "thesis-ch5",
            "--log",
            str(log),
        ]
    )
    assert rc == 0, err
    rc, out, err = _run(
        [
            "identify",
            str(log),
            *SMALL,
            "--check-top",
            "1",
            "--seed",
            "1",
            "--json",
            str(d / "r.json"),
            "--plot",
            str(d / "r.png"),
        ]
    )
    assert rc == 0, err
    return {"dir": d, "log": log, "out": out, "json": json.loads((d / "r.json").read_text())}


def test_simulate_log_is_the_simulation(door):
    log = read_log(door["log"])
    assert log.n_steps == 8 and log.times is None
    assert door["log"].read_text().startswith("# mechppl simulate table-3.3/revolute-1")
    from mechppl.models import World, get_instance, get_noise

    world = World(get_instance("table-3.3/revolute-1"), noise=get_noise("thesis-ch5").world)
    run = world.run(jax.random.PRNGKey(0), log.targets)  # simulate's default seed 0
    assert np.array_equal(log.observations, np.asarray(run.observations, dtype=float))


def test_identify_finds_the_door(door):
    r = door["json"]
    assert r["best"] == "revolute" and r["types"] == ["free", "revolute"]
    p = r["posterior"]["revolute"]
    assert p["p"] > 0.95 and p["lo"] <= p["p"] + 1e-6 and p["hi"] >= p["p"] - 1e-6
    assert sum(v["p"] for v in r["posterior"].values()) == pytest.approx(1.0, abs=1e-5)
    assert r["filter"] == {**r["filter"], "kind": "particle", "replicates": 2, "seed": 1}
    assert list(r["checks"]) == ["revolute"] and r["checks"]["revolute"]["dof"] == 16
    assert r["explained"] and r["n_unexplained"] == 0
    assert r["verdict"].startswith("identified: revolute")
    est = r["estimates"][0]
    assert est["type"] == "revolute" and set(est["map"]["theta"]) == {"r", "alpha0"}
    assert set(est["summary"]) == {"r", "alpha0"}
    assert "identified: revolute" in door["out"] and "wrote" in door["out"]
    assert (door["dir"] / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_identify_json_to_stdout_and_quiet(door):
    rc, out, err = _run(
        ["identify", str(door["log"]), *SMALL, "--check-top", "0", "--json", "--no-plot"]
    )
    assert rc == 0 and json.loads(out)["best"] == "revolute" and json.loads(out)["checks"] == {}
    rc, out, _ = _run(
        ["identify", str(door["log"]), *SMALL, "--check-top", "0", "--quiet", "--no-plot"]
    )
    assert rc == 0 and out.count("\n") == 1 and out.startswith("identified: revolute")


def test_no_hypothesis_explains_a_log_far_from_every_type(door):
    """Pushes after the first land 1 m away: no type reaches there; the verdict says so."""
    log = read_log(door["log"])
    ob = log.observations.copy()
    ob[1:] = 1.0
    filt = make_filter("particle", types=("free", "revolute"), n_particles=100)
    with pytest.warns(UserWarning, match="no hypothesis explains"):
        ident = identify(
            RobotLog(log.targets, ob, None, "far.csv"), filt, replicates=2, check_top=0
        )
    assert not ident.explained and ident.n_unexplained == 7
    assert ident.verdict.startswith("no hypothesis explains the log: no hypothesis explains")


@pytest.fixture(scope="module")
def tiny():
    """A one-type bank (free body: random transitions, cheap to compile) and a log."""
    bank = ParticleBank(types=("free",), n_particles=16)
    rng = np.random.default_rng(3)
    tg = rng.uniform(-0.12, 0.12, (5, 2))
    ob = tg + rng.normal(0, 0.03, (5, 2))
    return bank, tg, ob


@pytest.mark.slow  # a one-type bank's compiles (the door test covers both paths)
def test_run_log_is_run_replicates_in_any_chunking(tiny):
    bank, tg, ob = tiny
    key = jax.random.PRNGKey(7)
    states, trace = bank.run_replicates(key, tg, ob, 3)
    for chunk in (2,):  # three chunks, the last padded and masked
        run = run_log(bank, key, tg, ob, 3, chunk=chunk)
        for a, b in zip(
            jax.tree_util.tree_leaves(run.states), jax.tree_util.tree_leaves(states), strict=True
        ):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
        assert run.posterior.shape == (3, 6, 1)


@pytest.mark.slow  # a one-type bank's compiles (the door test covers both paths)
def test_sampled_check_is_filter_predictive_check(tiny):
    from mechppl.analysis.model_quality import filter_predictive_check

    bank, tg, ob = tiny
    key = jax.random.PRNGKey(11)
    ref = filter_predictive_check(lambda t: bank, ["free"], key, tg, ob, num_samples=32)["free"]
    got = sampled_check(bank, key, tg, ob, num_samples=32, chunk=2)  # the same key use
    np.testing.assert_allclose(got.residuals, ref.residuals, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(got.pit, ref.pit, atol=1e-9)
    assert got.dof == ref.dof == 10
    assert got.chi2 == pytest.approx(ref.chi2, rel=1e-4)
    assert got.log_score == pytest.approx(ref.log_score, rel=1e-5, abs=1e-4)


# --- refused input -----------------------------------------------------------------------

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    root = tmp_path_factory.mktemp("identify_bad")
    (root / "adir").mkdir()
    good = "target_x,target_y,obs_x,obs_y\n0.12,0,0.05,-0.04\n0.0,0.12,0.01,0.03\n"
    (root / "good.csv").write_text(good)
    (root / "afile").write_text("x")
    cwd = os.getcwd()
    os.chdir(root)
    mp = pytest.MonkeyPatch()

    def boom(*a, **k):
        raise AssertionError("work started before the input was checked")

    import mechppl.identify
    import mechppl.models.world

    mp.setattr(mechppl.identify, "identify", boom)
    mp.setattr(mechppl.models.world.World, "run", boom)
    yield root
    mp.undo()
    os.chdir(cwd)


def _snapshot(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _refused(argv, root, *needles):
    before = _snapshot(root)
    rc, out, err = _run(argv)
    assert rc == 2, (argv, err)
    assert err.startswith("mechppl: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err
    assert _snapshot(root) == before


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["identify", "nope.csv"], ["no such file"]),
        (["identify", "adir"], ["unknown format"]),
        (["identify", "afile"], ["unknown format"]),
        (["identify", "good.csv", "--filter", "grid", "--particles", "100"], ["--particles"]),
        (["identify", "good.csv", "--replicates", "1"], ["--replicates"]),
        (["identify", "good.csv", "--hypotheses", "table-3.2"], ["--hypotheses needs"]),
        (["identify", "good.csv", "--types", "free,nope"], ["--types", "unknown mechanism"]),
        (["identify", "good.csv", "--types", "free,,fixed"], ["empty name"]),
        (["identify", "good.csv", "--types", "free,free"], ["twice"]),
        (["identify", "good.csv", "--filter", "quadrature", "--types", "latch-1"], ["latch-1"]),
        (["identify", "good.csv", "--plot", "x.txt"], ["--plot"]),
        (["identify", "good.csv", "--json", "adir"], ["--json"]),
        (["identify", "good.csv", "--json", "o.png", "--plot", "o.png"], ["same file"]),
        (["identify", "good.csv", "--sigma-obs", "0"], ["--sigma-obs"]),
        (["identify", "good.csv", "--check-top", "7"], ["--check-top"]),
        (["identify"], []),
        (["simulate", "table-3.2/free", "--targets", "0.1,0", "--log", "x.txt"], ["--log"]),
        (["simulate", "table-3.2/free", "--targets", "0.1,0", "--log", "adir"], ["--log"]),
        (
            [
                "simulate",
                "table-3.2/free",
                "--targets",
                "0.1,0",
                "--log",
                "a.csv",
                "--json",
                "a.csv",
            ],
            ["same file"],
        ),
    ],
)
def test_bad_identify_input_refused(sandbox, argv, needles):
    _refused(argv, sandbox, *needles)


CELL = st.one_of(
    st.sampled_from(["", "abc", "nan", "inf", "-inf", "1e999", "0.5", "-0.2", "0x1", '"']),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=5),
)


@SETTINGS
@given(
    row=st.integers(0, 2),
    col=st.integers(0, 4),
    cell=CELL,
    fmt=st.sampled_from(["csv", "json"]),
    header=st.sampled_from([list(COLUMNS), [*COLUMNS, "t"], ["target_x", "obs_x", "obs_y"]]),
)
def test_fuzz_bad_logs_refused_before_any_work(sandbox, row, col, cell, fmt, header):
    rows = [
        ["0.12", "0", "0.05", "-0.04", "0"],
        ["0", "0.12", "0.01", "0.03", "1"],
        ["-0.12", "0", "-0.05", "0.01", "2"],
    ]
    rows = [r[: len(header)] for r in rows]
    if col < len(header):
        rows[row][col] = cell
    text = ",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n"
    try:
        parse_csv(text)
    except ValueError:
        pass
    else:
        assume(False)  # a valid log: not a refusal to test
    path = sandbox / f"fuzz.{fmt}"
    if fmt == "json":

        def val(v):
            try:
                return json.loads(v)
            except ValueError:
                return v

        text = json.dumps([dict(zip(header, map(val, r), strict=True)) for r in rows])
    path.write_text(text)
    try:
        _refused(["identify", path.name, "--no-plot"], sandbox, path.name)
    finally:
        path.unlink()


# --- slow: the six-type bank ------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    "instance",
    # not table-3.3/latch-2-1: 500 particles x 4 replicates on eval24 (seed 2) give it to
    # latch-1 (docs/logs.md)
    ["table-3.3/revolute-1", "table-3.3/prismatic-2", "table-3.3/fixed"],
)
def test_round_trip_six_types(tmp_path, instance):
    """simulate a known mechanism -> identify it with the default six-type bank -> the
    true type wins (500 particles per type, 4 replicates, the 24 actuation targets)."""
    log = tmp_path / "log.json"
    from mechppl.models import get_instance

    rc, _, err = _run(
        [
            "simulate",
            instance,
            "--targets",
            "eval24",
            "--noise",
            "thesis-ch5",
            "--seed",
            "2",
            "--log",
            str(log),
        ]
    )
    assert rc == 0, err
    rc, out, err = _run(
        [
            "identify",
            str(log),
            "--particles",
            "500",
            "--replicates",
            "4",
            "--check-top",
            "1",
            "--json",
            "--no-plot",
        ]
    )
    assert rc == 0, err
    r = json.loads(out)
    true_type = get_instance(instance).kind.name
    assert r["types"] == ["free", "fixed", "revolute", "prismatic", "latch-1", "latch-2"]
    assert r["best"] == true_type and r["posterior"][true_type]["p"] > 0.9, r["posterior"]


@pytest.mark.slow
@pytest.mark.parametrize("filt", ["grid", "quadrature"])
def test_round_trip_exact_filters(tmp_path, filt):
    log = tmp_path / "log.csv"
    rc, _, err = _run(
        [
            "simulate",
            "table-3.3/prismatic-2",
            "--targets",
            "eval24",
            "--noise",
            "thesis-ch3",
            "--log",
            str(log),
        ]
    )
    assert rc == 0, err
    rc, out, err = _run(["identify", str(log), "--filter", filt, "--json", "--no-plot"])
    assert rc == 0, err
    r = json.loads(out)
    assert r["best"] == "prismatic" and r["posterior"]["prismatic"]["p"] > 0.95  # quad: 0.988
    p = r["posterior"]["prismatic"]
    assert p["lo"] == p["p"] == p["hi"] and p["log_evidence_se"] == 0  # exact
