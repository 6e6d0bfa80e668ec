"""The MuJoCo world reports the grasp's orientation (issue #23: Pose in the worlds).

The handle body's rotation relative to its start, from MuJoCo's body quaternion, is what
``kind.orientation`` predicts at the configuration the physics reached: a lid (hinge about
+x, turned 3–47°), a planar door (7–9°) and a drawer at a heading (no turn), each observed
at σ_rot = 0.1°, so the angle between the two is noise: below 0.5° (≈ 4.5 σ_rot·χ₃'s
scale; measured 0.16–0.23°).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")

from mechppl.models import Mechanism  # noqa: E402
from mechppl.models.noise import Noise  # noqa: E402
from mechppl.models.pose import Pose  # noqa: E402
from mechppl.models.registry import REVOLUTE  # noqa: E402
from mechppl.models.rotation import quat_to_matrix  # noqa: E402
from mechppl.models.spatial import PRISMATIC_3D, REVOLUTE_3D  # noqa: E402
from mechppl.physics import PhysicsWorld  # noqa: E402

CASES = [
    (
        Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0, 0.2, 0), axis=(1, 0, 0))),
        [[0, 0.05, 0.1], [0, 0.1, 0.12], [0, -0.05, 0.0]],
    ),
    (Mechanism(REVOLUTE, (0.3, 0.5)), [[0.05, 0.1], [0.1, 0.12]]),
    (
        Mechanism(PRISMATIC_3D, PRISMATIC_3D.from_explicit(direction=(0.8, 0.6, 0))),
        [[0.1, 0.05, 0.0]],
    ),
]


@pytest.mark.parametrize("case", range(len(CASES)), ids=["lid", "door", "drawer"])
def test_physics_orientation_is_the_kinematic_one(case):
    m, tg = CASES[case]
    w = PhysicsWorld(m, noise=Noise(0, 0.001), observation=Pose(0.001, sigma_deg=0.1))
    run = w.run(jax.random.key(0), np.asarray(tg, float))
    assert run.observations.shape == (len(tg), m.kind.dim + 4)
    for t in range(len(tg)):
        Rk = np.asarray(m.kind.orientation(m.theta_array, jnp.asarray(run.configs[t + 1])))
        Ro = np.asarray(quat_to_matrix(jnp.asarray(run.observations[t, -4:])))
        ang = np.degrees(np.arccos(np.clip((np.trace(Rk.T @ Ro) - 1) / 2, -1, 1)))
        assert ang < 0.5, (m.kind.name, t, ang)
