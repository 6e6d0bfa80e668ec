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


def test_predictive_kernel_is_the_pose_model_on_the_points():
    """``predictive_kernel`` on a made-up predictive (no filter run): with rotations it
    scores and draws with ``filt.pose`` at each point's handle and rotation; without, with
    ``filt.observation`` alone."""
    from types import SimpleNamespace

    from mechppl.actions import predictive_kernel
    from mechppl.inference.base import Predictive
    from mechppl.models.observation import Gaussian
    from mechppl.models.pose import Pose

    pose = Pose(0.01, sigma_deg=5.0)
    filt = SimpleNamespace(observation=Gaussian(0.01), pose=pose)
    h = jnp.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    c, s = np.cos(0.3), np.sin(0.3)
    R = jnp.array([np.eye(3), [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]])
    o = jnp.array([0.1, 0.0, 0.0, c, 0.0, 0.0, 0.0])
    o = o.at[3:].set(jnp.array([np.cos(0.15), 0.0, 0.0, np.sin(0.15)]))
    sample, log_prob = predictive_kernel(
        filt, Predictive(h[None], jnp.zeros((1, 2)), jnp.zeros(2, int), R[None])
    )
    sample0, log_prob0 = predictive_kernel(
        filt, Predictive(h[None], jnp.zeros((1, 2)), jnp.zeros(2, int))
    )

    @jax.jit  # one program, not one per primitive
    def run(o, h, R):
        return (
            log_prob(o, h, R),
            pose.log_prob(o, h, R),
            sample(jax.random.key(0), h, R, 1),
            log_prob0(o[:3], h, None),
            Gaussian(0.01).log_prob(o[:3], h),
        )

    lp, ref, draw, lp0, ref0 = run(o, h, R)
    np.testing.assert_allclose(lp, ref, rtol=1e-6)
    assert float(lp[1]) > float(lp[0]) + 10  # the turned point explains the turned grasp
    assert draw.shape == (7,)
    np.testing.assert_allclose(lp0, ref0, rtol=1e-6)
