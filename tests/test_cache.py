"""The on-disk compilation cache (:mod:`mechppl.cache`): its folder, its opt-outs, that a
second process reads what the first compiled, and the CLI's and the Identifier's use of it.

The conftest sets ``MECHPPL_NO_CACHE=1`` and a temporary ``MECHPPL_CACHE_DIR`` for the
whole suite; the tests here lift the opt-out only with a folder under ``tmp_path``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

import mechppl.cache as mcache
from mechppl.cache import CompilationCacheWarning, cache_dir, cache_disabled
from mechppl.cli import build_parser, main

HITS = "/jax/compilation_cache/cache_hits"
#: a child process: a tiny jitted program after enable_compilation_cache(); prints the
#: folder in use, the result and the persistent-cache hits JAX reported
TINY = (
    "import jax, jax.numpy as jnp\n"
    "from jax import monitoring\n"
    "ev = []\n"
    "monitoring.register_event_listener(lambda e, **k: ev.append(e))\n"
    "from mechppl.cache import enable_compilation_cache\n"
    "d = enable_compilation_cache()\n"
    "f = jax.jit(lambda x: jnp.sin(x) @ x.T)\n"
    f"print(d, float(f(jnp.ones((3, 3))).sum()), ev.count({HITS!r}))\n"
)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _jax_cache_untouched():
    """Whatever a test here does, the session's JAX leaves with no cache folder set."""
    before = jax.config.jax_compilation_cache_dir
    yield
    if jax.config.jax_compilation_cache_dir != before:
        from jax.experimental.compilation_cache import compilation_cache as cc

        jax.config.update("jax_compilation_cache_dir", before)
        cc.reset_cache()
        pytest.fail("the test left JAX's compilation cache folder set")


@pytest.fixture
def cache_on(monkeypatch, tmp_path):
    """The cache allowed, in ``tmp_path/cache``; returns that folder (not yet created)."""
    folder = tmp_path / "cache"
    monkeypatch.delenv("MECHPPL_NO_CACHE", raising=False)
    monkeypatch.setenv("MECHPPL_CACHE_DIR", str(folder))
    return folder


def _child_env(folder, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MECHPPL_NO_CACHE"}
    env |= {"MECHPPL_CACHE_DIR": str(folder), "PYTHONPATH": str(ROOT), **extra}
    return env


def _entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("*-cache")) if folder.is_dir() else []


# --- the folder ---------------------------------------------------------------------------


def test_the_folder_follows_the_environment():
    home = {"HOME": "/home/u"}
    assert cache_dir(environ=home) == Path("/home/u/.cache/mechppl/jax")
    assert cache_dir(environ=home | {"XDG_CACHE_HOME": "/x"}) == Path("/x/mechppl/jax")
    # the XDG spec: a relative XDG_CACHE_HOME is ignored
    assert cache_dir(environ=home | {"XDG_CACHE_HOME": "rel"}) == Path("/home/u/.cache/mechppl/jax")
    env = home | {"XDG_CACHE_HOME": "/x", "MECHPPL_CACHE_DIR": "/m/c"}
    assert cache_dir(environ=env) == Path("/m/c")
    assert cache_dir("/given", environ=env) == Path("/given")  # an explicit path first
    assert cache_dir(environ=home | {"MECHPPL_CACHE_DIR": "~/c"}) == Path.home() / "c"
    assert cache_dir(environ=home | {"MECHPPL_CACHE_DIR": "  "}) == Path(
        "/home/u/.cache/mechppl/jax"
    )


@pytest.mark.parametrize("value", ["1", "yes", "true", "TRUE", "on", "anything"])
def test_mechppl_no_cache_turns_it_off(value):
    env = {"HOME": "/h", "MECHPPL_NO_CACHE": value, "MECHPPL_CACHE_DIR": "/m"}
    assert cache_disabled(env) and cache_dir("/given", environ=env) is None


@pytest.mark.parametrize("value", ["", "0", "false", "No", " off "])
def test_mechppl_no_cache_false_values_leave_it_on(value):
    env = {"HOME": "/h", "MECHPPL_NO_CACHE": value}
    assert not cache_disabled(env) and cache_dir(environ=env) == Path("/h/.cache/mechppl/jax")


def test_enable_creates_nothing_when_turned_off(monkeypatch, tmp_path):
    monkeypatch.setenv("MECHPPL_NO_CACHE", "1")
    monkeypatch.setenv("MECHPPL_CACHE_DIR", str(tmp_path / "c"))
    assert mcache.enable_compilation_cache() is None
    assert mcache.enable_compilation_cache(tmp_path / "d") is None
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_an_unusable_folder_warns_once_and_runs_uncached(cache_on, monkeypatch, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("MECHPPL_CACHE_DIR", str(blocker / "jax"))
    with pytest.warns(CompilationCacheWarning, match="running without it") as caught:
        assert mcache.enable_compilation_cache() is None
    assert len(caught) == 1 and str(blocker / "jax") in str(caught[0].message)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same folder again: quiet
        assert mcache.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir is None


# --- a second process reads the first one's programs -------------------------------------


def test_a_second_process_hits_the_cache(tmp_path):
    folder = tmp_path / "c"
    env = _child_env(folder)

    def run():
        r = subprocess.run(
            [sys.executable, "-c", TINY], capture_output=True, text=True, timeout=120, env=env
        )
        assert r.returncode == 0, r.stderr
        return r.stdout.split()

    d, value, hits = run()
    assert d == str(folder) and hits == "0"
    written = _entries(folder)
    assert len(written) >= 1 and all(n.startswith("jit_") for n in written)
    assert oct(folder.stat().st_mode & 0o777) == "0o700"  # JAX trusts the folder's code
    d2, value2, hits2 = run()
    # every program read back, not compiled (MIN_COMPILE_TIME_S = 0: all were written)
    assert (d2, value2) == (d, value) and int(hits2) >= len(written)
    assert _entries(folder) == written  # nothing new written


# --- the command line ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", "x", "--targets", "0,0"],
        ["demo"],
        ["study", "thesis-3.5"],
        ["identify", "log.csv"],
    ],
)
def test_every_computing_command_has_no_cache(command):
    parser = build_parser()
    assert parser.parse_args(command).no_cache is False
    assert parser.parse_args([*command, "--no-cache"]).no_cache is True
    assert not hasattr(parser.parse_args(["instances"]), "no_cache")


class _Called(Exception):
    pass


def _raise_called(*a, **k):
    raise _Called


SIMULATE = ["simulate", "table-3.3/revolute-1", "--targets", "0.1,0"]


def test_the_cli_enables_the_cache_after_the_checks(monkeypatch):
    monkeypatch.setattr(mcache, "enable_compilation_cache", _raise_called)
    with pytest.raises(_Called):
        main(SIMULATE)
    assert main(["simulate", "no/such", "--targets", "0.1,0"]) == 2  # checks first
    assert main(["study", "--list"]) == 0  # a listing compiles nothing
    assert main(["instances"]) == 0


def test_no_cache_leaves_the_folder_absent(cache_on, capsys):
    assert main([*SIMULATE, "--no-cache"]) == 0
    assert not cache_on.exists()
    assert capsys.readouterr().err == ""


def test_an_unusable_folder_is_one_warning_line(cache_on, monkeypatch, tmp_path, capsys):
    assert main([*SIMULATE, "--no-cache"]) == 0
    plain = capsys.readouterr().out
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("MECHPPL_CACHE_DIR", str(blocker / "jax"))
    assert main(SIMULATE) == 0
    out, err = capsys.readouterr()
    assert out == plain
    assert err.count("\n") == 1 and err.startswith("mechppl: warning: compilation cache "), err


@pytest.mark.slow
def test_a_second_cli_process_hits_the_cache(tmp_path):
    """``mechppl simulate`` twice in new processes: the second reads every program back."""
    folder = tmp_path / "c"
    code = (
        "import sys\nfrom jax import monitoring\nev = []\n"
        "monitoring.register_event_listener(lambda e, **k: ev.append(e))\n"
        "from mechppl.cli import main\n"
        f"rc = main({SIMULATE!r})\n"
        f"print('hits', ev.count({HITS!r}), "
        "ev.count('/jax/compilation_cache/compile_requests_use_cache'), rc)\n"
    )
    outs = []
    for _ in range(2):
        r = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            timeout=300,
            env=_child_env(folder),
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        outs.append(r.stdout)
    *_, first = outs[0].splitlines()
    *_, second = outs[1].splitlines()
    assert outs[0].splitlines()[:-1] == outs[1].splitlines()[:-1]  # the same run
    _, h1, n1, rc1 = first.split()
    _, h2, n2, rc2 = second.split()
    assert (h1, rc1, rc2) == ("0", "0", "0") and n1 == n2
    # every program compiled after the checks was written, and read back by the second
    # (the models' import-time programs compile before the cache is on: n1 > entries)
    assert int(h2) == len(_entries(folder)) >= 1


# --- the Identifier -------------------------------------------------------------------------


def test_the_identifier_enables_it_unless_cache_false(monkeypatch):
    import mechppl.app.identifier as mid

    monkeypatch.setattr(mid, "enable_compilation_cache", _raise_called)
    with pytest.raises(_Called):
        mid.Identifier(filter="grid")
    with pytest.raises(_Called):
        mid.Identifier.load("no-such-file.npz")
    ident = mid.Identifier(filter="grid", cache=False)
    assert ident.n_steps == 0


def test_the_identifier_runs_uncached_on_an_unusable_folder(cache_on, monkeypatch, tmp_path):
    import mechppl as mp

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("MECHPPL_CACHE_DIR", str(blocker / "jax"))
    with pytest.warns(CompilationCacheWarning):
        ident = mp.Identifier(filter="grid")
    assert ident.n_steps == 0 and jax.config.jax_compilation_cache_dir is None
