"""The pose-aware one-step-ahead predictive check (issue #23: observed orientation through
``identify``; ``docs/spatial.md``, "Orientation through identify and the Identifier").

A bank that observes the orientation is checked in (D + 3) coordinates per push: the
position, then the rotation vector of the observed and each drawn quaternion relative to
the draws' mean orientation. Reference: ``tests/oracles/numpy_pose_check.py`` (SciPy
rotations, float64), fed the very draws the check made (its key convention replayed).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from scipy import stats

from mechppl.analysis.model_quality import sampled_check
from mechppl.inference.smc import ParticleBank
from mechppl.models import Mechanism
from mechppl.models.noise import Noise
from mechppl.models.pose import Pose
from mechppl.models.spatial import PRISMATIC_3D, REVOLUTE_3D
from mechppl.models.world import World
from tests.inference.test_bank_pose import fixed_axis_prior
from tests.oracles.numpy_pose_check import step_residual

T = 4  # pushes of the small lid log
N_DRAWS = 64  # predictive draws per push (the check's num_samples)
SIGMA_DEG = 5.0


def lid_log(T=T, seed=3):
    """A lid about +x through (0, 0.12, 0), r = 0.12 m; T random pushes in the box; the
    kinematic world with Pose(1 cm, 5°), σ_t = 2 cm."""
    lid = Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0, 0.12, 0), axis=(1, 0, 0)))
    tg = np.random.default_rng(seed).uniform(-0.15, 0.15, (T, 3))
    world = World(lid, noise=Noise(0.02, 0.01), observation=Pose(0.01, sigma_deg=SIGMA_DEG))
    return tg, np.asarray(world.run(jax.random.key(7 + seed), tg).observations, float)


@pytest.fixture(scope="module")
def setup():
    bank = ParticleBank(
        (REVOLUTE_3D,),
        300,
        noise=Noise(0.02, 0.01),
        priors=(fixed_axis_prior(),),
        orientation_sigma_deg=SIGMA_DEG,
    )
    tg, ob = lid_log()
    check = sampled_check(bank, jax.random.key(11), tg, ob, num_samples=N_DRAWS)
    return bank, tg, ob, check


def _replayed_draws(bank, key, tg, ob):
    """The predictive draws the check made, by its key convention (sampled_check's
    docstring), one push at a time (jitted: one program per function)."""
    sample = jax.jit(jax.vmap(bank.sample_observation, in_axes=(0, None, None)))
    update = jax.jit(bank.update)
    key, k0 = jax.random.split(key)
    s = bank.init(k0)
    out = []
    for t in range(tg.shape[0]):
        key, ks, ku = jax.random.split(key, 3)
        tgt = np.asarray(tg[t], np.float32)
        out.append(np.asarray(sample(jax.random.split(ks, N_DRAWS), s, tgt), float))
        s = update(ku, s, tgt, np.asarray(ob[t], np.float32))
    return out


def test_check_is_the_numpy_reference_in_tangent_coordinates(setup):
    """Residuals (T, 6) and PIT of the check against the SciPy oracle on the same draws:
    residuals to 2e-3 (float32 against float64), each PIT within one draw's step 1/N (a
    coordinate within rounding of the observation's); χ² on 6T dof, its p-value the
    χ²(6T) tail."""
    bank, tg, ob, check = setup
    draws = _replayed_draws(bank, jax.random.key(11), tg, ob)
    ref = [step_residual(d, o, 3) for d, o in zip(draws, ob, strict=True)]
    res = np.stack([r for r, _ in ref])
    pit = np.stack([p for _, p in ref])
    assert check.residuals.shape == (T, 6) and check.dof == 6 * T
    np.testing.assert_allclose(check.residuals, res, atol=2e-3, rtol=2e-3)
    assert np.max(np.abs(check.pit - pit)) <= 1.0 / N_DRAWS + 1e-9
    assert check.chi2 == pytest.approx(float(np.sum(check.residuals**2)), rel=1e-12)
    assert check.p_value == pytest.approx(stats.chi2.sf(check.chi2, 6 * T), rel=1e-9)
    # the orientation part is not the raw quaternion: the reference's rotation vector of
    # the observation [rad] is ≲ a few σ_rot, the residual's last three coordinates O(1)
    assert np.all(np.abs(res[:, 3:]) < 6), res


def test_tangent_coordinates_are_the_scipy_reference():
    """tangent_coordinates (jitted, float32) against the SciPy oracle (float64) on 64
    synthetic pose draws about a rotation of 40°, each quaternion's sign random: to 1e-5."""
    from scipy.spatial.transform import Rotation

    from mechppl.analysis.model_quality import tangent_coordinates
    from tests.oracles.numpy_pose_check import tangent_coordinates as ref_coordinates

    rng = np.random.default_rng(0)
    base = Rotation.from_rotvec([0.4, -0.5, 0.3])
    rots = base * Rotation.from_rotvec(rng.normal(0, 0.1, (65, 3)))
    q = rots.as_quat()[:, [3, 0, 1, 2]] * rng.choice([-1.0, 1.0], (65, 1))
    poses = np.concatenate([rng.normal(0, 0.05, (65, 3)), q], 1)
    draws, ob = poses[:64], poses[64]
    got = jax.jit(tangent_coordinates, static_argnums=2)(np.float32(draws), np.float32(ob), 3)
    want = ref_coordinates(draws, ob, 3)
    np.testing.assert_allclose(got[0], want[0], atol=1e-5)
    np.testing.assert_allclose(got[1], want[1], atol=1e-5)
    # flipping the observation's sign moves nothing
    again = ref_coordinates(draws, np.concatenate([ob[:3], -ob[3:]]), 3)
    np.testing.assert_allclose(again[1], want[1], atol=1e-12)


def test_the_sign_of_an_observed_quaternion_does_not_matter(setup):
    """q and −q are the same rotation: flipping the observed quaternions of pushes 1 and 3
    leaves the check's numbers (same key) unchanged to float32 rounding."""
    bank, tg, ob, check = setup
    flipped = ob.copy()
    flipped[[0, 2], 3:] *= -1
    again = sampled_check(bank, jax.random.key(11), tg, flipped, num_samples=N_DRAWS)
    np.testing.assert_allclose(again.residuals, check.residuals, atol=1e-4)
    np.testing.assert_array_equal(again.pit, check.pit)
    assert again.log_score == pytest.approx(check.log_score, abs=1e-3)


#: logs of the statistical check, and the most flagged among them a calibrated check
#: allows: flagged = χ² or KS p < 0.01, nominally ≤ 2 %; even at a 5 % rate P(X ≥ 4) of
#: Binomial(20, 0.05) is 0.016
N_LOGS, MAX_FALSE_ALARMS = 20, 3


@pytest.fixture(scope="module")
def from_the_model():
    """N_LOGS logs of 8 pushes from lids drawn from the bank's own prior (the axis +x, r ~
    U(0.05, 0.15) m, α₀ uniform: ``fixed_axis_prior``), the world's noise the filter's.

    The known axis keeps the bank accurate at 500 particles: under the full 4-parameter
    prior (axis uniform on S², r ~ U(0.1, 0.4) m) the bootstrap bank's predictive is too
    narrow — 11 of 20 such logs flagged with the orientation, 7 of 20 by position alone —
    which is the bank's particle error, not the check's (docs/spatial.md)."""
    prior = fixed_axis_prior()
    thetas = np.asarray(prior.sample(jax.random.key(5), (N_LOGS,)))
    noise = Noise(0.01, 0.01)
    logs = []
    for i, th in enumerate(thetas):
        world = World(
            Mechanism(REVOLUTE_3D, tuple(th)), noise=noise, observation=Pose(0.01, SIGMA_DEG)
        )
        tg = np.random.default_rng(100 + i).uniform(-0.12, 0.12, (8, 3))
        logs.append((tg, np.asarray(world.run(jax.random.key(i), tg).observations, float)))
    return prior, noise, logs


def test_logs_from_the_model_pass_and_a_drawer_fails_them(from_the_model):
    """Calibration: of 20 lid logs simulated from the model (the bank's prior, its noise)
    at most 3 are flagged by the revolute-3d check; the prismatic-3d check flags at least
    18 of the same logs (a drawer's grasp does not turn, and its line misses the arc).
    Measured: 2 and 20 of 20 (500 particles, 256 draws; 1 of 20 at 3000 particles, and
    0 of 20 by the position-only check of the same logs)."""
    prior, noise, logs = from_the_model
    rev = ParticleBank(
        (REVOLUTE_3D,), 500, noise=noise, priors=(prior,), orientation_sigma_deg=SIGMA_DEG
    )
    pri = ParticleBank((PRISMATIC_3D,), 500, noise=noise, orientation_sigma_deg=SIGMA_DEG)
    flag_rev = [sampled_check(rev, jax.random.key(i), *lg).flagged for i, lg in enumerate(logs)]
    flag_pri = [sampled_check(pri, jax.random.key(i), *lg).flagged for i, lg in enumerate(logs)]
    print(f"revolute-3d flagged {sum(flag_rev)}/{N_LOGS}; prismatic-3d {sum(flag_pri)}/{N_LOGS}")
    assert sum(flag_rev) <= MAX_FALSE_ALARMS, flag_rev
    assert sum(flag_pri) >= N_LOGS - 2, flag_pri
