"""Action choice values the observed orientation (issue #23 item 3: "every strategy ...
working through the predictive"): a particle bank with ``orientation_sigma_deg`` hands the
entropy and infogain strategies a predictive with the grasp's rotations
(``Predictive.orientations``), scored with the bank's whole ``Pose`` model
(``mechppl.actions.predictive_kernel``).

The case: a hinge or a drawer (revolute-3d vs prismatic-3d, uniform directions), the
positions made uninformative (σ_obs = 5 m). By position alone no push can tell them apart:
the information gain about the type is 0 (the two predictives are the same 5-m blur, to
~1e-4 nats). Observing the orientation at 2°, a push tells whether the grasp turned — a
door's leaf turns, a drawer's does not — so the gain is positive, and bounded by the type
entropy log 2 = 0.693 nats.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

TARGETS = jnp.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.1], [0.07, 0.07, 0.0]])


@pytest.fixture(scope="module")
def banks():
    from mechppl.inference.smc import ParticleBank
    from mechppl.models.noise import Noise
    from mechppl.models.registry import get_type

    types = (get_type("revolute-3d"), get_type("prismatic-3d"))
    out = {}
    for sd in (None, 2.0):
        b = ParticleBank(types, noise=Noise(0.01, 5.0), n_particles=200, orientation_sigma_deg=sd)
        out[sd] = (b, b.init(jax.random.PRNGKey(0)))
    return out


def test_predictive_carries_the_grasp_rotations(banks):
    b, st = banks[2.0]
    pred = b.predictive(jax.random.PRNGKey(1), st, TARGETS)
    assert pred.orientations.shape == pred.handles.shape[:2] + (3, 3)
    R = np.asarray(pred.orientations, float)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5
    )
    # the drawer's points (hypothesis 1) never turn: the identity rotation
    drawer = np.asarray(pred.hypothesis) == 1
    np.testing.assert_allclose(
        R[:, drawer], np.broadcast_to(np.eye(3), R[:, drawer].shape), atol=1e-6
    )
    b0, st0 = banks[None]
    assert b0.predictive(jax.random.PRNGKey(1), st0, TARGETS).orientations is None


def test_infogain_values_the_orientation(banks):
    from mechppl.actions import infogain_scores

    ig = {
        sd: np.asarray(
            jax.jit(infogain_scores, static_argnums=(0, 4))(
                b, jax.random.PRNGKey(1), st, TARGETS, 16
            )
        )
        for sd, (b, st) in banks.items()
    }
    assert np.all(np.abs(ig[None]) < 5e-3), ig[None]
    assert np.all(ig[2.0] > 0.1) and np.all(ig[2.0] < math.log(2) + 0.05), ig[2.0]
