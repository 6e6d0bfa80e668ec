"""The NumPyro program with the grasp's orientation observed (issue #23 item 2: "every
filter and the NumPyro programs use it"): ``mechanism_program(..., observation=Pose(σ_o,
sigma_deg=σ_rot))`` samples ``"obs"`` (T, D + 4) from :class:`~mechppl.models.pose.
PoseDistribution`.

Reference, independent of mechppl: a lid's handle and grasp rotation by SciPy — the
start point (the origin) turned about the hinge axis through the pivot by β = x − α₀, and
the grasp rotated by the same β — and the rotation density of
``tests/oracles/numpy_pose_evidence.py`` (SciPy rotations) plus a NumPy Gaussian.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_pose_evidence import rotation_log_density
from numpyro import handlers
from scipy.spatial.transform import Rotation

from mechppl.models.noise import Noise
from mechppl.models.pose import Pose
from mechppl.models.program import mechanism_program
from mechppl.models.spatial import REVOLUTE_3D

PIVOT, AXIS = np.array([0.0, 0.2, 0.0]), np.array([1.0, 0.0, 0.0])
LID = REVOLUTE_3D.from_explicit(pivot=PIVOT, axis=AXIS)
TARGETS = np.array([[0.0, 0.05, 0.1], [0.0, 0.1, 0.15], [0.0, 0.0, 0.05], [0.0, -0.05, 0.0]])
NOISE = Noise(0.01, 0.01)
POSE = Pose(0.01, sigma_deg=5.0)


def test_program_samples_and_scores_poses_like_the_reference():
    @jax.jit  # one program, not one per primitive
    def trace(theta, targets):
        model = handlers.seed(handlers.condition(mechanism_program, {"theta": theta}), 3)
        tr = handlers.trace(model).get_trace(REVOLUTE_3D, targets, NOISE, observation=POSE)
        ll = jnp.sum(tr["obs"]["fn"].log_prob(tr["obs"]["value"]))
        return tr["obs"]["value"], tr["x"]["value"][:, 0], ll

    with jax.enable_x64(True):
        obs, x, ll = (np.asarray(a) for a in trace(jnp.asarray(LID), jnp.asarray(TARGETS)))
        ll = float(ll)
    assert obs.shape == (4, 7)
    np.testing.assert_allclose(np.linalg.norm(obs[:, 3:], axis=1), 1.0, atol=1e-12)
    ref = 0.0
    for t in range(4):
        turn = Rotation.from_rotvec(AXIS * (x[t] - LID[3]))
        h = PIVOT + turn.apply(-PIVOT)  # the origin turned about the axis through the pivot
        d = obs[t, :3] - h
        ref += -0.5 * d @ d / 0.01**2 - 1.5 * np.log(2 * np.pi * 0.01**2)
        ref += float(rotation_log_density(obs[t, 3:], turn.as_matrix(), np.radians(5.0)))
    assert ll == pytest.approx(ref, abs=1e-8)


def test_predictive_draws_and_shape_refusals():
    from numpyro.infer import Predictive

    pred = Predictive(mechanism_program, num_samples=3)
    out = pred(jax.random.key(0), REVOLUTE_3D, jnp.asarray(TARGETS), NOISE, observation=POSE)
    assert out["obs"].shape == (3, 4, 7)
    np.testing.assert_allclose(
        np.linalg.norm(np.asarray(out["obs"])[..., 3:], axis=-1), 1.0, atol=1e-5
    )
    with pytest.raises(ValueError, match=r"obs must have shape \(4, 7\).*quaternion"):
        handlers.seed(mechanism_program, 0)(
            REVOLUTE_3D, jnp.asarray(TARGETS), NOISE, jnp.zeros((4, 3)), observation=POSE
        )
    with pytest.raises(ValueError, match="sigma|σ"):
        handlers.seed(mechanism_program, 0)(
            REVOLUTE_3D, jnp.asarray(TARGETS), Noise(0.01, 0.02), observation=POSE
        )
    with pytest.raises(ValueError, match="grasp rotation"):
        POSE.distribution(jnp.zeros(3))
