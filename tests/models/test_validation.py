"""Input validation of the lower-level world API (issue #8 item 7).

``World.step`` used to return NaN for a NaN target, junk for a state of the wrong shape,
and a cryptic JAX shape error for a (3,) target. It now names the argument and the
expected shape, and checks values only on concrete inputs so jit/vmap keep working.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import World, get_instance, get_noise
from mechppl.models.world import world_transition

KEY = jax.random.PRNGKey(3)


@pytest.fixture(scope="module")
def latch2():
    return World(get_instance("table-3.2/latch-2"), noise=get_noise("thesis-ch5").world)


def test_world_step_names_bad_arguments(latch2):
    x0 = latch2.start()
    t = jnp.array([0.12, -0.12])
    with pytest.raises(ValueError, match=r"target contains NaN or infinite values"):
        latch2.step(KEY, x0, jnp.array([jnp.nan, 0.0]))
    with pytest.raises(ValueError, match=r"target contains NaN"):
        latch2.step(KEY, x0, [0.1, np.inf])
    with pytest.raises(ValueError, match=r"target must have shape \(2,\) .*; got \(3,\)"):
        latch2.step(KEY, x0, jnp.array([0.1, 0.0, 0.0]))
    with pytest.raises(
        ValueError,
        match=r"x must have shape \(2,\) \(the latch-2 configuration "
        r"\('beta1', 'beta2'\)\); got \(3,\)",
    ):
        latch2.step(KEY, jnp.zeros(3), t)
    with pytest.raises(ValueError, match=r"x must have shape \(2,\).*got \(1, 2\)"):
        latch2.step(KEY, x0[None], t)
    with pytest.raises(ValueError, match=r"x contains NaN"):
        latch2.step(KEY, x0.at[1].set(jnp.nan), t)
    rev = World(get_instance("table-3.2/revolute"))
    with pytest.raises(ValueError, match=r"x must have shape \(1,\) \(the revolute"):
        rev.step(KEY, jnp.zeros(2), t)
    fixed = World(get_instance("table-3.2/fixed"))
    with pytest.raises(ValueError, match=r"x must have shape \(0,\)"):
        fixed.step(KEY, jnp.zeros(2), t)
    x1, o1 = fixed.step(KEY, fixed.start(), t)
    assert x1.shape == (0,) and o1.shape == (2,)


def test_world_step_values_and_tracing_unchanged():
    """Valid inputs give exactly the pure transition's draws; under jit and vmap the shape
    checks still run and the value checks step aside."""
    world = World(get_instance("table-3.3/revolute-1"), noise=get_noise("thesis-ch5").world)
    m = world.mechanism
    x0, t = world.start(), jnp.array([0.12, -0.12])
    x1, o1 = world.step(KEY, x0, t)
    xr, orf = world_transition(
        m.kind,
        world.controller,
        KEY,
        m.theta_array,
        x0,
        t,
        world.noise.sigma_trans,
        world.observation,
    )
    np.testing.assert_allclose(np.asarray(x1), np.asarray(xr), atol=1e-7)
    np.testing.assert_allclose(np.asarray(o1), np.asarray(orf), atol=1e-7)
    xj, oj = jax.jit(lambda x, tt: world.step(KEY, x, tt))(x0, t)
    np.testing.assert_allclose(np.asarray(oj), np.asarray(o1), atol=1e-6)
    keys = jax.random.split(KEY, 5)
    xs, os_ = jax.vmap(lambda k: world.step(k, x0, t))(keys)
    assert xs.shape == (5, 1) and os_.shape == (5, 2)
    np.testing.assert_allclose(
        np.asarray(os_[0]), np.asarray(world.step(keys[0], x0, t)[1]), atol=1e-6
    )
    with pytest.raises(ValueError, match=r"target must have shape \(2,\)"):
        jax.jit(lambda tt: world.step(KEY, x0, tt))(jnp.zeros(3))
    # a traced NaN cannot be refused: it flows through (documented), no exception
    x_nan, _ = jax.jit(lambda tt: world.step(KEY, x0, tt))(jnp.array([jnp.nan, 0.0]))
    assert x_nan.shape == (1,)


def test_model_outputs_keep_the_input_dtype_under_x64():
    # issue #8 item 0: with x64 on, start/handle/config_scale returned float64 for float32
    # inputs (jnp.ones / jnp.zeros without a dtype), which broke a float32 bank's scan carry
    import subprocess
    import sys

    code = """
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from mechppl.models import get_instance
names = ["table-3.3/free", "table-3.2/fixed", "table-3.2/revolute", "table-3.2/prismatic",
         "table-3.2/latch-1", "table-3.2/latch-2"]
for n in names:
    m = get_instance(n)
    th = jnp.asarray(m.theta_array, jnp.float32)
    x = m.kind.start(th)
    outs = [x, m.kind.handle(th, x), m.kind.config_scale(th, x)]
    assert all(o.dtype == jnp.float32 for o in outs), (n, [o.dtype for o in outs])
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
