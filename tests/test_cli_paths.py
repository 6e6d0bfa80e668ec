"""Outputs never replace what the command does not own (issue #25 items 1, 2, 4).

A Hypothesis test draws output paths from a temporary tree — regular files, folders,
symbolic links to files and to folders, links to a stand-in "device" (a file under a
folder that ``mechppl.io.PSEUDO_FS`` is made to include: nothing here touches the real
``/dev``, though CI runs as root), the command's own input, a hard link to it and
relative and absolute spellings of one file — for ``simulate``, ``identify``, ``demo`` and
``study``. Each drawn command must be refused (exit 2, one line) exactly when an
independent rule says so (below), and afterwards every file and link of the tree is
byte-identical. The work of each command is replaced by a sentinel raised where it would
start (``World.run``, ``run_demo``, ``run_study``, ``make_filter``, ``build_study``), so
an accepted command is recognised by the sentinel and no JAX work runs.
"""

import contextlib
import io
import os
import shutil
from pathlib import Path

import pytest
from fs_state import tree_state
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from studies.test_config_study import SMALL as SMALL_STUDY

from mechppl.cli import main

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
EXTS = (".json", ".png", ".csv")


class Started(Exception):
    """The command passed every check and began its work."""


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    import mechppl.io
    import mechppl.models.world
    import mechppl.studies.demo
    import mechppl.studies.runner
    import mechppl.studies.thesis
    from mechppl.logs import RobotLog, write_log

    root = Path(os.path.realpath(tmp_path_factory.mktemp("paths")))
    (root / "dir").mkdir()
    (root / "dir" / "inside.txt").write_text("someone's notes\n")
    (root / "empty").mkdir()
    (root / "fakedev").mkdir()
    for ext in EXTS:
        (root / f"reg{ext}").write_text(f"a regular file {ext}\n")
        (root / f"link{ext}").symlink_to(f"reg{ext}")
        (root / "fakedev" / f"null{ext}").write_text("the stand-in device\n")
        (root / f"dev{ext}").symlink_to(root / "fakedev" / f"null{ext}")
        os.link(root / f"reg{ext}", root / f"hreg{ext}")  # two names of one file
    (root / "linkdir").symlink_to("dir")
    (root / "linkempty").symlink_to("empty")
    (root / "linkdev").symlink_to("fakedev")
    write_log(root / "door.json", RobotLog([[0.1, 0.0], [0.1, 0.05]], [[0.1, 0.0], [0.1, 0.05]]))
    os.link(root / "door.json", root / "hard.json")
    shutil.copy(mechppl.studies.config.bundled_configs()["thesis-3.5"], root / "cfg.toml")
    os.link(root / "cfg.toml", root / "hardcfg.toml")

    return root


@pytest.fixture
def paths(tree, monkeypatch):
    """The tree as the current folder, its stand-in device folder a pseudo file system,
    and every command's work replaced by raising :class:`Started`."""
    import mechppl.io
    import mechppl.models.world
    import mechppl.studies.demo
    import mechppl.studies.runner
    import mechppl.studies.thesis

    root = tree

    def started(*a, **k):
        raise Started

    mp = monkeypatch
    pseudo = (*getattr(mechppl.io, "PSEUDO_FS", ()), str(root / "fakedev"))
    mp.setattr(mechppl.io, "PSEUDO_FS", pseudo, raising=False)  # (the old io had none)
    mp.setattr(mechppl.models.world.World, "run", started)
    mp.setattr(mechppl.studies.demo, "run_demo", started)
    mp.setattr(mechppl.studies.thesis, "run_study", started)
    mp.setattr(mechppl.studies.runner, "build_study", started)
    mp.setattr("mechppl.cli.identify.make_filter", started)
    mp.chdir(root)
    return root


# --- the paths and the independent rule ----------------------------------------------------


def _spell(root: Path, rel: str, how: str) -> str:
    """One file, several spellings: relative, ./relative, absolute, through dir/.."""
    return {"rel": rel, "dot": f"./{rel}", "abs": str(root / rel), "up": f"dir/../{rel}"}[how]


FILE_NAMES = st.sampled_from(
    [
        "new",
        "reg",
        "link",
        "dev",
        "dir",
        "linkdir",
        "empty",
        "in-dir",
        "in-linkdir",
        "in-linkdev",
        "in-reg",
    ]
)
SPELLINGS = st.sampled_from(["rel", "dot", "abs", "up"])


def _file_path(name: str, ext: str) -> str:
    return {
        "new": f"new{ext}",
        "reg": f"reg{ext}",
        "link": f"link{ext}",
        "dev": f"dev{ext}",
        "dir": "dir",
        "linkdir": "linkdir",
        "empty": "empty",
        "in-dir": f"dir/new{ext}",
        "in-linkdir": f"linkdir/new{ext}",
        "in-linkdev": f"linkdev/new{ext}",
        "in-reg": f"reg.json/new{ext}",
    }[name]


def must_refuse_file(root: Path, rel: str, inputs=()) -> bool:
    """The rule, from the tree's layout alone (no mechppl code): a file output is refused
    when it is a link, a folder, under the stand-in device folder (as written or
    resolved), under a file, or the same file as an input (device and inode)."""
    p = root / rel
    if os.path.islink(p) or os.path.isdir(p):
        return True
    parts = Path(rel).parts
    if parts[0] in ("linkdev", "fakedev") or (parts[0] == "reg.json" and len(parts) > 1):
        return True
    if p.exists():
        ino = os.stat(p).st_ino
        if any(os.stat(root / i).st_ino == ino for i in inputs):
            return True
    return False


def _run(argv):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            rc = main(argv)
        except Started:
            rc = "started"
    return rc, err.getvalue()


def _check(root, argv, refuse: bool):
    before = tree_state(root)
    rc, err = _run(argv)
    if refuse:
        assert rc == 2, (argv, rc, err)
        assert err.startswith("mechppl: error: ") and err.count("\n") == 1, (argv, err)
    else:
        assert rc == "started", (argv, rc, err)
    assert tree_state(root) == before, argv


# --- the tests -----------------------------------------------------------------------------


@SETTINGS
@given(
    option=st.sampled_from(["--json", "--plot", "--log"]),
    name=FILE_NAMES,
    how=SPELLINGS,
    other=st.sampled_from([None, "same", "new", "hard"]),
)
def test_simulate_outputs(paths, option, name, how, other):
    ext = {"--json": ".json", "--plot": ".png", "--log": ".csv"}[option]
    rel = _file_path(name, ext)
    argv = ["simulate", "table-3.3/free", "--targets", "0.1,0", option, _spell(paths, rel, how)]
    refuse = must_refuse_file(paths, rel)
    if other in ("same", "new") and option != "--json":  # a second output: one file or two
        second = rel.replace(ext, ".json") if other == "new" else _spell(paths, rel, "abs")
        argv += ["--json", second]
        same = other == "same" or os.path.realpath(paths / second) == os.path.realpath(paths / rel)
        refuse = refuse or same or must_refuse_file(paths, second)
        if other == "same":  # --json FILE.png: the same path twice
            refuse = True
    if other == "hard" and option != "--json":  # --json: a hard link to this output
        argv += ["--json", f"hreg{ext}"]
        refuse = refuse or name == "reg" or must_refuse_file(paths, f"hreg{ext}")
    _check(paths, argv, refuse)


@SETTINGS
@given(
    option=st.sampled_from(["--json", "--plot"]),
    name=st.one_of(FILE_NAMES, st.sampled_from(["input", "hard"])),
    how=SPELLINGS,
    log=st.sampled_from(["door.json", "./door.json", "hard.json", "abs"]),
)
def test_identify_outputs(paths, option, name, how, log):
    ext = ".json" if option == "--json" else ".png"
    rel = {"input": "door.json", "hard": "hard.json"}.get(name) or _file_path(name, ext)
    log_arg = str(paths / "door.json") if log == "abs" else log
    argv = ["identify", log_arg, option, _spell(paths, rel, how)]
    if option == "--json":
        argv.append("--no-plot")
    refuse = must_refuse_file(paths, rel, inputs=["door.json"])
    if option == "--plot" and not rel.endswith(".png"):
        refuse = True  # the figure's format comes from its extension
    _check(paths, argv, refuse)


@SETTINGS
@given(name=FILE_NAMES, how=SPELLINGS)
def test_demo_outputs(paths, name, how):
    rel = _file_path(name, ".png")
    _check(paths, ["demo", "--out", _spell(paths, rel, how)], must_refuse_file(paths, rel))


STUDY_FOLDERS = {
    # name: (path, refused?) — the rule: a new or empty folder (or a link to one) is free;
    # a folder holding files of no run, a file, a link to a file, the stand-in device
    # folder or a path under it, or the config file itself are refused
    "new": ("newstudy", False),
    "new-in-dir": ("dir/sub", False),
    "empty": ("empty", False),
    "linkempty": ("linkempty", False),
    "dir": ("dir", True),
    "linkdir": ("linkdir", True),
    "reg": ("reg.json", True),
    "link": ("link.json", True),
    "dev": ("dev.json", True),
    "fakedev": ("linkdev", True),
    "in-dev": ("linkdev/sub", True),
    "config": ("cfg.toml", True),
    "hardcfg": ("hardcfg.toml", True),
    "root": (".", True),  # holds the config: not empty, no run
}


@SETTINGS
@given(
    which=st.sampled_from(sorted(STUDY_FOLDERS)),
    how=st.sampled_from(["rel", "dot", "abs"]),
    study=st.sampled_from(["thesis-3.6", "cfg.toml", "./hardcfg.toml"]),
)
def test_study_folders(paths, which, how, study):
    rel, refuse = STUDY_FOLDERS[which]
    path = str(paths) if rel == "." and how == "abs" else _spell(paths, rel, how)
    argv = ["study", study, "--out", path, "--quiet"]
    _check(paths, argv, refuse)


# --- one test per defect of the issue, each failing on the code before it -------------------


@pytest.fixture
def standin(tmp_path, monkeypatch):
    """tmp/fakedev/stdout, a stand-in device under a stand-in pseudo file system, and
    tmp/stdout -> fakedev/stdout (as /dev/stdout -> /proc/self/fd/1); cwd tmp."""
    import mechppl.io

    dev = tmp_path / "fakedev"
    dev.mkdir()
    (dev / "stdout").write_bytes(b"the stand-in device\n")
    (tmp_path / "stdout").symlink_to(dev / "stdout")
    pseudo = (*getattr(mechppl.io, "PSEUDO_FS", ()), str(dev))
    monkeypatch.setattr(mechppl.io, "PSEUDO_FS", pseudo, raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


SIM = ["simulate", "table-3.3/free", "--targets=-0.1,0.05;0.1,0"]  # shared: one compile


@pytest.mark.parametrize("option", ["--json", "--plot", "--log"])
def test_item1_a_link_to_a_device_survives_every_output_option(standin, capsys, option):
    """The defect: the link was followed for the check, then replaced by the rename."""
    ext = {"--json": ".json", "--plot": ".png", "--log": ".csv"}[option]
    (standin / f"out{ext}").symlink_to(standin / "fakedev" / "stdout")
    before = tree_state(standin)
    rc = main([*SIM, option, f"out{ext}"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("mechppl: error: ") and err.count("\n") == 1, err
    assert tree_state(standin) == before


def test_item1_dev_stdout_points_at_dash_and_dash_prints_json(standin, capsys):
    import json

    rc = main([*SIM, "--json", "/dev/stdout"])
    assert rc == 2 and "--json -" in capsys.readouterr().err
    rc = main([*SIM, "--json", "-", "--seed", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    data = json.loads(out)  # the JSON alone: no table, no "wrote"
    assert data["targets"] == [[-0.1, 0.05], [0.1, 0.0]] and data["seed"] == 3
    assert abs(data["positions"][1][0] - 0.1) < 1e-6  # free: the handle follows the target


@pytest.mark.parametrize(
    "spelling", ["door.json", "./door.json", "ABS", "sub/../door.json", "hard.json"]
)
def test_item2_identify_never_overwrites_its_log(tmp_path, monkeypatch, capsys, spelling):
    from mechppl.logs import RobotLog, write_log

    monkeypatch.chdir(tmp_path)
    write_log("door.json", RobotLog([[0.1, 0.0]], [[0.1, 0.0]]))
    os.link("door.json", "hard.json")
    before = tree_state(tmp_path)
    path = str(tmp_path / "door.json") if spelling == "ABS" else spelling
    rc = main(["identify", "door.json", "--json", path, "--no-plot", "--particles", "10"])
    err = capsys.readouterr().err
    assert rc == 2 and "the input LOG and --json name the same file" in err, err
    assert tree_state(tmp_path) == before


@pytest.fixture
def recorder(monkeypatch):
    import mechppl.studies.thesis

    calls = []
    monkeypatch.setattr(
        mechppl.studies.thesis, "run_study", lambda name, **kw: calls.append((name, kw))
    )
    return calls


def test_item4_the_readme_noise_lines_get_their_own_folders(tmp_path, monkeypatch, recorder):
    monkeypatch.chdir(tmp_path)
    for noise in ("learned", "thesis-ch3-effective", None):
        assert main(["study", "thesis-3.6", "--quiet", *(["--noise", noise] if noise else [])]) == 0
    assert main(["study", "thesis-3.6", "--quiet", "--sigma-obs", "0.05"]) == 0
    names = [Path(kw["out"]).name for _, kw in recorder]
    assert names == [
        "study-thesis-3.6-learned",
        "study-thesis-3.6-thesis-ch3-effective",
        "study-thesis-3.6-thesis-ch3",
        "study-thesis-3.6-thesis-ch3-obs0.05",
    ]


def test_item4_a_thesis_study_refuses_a_folder_of_another_run(tmp_path, capsys, recorder):
    from mechppl.studies import thesis

    out = tmp_path / "s"
    out.mkdir()  # a folder as an earlier mechppl left it: the outputs, no lock file
    for name in ("results.nc", "summary.json", "table.md"):
        (out / name).write_text(f"the learned run's {name}\n")
    before = tree_state(tmp_path)
    rc = main(["study", "thesis-3.6", "--noise", "thesis-ch3-effective", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "is not empty and is not a study folder" in err, err
    assert tree_state(tmp_path) == before and recorder == []
    for name in ("results.nc", "summary.json", "table.md"):
        (out / name).unlink()
    import json

    from mechppl.io import package_version
    from mechppl.studies import runner

    cfg, _ = thesis.thesis_config("thesis-3.6", noise="learned")
    manifest = runner._manifest(cfg, package_version(), "2025-01-01T00:00:00+00:00", 3)
    (out / runner.MANIFEST).write_text(json.dumps(manifest))  # a learned run's folder
    before = tree_state(tmp_path)
    rc = main(["study", "thesis-3.6", "--noise", "thesis-ch3-effective", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "holds a study of a different config" in err, err
    assert tree_state(tmp_path) == before and recorder == []
    # the same run again is that folder's own: it resumes there (the same numbers)
    assert main(["study", "thesis-3.6", "--noise", "learned", "--out", str(out), "--quiet"]) == 0
    assert len(recorder) == 1


def test_item4_a_second_study_on_a_locked_folder_refuses_at_once(tmp_path, capsys, recorder):
    """Two processes: one holds the folder's lock (as a running study does); the second
    study on that folder is refused at once, exit 2, naming the other's pid."""
    import subprocess
    import sys
    import textwrap

    out = tmp_path / "s"
    code = textwrap.dedent(
        f"""
        import fcntl, json, os, sys
        os.makedirs({str(out)!r})
        with open(os.path.join({str(out)!r}, ".mechppl.lock"), "w") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fh.write(json.dumps({{"pid": os.getpid()}}))
            fh.flush()
            print("locked", flush=True)
            sys.stdin.readline()
        """
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        for name in ("thesis-3.6", "thesis-3.5.toml"):
            rc = main(["study", name, "--out", str(out), "--quiet"])
            err = capsys.readouterr().err
            assert rc == 2 and f"another study is running in this folder (pid {holder.pid})" in err
        assert recorder == []
    finally:
        holder.communicate("done\n", timeout=30)
    assert main(["study", "thesis-3.6", "--out", str(out), "--quiet"]) == 0  # released


def test_item6_disk_full_while_writing_results_nc_is_one_line_exit_1(tmp_path, monkeypatch, capsys):
    """The defect: an h5py RuntimeError traceback, then a segfault, or an errno without
    the file. Now: the free space is checked against the file's size first."""
    import collections
    import shutil

    import numpy as np
    import xarray as xr

    import mechppl.studies.thesis as thesis
    from mechppl.studies import runner

    ds = xr.Dataset({"posterior": (("run", "step"), np.full((50, 11), 0.1))})
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(40_960, 36_864, 4096))

    def run_study(name, *, out, **kw):  # the one engine's writer (results.nc first)
        out.mkdir(parents=True, exist_ok=True)  # the engine makes the folder first
        run = runner.StudyRun(None, None, {}, ds, {})
        runner.write_outputs(out, run, {"study": name}, runner.GENERIC, figures=False)

    monkeypatch.setattr(thesis, "run_study", run_study)
    monkeypatch.setattr(thesis, "format_table", lambda summary: "")
    out = tmp_path / "s"
    rc = main(["study", "thesis-3.6", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("mechppl: error: [Errno 28] No space left on device")
    assert err.rstrip().endswith(f"'{out / 'results.nc'}'"), err
    assert sorted(p.name for p in out.iterdir()) == []  # nothing half-written


def test_item9_version_imports_no_jax():
    import subprocess
    import sys

    code = (
        "import sys; from mechppl.cli import main; rc = main(['--version']); "
        "print('jax' in sys.modules, rc)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.split("\n")[1] == "False 0", r.stdout + r.stderr


def test_item9_a_closed_pipe_is_quiet(monkeypatch, capsys):
    """``mechppl study --list | head -1``: every write to standard output is EPIPE."""
    import io
    import sys

    class ClosedPipe(io.TextIOBase):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def fileno(self):
            raise io.UnsupportedOperation("no file descriptor here")

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    rc = main(["study", "--list"])
    monkeypatch.undo()
    assert rc == 141 and capsys.readouterr().err == ""


@pytest.mark.slow
def test_item9_a_closed_pipe_is_quiet_in_a_process():
    """``mechppl study --list | head -1``: the reader closed the pipe before the writer."""
    import subprocess
    import sys

    rd, wr = os.pipe()
    os.close(rd)  # the reader is gone: every write is EPIPE
    try:
        r = subprocess.run(
            [sys.executable, "-m", "mechppl", "study", "--list"],
            stdout=wr,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(wr)
    assert r.returncode in (0, 141) and r.stderr == "", (r.returncode, r.stderr)


@pytest.mark.parametrize("argv", [["study"], ["study", "thesis-9.9"]])
def test_item9_study_without_a_known_name_lists_every_study(argv, capsys):
    from mechppl.studies.config import bundled_configs

    assert main(argv) == 2
    err = capsys.readouterr().err
    for name in [*bundled_configs(), "thesis-5.4", "thesis-5.4-robot"]:
        assert name in err, (name, err)
    assert all(f"{n}.toml" in err for n in bundled_configs())


def test_item9_a_toml_with_a_bom_is_a_config():
    from mechppl.studies.config import bundled_configs, parse_config

    path = bundled_configs()["thesis-3.5"]
    text = path.read_text()
    assert parse_config("\ufeff" + text) == parse_config(text)


def test_item9_a_toml_file_with_a_bom_is_read(tmp_path):
    from mechppl.studies.config import bundled_configs, load_config

    path = bundled_configs()["thesis-3.5"]
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert load_config(tmp_path / "bom.toml")[0] == load_config(path)[0]


@pytest.mark.parametrize(
    "old, new, shown",
    [("k = 10", "k = [10]", "got [10]"), ("trials = 10", "trials = {a = 1}", "got {'a': 1}")],
)
def test_item9_messages_show_the_value_not_its_type(old, new, shown):
    from mechppl.studies.config import ConfigError, bundled_configs, parse_config

    text = bundled_configs()["thesis-3.5"].read_text().replace(old, new, 1)
    with pytest.raises(ConfigError) as e:
        parse_config(text)
    msg = str(e.value)
    assert msg.endswith(shown) and "got list" not in msg and "got dict" not in msg, msg


def test_item9_demo_help_says_what_the_particle_demo_runs(capsys):
    from mechppl.studies.particle_demo import DEMO_PROPOSAL, DEMO_REJUVENATION, DEMO_STRATEGY

    assert main(["demo", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "random actions" not in text and "is refused" not in text
    assert f"default {DEMO_STRATEGY}" in text and DEMO_PROPOSAL in text
    assert DEMO_REJUVENATION.upper() in text


def test_item9_the_log_comment_reproduces_the_log(tmp_path, monkeypatch):
    import shlex

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    monkeypatch.chdir(tmp_path / "a")
    assert main([*SIM, "--noise", "thesis-ch3", "--seed", "5", "--log", "door.csv"]) == 0
    first = (tmp_path / "a" / "door.csv").read_text()
    comment = first.splitlines()[0]
    assert comment.startswith("# mechppl simulate ")
    again = shlex.split(comment[2:])
    monkeypatch.chdir(tmp_path / "b")
    assert main(again[1:]) == 0
    assert (tmp_path / "b" / "door.csv").read_text() == first


def test_item9_the_eta_leaves_out_the_compile():
    """A phase's first chunk includes its compile; the bar's rate restarts after it."""
    import io

    from tqdm import tqdm

    from mechppl.inference.run import advance as _advance

    clock = [0.0]
    bar = tqdm(total=10_000, file=io.StringIO(), mininterval=0, miniters=1, smoothing=0.3)
    bar._time = lambda: clock[0]
    bar.start_t = bar.last_print_t = 0.0
    clock[0] = 20.0  # 20 s of compile, then a chunk of 128 steps
    _advance(bar, 128, compiled=True)
    for _ in range(5):  # steady: 128 steps in 0.1 s
        clock[0] += 0.1
        _advance(bar, 128, compiled=False)
    rate = bar.format_dict["rate"]
    assert bar.n == 768 and rate == pytest.approx(1280.0, rel=1e-6)
    eta = (bar.total - bar.n) / rate
    assert eta == pytest.approx((10_000 - 768) / 1280.0)  # 7.2 s, not 1.3 h


@pytest.mark.slow
def test_item6_a_real_full_tmpfs_then_resume_with_room(tmp_path, capsys):
    """A 40 kB tmpfs (as in the issue): the batches fit, results.nc (41 kB) does not —
    one line naming it and the errno, exit 1, nothing half-written; remounted with room,
    the same command finishes from the batches, to the dataset of a run with room."""
    import subprocess

    import xarray as xr

    fs = tmp_path / "fs"
    fs.mkdir()
    if (
        os.geteuid() != 0
        or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=40k", "tmpfs", str(fs)], capture_output=True
        ).returncode
    ):
        pytest.skip("mounting a tmpfs needs root and CAP_SYS_ADMIN")
    try:
        (tmp_path / "small.toml").write_text(SMALL_STUDY)
        argv = ["study", str(tmp_path / "small.toml"), "--quiet", "--out"]
        assert main([*argv, str(fs / "run")]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith("mechppl: error: [Errno 28] No space left on device")
        assert err.rstrip().endswith(f"'{fs / 'run' / 'results.nc'}'"), err
        assert not (fs / "run" / "results.nc").exists()
        assert not [p for p in (fs / "run").rglob(".*.tmp*")]  # no temporary file left
        subprocess.run(["mount", "-o", "remount,size=16m", str(fs)], check=True)
        assert main([*argv, str(fs / "run")]) == 0
        assert main([*argv, str(tmp_path / "ref")]) == 0
        with (
            xr.open_dataset(fs / "run" / "results.nc", engine="h5netcdf") as a,
            xr.open_dataset(tmp_path / "ref" / "results.nc", engine="h5netcdf") as b,
        ):
            xr.testing.assert_identical(a.load(), b.load())
    finally:
        subprocess.run(["umount", str(fs)], check=False)
