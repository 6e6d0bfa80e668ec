"""The JAX controller against an independent one-state-at-a-time NumPy implementation."""

import jax
import numpy as np
import pytest

from mechppl.models import LATCH1, LATCH2, PRISMATIC, REVOLUTE, batch_step
from mechppl.models.reference import reference_step

N = 60


def _states(kind, key):
    k1, k2, k3 = jax.random.split(key, 3)
    theta = kind.default_prior().sample(k1, (N,))
    x0 = jax.vmap(kind.start)(theta)
    targets = jax.random.uniform(k3, (N, 2), minval=-0.15, maxval=0.15)
    # first push from the start, then a second push from wherever that led
    x1 = batch_step(kind)(theta, x0, targets)
    targets2 = jax.random.uniform(k2, (N, 2), minval=-0.15, maxval=0.15)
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
