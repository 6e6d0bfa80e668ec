"""Learned noise over particle banks as one traced step, and σ_trans learned too (issues
#22 item 2, #24 item 4): the batched bank marginal against the loop of its components,
the joint (σ_trans, σ_obs) marginal against its components run one by one in float64,
and ``mechppl identify --noise learned`` on a tiny log."""

import contextlib
import io
import json

import jax
import numpy as np
import pytest
from scipy.special import logsumexp

from mechppl.inference import GridFilter, ParticleBank, run_filter
from mechppl.inference.noise_marginal import NoiseMarginal, learned_noise
from mechppl.models import TABLE_3_2, Noise, World

DOOR = next(m for m in TABLE_3_2 if m.kind.name == "revolute")
TARGETS = np.array([[0.12, 0.0], [0.12, -0.12], [0.0, -0.12], [-0.12, 0.0]] * 2)
#: two components differing in both σ_trans and σ_obs [m]
LEVELS = (Noise(0.02, 0.01), Noise(0.1, 0.05))


@pytest.fixture(scope="module")
def door_obs():
    run = World(DOOR, Noise(0.02, 0.03)).run(jax.random.key(3), TARGETS)
    return np.asarray(run.observations, float)


@pytest.mark.parametrize(
    "opts",
    [
        # perturb and the MH move read σ_trans (slow: the MH move's compile, twice):
        # ``pytest -m slow tests/inference/test_noise_marginal_bank.py``
        pytest.param({"proposal": "bootstrap", "rejuvenation": "mh"}, marks=pytest.mark.slow),
        {"proposal": "adapted"},  # the adapted proposal's closed form reads σ_t and σ_o
    ],
    ids=["bootstrap-mh", "adapted"],
)
def test_batched_banks_equal_the_loop(door_obs, opts):
    """Banks equal but for (σ_trans, σ_obs) run as one group (one traced step) and agree
    with the same marginal run as a loop of its banks (``batch=False``) to float32
    rounding: measured identical bits for bootstrap + MH, ≤ 8e-6 nats of component log
    evidence for the adapted proposal (six components, 12 steps; here 2 and 8). One type:
    the σ paths are per type, a second only adds compile."""
    comps = tuple(
        ParticleBank(types=("revolute",), n_particles=200, noise=n, history=8, **opts)
        for n in LEVELS
    )
    batched = NoiseMarginal(comps, (0.0, 0.0), ("a", "b"))
    loop = NoiseMarginal(comps, (0.0, 0.0), ("a", "b"), batch=False)
    assert batched.groups == ((0, 1),) and not loop.batched
    sb, tb = run_filter(batched, jax.random.key(1), TARGETS, door_obs)
    sl, tl = run_filter(loop, jax.random.key(1), TARGETS, door_obs)
    eb = np.asarray(batched.component_log_evidence(sb))
    el = np.asarray(loop.component_log_evidence(sl))
    assert np.all(np.isfinite(el))
    np.testing.assert_allclose(eb, el, rtol=1e-6, atol=5e-5)
    np.testing.assert_allclose(np.asarray(tb.posterior), np.asarray(tl.posterior), atol=1e-5)
    for k in range(2):  # every component's particles, not only its evidence
        a, b = batched.component_state(sb, k), loop.component_state(sl, k)
        for ta, tb_ in zip(a.types, b.types, strict=True):
            np.testing.assert_allclose(np.asarray(ta.theta), np.asarray(tb_.theta), atol=1e-5)
            np.testing.assert_array_equal(np.asarray(ta.n_proposed), np.asarray(tb_.n_proposed))
    if opts.get("rejuvenation") == "mh":  # the move ran, so its σ_trans was exercised
        assert int(batched.component_state(sb, 0).types[0].n_proposed) > 0
    if opts["proposal"] == "adapted":
        return
    tg = TARGETS[1]  # the read-outs, in the slow case only (six more programs)
    np.testing.assert_allclose(
        np.asarray(batched.nominal_observations(sb, tg)),
        np.asarray(loop.nominal_observations(sl, tg)),
        atol=1e-5,
    )
    np.testing.assert_allclose(
        np.asarray(batched.sample_observation(jax.random.key(2), sb, tg)),
        np.asarray(loop.sample_observation(jax.random.key(2), sl, tg)),
        atol=1e-5,
    )


def test_joint_sigma_grid_is_its_components_run_one_by_one(door_obs):
    """The 2 σ_trans × 2 σ_obs grid filter marginal (one group per σ_trans: the grid's
    transition table is built per σ_trans) against its four components run alone, the
    marginal formed in float64 NumPy: log evidence, P(h | o), P(σ_k | o) and its margins
    over σ_trans and σ_obs."""
    pairs = [m for m in TABLE_3_2 if m.kind.name in ("fixed", "prismatic", "revolute")]
    st, so = (0.01, 0.03), (0.02, 0.05)
    lw = np.log([0.1, 0.2, 0.3, 0.4])

    def make(n):
        return GridFilter(pairs, noise=n, resolution=0.05)

    m = learned_noise(make, sigma_obs=so, sigma_trans=st, log_weights=lw)
    assert m.groups == ((0, 1), (2, 3))
    state, tr = run_filter(m, jax.random.key(0), TARGETS, door_obs)
    le = np.stack(
        [
            np.asarray(
                run_filter(make(Noise(a, b)), jax.random.key(0), TARGETS, door_obs)[0].log_evidence,
                float,
            )
            for a in st
            for b in so
        ]
    )  # (K, H), each component alone
    lw64 = lw - logsumexp(lw)
    want = logsumexp(lw64[:, None] + le, axis=0)
    np.testing.assert_allclose(np.asarray(m.log_evidence(state)), want, rtol=1e-5, atol=1e-3)
    prior = np.full(len(pairs), -np.log(len(pairs)))
    joint = lw64[:, None] + prior[None] + le
    pn = np.exp(logsumexp(joint, axis=1) - logsumexp(joint))
    np.testing.assert_allclose(np.asarray(m.noise_posterior(state)), pn, atol=1e-5)
    margins = m.level_posteriors(m.noise_posterior(state))
    np.testing.assert_allclose(
        list(margins["sigma_trans"].values()), pn.reshape(2, 2).sum(1), atol=1e-5
    )
    np.testing.assert_allclose(
        list(margins["sigma_obs"].values()), pn.reshape(2, 2).sum(0), atol=1e-5
    )
    assert list(margins["sigma_trans"]) == list(st) and list(margins["sigma_obs"]) == list(so)


class _Stop(Exception):
    pass


def _door_log(tmp_path, door_obs):
    from mechppl.logs import RobotLog, write_log

    log = tmp_path / "door.csv"
    write_log(log, RobotLog(TARGETS, door_obs, None, "door"))
    return log


def test_cli_noise_learned_builds_the_joint_marginal(tmp_path, door_obs, monkeypatch):
    """``mechppl identify LOG --noise learned`` hands identify the NoiseMarginal of banks
    over the default 3 × 9 (σ_trans, σ_obs) grid, one group; ``--sigma-trans`` fixes
    σ_trans (9 levels); another filter is refused. No run (identify is stubbed)."""
    import mechppl.cli.identify as ci
    from mechppl.cli import main
    from mechppl.noise_presets import DEFAULT_SIGMA_OBS, LEARNED_SIGMA_TRANS

    seen = []

    def grab(log, filt, **kw):
        seen.append(filt)
        raise _Stop

    monkeypatch.setattr(ci, "identify", grab)
    log = str(_door_log(tmp_path, door_obs))
    base = ["identify", log, "--types", "free,revolute", "--particles", "100", "--no-plot"]
    with pytest.raises(_Stop):
        main([*base, "--noise", "learned"])
    f = seen[-1]
    assert isinstance(f, NoiseMarginal) and f.groups == (tuple(range(27)),)
    want = [(a, b) for a in LEARNED_SIGMA_TRANS for b in DEFAULT_SIGMA_OBS]
    assert [tuple(lv) for lv in f.levels] == want
    assert {c.n_particles for c in f.components} == {100}
    with pytest.raises(_Stop):
        main([*base, "--noise", "learned", "--sigma-trans", "0.05"])
    assert [tuple(lv) for lv in seen[-1].levels] == [(0.05, b) for b in DEFAULT_SIGMA_OBS]
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["identify", log, "--filter", "grid", "--noise", "learned"])
    assert rc == 2 and "--noise learned needs --filter particle" in err.getvalue()


@pytest.mark.slow
def test_cli_identify_noise_learned(tmp_path, monkeypatch, door_obs):
    """``mechppl identify LOG --noise learned`` end to end: a NoiseMarginal of banks over
    the σ_trans × σ_obs grid (shrunk here to 2 × 2, monkeypatched, to keep the compile
    small), the leading type checked with the noise marginalised, the posterior over
    σ_trans and σ_obs in the text and the JSON. Slow (about 30 s of CPU):
    ``pytest -m slow tests/inference/test_noise_marginal_bank.py``."""
    import mechppl.cli.identify as ci
    import mechppl.noise_presets as npr
    from mechppl.cli import main

    monkeypatch.setattr(npr, "LEARNED_SIGMA_TRANS", (0.02, 0.1))
    monkeypatch.setattr(npr, "DEFAULT_SIGMA_OBS", (0.01, 0.03))
    log = _door_log(tmp_path, door_obs)
    seen = []
    real = ci.identify
    monkeypatch.setattr(ci, "identify", lambda lg, f, **kw: seen.append(f) or real(lg, f, **kw))
    out, err = io.StringIO(), io.StringIO()
    argv = ["identify", str(log), "--noise", "learned", "--types", "free,revolute"]
    argv += ["--particles", "100", "--replicates", "2", "--check-top", "1", "--no-plot"]
    argv += ["--json", str(tmp_path / "r.json")]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    assert rc == 0, err.getvalue()
    filt = seen[0]
    assert isinstance(filt, NoiseMarginal) and filt.groups == ((0, 1, 2, 3),)
    assert [tuple(lv) for lv in filt.levels] == [(a, b) for a in (0.02, 0.1) for b in (0.01, 0.03)]
    text = out.getvalue()
    assert "noise learned over 4 levels" in text and "P(sigma_trans [m] | log)" in text
    res = json.loads((tmp_path / "r.json").read_text())
    assert res["best"] == "revolute"
    nz = res["noise"]
    assert sum(nz["posterior"]) == pytest.approx(1.0, abs=1e-9)
    assert set(nz["sigma_trans_m"]) == {"0.02", "0.1"}
    assert sum(nz["sigma_obs_m"].values()) == pytest.approx(1.0, abs=1e-9)
    assert "revolute" in res["checks"]
    # the world's σ_trans is 0.02 m: its level carries most of the posterior
    assert nz["sigma_trans_m"]["0.02"] > 0.5, nz


def test_identifier_learns_the_noise_and_saves_it():
    """``Identifier(..., learned=...)`` runs the joint marginal online, reports the noise
    posterior (the prior's margins before any push: uniform over 2 × 2 levels) and its
    configuration rebuilds the equal filter (no push: only the prior's programs)."""
    from mechppl.app.identifier import Identifier
    from mechppl.app.identifier_config import filter_config, filter_from_config

    ident = Identifier(
        "particle",
        strategy="random",
        learned=((0.01, 0.05), (0.02, 0.1)),
        types=("free", "revolute"),
        n_particles=50,
        cache=False,
    )
    assert ident.filter.groups == ((0, 1, 2, 3),)
    nz = ident.noise_posterior()
    assert nz["sigma_trans"] == pytest.approx({0.02: 0.5, 0.1: 0.5})
    assert nz["sigma_obs"] == pytest.approx({0.01: 0.5, 0.05: 0.5})
    cfg = json.loads(json.dumps(filter_config(ident.filter)))
    assert cfg["kind"] == "learned" and len(cfg["levels"]) == 4
    assert filter_from_config(cfg) == ident.filter
    assert (
        Identifier("particle", types=("free",), n_particles=50, cache=False).noise_posterior()
        is None
    )


def test_the_identifier_summary_does_not_call_a_learned_bank_posterior_exact():
    """The ``Identifier``'s summary over learned noise labels its type posterior as the
    particle estimate it is (it read "(exact)", the grid's label); any filter that is not a
    noise marginal keeps "exact"."""
    from mechppl.app.identifier import Identifier
    from mechppl.app.identifier_readout import _posterior_kind

    ident = Identifier(
        "particle", learned=((0.01,), (0.02, 0.1)), types=("free",), n_particles=50, cache=False
    )
    text = ident.summary().text
    assert "(marginal over 2 noise levels, particle estimate)" in text and "(exact)" not in text
    assert _posterior_kind(ident.filter.components[0]) == "exact"
