"""Fuzzing the `mechppl` command line with Hypothesis: every bad input is refused up front.

Each example is a valid command with one bad ingredient — a string, a seed, a count, an
output path or an option combination. Whatever it is, ``mechppl.cli.main`` must answer
with exit code 2 and one line ``mechppl: error: ...`` (no traceback), start no work (the
simulation, demo and study entry points raise if called), and leave no file behind in its
sandbox folder. It runs in-process and never reaches JAX, so it is fast.
"""

import contextlib
import io
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechppl.cli import SEED_MAX, main
from mechppl.models import INSTANCES

SETTINGS = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    """A folder with a file ``afile``, a folder ``adir`` and a study folder ``old`` whose
    ``results.nc`` is a folder and a symbolic link ``loop`` to itself; the tests run
    inside it."""
    root = tmp_path_factory.mktemp("cli_fuzz")
    (root / "afile").write_text("x")
    (root / "adir").mkdir()
    (root / "old" / "results.nc").mkdir(parents=True)
    (root / "loop").symlink_to("loop")
    cwd = os.getcwd()
    os.chdir(root)
    yield root
    os.chdir(cwd)


@pytest.fixture(scope="module")
def no_work():
    import mechppl.models.world
    import mechppl.studies.demo
    import mechppl.studies.thesis

    def boom(*a, **k):
        raise AssertionError("work started before the input was checked")

    mp = pytest.MonkeyPatch()
    mp.setattr(mechppl.models.world.World, "run", boom)
    mp.setattr(mechppl.studies.demo, "run_demo", boom)
    mp.setattr(mechppl.studies.thesis, "run_study", boom)
    yield
    mp.undo()


def _snapshot(root: Path):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def _check_refused(argv, root):
    before = _snapshot(root)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    text = err.getvalue()
    assert rc == 2, (argv, text)
    assert "Traceback" not in text, (argv, text)
    assert text.startswith("mechppl: error: ") and text.count("\n") == 1, (argv, text)
    assert _snapshot(root) == before, argv
    return text


# --- the ingredients ---------------------------------------------------------------------


def _is_int_in(text, lo, hi):
    try:
        return lo <= int(text.strip()) <= hi
    except ValueError:
        return False


def bad_ints(lo, hi):
    """Strings that are not an integer in lo..hi: out of range, floats, text."""
    return st.one_of(
        st.integers(max_value=lo - 1, min_value=-(2**200)).map(str),
        st.integers(min_value=hi + 1, max_value=2**200).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.sampled_from(["", " ", "1.5", "1e3", "0x10", "ten", "--", "-", "١٠١٠١٠١٠١٠١٠"]),
        st.text(max_size=12),
    ).filter(lambda s: not _is_int_in(s, lo, hi))


SEED_OPTS = st.sampled_from(
    [
        ["simulate", "table-3.2/free", "--targets", "0.1,0"],
        ["demo"],
        ["study", "thesis-3.6"],
    ]
)

#: Output paths that cannot be written as a file.
BAD_FILES = st.one_of(
    st.sampled_from(
        [
            "/proc/x.json",
            "/proc/self/x.png",
            "/sys/x.png",
            "/dev/null",
            "adir",
            "/proc",
            ".",
            "",
            "afile/sub.png",
            "afile/a/b/c.png",
            "old/results.nc",
            "loop",
            "loop/x.png",
        ]
    ),
    st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=8).map(
        lambda s: f"afile/{s}.png"
    ),
    st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=8).map(
        lambda s: f"/proc/{s}.png"
    ),
    st.integers(256, 400).map(lambda n: "a" * n + ".png"),
)
#: Output paths that cannot be a folder.
BAD_DIRS = st.sampled_from(
    [
        "/proc/x",
        "/proc",
        "/sys/x",
        "afile",
        "afile/sub",
        "afile/a/b",
        "old",
        "",
        "/dev/null",
        "loop",
        "loop/sub",
    ]
)
#: Figure names with an extension matplotlib cannot write here (or none).
BAD_FIGURES = st.one_of(
    st.sampled_from(["x.pgf", "x", "x.json", "x.PNG.bak", "x.", "adir/x.txt"]),
    st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=5)
    .filter(lambda e: e not in {"png", "pdf", "svg", "eps", "ps", "jpg", "jpeg"})
    .map(lambda e: f"fig.{e}"),
)


# --- the fuzz tests ----------------------------------------------------------------------


@SETTINGS
@given(cmd=SEED_OPTS, seed=bad_ints(0, SEED_MAX))
def test_bad_seeds_refused(sandbox, no_work, cmd, seed):
    text = _check_refused([*cmd, "--seed", seed], sandbox)
    assert "--seed" in text


@SETTINGS
@given(
    which=st.sampled_from(
        [
            (["demo"], "--steps", 1, 100),
            (["study", "thesis-3.5"], "--steps", 1, 100),
            (["study", "thesis-3.6"], "--trials", 1, 100),
            (["study", "thesis-3.6"], "--k", 1, 1000),
        ]
    ),
    data=st.data(),
)
def test_bad_counts_refused(sandbox, no_work, which, data):
    cmd, option, lo, hi = which
    value = data.draw(bad_ints(lo, hi))
    text = _check_refused([*cmd, option, value], sandbox)
    assert option in text


@SETTINGS
@given(name=st.text(max_size=30).filter(lambda s: s not in INSTANCES), cmd=st.booleans())
def test_unknown_instance_names_refused(sandbox, no_work, name, cmd):
    argv = ["simulate", name, "--targets", "0,0"] if cmd else ["demo", "--instance", name]
    _check_refused(argv, sandbox)


@SETTINGS
@given(
    targets=st.one_of(
        st.text(max_size=40),
        st.lists(st.tuples(st.floats(), st.floats()), min_size=1, max_size=5).map(
            lambda ts: ";".join(f"{x!r},{y!r}" for x, y in ts)
        ),
    ).filter(lambda s: s.strip().lower() != "eval24"),
    noise=st.sampled_from(["none", "thesis-ch3"]),
)
def test_bad_targets_refused(sandbox, no_work, targets, noise):
    from mechppl.domain import parse_targets

    try:
        parse_targets(targets)
    except ValueError:
        pass
    else:  # a valid sequence: make the example bad through the noise name instead
        noise = "no-such-noise"
    _check_refused(["simulate", "table-3.2/free", "--targets", targets, "--noise", noise], sandbox)


@SETTINGS
@given(
    path=BAD_FILES, where=st.sampled_from(["--json", "--plot", "demo"]), good_other=st.booleans()
)
def test_bad_output_files_refused(sandbox, no_work, path, where, good_other):
    sim = ["simulate", "table-3.3/latch-1-2", "--targets", "eval24"]
    if where == "demo":
        argv = ["demo", "--out", path]
    elif where == "--json":
        argv = [*sim, "--json", path] + (["--plot", "good.png"] if good_other else [])
    else:
        argv = [*sim, "--plot", path] + (["--json", "good.json"] if good_other else [])
    text = _check_refused(argv, sandbox)
    assert ("--out" if where == "demo" else where) in text


@SETTINGS
@given(path=BAD_FIGURES, cmd=st.sampled_from(["demo", "simulate"]))
def test_bad_figure_formats_refused(sandbox, no_work, path, cmd):
    argv = (
        ["demo", "--out", path]
        if cmd == "demo"
        else ["simulate", "table-3.2/free", "--targets", "0,0", "--plot", path]
    )
    _check_refused(argv, sandbox)


@SETTINGS
@given(path=BAD_DIRS, name=st.sampled_from(["thesis-3.5", "thesis-3.6"]))
def test_bad_study_folders_refused(sandbox, no_work, path, name):
    text = _check_refused(["study", name, "--out", path, "--no-progress"], sandbox)
    assert "--out" in text


#: Valid options that may go with a bad combination, in any order.
DEMO_EXTRAS = [
    ["--seed", "3"],
    ["--steps", "2"],
    ["--instance", "table-3.3/free"],
    ["--out", "d.png"],
]
SIM_EXTRAS = [["--seed", "3"], ["--noise", "thesis-ch3"]]


def _with_extras(bad, extras):
    return st.tuples(
        st.just(bad), st.lists(st.sampled_from(extras), unique_by=tuple, max_size=len(extras))
    ).flatmap(
        lambda t: st.permutations([t[0], *t[1]]).map(lambda parts: [a for p in parts for a in p])
    )


@SETTINGS
@given(
    argv=st.one_of(
        # the particle demo is jitted: the host-stepped physics world is refused
        st.just(["--filter", "particle", "--world", "physics"])
        .flatmap(lambda s: _with_extras(s, DEMO_EXTRAS))
        .map(lambda a: ["demo", *a]),
        # --json and --plot naming one file
        st.sampled_from(["o.png", "./o.png", "adir/../o.png"])
        .flatmap(lambda p: _with_extras(["--json", "o.png", "--plot", p], SIM_EXTRAS))
        .map(lambda a: ["simulate", "table-3.2/free", "--targets", "0,0", *a]),
        # missing or unknown arguments
        st.sampled_from(
            [
                ["demo", "--bogus"],
                ["study"],
                ["simulate"],
                ["instances", "extra"],
                ["demo", "--steps"],
                ["study", "thesis-3.6", "--k"],
                ["nope"],
                [],
                ["simulate", "table-3.2/free"],
                ["demo", "--filter"],
                ["study", "thesis-3.6", "thesis-3.5"],
            ]
        ),
    )
)
def test_bad_option_combinations_refused(sandbox, no_work, argv):
    _check_refused(argv, sandbox)
