"""The closed loop (mechppl/studies/loop.py): several strategies behind one compile give
exactly the runs of one loop per strategy."""

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.grid import GridFilter
from mechppl.models import TABLE_3_2
from mechppl.studies.loop import make_closed_loop


def test_strategy_switch_equals_one_loop_per_strategy():
    pairs = [m for m in TABLE_3_2 if m.kind.name in ("fixed", "prismatic", "revolute")]
    filt = GridFilter(pairs, resolution=0.09)
    kw = dict(action_set="absolute", steps=2, k=2)
    names = ("entropy", "racing")
    multi = jax.jit(make_closed_loop(filt, pairs, strategy=names, **kw))
    key, world = jax.random.PRNGKey(5), jnp.int32(2)
    for i, name in enumerate(names):
        single = jax.jit(make_closed_loop(filt, pairs, strategy=name, **kw))(key, world)
        both = multi(key, world, jnp.int32(i))
        np.testing.assert_array_equal(np.asarray(both.action), np.asarray(single.action))
        np.testing.assert_allclose(
            np.asarray(both.posterior), np.asarray(single.posterior), rtol=0, atol=1e-6
        )
    # the strategies differ on this case, so the index really selects
    acts = [np.asarray(multi(key, world, jnp.int32(i)).action) for i in range(len(names))]
    assert not np.array_equal(acts[0], acts[1])
