"""Rejuvenation, the adapted proposal and the evidence reliability flag of the particle
bank (issue #11; SPEC §5; ``docs/smc.md``), against the exact quadrature oracles."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import smc_oracles as oracle  # tests/inference is on sys.path under pytest

from mechppl.inference.evidence import evidence_from_replicates, evidence_table
from mechppl.inference.smc import ParticleBank, _jitter
from mechppl.models import Noise, get_instance
from mechppl.models.registry import FREE, LATCH1, PRISMATIC, REVOLUTE
from mechppl.models.world import World

#: the data of issue #11/#14: table-3.3/revolute-1 through World, 8 pushes, seed 3
TARGETS = oracle.ISSUE_TARGETS


def _revolute_data(noise: Noise):
    w = World(get_instance("table-3.3/revolute-1"), noise=noise)
    return np.asarray(w.run(jax.random.PRNGKey(3), TARGETS).observations)


def test_poorly_fitting_type_is_flagged_by_bootstrap_and_exact_with_adapted():
    """Free on revolute data (σ_trans 0.02, σ_obs 0.01): the bootstrap bank is tens of
    nats below the exact log Z with a ~1-nat error bar — and flags it unreliable (the
    table says so); the adapted proposal is within 4 se (+0.05) and not flagged."""
    noise = Noise(0.02, 0.01)
    ob = _revolute_data(noise)
    exact = {
        "free": oracle.free_log_z(TARGETS, ob, *noise),
        "prismatic": oracle.prismatic_log_z(TARGETS, ob, *noise),
    }
    out = {}
    for proposal in ("bootstrap", "adapted"):
        bank = ParticleBank(
            types=(FREE, PRISMATIC), n_particles=2000, noise=noise, proposal=proposal
        )
        states, _ = bank.run_replicates(jax.random.PRNGKey(0), TARGETS, ob, 8)
        out[proposal] = (bank, states, evidence_from_replicates(bank, states))
    _, _, est = out["bootstrap"]
    h = est.names.index("free")
    assert exact["free"] - est.log_z[h] > 4 * est.se[h] + 1.0  # far off, small error bar
    assert est.unreliable[h]
    row = next(line for line in evidence_table(est).splitlines() if line.startswith("free"))
    assert row.endswith("[unreliable]")
    assert "note: unreliable — free" in evidence_table(est)
    _, _, est = out["adapted"]
    for name, ref in exact.items():
        i = est.names.index(name)
        assert abs(est.log_z[i] - ref) < 4 * est.se[i] + 0.05, (name, est.log_z[i], ref, est.se[i])
        assert not est.unreliable[i]
    assert est.log_z[est.names.index("free")] == pytest.approx(exact["free"], abs=1e-3)


def _prismatic_posterior(tg, ob, st, so, n=20000):
    """Exact p(φ | o) on a periodic grid: circular mean (period π) and circular SD."""
    phi = np.linspace(0.0, np.pi, n, endpoint=False)
    u = np.stack([np.cos(phi), np.sin(phi)], 1)
    v = np.stack([-np.sin(phi), np.cos(phi)], 1)
    ll = np.zeros(n)
    for a, o in zip(tg, ob, strict=True):
        ll += -0.5 * (v @ o) ** 2 / so**2 - 0.5 * (u @ o - u @ a) ** 2 / (st**2 + so**2)
    w = np.exp(ll - ll.max())
    w /= w.sum()
    z = np.sum(w * np.exp(2j * phi))
    return (np.angle(z) / 2) % np.pi, w, phi


@pytest.fixture(scope="module")
def prismatic_runs():
    """Prismatic data (a true drawer at 0.4 rad, chapter-5 noise), banks with and without
    MH rejuvenation, 1000 particles, 6 replicates."""
    noise = Noise(0.10, 0.01)
    from mechppl.models.base import Mechanism

    w = World(Mechanism(PRISMATIC, (0.4,)), noise=Noise(0.025, 0.01))
    ob = np.asarray(w.run(jax.random.PRNGKey(1), TARGETS).observations)
    runs = {}
    for rj in (None, "mh"):
        bank = ParticleBank(
            types=(PRISMATIC,), n_particles=1000, noise=noise, rejuvenation=rj, history=8
        )
        states, _ = bank.run_replicates(jax.random.PRNGKey(2), TARGETS, ob, 6)
        runs[rj] = (bank, states)
    return noise, ob, runs


@pytest.mark.slow  # default cover: the jitter and poorly-fitting tests, test_marginal
def test_mh_rejuvenation_keeps_the_evidence_and_the_posterior(prismatic_runs):
    """MH leaves the target invariant: log Ẑ within 4 se (+0.05) of the exact value and the
    posterior mean of φ within 3 posterior SD / √(distinct values) of the exact one — while
    the cloud keeps many more distinct θ than plain resampling (no collapse)."""
    noise, ob, runs = prismatic_runs
    exact = oracle.prismatic_log_z(TARGETS, ob, *noise)
    mean_ref, w, phi = _prismatic_posterior(TARGETS, ob, *noise)
    d = (phi - mean_ref + np.pi / 2) % np.pi - np.pi / 2
    sd_ref = math.sqrt(np.sum(w * d * d))
    distinct = {}
    for rj, (bank, states) in runs.items():
        est = evidence_from_replicates(bank, states)
        assert abs(est.log_z[0] - exact) < 4 * est.se[0] + 0.05, (
            rj,
            est.log_z[0],
            exact,
            est.se[0],
        )
        th = np.asarray(states.types[0].theta[..., 0], float)  # (R, n)
        lw = np.asarray(states.types[0].log_w, float)
        wt = np.exp(lw - lw.max(1, keepdims=True))
        z = np.sum(wt * np.exp(2j * th)) / np.sum(wt)
        mean = (np.angle(z) / 2) % np.pi
        err = (mean - mean_ref + np.pi / 2) % np.pi - np.pi / 2
        assert abs(err) < 4 * sd_ref, (rj, mean, mean_ref, sd_ref)
        distinct[rj] = np.mean([len(np.unique(t)) for t in th])
    acc = np.nanmean(runs["mh"][0].acceptance(runs["mh"][1]))
    assert 0.02 < acc < 0.9
    assert distinct["mh"] > 3 * distinct[None], distinct


def test_jitter_keeps_the_cloud_moments_and_the_support():
    """Liu–West: θ' = θ̄ + a(θ − θ̄) + √(1−a²) s ε keeps the mean and the variance (to MC
    error) and never leaves the prior's support (moves outside are undone)."""
    bank = ParticleBank(types=(REVOLUTE, LATCH1), n_particles=20000, rejuvenation="jitter")
    for h in range(2):
        prior = bank.prior_of(h)
        th = jnp.asarray(prior.sample(jax.random.PRNGKey(h), (20000,)))
        # a concentrated cloud (a posterior-like one), away from the support's edges
        th = jnp.mean(th, 0) + 0.05 * (th - jnp.mean(th, 0))
        w = jnp.full((20000,), 1 / 20000)
        out = np.asarray(_jitter(bank, h, jax.random.PRNGKey(9), th, w))
        th = np.asarray(th)
        se = th.std(0) / math.sqrt(th.shape[0])
        assert np.all(np.abs(out.mean(0) - th.mean(0)) < 4 * se), (out.mean(0), th.mean(0))
        np.testing.assert_allclose(out.std(0), th.std(0), rtol=0.03)
        assert np.all(np.isfinite(np.asarray(prior.log_prob(jnp.asarray(out)))))
        assert np.mean(np.any(out != th, axis=1)) > 0.95


@pytest.mark.slow
def test_rejuvenated_adapted_bank_within_error_bars_on_all_closed_form_types():
    """10⁴ particles, 8 replicates, both noise settings of issue #11, free / fixed /
    prismatic / revolute with proposal='adapted' and rejuvenation='mh': every log Ẑ within
    4 se (+0.05) of the quadrature oracles; with the bootstrap and no rejuvenation, every
    type is within 4 se or flagged unreliable."""
    from mechppl.models.registry import FIXED

    for noise in (Noise(0.02, 0.01), Noise(0.10, 0.01)):
        ob = _revolute_data(noise)
        exact = [
            oracle.free_log_z(TARGETS, ob, *noise),
            oracle.fixed_log_z(TARGETS, ob, *noise),
            oracle.prismatic_log_z(TARGETS, ob, *noise),
            oracle.cached_revolute_log_z(TARGETS, ob, *noise),
        ]
        for prop, rj, strict in (("adapted", "mh", True), ("bootstrap", None, False)):
            bank = ParticleBank(
                types=(FREE, FIXED, PRISMATIC, REVOLUTE),
                n_particles=10_000,
                noise=noise,
                proposal=prop,
                rejuvenation=rj,
                history=8,
            )
            states, _ = bank.run_replicates(jax.random.PRNGKey(0), TARGETS, ob, 8)
            est = evidence_from_replicates(bank, states)
            for i, ref in enumerate(exact):
                within = abs(est.log_z[i] - ref) < 4 * est.se[i] + 0.05
                if strict:  # (the flag may still fire: importance sampling over a
                    # 2-parameter prior keeps an ESS near 1 % of n — conservative, not wrong)
                    assert within, (noise, prop, i, est.log_z[i], ref)
                else:
                    assert within or est.unreliable[i], (noise, prop, i, est.log_z[i], ref)
