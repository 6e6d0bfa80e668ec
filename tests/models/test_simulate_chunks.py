"""``simulate.step_all`` pads the last chunk of a sub-stepped type instead of letting
``lax.map`` vmap the remainder as a second copy of the flow (issue #22: half of a latch
bank's XLA compile was that copy; ``benchmarks/RESULTS.md``, "One flow per call site").

The claim is twofold: the same numbers bit for bit as ``lax.map`` over the unpadded states
(which is what ``step_all`` computed before), and one flow loop in the program instead of
two. Fixed seeds; float32 (the package's default dtype).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import get_type
from mechppl.models.base import DEFAULT_CONTROLLER
from mechppl.models.simulate import CHUNK, step_all

N = CHUNK + 44  # one full chunk and a remainder of 44


def _states(kind, n, seed):
    key = jax.random.PRNGKey(seed)
    theta = kind.default_prior().sample(key, (n,))
    x = jax.vmap(kind.start)(theta)
    target = jax.random.uniform(jax.random.fold_in(key, 1), (n, 2), minval=-0.4, maxval=0.4)
    return theta, x, target


def _unpadded(kind, theta, x, target):
    """``step_all`` before the padding: ``lax.map`` with a vmapped remainder."""

    def one(a):
        return kind.step(a[0], a[1], a[2], DEFAULT_CONTROLLER)

    return jax.lax.map(one, (theta, x, target), batch_size=CHUNK)


def _whiles(fn, *args) -> int:
    return jax.jit(fn).lower(*args).as_text().count("stablehlo.while")


@pytest.mark.parametrize("name", ["latch-1", "latch-2"])
def test_padded_chunks_are_the_unpadded_numbers_and_one_flow(name):
    kind = get_type(name)
    theta, x, target = _states(kind, N, seed=3)
    new = jax.jit(lambda a, b, c: step_all(kind, DEFAULT_CONTROLLER, a, b, c))
    old = jax.jit(lambda a, b, c: _unpadded(kind, a, b, c))
    # three pushes in a row, so that the states leave the latched start
    xn, xo = x, x
    for s in range(3):
        xn, xo = new(theta, xn, target + 0.05 * s), old(theta, xo, target + 0.05 * s)
        np.testing.assert_array_equal(np.asarray(xn), np.asarray(xo))
    assert xn.shape == (N, kind.n_config)
    moved = np.abs(np.asarray(xn) - np.asarray(x)).max(axis=1) > 1e-3
    assert moved.mean() > 0.3  # many handles left the latch (the claim is not vacuous)
    # the flow's loops: lax.map's scan, the flow in its body, and the remainder's flow copy
    n_new = _whiles(lambda a, b, c: step_all(kind, DEFAULT_CONTROLLER, a, b, c), theta, x, target)
    n_old = _whiles(lambda a, b, c: _unpadded(kind, a, b, c), theta, x, target)
    assert n_new == n_old - 1, (n_new, n_old)


def test_a_multiple_of_the_chunk_is_not_padded_and_small_batches_are_one_vmap():
    kind = get_type("latch-2")
    theta, x, target = _states(kind, 2 * CHUNK, seed=5)
    new = step_all(kind, DEFAULT_CONTROLLER, theta, x, target)
    np.testing.assert_array_equal(np.asarray(new), np.asarray(_unpadded(kind, theta, x, target)))
    theta, x, target = _states(kind, 7, seed=6)
    small = step_all(kind, DEFAULT_CONTROLLER, theta, x, target)
    ref = jax.jit(jax.vmap(lambda a, b, c: kind.step(a, b, c, DEFAULT_CONTROLLER)))(
        theta, x, target
    )
    np.testing.assert_array_equal(np.asarray(small), np.asarray(ref))


def test_padded_map_takes_pytrees_and_every_length():
    """``padded_map`` over a pytree: lax.map's values for N below, at, and above multiples
    of the batch (an elementwise function: exact), one leading axis of N out."""
    from mechppl.models.simulate import padded_map

    def f(e):
        return {"s": jnp.sin(e["a"]) * e["b"][0], "t": e["b"] ** 2}

    for n in (1, 63, 64, 65, 130):
        xs = {"a": jnp.linspace(0.0, 3.0, n), "b": jnp.arange(2.0 * n).reshape(n, 2)}
        got, want = padded_map(f, xs, 64), jax.lax.map(f, xs, batch_size=64)
        assert got["s"].shape == (n,) and got["t"].shape == (n, 2)
        for k in ("s", "t"):
            np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(want[k]))
