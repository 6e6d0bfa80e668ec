"""The exact grid filter (SPEC §5 "Exact grid inference"; thesis §3.1, §3.4).

Oracles: brute-force path enumeration on a tiny space, dynamax's ``hmm_filter`` on the
same dense matrix, and an independent float64 NumPy/SciPy forward recursion.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_grid import log_evidence
from numpy_grid import transitions as _reference_transitions
from scipy.special import logsumexp as np_lse

from mechppl.inference import run_filter
from mechppl.inference.base import BeliefFilter, NoHypothesisExplainsData
from mechppl.inference.grid import GridFilter, build_cells, dense_transition
from mechppl.models import FIXED, FREE, PRISMATIC, TABLE_3_2, TABLE_3_3, Mechanism, World
from mechppl.models.noise import Noise
from mechppl.models.simulate import handles, nominal_step

KEY = jax.random.PRNGKey(0)


@pytest.fixture(scope="module")
def f33():
    return GridFilter(TABLE_3_3)


@pytest.fixture(scope="module")
def tiny():
    """13 cells: free 3x3 (0.15 m spacing), fixed 1, prismatic at 45 degrees 3."""
    hyps = [Mechanism(FREE, ()), Mechanism(FIXED, ()), Mechanism(PRISMATIC, (np.pi / 4,))]
    return GridFilter(hyps, noise=Noise(0.08, 0.1), resolution=0.15, margin=0.0)


def _loglik(filt, i, obs):
    _, hc = filt.cells(i)
    s = filt.noise.sigma_obs
    return -0.5 * np.sum((hc - obs) ** 2, -1) / s**2 - np.log(2 * np.pi * s**2)


def _numpy_evidence(filt, i, targets, obs):
    """The NumPy oracle's forward recursion in log space (``tests/oracles/numpy_grid.py``)
    under the filter's Gaussian N(o; h, σ_obs² I)."""
    return log_evidence(filt, i, targets, obs, lambda hc, tg, o: _loglik(filt, i, o))


def _run(filt, targets, obs):
    s = filt.init(KEY)
    for t, o in zip(targets, obs, strict=True):
        s = filt.update(KEY, s, jnp.asarray(t), jnp.asarray(o))
    return s


def test_default_cell_counts_beside_thesis():
    # SPEC §9: the thesis had 292 (Table 3.2) and 456 (Table 3.3) states; ours (docs/grid.md)
    f32 = GridFilter(TABLE_3_2)
    f = GridFilter(TABLE_3_3)
    assert f32.n_cells == 311
    assert f.n_cells == 448
    assert list(f.sizes) == [169, 1, 16, 16, 17, 13, 55, 55, 53, 53]
    # block-diagonal cost Σ n_b² is under a fifth of the dense n²
    assert f.transition_cost == int(np.sum(f.sizes**2))
    assert f.transition_cost < 0.21 * f.n_cells**2


def test_start_cell_is_origin_for_every_pair(f33):
    for i in range(f33.n_hypotheses):
        cfg, hc = f33.cells(i)
        np.testing.assert_allclose(hc[0], [0.0, 0.0], atol=1e-6)
        assert np.all(np.abs(hc) <= 0.15 + 0.03 + 1e-6)


def test_protocol(f33):
    assert isinstance(f33, BeliefFilter)
    assert f33.hypothesis_types[6] == "latch-1"
    s = f33.init(KEY)
    np.testing.assert_allclose(np.asarray(f33.posterior(s)), np.full(10, 0.1), atol=1e-7)


def test_brute_force_path_enumeration(tiny):
    """Evidence of every pair = sum over all cell paths of Π T · N(o | h) (T = 3 steps)."""
    targets = np.array([[0.12, 0.12], [-0.12, 0.0], [0.0, -0.12]])
    obs = np.array([[0.10, 0.13], [-0.05, 0.08], [0.02, -0.09]])
    s = _run(tiny, targets, obs)
    for i in range(tiny.n_hypotheses):
        Ts = _reference_transitions(tiny, i, targets)
        n = Ts.shape[1]
        lls = [np.exp(_loglik(tiny, i, o)) for o in obs]
        total = 0.0
        for path in itertools.product(range(n), repeat=3):
            prev, p = 0, 1.0
            for t, x in enumerate(path):
                p *= Ts[t, prev, x] * lls[t][x]
                prev = x
            total += p
        assert float(s.log_evidence[i]) == pytest.approx(np.log(total), abs=2e-4)
    assert tiny.sizes.tolist() == [9, 1, 3]


@pytest.mark.slow  # the per-pair float64 forward pass below checks the same evidence by default
def test_dynamax_marginal_loglik_on_dense_matrix():
    """The whole space's log p(o_1:T) against dynamax hmm_filter on the dense (n, n)."""
    dyn = pytest.importorskip("dynamax.hidden_markov_model")
    # one pair of each type (free, fixed, revolute-1, prismatic-1, latch-1-1, latch-2-1):
    # the same exactness check as on all ten pairs, at half the compiles
    pairs = [TABLE_3_3[i] for i in (0, 1, 2, 4, 6, 8)]
    filt = GridFilter(pairs, resolution=0.06, noise=Noise(0.03, 0.1))
    world = World(TABLE_3_3[8])  # latch-2-1
    targets = np.array([[0.12, -0.12], [0.12, 0.12], [-0.12, 0.12], [0.0, -0.12], [0.12, 0.0]])
    run = world.run(jax.random.PRNGKey(3), targets)
    s = _run(filt, targets, run.observations)
    n = filt.n_cells
    offs = np.concatenate([[0], np.cumsum(filt.sizes)])
    dense = []
    for t in targets:
        T = np.zeros((n, n))
        for i in range(filt.n_hypotheses):
            T[offs[i] : offs[i + 1], offs[i] : offs[i + 1]] = _reference_transitions(filt, i, [t])[
                0
            ]
        dense.append(T)
    dense = np.array(dense)
    # the filter's own dense export is the same matrix
    np.testing.assert_allclose(dense_transition(filt, targets[0]), dense[0], atol=1e-5)
    init = np.zeros(n)
    init[offs[:-1]] = 1.0 / filt.n_hypotheses
    lls = np.stack(
        [
            np.concatenate([_loglik(filt, i, o) for i in range(filt.n_hypotheses)])
            for o in run.observations
        ]
    )
    post = dyn.hmm_filter(jnp.asarray(init @ dense[0]), jnp.asarray(dense[1:]), jnp.asarray(lls))
    ours = float(filt.log_marginal_likelihood(s))
    assert ours == pytest.approx(float(post.marginal_loglik), abs=2e-3)


def test_pair_evidence_against_numpy_scipy(f33):
    world = World(TABLE_3_3[6])  # latch-1-1
    targets = np.array([[-0.12, 0.0], [0.12, 0.12], [0.0, -0.12], [-0.12, -0.12]])
    run = world.run(jax.random.PRNGKey(7), targets)
    s = _run(f33, targets, run.observations)
    for i in (0, 2, 4, 6, 8):
        ref = _numpy_evidence(f33, i, targets, run.observations)
        assert float(s.log_evidence[i]) == pytest.approx(ref, abs=2e-3, rel=1e-5)
    # type evidence: one pair per type here is the pair itself; two pairs: log-mean-exp
    te = np.asarray(f33.type_log_evidence(s))
    le = np.asarray(s.log_evidence)
    assert te[f33.type_names.index("free")] == pytest.approx(le[0], abs=1e-5)
    assert te[f33.type_names.index("latch-1")] == pytest.approx(
        np_lse(le[6:8]) - np.log(2), abs=1e-4
    )
    np.testing.assert_allclose(np.asarray(f33.type_posterior(s)).sum(), 1.0, atol=1e-6)


def test_prediction_conserves_mass_per_pair(f33):
    s = f33.update(KEY, f33.init(KEY), jnp.array([0.12, 0.0]), jnp.array([0.1, 0.0]))
    pred = f33.predict(s, jnp.array([0.0, 0.12]))
    for lp in pred:
        np.testing.assert_allclose(
            np.exp(np.asarray(jax.scipy.special.logsumexp(lp, -1))), 1.0, atol=1e-5
        )


@pytest.mark.slow  # tests/studies/test_demo.py::test_latch2_single_trial_example covers it
def test_latch2_slides_out_of_catch_on_grid():
    # SPEC §3: Latch 2 (Table 3.2) toward (0.12, -0.12) ends near (0.12, -0.10)
    filt = GridFilter(TABLE_3_2)
    s = filt.update(KEY, filt.init(KEY), jnp.array([0.12, -0.12]), jnp.array([0.12, -0.10]))
    _, h = filt.map_cells(s)
    np.testing.assert_allclose(np.asarray(h[5]), [0.12, -0.09], atol=0.016)
    nom = filt.nominal_observations(filt.init(KEY), jnp.array([0.12, -0.12]))
    np.testing.assert_allclose(np.asarray(nom[5]), [0.12, -0.10], atol=0.02)
    np.testing.assert_allclose(np.asarray(nom[1]), [0.0, 0.0], atol=1e-6)  # fixed
    np.testing.assert_allclose(np.asarray(nom[0]), [0.12, -0.12], atol=1e-6)  # free


def test_scan_and_vmap_match_step_by_step(tiny):
    targets = np.array([[0.12, 0.12], [-0.12, 0.0], [0.0, -0.12], [0.12, 0.0]])
    obs = np.array([[0.1, 0.1], [-0.1, 0.0], [0.0, -0.1], [0.1, 0.0]])
    s1 = _run(tiny, targets, obs)
    s2, tr = run_filter(tiny, KEY, jnp.asarray(targets), jnp.asarray(obs))
    np.testing.assert_allclose(np.asarray(s2.log_evidence), np.asarray(s1.log_evidence), atol=1e-5)
    le = tr.log_evidence
    assert le.shape == (5, 3) and tr.posterior.shape == (5, 3)
    np.testing.assert_array_equal(np.asarray(le[0]), 0.0)  # row 0 = the prior
    # many runs: jax.vmap of the one run function
    _, trb = jax.vmap(run_filter, in_axes=(None, None, 0, 0))(
        tiny, KEY, jnp.stack([targets, targets[::-1]]), jnp.stack([obs, obs[::-1]])
    )
    leb = trb.log_evidence
    np.testing.assert_allclose(np.asarray(leb[0]), np.asarray(le), atol=1e-5)
    s3 = _run(tiny, targets[::-1], obs[::-1])
    np.testing.assert_allclose(np.asarray(leb[1, -1]), np.asarray(s3.log_evidence), atol=1e-5)


def test_sample_observation_matches_exact_predictive_mean(tiny):
    s = tiny.update(KEY, tiny.init(KEY), jnp.array([0.12, 0.12]), jnp.array([0.1, 0.1]))
    tg = jnp.array([-0.12, 0.0])
    keys = jax.random.split(jax.random.PRNGKey(11), 4000)
    draws = np.asarray(jax.vmap(lambda k: tiny.sample_observation(k, s, tg))(keys))
    pred = tiny.predict(s, tg)
    post = np.asarray(tiny.posterior(s))
    mean = np.zeros(2)
    for g, lp in zip(tiny.groups, pred, strict=True):
        for r, i in enumerate(g.pairs):
            mean += post[i] * np.exp(np.asarray(lp[r])) @ g.handles[r]
    se = draws.std(0) / np.sqrt(len(draws))
    assert np.all(np.abs(draws.mean(0) - mean) < 5 * se)


def test_impossible_observation_keeps_valid_posterior(f33):
    s0 = f33.update(KEY, f33.init(KEY), jnp.array([0.12, 0.0]), jnp.array([0.11, 0.0]))
    p0 = np.asarray(f33.posterior(s0))
    # far but finite: every linear likelihood underflows, log space stays exact; no pair
    # explains it (issue #8): counted and warned
    with pytest.warns(NoHypothesisExplainsData, match="1 of 2 observations"):
        s1 = f33.update(KEY, s0, jnp.array([0.12, 0.12]), jnp.array([3.0, 3.0]))
    assert int(s1.n_underflow) == 1 and int(s1.n_impossible) == 0
    assert int(s0.n_unexplained) == 0 and int(s1.n_unexplained) == 1
    p1 = np.asarray(f33.posterior(s1))
    assert np.all(np.isfinite(p1)) and p1.sum() == pytest.approx(1.0, abs=1e-5)
    # the fixed pair's increment is exactly log N((3, 3); 0, 0.1² I) = -900 - log(2π 0.01)
    inc = float(s1.log_evidence[1] - s0.log_evidence[1])
    assert inc == pytest.approx(-900.0 - np.log(2 * np.pi * 0.01), rel=1e-5)
    # overflowing distance: the update is skipped, the event reported, no NaN
    with pytest.warns(NoHypothesisExplainsData):
        s2 = f33.update(KEY, s0, jnp.array([0.12, 0.12]), jnp.array([1e30, 1e30]))
    assert int(s2.n_impossible) == 1 and int(s2.n_unexplained) == 1
    np.testing.assert_allclose(np.asarray(f33.posterior(s2)), p0, atol=1e-6)
    assert all(np.all(~np.isnan(np.asarray(lb))) for lb in s2.log_belief)


def test_bad_input(f33):
    s = f33.init(KEY)
    with pytest.raises(ValueError, match="empty"):
        GridFilter([])
    with pytest.raises(ValueError, match="resolution"):
        GridFilter(TABLE_3_2, resolution=0.0)
    with pytest.raises(ValueError, match="resolution"):
        build_cells(TABLE_3_2[0], resolution=float("nan"))
    with pytest.raises(ValueError, match="margin"):
        GridFilter(TABLE_3_2, margin=-1.0)
    with pytest.raises(ValueError, match="prior"):
        GridFilter(TABLE_3_2, prior=[1.0, 2.0])
    with pytest.raises(ValueError, match="NaN"):
        f33.update(KEY, s, jnp.array([0.12, 0.0]), jnp.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        f33.update(KEY, s, jnp.array([0.12, 0.0]), jnp.array([0.1, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        run_filter(f33, KEY, np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="not a Mechanism"):
        GridFilter(["free"])
    with pytest.raises(ValueError, match="empty"):
        GridFilter(TABLE_3_2[:1], cells={0: np.zeros((0, 2))})


def test_grid_nominal_handles_match_model_step(f33):
    """The grid's batched nominal handles agree with the models' own step to 1e-5."""
    for g in f33.groups:
        if g.kind.name not in ("latch-1", "latch-2"):
            continue
        nominal = jax.jit(lambda t, g=g: f33._nominal_handles(g, t))  # one compile per group
        for tg in ([0.12, -0.12], [-0.12, 0.12], [0.03, 0.15], [0.0, 0.0]):
            fast = np.asarray(nominal(jnp.asarray(tg)))
            for r, i in enumerate(g.pairs):
                m = f33.hypotheses[i]
                cfg, _ = f33.cells(i)
                # padded to 256 rows as in _reference_transitions (rows are independent), so
                # the model step reuses test_pair_evidence_against_numpy_scipy's compile
                n = cfg.shape[0]
                pad = np.concatenate([cfg, np.repeat(cfg[:1], max(0, 256 - n), axis=0)])
                nxt = nominal_step(m.kind, np.asarray(m.theta), pad, np.asarray(tg))[:n]
                ref = handles(m.kind, np.asarray(m.theta), nxt)
                np.testing.assert_allclose(fast[r, : len(cfg)], np.asarray(ref), atol=1e-5)


def test_type_evidence_with_a_zero_prior_type_is_finite(tiny):
    """A type whose pairs all have prior 0 gets its within-type pairs weighted uniformly:
    its type evidence is the plain pair evidence, never NaN (review finding). On the tiny
    space (free, fixed, prismatic; one pair per type, as in Table 3.2) with fixed's prior 0:
    the reference is the tiny fixture, whose update the other tests have compiled."""
    filt = GridFilter(
        tiny.hypotheses, noise=tiny.noise, resolution=0.15, margin=0.0, prior=[1, 0, 1]
    )
    assert filt.sizes.tolist() == tiny.sizes.tolist()  # the same cells as the reference
    o = jnp.array([0.11, 0.01])
    t = jnp.array([0.12, 0.0])
    s = filt.update(KEY, filt.init(KEY), t, o)
    s_ref = tiny.update(KEY, tiny.init(KEY), t, o)
    got = np.asarray(filt.type_log_evidence(s))
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, np.asarray(tiny.type_log_evidence(s_ref)), rtol=1e-6)
    assert float(filt.posterior(s)[1]) == 0.0
