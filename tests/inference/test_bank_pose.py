"""The particle bank with an observed orientation (issue #23: Pose in the bank, the worlds
and the loop; ``docs/spatial.md``, "Orientation in the bank").

References (``tests/oracles/numpy_pose_evidence.py``, none of which reads mechppl):

* a lid with a known axis (+x), θ = (r, α₀) uniform on [0.05, 0.15] m × [−π, π): the
  evidence by a 2-D trapezoid over (r, α₀) of the per-step integrals over the leaf angle
  (position, transition and the orientation density with its Jacobian), converged to 1e-7
  nats (256 → 512 angle nodes, 64² → 96² window nodes: 115.764948 both). r ≤ 0.15 m
  keeps reach / r ≥ π, so every step reaches its nominal angle from any configuration;
* fixed and prismatic: the orientation factor is the known constant Σ_t log p(q_t | I).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
import pytest
from numpyro.distributions import constraints

from mechppl.inference.smc import ParticleBank
from mechppl.models import Mechanism
from mechppl.models.noise import Noise
from mechppl.models.pose import Pose
from mechppl.models.spatial import FIXED_3D, PRISMATIC_3D, REVOLUTE_3D
from mechppl.models.world import World
from tests.oracles.numpy_pose_evidence import hinge_log_evidence, rotation_log_density

#: the lid's radius prior [m] (reach / r ≥ π: steps independent given θ)
LID_RANGE = (0.05, 0.15)
#: the quadrature's value on lid_data() (converged to 1e-7; recomputed in the test)
LID_LOG_Z = 115.764948


class FixedAxisPrior(dist.Distribution):
    """θ = (tilt, azimuth, r, α₀) of revolute-3d with the axis fixed: r ~ U(lo, hi),
    α₀ ~ U(−π, π) (what the bank draws; the density is the (r, α₀) box's)."""

    support = constraints.real_vector

    def __init__(self, tilt, azimuth, lo, hi):
        self.c = (float(tilt), float(azimuth), float(lo), float(hi))
        super().__init__(batch_shape=(), event_shape=(4,))

    def sample(self, key, sample_shape=()):
        t, a, lo, hi = self.c
        k1, k2 = jax.random.split(key)
        r = jax.random.uniform(k1, sample_shape, minval=lo, maxval=hi)
        a0 = jax.random.uniform(k2, sample_shape, minval=-math.pi, maxval=math.pi)
        return jnp.stack([jnp.full_like(r, t), jnp.full_like(r, a), r, a0], -1)

    def log_prob(self, v):
        _, _, lo, hi = self.c
        ok = (v[..., 2] >= lo) & (v[..., 2] <= hi)
        return jnp.where(ok, -math.log((hi - lo) * 2 * math.pi), -jnp.inf)


def fixed_axis_prior() -> FixedAxisPrior:
    th = REVOLUTE_3D.from_explicit(pivot=(0, 0.12, 0), axis=(1, 0, 0))
    return FixedAxisPrior(th[0], th[1], *LID_RANGE)


class LidData(NamedTuple):
    targets: np.ndarray  # (10, 3) [m]
    obs: np.ndarray  # (10, 7): positions [m], quaternions (w, x, y, z)
    noise: Noise
    sigmas: tuple  # (σ_t, σ_o [m], σ_rot [rad])


def lid_data() -> LidData:
    """A lid about +x through (0, 0.12, 0), r = 0.12 m, 10 random pushes in the box, from
    the kinematic world with Pose(1 cm, 5°) and σ_t = 2 cm."""
    lid = Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0, 0.12, 0), axis=(1, 0, 0)))
    noise = Noise(0.02, 0.01)
    tg = np.random.default_rng(3).uniform(-0.15, 0.15, (10, 3))
    run = World(lid, noise=noise, observation=Pose(0.01, sigma_deg=5)).run(jax.random.key(7), tg)
    return LidData(tg, np.asarray(run.observations, float), noise, (0.02, 0.01, math.radians(5)))


@pytest.fixture(scope="module")
def lid():
    return lid_data()


@pytest.mark.slow
def test_the_quadrature_reference_is_converged(lid):
    """The oracle's value (recomputed; 10–20 s) is the cached one to 1e-5, which the bank's
    tests below hold against.

    ``PYTHONPATH=. python -m pytest -m slow tests/inference/test_bank_pose.py``"""
    z = hinge_log_evidence((1, 0, 0), lid.targets, lid.obs, *lid.sigmas, LID_RANGE)
    assert abs(z - LID_LOG_Z) < 1e-5


def test_the_oracle_rotation_density_is_the_pose_model(lid):
    """The oracle's SciPy density and Pose.log_prob_rotation agree (float64 to 1e-9 over
    the lid's observations against 20 random rotations)."""
    from scipy.spatial.transform import Rotation

    R64 = Rotation.from_rotvec(np.random.default_rng(0).normal(0, 0.3, (20, 3))).as_matrix()
    with jax.enable_x64():
        q = jnp.asarray(lid.obs[:, 3:], jnp.float64)
        f = jax.jit(lambda q, R: Pose(0.01, sigma_deg=5).log_prob_rotation(q, R))
        mine = f(q[:, None], jnp.asarray(R64)[None])
        ref = rotation_log_density(np.asarray(q)[:, None], R64[None], math.radians(5))
        assert np.max(np.abs(np.asarray(mine) - ref)) < 1e-9


def _evidence_check(lid, dtype, props, n):
    ctx = jax.enable_x64() if dtype == "float64" else _null()
    with ctx:
        for prop in props:
            bank = ParticleBank(
                (REVOLUTE_3D,),
                n,
                noise=lid.noise,
                priors=(fixed_axis_prior(),),
                proposal=prop,
                orientation_sigma_deg=5,
                dtype=dtype,
            )
            st, _ = bank.run_replicates(jax.random.key(0), lid.targets, lid.obs, 8)
            lz = np.asarray(bank.log_evidence(st), float)[0]
            se = lz.std(ddof=1) / math.sqrt(len(lz))
            slack = 0.0 if prop == "bootstrap" else 0.5 * lz.var(ddof=1)
            assert abs(lz.mean() - LID_LOG_Z) < 4 * se + slack + 0.02, (prop, lz)


def test_bank_evidence_with_orientation_against_quadrature(lid):
    """log Ẑ of the bootstrap bank with σ_rot = 5° (float32, 8 runs × 2000 particles) is
    within 4 se of the quadrature (measured at 10⁴: 115.79 ± 0.04 against 115.765)."""
    _evidence_check(lid, "float32", ("bootstrap",), 2000)


@pytest.mark.slow
def test_bank_evidence_with_orientation_float64_and_adapted(lid):
    """The same in float64 (bootstrap, 4000 particles), and ``proposal="adapted"`` in
    float32 (the turning lid then moves by the transition: the same estimator).

    ``PYTHONPATH=. python -m pytest -m slow tests/inference/test_bank_pose.py``"""
    _evidence_check(lid, "float64", ("bootstrap",), 4000)
    _evidence_check(lid, "float32", ("adapted",), 4000)


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


@pytest.mark.parametrize("dtype", ["float32", pytest.param("float64", marks=pytest.mark.slow)])
def test_fixed_and_prismatic_add_a_known_constant(lid, dtype):
    """For a grasp that does not turn the orientation factor is Σ_t log p(q_t | I) (the
    NumPy density) whatever θ and x: fixed-3d's log Ẑ is the position's plus it exactly,
    the adapted prismatic-3d's (same key, same θ draws) too, to float rounding."""
    ctx = jax.enable_x64() if dtype == "float64" else _null()
    tol = 1e-3 if dtype == "float32" else 1e-8
    with ctx:
        const = float(np.sum(rotation_log_density(lid.obs[:, 3:], np.eye(3), lid.sigmas[2])))
        out = {}
        for sd in (None, 5.0):
            bank = ParticleBank(
                (FIXED_3D, PRISMATIC_3D),
                200,
                noise=lid.noise,
                proposal="adapted",
                orientation_sigma_deg=sd,
                dtype=dtype,
            )
            obs = lid.obs if sd else lid.obs[:, :3]
            st, _ = bank.run(jax.random.key(1), lid.targets, obs)
            out[sd] = np.asarray(bank.log_evidence(st), float)
        fixed_pos = np.sum(
            -0.5 * np.sum(lid.obs[:, :3] ** 2, 1) / 0.01**2 - 1.5 * np.log(2 * np.pi * 0.01**2)
        )
        assert abs(out[None][0] - fixed_pos) < tol * abs(fixed_pos)
        assert np.all(np.abs(out[5.0] - out[None] - const) < tol * max(1.0, abs(const)))


def test_mh_target_with_orientation_differs_by_a_constant(lid):
    """Where MH runs exactly under an observed orientation (a grasp that does not turn:
    prismatic-3d), its target is the position-only target plus a θ-independent constant,
    so its moves are the position-only moves (float64, same key: identical θ), and those
    leave the posterior invariant (tests/inference/test_bank_3d_exact.py). A turning grasp
    (revolute-3d) has no exact move and no adapted proposal: it moves by the transition
    and is jittered (flagged), as the latches are."""
    with jax.enable_x64():
        th = {}
        for sd in (None, 5.0):
            bank = ParticleBank(
                (PRISMATIC_3D,),
                100,
                noise=lid.noise,
                proposal="adapted",
                rejuvenation="mh",
                orientation_sigma_deg=sd,
                dtype="float64",
            )
            obs = lid.obs if sd else lid.obs[:, :3]
            st, _ = bank.run(jax.random.key(2), lid.targets, obs)
            assert int(st.types[0].n_accepted) > 0
            th[sd] = np.asarray(st.types[0].theta)
        assert np.array_equal(th[None], th[5.0])
    boot = ParticleBank((REVOLUTE_3D, PRISMATIC_3D), 10, rejuvenation="mh", orientation_sigma_deg=5)
    assert boot.rejuvenation_moves == ("jitter", "mh")
    adapted = ParticleBank(
        (REVOLUTE_3D, PRISMATIC_3D),
        10,
        proposal="adapted",
        rejuvenation="mh",
        orientation_sigma_deg=5,
    )
    assert adapted.proposals == ("bootstrap", "adapted")
    assert adapted.rejuvenation_moves == ("jitter", "mh")


def test_the_unexplained_floor_adds_the_orientation_part():
    """The floor is the position's χ²(3) floor plus the orientation's χ²(3) floor at σ_rot
    (−q/2 − (3/2) log 2πσ², q = χ²₃ isf(1e-6) = 30.66), and a turned grasp the types
    cannot explain is flagged while the position alone is not."""
    from scipy.stats import chi2

    q = chi2.isf(1e-6, 3)
    s = math.radians(5)
    bank = ParticleBank((FIXED_3D,), 10, noise=Noise(0.01, 0.01), orientation_sigma_deg=5)
    want = (-q / 2 - 1.5 * math.log(2 * math.pi * 0.01**2)) + (
        -q / 2 - 1.5 * math.log(2 * math.pi * s**2)
    )
    assert abs(bank.unexplained_floor - want) < 1e-9
    turned = Pose.pack(jnp.zeros(3), jnp.asarray([math.cos(0.5), math.sin(0.5), 0.0, 0.0]))
    st = bank.init(jax.random.key(0))
    with pytest.warns(Warning, match="explain"):
        st = bank.update(jax.random.key(1), st, jnp.zeros(3), turned)
    assert int(st.n_unexplained) == 1


def test_refusals_and_the_pose_argument():
    """A Pose observation sets orientation_sigma_deg (the position model stays
    bank.observation; a Pose without sigma_deg is the position-only bank, equal to it);
    disagreeing σ, an observation of the wrong width, a non-unit quaternion, and the grid
    and quadrature filters are refused with messages that say what to do."""
    from mechppl.inference.grid import GridFilter
    from mechppl.inference.quadrature import QuadratureFilter
    from mechppl.models.observation import Gaussian
    from mechppl.models.registry import REVOLUTE

    noise = Noise(0.02, 0.01)
    a = ParticleBank((FIXED_3D,), 10, noise=noise, observation=Pose(Gaussian(0.01), sigma_deg=4))
    assert a.orientation_sigma_deg == pytest.approx(4.0) and a.observation == Gaussian(0.01)
    assert a.obs_dim == 7 and a.pose.orientation
    assert ParticleBank((FIXED_3D,), 10, noise=noise, observation=Pose(0.01)) == ParticleBank(
        (FIXED_3D,), 10, noise=noise
    )
    with pytest.raises(ValueError, match="disagree"):
        ParticleBank(
            (FIXED_3D,), 10, noise=noise, observation=Pose(0.01, 4), orientation_sigma_deg=5
        )
    with pytest.raises(ValueError, match="above 30"):
        ParticleBank((FIXED_3D,), 10, noise=noise, orientation_sigma_deg=45)
    st = a.init(jax.random.key(0))
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        a.update(jax.random.key(0), st, jnp.zeros(3), jnp.zeros(3))
    with pytest.raises(ValueError, match="unit length"):
        a.update(jax.random.key(0), st, jnp.zeros(3), jnp.asarray([0, 0, 0, 1.1, 0, 0, 0]))
    with pytest.raises(ValueError, match="positions only.*particle bank"):
        GridFilter([Mechanism(REVOLUTE, (0.3, 0.0))], observation=Pose(0.01, sigma_deg=5))
    with pytest.raises(ValueError, match="positions only.*particle bank"):
        QuadratureFilter(observation=Pose(0.01, sigma_deg=5))


def test_the_world_reports_orientation(lid):
    """R_obs = R_true Exp(ε): the world's quaternions against the true leaf's rotation give
    Σ θ²/σ² ~ σ² χ²(3·T) within 4 sd (T = 60 pushes); the positions are the position-only
    world's draws with the same key, bit for bit."""
    lid_m = Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0, 0.12, 0), axis=(1, 0, 0)))
    tg = np.random.default_rng(5).uniform(-0.15, 0.15, (60, 3))
    noise = Noise(0.02, 0.01)
    pose = World(lid_m, noise=noise, observation=Pose(0.01, sigma_deg=5)).run(jax.random.key(3), tg)
    plain = World(lid_m, noise=noise).run(jax.random.key(3), tg)
    assert pose.observations.shape == (60, 7)
    assert np.array_equal(pose.observations[:, :3], plain.observations)
    R = np.asarray(
        jax.vmap(lambda x: REVOLUTE_3D.orientation(lid_m.theta_array, x))(
            jnp.asarray(pose.configs[1:])
        ),
        float,
    )
    ll = rotation_log_density(pose.observations[:, 3:], R, math.radians(5))
    # invert the density for θ²: ll = −θ²/2σ² − c − log sinc²(θ/2) ≈ −θ²/2σ² − c + θ²/12
    s = math.radians(5)
    c = 1.5 * math.log(2 * math.pi * s**2)
    th2 = (-(ll + c)) / (0.5 / s**2 - 1 / 12)
    stat = float(np.sum(th2) / s**2)
    k = 3 * 60
    assert abs(stat - k) < 4 * math.sqrt(2 * k)


def test_docs_orientation_loop_example_runs(capsys):
    """docs/spatial.md's fourth Python block (the closed loop with the orientation observed)
    runs as written: (6, 7) observations (position and quaternion) and the lid named."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "spatial.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```", doc, re.S | re.M)
    exec(compile(blocks[3], "docs/spatial.md", "exec"), {})
    assert capsys.readouterr().out.strip() == "(6, 7) [0. 0. 1.]"


def test_run_filter_takes_a_pose_banks_observations(lid):
    """``run_filter`` takes (T, 3) targets and (T, 7) observations for a bank that observes
    the orientation, and reaches the bank's own ``run`` (same key: the same log Ẑ to 1e-5);
    planar widths, or positions without the quaternion, are refused naming both shapes."""
    from mechppl.inference.run import run_filter

    bank = ParticleBank(
        (REVOLUTE_3D,), 200, noise=lid.noise, priors=(fixed_axis_prior(),), orientation_sigma_deg=5
    )
    key = jax.random.key(0)
    final, trace = run_filter(bank, key, lid.targets, lid.obs)
    own, _ = bank.run(key, lid.targets, lid.obs)
    lz, ref = (float(np.asarray(bank.log_evidence(s))[0]) for s in (final, own))
    assert np.isfinite(lz) and abs(lz - ref) < 1e-5 * abs(ref), (lz, ref)
    assert trace.log_evidence.shape == (11, 1)
    with pytest.raises(ValueError, match=r"\(T, 3\) and \(T, 7\).*got \(10, 3\) and \(10, 3\)"):
        run_filter(bank, key, lid.targets, lid.obs[:, :3])
    with pytest.raises(ValueError, match=r"\(T, 3\) and \(T, 7\)"):
        run_filter(bank, key, lid.targets[:, :2], lid.obs)
