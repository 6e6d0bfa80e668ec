"""The float32 bootstrap bank at 10⁶ (default suite) and 4·10⁶ (slow) particles (docs/smc.md
"Resampling at scale"): on data where the type fits poorly — prismatic on revolute data,
thesis-ch5 filter noise σ_trans/σ_obs = 0.10/0.01 m, 8 pushes, every step resamples — the
pooled log Ẑ of 8 replicates is within max(4 se, 0.5 nats) of the adapted bank's value
(exact for prismatic, ``docs/smc.md``; checked here against the quadrature oracle too),
and at most 2 replicates lie more than 3 nats above it. With the float32 CDF resampler
every one of the 8 replicates at 10⁶ was 4.2–8.4 nats above (pooled +7.28 ± 0.37 nats) on
this data."""

import jax
import numpy as np
import pytest
import smc_oracles as oracle  # noqa: E402  (tests/inference is on sys.path under pytest)
from test_bank_float32 import NOISE, SO, ST, T8  # noqa: E402  (the same 8 pushes and noise)

from mechppl.inference.evidence import pooled_log_evidence
from mechppl.inference.smc import ParticleBank
from mechppl.models import PRISMATIC, World, get_instance

SEED = 11  # held out: not test_bank_float32's seed 7 (where the old resampler was fine)


def _replicates(obs, n, reps, key, proposal="bootstrap"):
    """log Ẑ (reps,) of the single-prismatic bank, one ``run`` per key (one compile)."""
    bank = ParticleBank(types=(PRISMATIC,), n_particles=n, proposal=proposal)
    out = []
    for k in jax.random.split(jax.random.key(key), reps):
        _, tr = bank.run(k, T8, obs)
        out.append(float(tr.log_evidence[-1, 0]))
    return np.array(out)


@pytest.fixture(scope="module")
def data():
    """Observations (8, 2) of Table 3.2's revolute and the adapted bank's log Ẑ (pooled
    over 4 × 10⁴ particles), checked against the quadrature oracle."""
    w = World(get_instance("table-3.2/revolute"), noise=NOISE.world)
    obs = np.asarray(w.run(jax.random.key(SEED), T8).observations)
    lz = _replicates(obs, 10_000, 4, 5, proposal="adapted")
    ref, se = pooled_log_evidence(lz)
    exact = oracle.prismatic_log_z(T8, obs, ST, SO)
    assert abs(ref[0] - exact) < 4 * se[0] + 0.02, (ref, se, exact)  # measured +0.005
    return obs, float(ref[0])


def _check(lz, ref):
    pooled, se = pooled_log_evidence(lz)
    d = pooled[0] - ref
    assert abs(d) < max(4 * se[0], 0.5), (d, se, lz - ref)
    assert np.count_nonzero(lz - ref > 3.0) <= 2, lz - ref


def test_float32_bootstrap_evidence_unbiased_at_1e6(data):
    # in the default suite: 10⁶ is where a user goes when the error bars are too wide
    # (16-18 s on 2 cores); 4·10⁶ below is slow
    # measured 2026-12-20: pooled −0.66 ± 0.37 nats, replicates −2.9 … +0.5 (old: +7.28)
    obs, ref = data
    _check(_replicates(obs, 1_000_000, 8, 100 + SEED), ref)


@pytest.mark.slow
def test_float32_bootstrap_evidence_unbiased_at_4e6(data):
    obs, ref = data
    _check(_replicates(obs, 4_000_000, 8, 200 + SEED), ref)
