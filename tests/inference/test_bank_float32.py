"""The particle bank in float32 at scale (issue #8 item 0): no particle of weight zero is
ever resampled, a float32 bank runs with ``jax_enable_x64`` on, and the evidence at
3e5 particles on data that kill most particles matches the quadrature oracle."""

import math
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import smc_oracles as oracle  # noqa: E402  (tests/inference is on sys.path under pytest)

from mechppl.inference.evidence import pooled_log_evidence
from mechppl.inference.smc import ParticleBank
from mechppl.models import PRISMATIC, World, get_instance, get_noise

NOISE = get_noise("thesis-ch5")  # filter σ_trans 0.10 m, σ_obs 0.01 m; world 0.025 / 0.01
ST, SO = NOISE.filter
#: 8 absolute pushes around the workspace
T8 = np.array(
    [
        [0.12, 0.0],
        [0.12, -0.12],
        [0.0, -0.12],
        [-0.12, 0.12],
        [0.0, 0.12],
        [0.12, 0.12],
        [-0.12, 0.0],
        [0.0, 0.0],
    ]
)


@pytest.fixture(scope="module")
def revolute_obs():
    """Table 3.2's revolute pushed through T8 (world noise of ch. 5, seed 7)."""
    w = World(get_instance("table-3.2/revolute"), noise=NOISE.world)
    return w.run(jax.random.key(7), T8).observations


def test_resampling_never_revives_a_dead_particle():
    # 1e6 prismatic particles of which 99 % have weight exactly 0 (log W = −∞): the next
    # update resamples (ESS < n/2), and every particle's ancestor — its Eve index, since
    # the prior's Eves are 0..n-1 — must be a live one. Before the fix ~45 came back.
    n = 1_000_000
    bank = ParticleBank(types=(PRISMATIC,), n_particles=n)
    s = bank.init(jax.random.key(0))
    rng = np.random.default_rng(1)
    live = rng.choice(n, n // 100, replace=False)
    lw = np.full(n, -np.inf, np.float32)
    lw[live] = rng.normal(0.0, 2.0, live.size)
    lw[live] -= np.logaddexp.reduce(lw[live].astype(float))
    tp = s.types[0]
    tp = tp._replace(log_w=jnp.asarray(lw), ess=jnp.float32(1.0 / np.sum(np.exp(2.0 * lw))))
    s = s._replace(types=(tp,))
    s2 = bank.update(jax.random.key(2), s, jnp.array([0.12, 0.0]), jnp.array([0.1, 0.01]))
    assert bool(s2.types[0].resampled)
    eve = np.asarray(s2.types[0].eve)
    assert np.count_nonzero(np.isneginf(lw[eve])) == 0
    # and the live ones keep their share: the heaviest live particle's copies ≈ n W
    top = live[np.argmax(lw[live])]
    assert abs(np.count_nonzero(eve == top) - n * math.exp(lw[top])) <= 1.0


@pytest.mark.slow  # x64 by default: test_smc's float64 bank and test_validation's world
def test_float32_bank_runs_under_x64():
    # With x64 on, model code such as `config_scale`'s `jnp.ones` (free, prismatic, latch)
    # and fixed's handle are float64; the bank used to carry that into its scan and raise
    # a carry-dtype TypeError. x64 is process-global, so this runs in a subprocess with
    # JAX_ENABLE_X64=1 (latch-1, same cause as free, is left out to save compile time).
    code = (
        "import jax, numpy as np\n"
        "assert jax.config.jax_enable_x64\n"
        "from mechppl.inference.smc import ParticleBank\n"
        "b = ParticleBank(types=('free', 'fixed', 'revolute', 'prismatic'), n_particles=300,\n"
        "                 dtype='float32')\n"
        "tg = [[0.12, 0.0], [0.12, -0.12], [0.0, -0.12]]\n"
        "ob = [[0.1, 0.01], [0.11, -0.09], [0.02, -0.1]]\n"
        "s, tr = b.run(jax.random.key(0), tg, ob)\n"
        "s2 = b.update(jax.random.key(1), s, [0.0, 0.0], [0.0, 0.01])\n"
        "o = b.sample_observation(jax.random.key(2), s2, [0.12, 0.0])\n"
        "nom = b.nominal_observations(s2, [0.12, 0.0])\n"
        "dts = {str(a.dtype) for tp in s2.types for a in (tp.theta, tp.x, tp.log_w, tp.log_z)}\n"
        "print(sorted(dts), tr.log_evidence.dtype, o.dtype, nom.dtype)\n"
        "print(repr(float(tr.log_evidence[-1, 1])), bool(np.all(np.isfinite(tr.log_evidence))))\n"
    )
    env = {**__import__("os").environ, "JAX_ENABLE_X64": "1"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    line1, line2 = res.stdout.strip().splitlines()
    assert line1 == "['float32'] float32 float32 float32"
    lz_fixed, finite = line2.split()
    assert finite == "True"
    ref = oracle.fixed_log_z(None, np.array([[0.1, 0.01], [0.11, -0.09], [0.02, -0.1]]), ST, SO)
    assert float(lz_fixed) == pytest.approx(ref, rel=1e-5)


def _pooled_vs_oracle(obs, n, reps, key):
    bank = ParticleBank(types=(PRISMATIC,), n_particles=n)
    _, tr = bank.run_replicates(jax.random.key(key), T8, obs, reps)
    lz = np.asarray(tr.log_evidence[:, -1, :], dtype=float)
    pooled, se = pooled_log_evidence(lz)
    ref = oracle.prismatic_log_z(T8, obs, ST, SO)
    return pooled[0], se[0], ref, lz[:, 0], np.asarray(tr.ess[:, :, 0]) / n


def test_evidence_at_3e5_particles_on_killing_data(revolute_obs):
    # Prismatic alone on revolute data, σ_obs 0.01 ≪ σ_trans 0.10: the first push leaves an
    # ESS under 2 % of n and a third of the weights exactly 0 in float32, every step
    # resamples. 3e5 particles × 4 replicates: the pooled (log-mean-exp) log Ẑ within
    # 4 se + 0.05 nats of the quadrature oracle, every replicate within 0.5 nats.
    pooled, se, ref, lz, ess = _pooled_vs_oracle(revolute_obs, 300_000, 4, 1)
    assert np.all(ess[:, 0] < 0.02)
    assert se < 0.1
    assert abs(pooled - ref) < 4 * se + 0.05, (pooled, se, ref)
    assert np.all(np.abs(lz - ref) < 0.5), lz - ref


@pytest.mark.slow
def test_evidence_at_1e6_particles_on_killing_data(revolute_obs):
    # the size of the original report (1e6 × 12 replicates; ~20 s on 2 cores)
    pooled, se, ref, lz, _ = _pooled_vs_oracle(revolute_obs, 1_000_000, 12, 2)
    assert abs(pooled - ref) < 4 * se + 0.05, (pooled, se, ref)
    assert np.all(lz - ref < 0.5), lz - ref
