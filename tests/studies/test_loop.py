"""The closed loop (mechppl/simulation/loop.py): several strategies behind one compile give
exactly the runs of one loop per strategy."""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.grid import GridFilter
from mechppl.models import TABLE_3_2
from mechppl.simulation.loop import make_closed_loop

PAIRS = [m for m in TABLE_3_2 if m.kind.name in ("fixed", "prismatic", "revolute")]
FILT = GridFilter(PAIRS, resolution=0.09)
#: one loop configuration for the two grid tests below, so the racing loop compiles once
LOOP = dict(action_set="relative", steps=3, k=2)


@functools.cache
def _loop(strategy):
    """The jitted closed loop of ``strategy`` (a name or a tuple: a lax.switch)."""
    return jax.jit(make_closed_loop(FILT, PAIRS, strategy=strategy, **LOOP))


def test_strategy_switch_equals_one_loop_per_strategy():
    # random (keyed, as entropy is) and racing (key-free): the switch must thread the keys
    # and select the branch; entropy's selection would triple the compile (it behind the
    # switch: test_protocol.py::test_every_strategy_inside_the_closed_loop)
    names = ("random", "racing")
    multi = _loop(names)
    key, world = jax.random.PRNGKey(5), jnp.int32(2)
    for i, name in enumerate(names):
        single = _loop(name)(key, world)
        both = multi(key, world, jnp.int32(i))
        np.testing.assert_array_equal(np.asarray(both.action), np.asarray(single.action))
        np.testing.assert_allclose(
            np.asarray(both.posterior), np.asarray(single.posterior), rtol=0, atol=1e-6
        )
    # the strategies differ on this case, so the index really selects
    acts = [np.asarray(multi(key, world, jnp.int32(i)).action) for i in range(len(names))]
    assert not np.array_equal(acts[0], acts[1])


def test_run_is_init_then_step_on_split_keys():
    """make_closed_loop's run is exactly make_loop_step's init then step on
    jax.random.split(key, T) — what the demos call one action at a time."""
    from mechppl.simulation.loop import make_loop_step

    key, world = jax.random.PRNGKey(3), jnp.int32(2)
    rec = _loop("racing")(key, world)  # the loop test_strategy_switch... compiled
    init, step = make_loop_step(
        FILT, PAIRS, strategy="racing", action_set=LOOP["action_set"], k=LOOP["k"]
    )
    carry = init(key, world)
    for t, kt in enumerate(jax.random.split(key, LOOP["steps"])):
        carry, s = jax.jit(step)(kt, carry, world)
        assert int(s.action) == int(rec.action[t])
        np.testing.assert_allclose(  # scan and step compile apart: float32 round-off only
            np.asarray(s.observation), np.asarray(rec.observations[t]), rtol=0, atol=1e-6
        )
        np.testing.assert_allclose(
            np.asarray(s.posterior), np.asarray(rec.posterior[t + 1]), rtol=0, atol=1e-6
        )


def test_bias_argument_is_the_worlds_bias():
    """run(..., bias=f) moves the true world exactly as World(mech, bias=f).step with the
    loop's world keys (thesis §5.3.1); vmapped over f, one compile."""
    from mechppl.models import World

    door = next(m for m in TABLE_3_2 if m.kind.name == "revolute")
    filt = GridFilter([door], resolution=0.09)
    run = make_closed_loop(filt, [door], strategy="random", action_set="absolute", steps=4)
    key = jax.random.PRNGKey(11)
    fractions = jnp.array([1.0, 0.4])
    recs = jax.jit(jax.vmap(lambda b: run(key, 0, bias=b)))(fractions)
    for i, f in enumerate((1.0, 0.4)):
        world = World(door, noise=(0.0, 0.01), bias=f)
        x = world.start()
        for t, kt in enumerate(jax.random.split(key, 4)):
            kw = jax.random.split(kt, 3)[1]
            x, o = world.step(kw, x, recs.targets[i, t])
            np.testing.assert_allclose(
                np.asarray(o), np.asarray(recs.observations[i, t]), atol=1e-6
            )
            np.testing.assert_allclose(
                np.asarray(x), np.asarray(recs.true_configs[i, t, :1]), atol=1e-6
            )
    # the same actions (random strategy, one key), but the biased world lags behind
    np.testing.assert_array_equal(np.asarray(recs.action[0]), np.asarray(recs.action[1]))
    assert not np.allclose(np.asarray(recs.observations[0]), np.asarray(recs.observations[1]))
    # bias=None is the world's own bias (1 for a Mechanism)
    own = jax.jit(lambda k: run(k, 0))(key)
    np.testing.assert_allclose(
        np.asarray(own.observations), np.asarray(recs.observations[0]), atol=1e-6
    )


def test_filter_key_replicates_share_world_and_actions():
    """filter_key gives replicated particle banks one world and one action sequence, each
    with its own filter randomness (the particle demo's error bars)."""
    from mechppl.inference import ParticleBank

    drawer = next(m for m in TABLE_3_2 if m.kind.name == "prismatic")
    bank = ParticleBank(types=("prismatic", "revolute"), n_particles=64)
    run = make_closed_loop(bank, [drawer], strategy="random", action_set="relative", steps=3)
    fkeys = jax.random.split(jax.random.key(2), 3)
    recs = jax.jit(jax.vmap(lambda fk: run(jax.random.key(1), 0, filter_key=fk)))(fkeys)
    obs = np.asarray(recs.observations)
    assert np.all(obs == obs[:1])  # one world, one action sequence
    le = np.asarray(recs.log_evidence[:, -1])
    assert np.all(np.isfinite(le)) and not np.allclose(le[0], le[1])  # own particles each
