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
import stat
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
    (root / "linkdir").symlink_to("dir")
    (root / "linkempty").symlink_to("empty")
    (root / "linkdev").symlink_to("fakedev")
    write_log(root / "door.json", RobotLog([[0.1, 0.0], [0.1, 0.05]], [[0.1, 0.0], [0.1, 0.05]]))
    os.link(root / "door.json", root / "hard.json")
    shutil.copy(mechppl.studies.config.bundled_configs()["thesis-3.5"], root / "cfg.toml")
    os.link(root / "cfg.toml", root / "hardcfg.toml")

    def started(*a, **k):
        raise Started

    mp = pytest.MonkeyPatch()
    mp.setattr(mechppl.io, "PSEUDO_FS", (*mechppl.io.PSEUDO_FS, str(root / "fakedev")))
    mp.setattr(mechppl.models.world.World, "run", started)
    mp.setattr(mechppl.studies.demo, "run_demo", started)
    mp.setattr(mechppl.studies.thesis, "run_study", started)
    mp.setattr(mechppl.studies.runner, "build_study", started)
    mp.setattr("mechppl.identify.make_filter", started)
    mp.chdir(root)
    yield root
    mp.undo()


def _state(root):
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            s = os.lstat(p)
            if stat.S_ISLNK(s.st_mode):
                out[p] = ("link", os.readlink(p), s.st_ino)
            elif stat.S_ISREG(s.st_mode):
                out[p] = ("file", Path(p).read_bytes(), s.st_ino, s.st_nlink)
            else:
                out[p] = ("dir", s.st_ino)
    return out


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
    before = _state(root)
    rc, err = _run(argv)
    if refuse:
        assert rc == 2, (argv, rc, err)
        assert err.startswith("mechppl: error: ") and err.count("\n") == 1, (argv, err)
    else:
        assert rc == "started", (argv, rc, err)
    assert _state(root) == before, argv


# --- the tests -----------------------------------------------------------------------------


@SETTINGS
@given(
    option=st.sampled_from(["--json", "--plot", "--log"]),
    name=FILE_NAMES,
    how=SPELLINGS,
    other=st.sampled_from([None, "same", "new"]),
)
def test_simulate_outputs(tree, option, name, how, other):
    ext = {"--json": ".json", "--plot": ".png", "--log": ".csv"}[option]
    rel = _file_path(name, ext)
    argv = ["simulate", "table-3.3/free", "--targets", "0.1,0", option, _spell(tree, rel, how)]
    refuse = must_refuse_file(tree, rel)
    if other is not None and option != "--json":  # a second output: the same file or not
        second = rel.replace(ext, ".json") if other == "new" else _spell(tree, rel, "abs")
        argv += ["--json", second]
        same = other == "same" or os.path.realpath(tree / second) == os.path.realpath(tree / rel)
        refuse = refuse or same or must_refuse_file(tree, second)
        if other == "same":  # --json FILE.png: the same path twice
            refuse = True
    _check(tree, argv, refuse)


@SETTINGS
@given(
    option=st.sampled_from(["--json", "--plot"]),
    name=st.one_of(FILE_NAMES, st.sampled_from(["input", "hard"])),
    how=SPELLINGS,
    log=st.sampled_from(["door.json", "./door.json", "hard.json", "abs"]),
)
def test_identify_outputs(tree, option, name, how, log):
    ext = ".json" if option == "--json" else ".png"
    rel = {"input": "door.json", "hard": "hard.json"}.get(name) or _file_path(name, ext)
    log_arg = str(tree / "door.json") if log == "abs" else log
    argv = ["identify", log_arg, option, _spell(tree, rel, how)]
    if option == "--json":
        argv.append("--no-plot")
    refuse = must_refuse_file(tree, rel, inputs=["door.json"])
    if option == "--plot" and not rel.endswith(".png"):
        refuse = True  # the figure's format comes from its extension
    _check(tree, argv, refuse)


@SETTINGS
@given(name=FILE_NAMES, how=SPELLINGS)
def test_demo_outputs(tree, name, how):
    rel = _file_path(name, ".png")
    _check(tree, ["demo", "--out", _spell(tree, rel, how)], must_refuse_file(tree, rel))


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
def test_study_folders(tree, which, how, study):
    rel, refuse = STUDY_FOLDERS[which]
    path = str(tree) if rel == "." and how == "abs" else _spell(tree, rel, how)
    argv = ["study", study, "--out", path, "--quiet"]
    _check(tree, argv, refuse)
