"""The `mechppl` command line: output, files, and one-line errors with exit code 2.

Only `simulate` runs for real here (tiny); `demo` and `study` are checked up to the call of
their work (``run_demo`` / ``run_study`` replaced by a recorder) — tests/studies/ runs them.
"""

import argparse
import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mechppl
from mechppl import cli
from mechppl.cli import build_parser, main
from mechppl.models import INSTANCES
from mechppl.models.instances import describe_instance, format_number, format_value

LATCH2 = ["simulate", "table-3.2/latch-2", "--targets", "0.12,-0.12;0.12,0.12;-0.12,0.12"]


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err.strip()


def _assert_user_error(rc, err, *needles):
    assert rc == 2
    assert err.startswith("mechppl: error: ") and "\n" not in err and "Traceback" not in err
    for n in needles:
        assert n in err, err


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if any command gets past its checks to the computation."""
    import mechppl.models.world
    import mechppl.studies.demo
    import mechppl.studies.thesis

    def boom(*a, **k):
        raise AssertionError("work started before the input was checked")

    monkeypatch.setattr(mechppl.models.world.World, "run", boom)
    monkeypatch.setattr(mechppl.studies.demo, "run_demo", boom)
    monkeypatch.setattr(mechppl.studies.thesis, "run_study", boom)


@pytest.fixture
def recorder(monkeypatch):
    """Replace run_demo / run_study by a recorder of their keyword arguments."""
    import mechppl.studies.demo
    import mechppl.studies.thesis

    calls = []
    monkeypatch.setattr(mechppl.studies.demo, "run_demo", lambda **kw: calls.append(("demo", kw)))
    monkeypatch.setattr(
        mechppl.studies.thesis, "run_study", lambda name, **kw: calls.append((name, kw))
    )
    return calls


# --- simulate, for real -----------------------------------------------------------------


def test_simulate_prints_writes_json_and_plot(tmp_path, capsys):
    js, png = tmp_path / "o.json", tmp_path / "new" / "sub" / "o.png"  # folders created
    rc, out, _ = _run([*LATCH2, "--json", str(js), "--plot", str(png)], capsys)
    assert rc == 0
    assert "0.1200" in out and "-0.1000" in out
    assert out.count("table-3.2/latch-2") == 1 and "axis_point=(-0.1, -0.1)" in out
    data = json.loads(js.read_text())
    pos = np.array(data["positions"])
    assert pos.shape == (3, 2)
    # thesis Table 3.2 Latch 2: out of the catch, up, into the wall; noise-free by default
    np.testing.assert_allclose(pos, [[0.12, -0.10], [0.12, 0.0], [0.02, 0.0]], atol=5e-3)
    assert png.stat().st_size > 10_000
    # atomic writes leave no temporary files beside the outputs
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["o.json", "o.png"]


def test_simulate_eval24_with_noise(tmp_path):
    js = tmp_path / "o.json"
    assert (
        main(
            [
                "simulate",
                "table-3.3/free",
                "--targets",
                "eval24",
                "--noise",
                "thesis-ch3",
                "--seed",
                "3",
                "--json",
                str(js),
            ]
        )
        == 0
    )
    data = json.loads(js.read_text())
    pos, true = np.array(data["positions"]), np.array(data["true_handles"])
    assert pos.shape == (24, 2)
    assert 0.003 < np.std(pos - true) < 0.02  # observation noise 0.01 m


# --- one-line errors, exit 2, before any work ---------------------------------------------


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "table-3.2/latch-3", "--targets", "0.1,0"], "unknown instance"),
        (["simulate", "table-3.2/free", "--targets", "0.3,0"], "outside the workspace"),
        (["simulate", "table-3.2/free", "--targets", "0.1;0"], "malformed target"),
        (["simulate", "table-3.2/free", "--targets", "nan,0"], "malformed target"),
        (["simulate", "table-3.2/free", "--targets", "0,0", "--noise", "x"], "unknown noise"),
        (["simulate", "table-3.2/free", "--targets", "0,0", "--seed", "a"], "--seed"),
        (["simulate", "table-3.2/free", "--targets", ";".join(["0,0"] * 1001)], "at most 1000"),
        (["simulate", "table-3.2/free"], "--targets"),
        (["demo", "--instance", "table-3.3/door"], "unknown instance"),
        (["demo", "--filter", "kalman"], "invalid choice"),
        (["study", "thesis-9.9"], "invalid choice"),
        (["frobnicate"], "invalid choice"),
        ([], "no command given"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, no_work):
    rc, _, err = _run(argv, capsys)
    _assert_user_error(rc, err, message)


SIM = ["simulate", "table-3.2/free", "--targets", "0.1,0"]


@pytest.mark.parametrize(
    "argv, option",
    [
        ([*SIM, "--json", "/proc/x.json"], "--json"),
        ([*SIM, "--json", "afile/sub.json"], "--json"),
        ([*SIM, "--json", "adir"], "--json"),
        ([*SIM, "--plot", "/proc/x.png"], "--plot"),
        ([*SIM, "--plot", "x.pgf"], "--plot"),  # needs LaTeX: refused up front
        ([*SIM, "--plot", "noext"], "--plot"),
        ([*SIM, "--json", "out.json", "--plot", "afile/x.png"], "--plot"),
        ([*SIM, "--json", "same.png", "--plot", "./same.png"], "same file"),
        ([*SIM, "--json", "a" * 300 + ".json"], "--json"),  # name too long
        ([*SIM, "--json", "loop"], "symbolic links"),
        ([*SIM, "--plot", "loop/x.png"], "symbolic links"),
        (["study", "thesis-3.6", "--out", "loop/x"], "symbolic links"),
        ([*SIM, "--json", ""], "empty path"),
        (["study", "thesis-3.6", "--out", ""], "empty path"),
        (["demo", "--out", "afile/sub.png"], "--out"),
        (["demo", "--out", "adir"], "--out"),
        (["demo", "--out", "/proc/x.png"], "--out"),
        (["study", "thesis-3.5", "--out", "/proc/x"], "--out"),
        (["study", "thesis-3.5", "--out", "afile"], "--out"),
        (["study", "thesis-3.5", "--out", "afile/sub"], "--out"),
        (["study", "thesis-3.6", "--out", "old"], "results.nc"),  # old/results.nc is a folder
    ],
)
def test_bad_output_path_refused_before_work_and_nothing_written(
    argv, option, tmp_path, monkeypatch, capsys, no_work
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    (tmp_path / "old" / "results.nc").mkdir(parents=True)
    (tmp_path / "loop").symlink_to("loop")
    before = sorted(map(str, tmp_path.rglob("*")))
    rc, _, err = _run(argv, capsys)
    _assert_user_error(rc, err, option)
    assert sorted(map(str, tmp_path.rglob("*"))) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_unwritable_folder_refused(tmp_path, capsys, no_work):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc, _, err = _run([*SIM, "--json", str(ro / "a" / "b.json")], capsys)
        _assert_user_error(rc, err, "--json", "not writable")
    finally:
        ro.chmod(0o700)


def test_missing_parent_folder_rule(tmp_path, capsys, no_work):
    """mechppl.io's rule: a missing folder is fine when its nearest existing ancestor is a
    writable folder (created at write time), refused when that ancestor is a file."""
    assert cli._check_file(str(tmp_path / "x" / "y" / "a.json"), "--json")
    assert not (tmp_path / "x").exists()  # checking creates nothing
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        cli._check_file(str(tmp_path / "f" / "y" / "a.json"), "--json")


@pytest.mark.parametrize("cmd", [SIM, ["demo"], ["study", "thesis-3.6"]])
@pytest.mark.parametrize(
    "seed", ["-1", "4294967296", "18446744073709551616", "1.5", "0x10", "", "1e3"]
)
def test_seed_bounds_everywhere(cmd, seed, capsys, no_work):
    rc, _, err = _run([*cmd, "--seed", seed], capsys)
    _assert_user_error(rc, err, "--seed", "4294967295")


def test_seed_and_count_bounds_accepted():
    p = build_parser()
    assert p.parse_args([*SIM, "--seed", str(2**32 - 1)]).seed == 2**32 - 1
    a = p.parse_args(
        ["study", "thesis-3.6", "--steps", "100", "--trials", "100", "--k", "1000", "--seed", "0"]
    )
    assert (a.steps, a.trials, a.k, a.seed) == (100, 100, 1000, 0)
    assert p.parse_args(["demo", "--steps", "1"]).steps == 1


@pytest.mark.parametrize(
    "argv, option",
    [
        (["demo", "--steps", "0"], "--steps"),
        (["demo", "--steps", "100000000"], "--steps"),
        (["study", "thesis-3.6", "--steps", "1000000000"], "--steps"),
        (["study", "thesis-3.6", "--trials", "101"], "--trials"),
        (["study", "thesis-3.6", "--trials", "0"], "--trials"),
        (["study", "thesis-3.6", "--k", "1001"], "--k"),
        (["study", "thesis-3.6", "--k", "ten"], "--k"),
    ],
)
def test_count_bounds(argv, option, capsys, no_work):
    rc, _, err = _run(argv, capsys)
    _assert_user_error(rc, err, option)


def test_particle_demo_refuses_the_physics_world(capsys, no_work):
    rc, _, err = _run(["demo", "--filter", "particle", "--world", "physics"], capsys)
    _assert_user_error(rc, err, "--world physics", "--filter grid")


def test_demo_and_study_get_their_options(tmp_path, recorder):
    out = str(tmp_path / "d.png")
    assert main(["demo", "--filter", "particle", "--strategy", "random", "--out", out]) == 0
    assert (
        main(["demo", "--instance", "table-3.3/fixed", "--seed", "7", "--steps", "3", "--out", out])
        == 0
    )
    assert (
        main(
            [
                "study",
                "thesis-3.5",
                "--trials",
                "2",
                "--k",
                "3",
                "--out",
                str(tmp_path / "s"),
                "--no-progress",
            ]
        )
        == 0
    )
    (_, particle), (_, grid), (study, kw) = recorder
    assert particle == {
        "instance": None,
        "seed": 0,
        "steps": 10,
        "filter": "particle",
        "out": out,
        "strategy": "random",  # given; without --strategy the demo's own default
    }
    assert grid["strategy"] == "racing" and grid["steps"] == 3 and grid["seed"] == 7
    assert study == "thesis-3.5" and kw["trials"] == 2 and kw["k"] == 3
    assert kw["progress"] is False and str(kw["out"]) == str(tmp_path / "s")
    assert not (tmp_path / "s").exists() and not os.path.exists(out)  # checked, not created


def test_cli_parses():  # was tests/studies/test_thesis_study.py::test_cli_parses
    ap = build_parser()
    a = ap.parse_args(["study", "thesis-3.6", "--seed", "2", "--trials", "3", "--out", "x"])
    assert (a.name, a.seed, a.trials, a.out) == ("thesis-3.6", 2, 3, "x")
    assert callable(a.prepare)
    d = ap.parse_args(["demo", "--instance", "table-3.3/fixed", "--filter", "particle"])
    assert d.instance == "table-3.3/fixed" and d.filter == "particle" and d.steps == 10


def test_study_names_are_the_studies():
    from mechppl.studies.thesis import STUDIES

    assert sorted(cli.STUDY_NAMES) == sorted(STUDIES)


def test_study_noise_choices_are_the_presets_and_learned():
    from mechppl.models.noise import LEARNED, NOISE_PRESETS

    assert cli.STUDY_NOISE_CHOICES == (*NOISE_PRESETS, LEARNED)


def test_study_noise_options_reach_run_study(tmp_path, recorder):
    argv = ["study", "thesis-3.6", "--out", str(tmp_path / "s"), "--noise", "learned"]
    assert main([*argv, "--sigma-trans", "0.02", "--world-sigma-obs", "0.05"]) == 0
    assert main(["study", "thesis-3.6", "--out", str(tmp_path / "t"), "--sigma-obs", "0.055"]) == 0
    (_, kw), (_, kw2) = recorder
    assert (kw["noise"], kw["sigma_trans"], kw["world_sigma_obs"], kw["sigma_obs"]) == (
        "learned",
        0.02,
        0.05,
        None,
    )
    assert kw2["noise"] == "thesis-ch3" and kw2["sigma_obs"] == 0.055
    assert kw["world_sigma_trans"] is None and kw2["world_sigma_trans"] is None


def test_study_world_sigma_trans_reaches_run_study_and_names_the_folder(
    tmp_path, recorder, monkeypatch
):
    """``--world-sigma-trans`` (``run_study`` took it, the CLI did not): it reaches the
    study and the default folder names it, as ``--world-sigma-obs`` does."""
    monkeypatch.chdir(tmp_path)
    assert main(["study", "thesis-3.5", "--world-sigma-trans", "0.01"]) == 0
    ((_, kw),) = recorder
    assert kw["world_sigma_trans"] == 0.01 and kw["world_sigma_obs"] is None
    assert Path(kw["out"]).name == "study-thesis-3.5-thesis-ch3-world-trans0.01"


@pytest.mark.parametrize(
    "extra, option",
    [
        (["--noise", "learned", "--sigma-obs", "0.05"], "learns sigma_obs"),
        (["--noise", "thesis-ch9"], "--noise"),
        (["--sigma-obs", "0"], "--sigma-obs"),
        (["--sigma-obs", "-0.1"], "--sigma-obs"),
        (["--sigma-obs", "nan"], "--sigma-obs"),
        (["--sigma-trans", "11"], "--sigma-trans"),
        (["--world-sigma-obs", "-1"], "--world-sigma-obs"),
        (["--world-sigma-trans", "-1"], "--world-sigma-trans"),
    ],
)
def test_study_noise_bad_input(extra, option, capsys, no_work):
    rc, _, err = _run(["study", "thesis-3.6", *extra], capsys)
    _assert_user_error(rc, err, option)


# --- errors while working ---------------------------------------------------------------


def test_a_bug_while_working_is_a_traceback_not_a_user_error(monkeypatch, tmp_path):
    import mechppl.studies.demo

    def bug(**kw):
        raise ValueError("a bug deep in the computation")

    monkeypatch.setattr(mechppl.studies.demo, "run_demo", bug)
    with pytest.raises(ValueError, match="a bug"):
        main(["demo", "--out", str(tmp_path / "d.png")])


def test_os_error_while_working_is_one_line_exit_1(monkeypatch, tmp_path, capsys):
    import mechppl.studies.demo

    def full(**kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mechppl.studies.demo, "run_demo", full)
    rc, _, err = _run(["demo", "--out", str(tmp_path / "d.png")], capsys)
    assert rc == 1 and err == "mechppl: error: [Errno 28] No space left on device"


def test_interrupt_is_exit_130(monkeypatch, tmp_path, capsys):
    import mechppl.studies.demo

    def stop(**kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(mechppl.studies.demo, "run_demo", stop)
    rc, _, err = _run(["demo", "--out", str(tmp_path / "d.png")], capsys)
    assert rc == 130 and err == "mechppl: interrupted"


# --- discoverability ----------------------------------------------------------------------


def test_version(capsys):
    assert mechppl.__version__ == importlib.metadata.version("mechppl")
    rc, out, _ = _run(["--version"], capsys)
    assert rc == 0 and out.strip() == f"mechppl {mechppl.__version__}"


def test_python_dash_m_mechppl():
    r = subprocess.run(
        [sys.executable, "-m", "mechppl", "--version"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0 and r.stdout.strip() == f"mechppl {mechppl.__version__}"
    r = subprocess.run(
        [sys.executable, "-m", "mechppl", "demo", "--seed", "-1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stderr.startswith("mechppl: error: argument --seed")


def test_every_option_has_help_and_no_missing_references():
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert set(subs.choices) == set(cli.COMMANDS)
    for name, p in subs.choices.items():
        for action in p._actions:
            assert action.help and action.help != argparse.SUPPRESS, (name, action.dest)
        text = p.format_help()
        assert "SPEC" not in text, name
    assert "SPEC" not in parser.format_help()
    sim = subs.choices["simulate"].format_help()
    assert "§5.4.1" in sim and "Fig. 5-3" in sim
    assert "1..100" in subs.choices["study"].format_help()


def test_instances_lists_each_once_with_clean_numbers(capsys):
    rc, out, _ = _run(["instances"], capsys)
    assert rc == 0
    for name in INSTANCES:
        assert out.count(name + " ") == 1, name
    tokens = out.replace("(", " ").replace(")", " ").replace(",", " ").replace("=", " ").split()
    assert "-0" not in tokens and not any("e-0" in t for t in tokens)
    # the thesis's explicit parameters beside the anchored ones
    line = next(ln for ln in out.splitlines() if ln.startswith("table-3.2/prismatic "))
    assert "phi=0.7854 rad" in line and "point=(-0.16, -0.16) m" in line
    line = next(ln for ln in out.splitlines() if ln.startswith("table-3.3/latch-1-1 "))
    assert "pivot=(0.27, 0) m" in line


def test_number_formatting():
    assert format_number(-0.0) == "0" and format_number(-2.36e-08) == "0"
    assert format_number(0.123456) == "0.1235" and format_number(-3.14159) == "-3.142"
    assert format_value((0.27, -2.36e-08)) == "(0.27, 0)"
    assert format_value(np.array([-0.0, 1.0])) == "(0, 1)"
    assert "thesis: point=(0.16, 0.16) m, angle=-2.356 rad" in describe_instance(
        "table-3.3/prismatic-1"
    )
    with pytest.raises(ValueError, match="unknown instance"):
        describe_instance("table-3.3/door")


def test_help_of_every_command_imports_no_jax():
    """``mechppl --help`` and each command's ``--help`` build every parser (the noise
    presets and strategy names come from :mod:`mechppl.noise_presets` and
    :mod:`mechppl.domain`), in a subprocess where importing jax, jaxlib or numpyro raises."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('jax', 'jaxlib', 'numpyro'):\n"
        "            raise ImportError(name + ' is hidden')\n"
        "sys.meta_path.insert(0, Block())\n"
        "from mechppl.cli import main\n"
        "for argv in ([], ['identify'], ['study'], ['demo'], ['simulate']):\n"
        "    try:\n"
        "        main([*argv, '--help'])\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0, (argv, e.code)\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.rstrip().endswith("ok"), r.stdout[-500:] + r.stderr
    assert "--noise {thesis-ch3,thesis-ch3-effective,thesis-ch5,none,learned}" in r.stdout
    assert "{random,entropy,racing,infogain}" in r.stdout


def test_strategy_names_are_the_registered_builtins():
    from mechppl.actions import STRATEGIES
    from mechppl.domain import STRATEGY_NAMES

    assert tuple(STRATEGIES)[: len(STRATEGY_NAMES)] == STRATEGY_NAMES
