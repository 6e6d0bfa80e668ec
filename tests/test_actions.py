"""Action selection against the BeliefFilter protocol (SPEC §6; thesis §3.4, §3.6.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.actions import (
    ABSOLUTE,
    RELATIVE,
    ActionSet,
    candidate_targets,
    choose,
    entropy_scores,
    get_action_set,
    make_selector,
    racing_scores,
    select_action,
)
from mechppl.domain import ABSOLUTE_TARGETS, valid_relative_mask
from mechppl.inference.base import entropy
from mechppl.inference.grid import GridFilter
from mechppl.models import FIXED, FREE, TABLE_3_3, Mechanism, World
from mechppl.simulation.loop import make_closed_loop, world_step_fn

KEY = jax.random.PRNGKey(1)


@pytest.fixture(scope="module")
def ff():
    """Free vs fixed: the simplest discrimination problem."""
    return GridFilter([Mechanism(FREE, (), "free"), Mechanism(FIXED, (), "fixed")])


def test_relative_targets_and_workspace_rule():
    pos = jnp.array([0.10, 0.10])
    targets, valid = candidate_targets(RELATIVE, pos)
    np.testing.assert_allclose(np.asarray(targets), 0.1 + np.asarray(RELATIVE.vectors), atol=1e-7)
    np.testing.assert_array_equal(np.asarray(valid), np.asarray(valid_relative_mask(pos)))
    # from (0.1, 0.1) only the moves with no +x or +y component stay inside: k = 4, 5, 6
    assert np.nonzero(np.asarray(valid))[0].tolist() == [4, 5, 6]
    # an estimate outside the workspace is clipped onto it first
    t2, v2 = candidate_targets(RELATIVE, jnp.array([0.2, 0.0]))
    np.testing.assert_allclose(np.asarray(t2[4]), [0.03, 0.0], atol=1e-7)
    assert bool(v2.any())
    ta, va = candidate_targets(ABSOLUTE, pos)
    np.testing.assert_allclose(np.asarray(ta), ABSOLUTE_TARGETS)
    assert bool(va.all())


def test_random_is_uniform_over_valid_and_never_invalid():
    valid = jnp.array([False, True, True, False, True, False, False, False])
    keys = jax.random.split(KEY, 3000)
    picks = np.asarray(jax.vmap(lambda k: choose(k, jnp.zeros(8), valid))(keys))
    counts = np.bincount(picks, minlength=8)
    assert counts[~np.asarray(valid)].sum() == 0
    # each of the 3 valid actions ~ 1000 ± 3 sd (sd = sqrt(3000 * 1/3 * 2/3) = 25.8)
    assert np.all(np.abs(counts[[1, 2, 4]] - 1000) < 78)


def test_racing_scores_are_nominal_distances(ff):
    s = ff.init(KEY)
    targets, valid = candidate_targets(ABSOLUTE, jnp.zeros(2))
    sc = np.asarray(racing_scores(ff, KEY, s, targets))
    # free goes to the target, fixed stays at the origin: distance = |target|
    np.testing.assert_allclose(sc, np.linalg.norm(ABSOLUTE_TARGETS, axis=1), atol=1e-6)
    picks = [
        int(select_action(ff, k, s, targets, valid, "racing")[0]) for k in jax.random.split(KEY, 40)
    ]
    corners = {0, 2, 6, 8}
    assert set(picks) <= corners and len(set(picks)) >= 3  # ties broken at random


@pytest.mark.slow  # test_entropy_score_equals_quadrature_expected_entropy: the same scores
def test_entropy_vectorised_equals_loop_reference(ff):
    """vmap over actions and samples gives what the thesis's double loop gives."""
    s = ff.update(KEY, ff.init(KEY), jnp.array([0.12, 0.0]), jnp.array([0.05, 0.0]))
    targets, _ = candidate_targets(ABSOLUTE, jnp.zeros(2))
    k = 6
    sc = np.asarray(entropy_scores(ff, KEY, s, targets, k=k))
    keys = jax.random.split(KEY, k)
    ref = []
    for a in range(targets.shape[0]):
        tot = 0.0
        for i in range(k):
            k1, k2 = jax.random.split(keys[i])
            o = ff.sample_observation(k1, s, targets[a])
            tot += float(entropy(ff.posterior(ff.update(k2, s, targets[a], o))))
        ref.append(-tot / k)
    np.testing.assert_allclose(sc, ref, atol=1e-5)
    # the centre target (0, 0) tells free from fixed least: its expected entropy is worst
    assert int(np.argmin(sc)) == 4
    st = np.asarray(entropy_scores(ff, KEY, s, targets, k=k, over="state"))
    assert st.shape == (9,) and np.all(st <= sc + 1e-6)  # H(state) >= H(pair)


def test_entropy_selector_picks_informative_action(ff):
    sel = make_selector(ff, "entropy", k=8)
    targets, valid = candidate_targets(ABSOLUTE, jnp.zeros(2))
    a, scores = sel(KEY, ff.init(KEY), targets, valid)
    assert int(a) != 4 and scores.shape == (9,)


def test_bad_input(ff):
    s = ff.init(KEY)
    targets, valid = candidate_targets(ABSOLUTE, jnp.zeros(2))
    with pytest.raises(ValueError, match="strategy"):
        select_action(ff, KEY, s, targets, valid, "greedy")
    with pytest.raises(ValueError, match="over"):
        entropy_scores(ff, KEY, s, targets, over="types")
    with pytest.raises(ValueError, match="k"):
        entropy_scores(ff, KEY, s, targets, k=0)
    with pytest.raises(ValueError, match="action set"):
        get_action_set("polar")
    with pytest.raises(ValueError, match="workspace"):
        get_action_set(ActionSet("absolute", np.array([[0.3, 0.0]])))

    class NoState:
        pass

    with pytest.raises(ValueError, match="state_entropy"):
        entropy_scores(NoState(), KEY, s, targets, over="state")


def test_world_step_matches_world_class():
    m = TABLE_3_3[8]
    f = world_step_fn(m)
    x = m.start()
    x2, o, _ = f(KEY, jnp.pad(x, (0, 0)), jnp.array([0.12, -0.12]))
    xw, ow = World(m).step(KEY, x, jnp.array([0.12, -0.12]))
    np.testing.assert_allclose(np.asarray(o), np.asarray(ow), atol=1e-6)
    np.testing.assert_allclose(np.asarray(x2), np.asarray(xw), atol=1e-6)


def test_closed_loop_racing_free_vs_fixed(ff):
    """True free body: racing always moves away, relative targets stay in the workspace,
    and the free pair wins; same key, same record."""
    worlds = [Mechanism(FREE, ()), Mechanism(FIXED, ())]
    run = jax.jit(make_closed_loop(ff, worlds, strategy="racing", action_set=RELATIVE, steps=4))
    rec = run(KEY, 0)
    assert np.all(np.abs(np.asarray(rec.targets)) <= 0.15 + 1e-6)
    assert float(rec.posterior[-1, 0]) > 0.95
    np.testing.assert_allclose(np.asarray(rec.posterior).sum(-1), 1.0, atol=1e-5)
    rec2 = run(KEY, 0)
    np.testing.assert_array_equal(np.asarray(rec.action), np.asarray(rec2.action))
    rec_fixed = run(KEY, 1)
    assert float(rec_fixed.posterior[-1, 1]) > 0.95


@pytest.mark.slow  # racing's scores are checked exactly by test_racing_scores_are_nominal_distances
def test_racing_picks_the_two_most_probable_of_many_pairs():
    """SELECTACTIONRACING (§3.6.2) over the ten pairs of Table 3.3: the score is the distance
    between the nominal observations of the two *most probable* pairs (top-2 found here
    with NumPy), not any other two."""
    filt = GridFilter(TABLE_3_3)
    world = World(TABLE_3_3[5])  # prismatic-2, axis along x
    run = world.run(jax.random.PRNGKey(4), [[0.12, 0.0], [-0.12, 0.0]])
    state = filt.init(KEY)
    for t, o in zip(run.targets, run.observations, strict=True):
        state = filt.update(KEY, state, jnp.asarray(t), jnp.asarray(o))
    p = np.asarray(filt.posterior(state))
    order = np.argsort(p)[::-1]
    targets = jnp.asarray(ABSOLUTE_TARGETS)
    got = np.asarray(racing_scores(filt, KEY, state, targets))
    nom = np.stack([np.asarray(filt.nominal_observations(state, t)) for t in targets])  # (A,H,2)
    expect = np.linalg.norm(nom[:, order[0]] - nom[:, order[1]], axis=-1)
    np.testing.assert_allclose(got, expect, atol=1e-6)
    wrong = np.linalg.norm(nom[:, order[-1]] - nom[:, order[-2]], axis=-1)
    assert np.max(np.abs(wrong - expect)) > 1e-3  # the check can tell the pairs apart


def test_entropy_score_equals_quadrature_expected_entropy(ff):
    """SELECTACTION's score is −E_o[H(P(pair | o))]. For free vs fixed after one push the
    expectation is a 2-D integral over o, computed here by quadrature from the SPEC §5
    prediction rule (Gaussian spread over the free cells, normalised) — independent of the
    filter code. k = 4000 samples: MC standard error ≤ 0.35/√4000 ≈ 0.006 nats."""
    state = ff.init(KEY)
    _, hf = ff.cells(0)  # the free pair's cell handles (n, 2)
    so, st = ff.noise.sigma_obs, ff.noise.sigma_trans
    g = np.linspace(-0.7, 0.7, 281)
    ox, oy = np.meshgrid(g, g, indexing="ij")
    o = np.stack([ox.ravel(), oy.ravel()], 1)  # (M, 2)
    dA = (g[1] - g[0]) ** 2

    def gauss(o, mu):
        d2 = np.sum((o[:, None, :] - mu[None, :, :]) ** 2, -1)
        return np.exp(-0.5 * d2 / so**2) / (2 * np.pi * so**2)

    targets = np.array([[0.12, 0.0], [0.0, 0.0], [0.06, -0.06]])
    expect = []
    for t in targets:
        w = np.exp(-0.5 * np.sum((hf - t) ** 2, 1) / st**2)
        w /= w.sum()
        pf = gauss(o, hf) @ w
        px = gauss(o, np.zeros((1, 2)))[:, 0]
        post = pf / (pf + px)
        h = -(
            np.where(post > 0, post * np.log(np.where(post > 0, post, 1)), 0)
            + np.where(post < 1, (1 - post) * np.log(np.where(post < 1, 1 - post, 1)), 0)
        )
        expect.append(np.sum(0.5 * (pf + px) * h) * dA)
    expect = np.array(expect)
    assert expect[1] == pytest.approx(np.log(2), abs=1e-3)  # a push to the origin tells nothing
    got = -np.asarray(entropy_scores(ff, KEY, state, jnp.asarray(targets), k=4000))
    np.testing.assert_allclose(got, expect, atol=0.025)
    assert expect[0] < expect[2] < expect[1]  # farther push, more information


def test_select_action_refuses_nan_targets_and_no_valid_action(ff):
    """Issue #8 item 7: NaN targets used to give index 0 and an all-invalid mask still
    gave an index; on concrete inputs both are now ValueErrors naming the problem."""
    s = ff.init(KEY)
    targets, valid = candidate_targets(ABSOLUTE, jnp.zeros(2))
    bad = targets.at[3, 1].set(jnp.nan)
    for strategy in ("random", "racing", "entropy"):
        with pytest.raises(ValueError, match=r"NaN or infinite values in rows \[3\]"):
            select_action(ff, KEY, s, bad, valid, strategy, k=2)
        with pytest.raises(ValueError, match="no valid action among the 9"):
            select_action(ff, KEY, s, targets, jnp.zeros(9, bool), strategy, k=2)
    with pytest.raises(ValueError, match="NaN"):
        make_selector(ff, "racing")(KEY, s, bad, valid)
    with pytest.raises(ValueError, match="no valid action"):
        make_selector(ff, "racing")(KEY, s, targets, jnp.zeros(9, bool))
    with pytest.raises(ValueError, match=r"targets must have shape \(A, 2\)"):
        select_action(ff, KEY, s, targets[:, :1], valid)
    with pytest.raises(ValueError, match=r"valid must have shape \(A,\) = \(9,\)"):
        select_action(ff, KEY, s, targets, valid[:4])


def test_nan_target_rows_are_never_chosen_under_jit(ff):
    """Traced inputs cannot raise: NaN rows are masked out instead. Racing free vs fixed
    scores |target|, so the best are the corners 0, 2, 6, 8; with corner 0 NaN (and
    marked valid) the choice falls on 2, 6 and 8 only. Old code: NaN scores made every
    comparison false and the pick was index 0."""
    s = ff.init(KEY)
    targets, valid = candidate_targets(ABSOLUTE, jnp.zeros(2))
    bad = targets.at[0].set(jnp.nan)

    @jax.jit
    def pick(k, t, v):
        return select_action(ff, k, s, t, v, "racing")[0]

    # 60 calls of the one compiled pick (a vmap of it would be a second, batched compile)
    picks = [int(pick(k, bad, valid)) for k in jax.random.split(KEY, 60)]
    assert set(picks) == {2, 6, 8}
    # no valid action under jit: -1, never a plausible-looking index
    assert int(pick(KEY, targets, jnp.zeros(9, bool))) == -1
    # choose: a NaN score loses to any finite one; all-NaN scores: uniform over valid
    sc = jnp.array([jnp.nan, 0.1, 0.3, jnp.nan])
    v = jnp.array([True, True, True, True])
    keys = jax.random.split(KEY, 200)
    got = np.asarray(jax.vmap(lambda k: choose(k, sc, v))(keys))
    assert set(got.tolist()) == {2}
    got = np.asarray(jax.vmap(lambda k: choose(k, jnp.full(4, jnp.nan), v.at[1].set(False)))(keys))
    assert set(got.tolist()) == {0, 2, 3}
    assert int(choose(KEY, jnp.zeros(4), jnp.zeros(4, bool))) == -1
