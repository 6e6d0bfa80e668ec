"""Shared fixtures. JAX compiles on first call, so compiled functions are shared per session."""

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
# No test reads or writes the user's on-disk compilation cache (mechppl.cache): the CLI and
# the Identifier run uncached in the tests and in the processes they start, whatever the
# developer's environment; a test of the cache itself lifts MECHPPL_NO_CACHE in a child's
# environment, where MECHPPL_CACHE_DIR points at a temporary folder.
os.environ["MECHPPL_NO_CACHE"] = "1"
_CACHE_DIR = tempfile.mkdtemp(prefix="mechppl-test-cache-")
os.environ["MECHPPL_CACHE_DIR"] = _CACHE_DIR
atexit.register(shutil.rmtree, _CACHE_DIR, ignore_errors=True)
# Test oracles that are not part of the package (``import numpy_kinematics``); a sys.path
# entry rather than an __init__.py, so pytest's rootdir-less import mode is unchanged.
sys.path.insert(0, str(Path(__file__).resolve().parent / "oracles"))

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture
def execute_notebook(tmp_path, monkeypatch):
    """``run(path) -> nb``: execute a notebook with *this* interpreter's kernel (a kernelspec
    written for it, so a fresh CI venv works without registration) and the kernel's own
    matplotlib backend (no Agg inherited from the tests), as a user's would; returns the
    executed ``nbformat`` notebook. Skips if nbformat, nbclient or ipykernel is missing."""
    import json

    def run(path, timeout: int = 300):
        nbformat = pytest.importorskip("nbformat")
        nbclient = pytest.importorskip("nbclient")
        pytest.importorskip("ipykernel")
        spec = tmp_path / "kernels" / "mechppl-test"
        spec.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
        (spec / "kernel.json").write_text(
            json.dumps({"argv": argv, "display_name": "mechppl test", "language": "python"})
        )
        monkeypatch.setenv("JUPYTER_PATH", str(tmp_path))
        monkeypatch.delenv("MPLBACKEND", raising=False)
        path = Path(path)
        nb = nbformat.read(path, as_version=4)
        nbclient.NotebookClient(
            nb,
            kernel_name="mechppl-test",
            timeout=timeout,
            resources={"metadata": {"path": str(path.parent)}},
        ).execute()
        return nb

    return run


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Mark the tests of ``tests/extended.py`` ``extended`` before ``-m`` deselects (so the
    default run skips them and ``pytest -m extended`` runs them). In a run of the whole
    suite (no paths, no ``-k``), a listed node id that names no collected test is an error:
    a renamed test must be renamed in the list too."""
    import importlib.util

    root = Path(__file__).resolve().parent
    spec = importlib.util.spec_from_file_location("_extended", root / "extended.py")
    extended = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(extended)
    EXTENDED, REASONS = extended.EXTENDED, extended.REASONS
    seen = set()
    for item in items:
        rel = Path(str(item.path)).resolve().relative_to(root).as_posix()
        nodeid = rel + "::" + item.name
        reason = EXTENDED.get(nodeid)
        if reason is not None:
            item.add_marker(pytest.mark.extended(reason=REASONS[reason]))
            seen.add(nodeid)
    whole = config.args_source == pytest.Config.ArgsSource.TESTPATHS
    if whole and not config.getoption("keyword") and (missing := sorted(set(EXTENDED) - seen)):
        raise pytest.UsageError(
            "tests/extended.py lists node ids that name no test: " + ", ".join(missing)
        )
