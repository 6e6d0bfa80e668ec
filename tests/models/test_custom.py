"""User-defined mechanism types (issue: the drawer example)."""

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import Mechanism, Noise, get_type, mechanism_program
from mechppl.models.custom import custom_type

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "drawer.py"


def _load_drawer():
    spec = importlib.util.spec_from_file_location("drawer_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_drawer_example_runs_and_respects_its_stops(tmp_path):
    mod = _load_drawer()
    run = mod.main(out=tmp_path / "drawer.png")
    y = run.handles[:, 1]
    # axis along +y, stops at -0.01 and +0.08: EVAL24's y-targets clip to the stops
    np.testing.assert_allclose(y.max(), 0.08, atol=1e-6)
    np.testing.assert_allclose(y.min(), -0.01, atol=1e-6)
    np.testing.assert_allclose(run.handles[:, 0], 0.0, atol=1e-6)
    assert get_type("drawer") is mod.DRAWER
    assert (tmp_path / "drawer.png").exists()


def test_custom_type_runs_in_the_numpyro_program(key):
    from numpyro.infer import Predictive

    drawer = _load_drawer().DRAWER
    out = Predictive(mechanism_program, num_samples=50)(
        key, drawer, jnp.array([[0.0, 0.12], [0.0, -0.12]]), Noise(0.01, 0.01)
    )
    assert out["x"].shape == (50, 2, 1) and np.all(np.isfinite(np.asarray(out["obs"])))


def test_custom_type_checks():
    with pytest.raises(ValueError, match="exactly one"):
        custom_type("bad", start=lambda t: jnp.zeros(1), handle=lambda t, x: jnp.zeros(2))
    with pytest.raises(ValueError, match="origin is not reachable"):
        custom_type("offset", config_names=("s",), start=lambda t: jnp.zeros(1),
                    handle=lambda t, x: x + 0.1 * jnp.ones(2),
                    step=lambda t, x, g: x, example_theta=())
    drawer = _load_drawer().DRAWER
    with pytest.raises(ValueError, match="non-negative"):
        Mechanism(drawer, (0.0, -0.1, 0.1))
    # a black-box step type also works with the batched simulator
    shift = custom_type("shift", config_names=("x", "y"), start=lambda t: jnp.zeros(2),
                        handle=lambda t, x: x, step=lambda t, x, g: 0.5 * (x + g))
    from mechppl.models import batch_step

    out = batch_step(shift)(jnp.zeros((3, 0)), jnp.zeros((3, 2)), jnp.ones((3, 2)) * 0.1)
    np.testing.assert_allclose(np.asarray(out), 0.05, atol=1e-7)
    jax.clear_caches()
