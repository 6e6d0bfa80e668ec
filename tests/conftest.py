"""Shared fixtures. JAX compiles on first call, so compiled functions are shared per session."""

import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
# Test oracles that are not part of the package (``import numpy_kinematics``); a sys.path
# entry rather than an __init__.py, so pytest's rootdir-less import mode is unchanged.
sys.path.insert(0, str(Path(__file__).resolve().parent / "oracles"))

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def key():
    return jax.random.PRNGKey(0)
