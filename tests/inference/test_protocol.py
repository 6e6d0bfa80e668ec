"""Conformance of every filter to the one interface and the one run function (STYLE
lessons 11, 13; issue #9 items 1-2).

Each filter — the grid filter (Table 3.2's free/fixed/prismatic/revolute instances), the
particle bank, the quadrature filter (types free/fixed/prismatic/revolute) and the
test-only toy filter (``tests/toy_filter.py``: fixed/free) — is one entry of ``FILTERS``;
a new filter is one more entry. Checked: shapes and dtypes of the
interface, ``run_filter`` = step-by-step ``update`` with the same keys, ``jax.vmap`` over
runs, and agreement of the three on the same data:

* grid vs quadrature: the log evidence of each type. The grid filter's hypotheses are the
  Table 3.2 instances, so it is compared with a quadrature filter whose θ grid is the one
  instance θ (a single cell). Fixed has no configuration: both exact, equal to 1e-4 nats.
  Free, prismatic, revolute: the grid discretises the configuration at 3 cm, within
  0.15 nats of the quadrature (0.02-0.1 seen).
* bank vs quadrature (θ integrated over the prior box): the type posterior, the bank's
  mean over 16 runs within 4 standard errors + 0.02 of the quadrature filter's.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_filter import ToyFilter

from mechppl.inference import (
    BeliefFilter,
    FilterTrace,
    GridFilter,
    ParticleBank,
    QuadratureFilter,
    run_filter,
)
from mechppl.inference.quadrature import theta_grid
from mechppl.models import TABLE_3_2, Noise, World, get_instance

TYPES = ("free", "fixed", "prismatic", "revolute")
NOISE = Noise(0.03, 0.03)
TARGETS = np.array([[0.12, 0.0], [0.12, -0.12], [0.0, -0.12]])
KEY = jax.random.key(1)
#: coarse θ grids: the quadrature stays exact in θ to well within the tolerances here
GRIDS = {"revolute": theta_grid("revolute", (32, 64)), "prismatic": theta_grid("prismatic", (180,))}


def _instance_grid(name):
    m = get_instance(f"table-3.2/{name}")
    th = np.asarray(m.theta, float)
    return theta_grid(m.kind, (1,) * th.size, bounds=(th - 1e-6, th + 1e-6))


def _grid():
    return GridFilter([m for m in TABLE_3_2 if m.kind.name in TYPES], noise=NOISE)


def _bank():
    return ParticleBank(types=TYPES, n_particles=500, noise=NOISE)


def _quadrature():
    return QuadratureFilter(TYPES, NOISE, grids=GRIDS, nodes=64)


FILTERS = {"grid": _grid, "bank": _bank, "quadrature": _quadrature, "toy": ToyFilter}
R = 16  # runs per vmap: the vmap test and the bank/quadrature comparison share one compile
_runs = jax.jit(jax.vmap(run_filter, in_axes=(None, 0, 0, 0)), static_argnums=0)


@pytest.fixture(scope="module")
def filters():
    return {name: make() for name, make in FILTERS.items()}


@pytest.fixture(scope="module")
def observations():
    """A door (Table 3.2's revolute): after three pushes revolute and prismatic are both
    plausible (≈ 0.53 / 0.45), so the type posterior comparison is not a 0/1 one."""
    run = World(get_instance("table-3.2/revolute"), Noise(0.0, 0.01)).run(
        jax.random.key(0), TARGETS
    )
    return np.asarray(run.observations, float)


@pytest.fixture(scope="module")
def traces(filters, observations):
    return {n: run_filter(f, KEY, TARGETS, observations) for n, f in filters.items()}


@pytest.mark.parametrize("name", FILTERS)
def test_interface_shapes_and_dtypes(filters, name):
    f = filters[name]
    assert isinstance(f, BeliefFilter)
    assert hash(f) == hash(FILTERS[name]()) and f == FILTERS[name]()  # static-jit ready
    H = len(f.hypothesis_names)
    assert len(f.hypothesis_types) == H and set(f.hypothesis_types) <= set(TYPES)
    s0 = f.init(jax.random.key(0))
    tg, ob = jnp.array([0.12, 0.0]), jnp.array([0.1, 0.01])
    s1 = f.update(jax.random.key(1), s0, tg, ob)
    assert jax.tree.structure(s1) == jax.tree.structure(s0)
    for a, b in zip(jax.tree.leaves(s0), jax.tree.leaves(s1), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
    for s in (s0, s1):
        le, p = f.log_evidence(s), f.posterior(s)
        assert le.shape == (H,) and jnp.issubdtype(le.dtype, jnp.floating)
        assert p.shape == (H,) and jnp.issubdtype(p.dtype, jnp.floating)
        assert float(jnp.sum(p)) == pytest.approx(1.0, abs=1e-5)
        o = f.sample_observation(jax.random.key(2), s, tg)
        assert o.shape == (2,) and jnp.issubdtype(o.dtype, jnp.floating)
        nom = f.nominal_observations(s, tg)
        assert nom.shape == (H, 2) and jnp.issubdtype(nom.dtype, jnp.floating)
    np.testing.assert_array_equal(np.asarray(f.log_evidence(s0)), 0.0)


@pytest.mark.parametrize("name", FILTERS)
def test_run_filter_is_step_by_step_update(filters, traces, observations, name):
    f = filters[name]
    final, tr = traces[name]
    T, H = TARGETS.shape[0], len(f.hypothesis_names)
    assert isinstance(tr, FilterTrace)
    assert tr.log_evidence.shape == (T + 1, H) and tr.posterior.shape == (T + 1, H)
    if tr.n_unexplained is not None:
        assert tr.n_unexplained.shape == (T + 1,)
        assert int(tr.n_unexplained[-1]) == int(final.n_unexplained) == 0
    k0, ks = jax.random.split(KEY)
    s = f.init(k0)
    rows = [f.log_evidence(s)]
    for k, t, o in zip(jax.random.split(ks, T), TARGETS, observations, strict=True):
        s = f.update(k, s, jnp.asarray(t, jnp.float32), jnp.asarray(o, jnp.float32))
        rows.append(f.log_evidence(s))
    np.testing.assert_allclose(np.asarray(tr.log_evidence), np.stack(rows), atol=1e-4)
    np.testing.assert_allclose(np.asarray(f.posterior(final)), np.asarray(tr.posterior[-1]))
    for a, b in zip(jax.tree.leaves(final), jax.tree.leaves(s), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-4)


@pytest.mark.parametrize("name", FILTERS)
def test_vmap_over_runs(filters, traces, observations, name):
    f = filters[name]
    keys = jax.random.split(jax.random.key(2), R).at[0].set(KEY)
    obs = jnp.stack([observations, observations[::-1]] * (R // 2)).astype(jnp.float32)
    tg = jnp.stack([TARGETS, TARGETS[::-1]] * (R // 2)).astype(jnp.float32)
    states, tr = _runs(f, keys, tg, obs)
    H = len(f.hypothesis_names)
    assert tr.log_evidence.shape == (R, TARGETS.shape[0] + 1, H)
    assert jax.tree.leaves(states)[0].shape[0] == R
    np.testing.assert_allclose(
        np.asarray(tr.log_evidence[0]), np.asarray(traces[name][1].log_evidence), atol=1e-4
    )
    _, one = run_filter(f, keys[1], tg[1], obs[1])
    np.testing.assert_allclose(np.asarray(tr.posterior[1]), np.asarray(one.posterior), atol=1e-5)


def test_bank_run_and_run_filter_reach_the_same_state(filters, traces, observations):
    bank = filters["bank"]
    s, bt = bank.run(KEY, TARGETS, observations)
    np.testing.assert_allclose(
        np.asarray(bt.log_evidence), np.asarray(traces["bank"][1].log_evidence[1:]), atol=1e-5
    )
    for a, b in zip(jax.tree.leaves(s), jax.tree.leaves(traces["bank"][0]), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-5)


def _by_type(filt, values):
    return np.array([np.asarray(values)[filt.hypothesis_types.index(t)] for t in TYPES])


def test_grid_and_quadrature_agree_on_log_evidence(filters, observations):
    grid = filters["grid"]
    inst = QuadratureFilter(
        TYPES, NOISE, grids={t: _instance_grid(t) for t in ("revolute", "prismatic")}, nodes=64
    )
    _, tq = run_filter(inst, KEY, TARGETS, observations)
    _, tg = run_filter(grid, KEY, TARGETS, observations)
    for t in range(TARGETS.shape[0] + 1):
        lg = _by_type(grid, tg.log_evidence[t])
        lq = _by_type(inst, tq.log_evidence[t])
        assert abs(lg[1] - lq[1]) < 1e-4  # fixed: both exact
        np.testing.assert_allclose(lg, lq, atol=0.15)
    # free and fixed have no θ: the prior-box quadrature filter gives the same numbers
    _, tfull = run_filter(filters["quadrature"], KEY, TARGETS, observations)
    np.testing.assert_allclose(
        _by_type(filters["quadrature"], tfull.log_evidence[-1])[:2],
        _by_type(inst, tq.log_evidence[-1])[:2],
        atol=1e-4,
    )


def test_bank_and_quadrature_agree_on_type_posterior(filters, traces, observations):
    bank, quad = filters["bank"], filters["quadrature"]
    keys = jax.random.split(jax.random.key(3), R)
    tg = jnp.broadcast_to(jnp.asarray(TARGETS, jnp.float32), (R, *TARGETS.shape))
    ob = jnp.broadcast_to(jnp.asarray(observations, jnp.float32), tg.shape)
    _, tb = _runs(bank, keys, tg, ob)
    p = np.stack([_by_type(bank, r) for r in np.asarray(tb.posterior[:, -1])])
    mean, se = p.mean(0), p.std(0, ddof=1) / np.sqrt(p.shape[0])
    q = _by_type(quad, traces["quadrature"][1].posterior[-1])
    assert q[2] > 0.3 and q[3] > 0.3  # prismatic and revolute both plausible
    assert np.all(np.abs(mean - q) < 4 * se + 0.02), (mean, se, q)


@pytest.mark.parametrize(
    "name",  # the grid and the toy by default; the bank and the quadrature filter: slow
    [n if n in ("grid", "toy") else pytest.param(n, marks=pytest.mark.slow) for n in FILTERS],
)
def test_every_strategy_inside_the_closed_loop(filters, name):
    """Each registered built-in strategy drives each filter through the one closed loop
    (mechppl.simulation.loop; one compile per filter, the strategies behind a lax.switch):
    valid actions only, a normalised posterior every step, the same record for the same
    key, and the (T+1, H) evidence row 0 = the prior's zeros."""
    from mechppl.simulation.loop import make_closed_loop

    f = filters[name]
    strategies = ("random", "entropy", "racing")
    door = get_instance("table-3.2/revolute")
    run = jax.jit(
        make_closed_loop(f, [door], strategy=strategies, action_set="relative", steps=2, k=2)
    )
    H = len(f.hypothesis_names)
    for i, _ in enumerate(strategies):
        rec = run(jax.random.key(4), 0, i)
        assert rec.posterior.shape == (3, H) and rec.log_evidence.shape == (3, H)
        a = np.asarray(rec.action)
        assert np.all(np.asarray(rec.valid)[np.arange(2), a])  # chosen actions are valid
        np.testing.assert_allclose(np.asarray(rec.posterior).sum(-1), 1.0, atol=1e-5)
        np.testing.assert_array_equal(np.asarray(rec.log_evidence[0]), 0.0)
        again = run(jax.random.key(4), 0, i)
        np.testing.assert_array_equal(np.asarray(again.action), a)
