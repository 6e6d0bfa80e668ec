"""The JAX controller against an independent one-state-at-a-time NumPy implementation."""

import jax
import numpy as np
import numpy_kinematics as nk  # tests/oracles, on sys.path via tests/conftest.py
import pytest
from numpy_kinematics import reference_step

from mechppl.models import LATCH1, LATCH2, PRISMATIC, REVOLUTE, batch_step

N = 60


def _states(kind, key, n=N):
    k1, k2, k3 = jax.random.split(key, 3)
    theta = kind.default_prior().sample(k1, (n,))
    x0 = jax.vmap(kind.start)(theta)
    targets = jax.random.uniform(k3, (n, 2), minval=-0.15, maxval=0.15)
    # first push from the start, then a second push from wherever that led
    x1 = batch_step(kind)(theta, x0, targets)
    targets2 = jax.random.uniform(k2, (n, 2), minval=-0.15, maxval=0.15)
    return theta, x1, targets2


@pytest.mark.parametrize("kind", [REVOLUTE, PRISMATIC, LATCH1, LATCH2], ids=lambda k: k.name)
def test_jax_step_matches_numpy_reference(kind, key):
    theta, x, targets = _states(kind, jax.random.fold_in(key, 11))
    got = np.asarray(jax.vmap(kind.handle)(theta, batch_step(kind)(theta, x, targets)))
    ref = []
    for th, xx, tt in zip(np.asarray(theta), np.asarray(x), np.asarray(targets), strict=True):
        xr = reference_step(kind.name, th, xx, tt)
        ref.append(np.asarray(kind.handle(th, xr)))
    err = np.linalg.norm(got - np.array(ref), axis=1)
    # float32 (JAX) vs float64 (NumPy) over 100 sub-steps; contacts may flip at a wall
    assert np.median(err) < 1e-5
    assert np.mean(err < 1e-3) >= 0.95, err.max()


def test_numpy_latch1_ports_agree(key):
    """The oracle's two latch-1 forms (per-state scalar, vectorised) give the same step, on
    states after a first push (some in the catch) and on perturbed start states."""
    n = 400
    # the states of _states, but the first push by the oracle's vectorised form (which the
    # JAX step matches, test above): no compile of the JAX step at this size
    k1, k2, k3 = jax.random.split(key, 3)
    theta = np.asarray(LATCH1.default_prior().sample(k1, (n,)), float)
    first = np.asarray(jax.random.uniform(k3, (n, 2), minval=-0.15, maxval=0.15), float)
    x = nk.l1_step(theta, nk.l1_start(theta), first)
    targets = np.asarray(jax.random.uniform(k2, (n, 2), minval=-0.15, maxval=0.15), float)
    rng = np.random.default_rng(0)
    x = np.concatenate([x, nk.l1_start(theta) + rng.normal(0.0, [0.05, 0.03], (n, 2))])
    theta, targets = np.concatenate([theta, theta]), np.concatenate([targets, targets[::-1]])
    x = nk.l1_project(theta, x)
    scalar = np.array([reference_step("latch-1", *a) for a in zip(theta, x, targets, strict=True)])
    vec = nk.l1_step(theta, x, targets)  # per-row targets (2n, 2) broadcast like (2,)
    err = np.linalg.norm(nk.l1_handle(theta, scalar) - nk.l1_handle(theta, vec), axis=1)
    assert np.mean(err < 1e-9) >= 0.99, np.sort(err)[-5:]
