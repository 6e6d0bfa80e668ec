"""The key functions of a study's runs, the one place a run's key is made
(:func:`run_keys`): each ``(seed, strategy key id, m (M,), t (n,),
trials) -> (M, n, 2)``, a function of the seed and the indices alone, never of the order
in which batches ran. The thesis studies' schemes are kept as named functions: their
numbers depend on them."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def _fold_in_keys(seed, s, m, t, trials):
    """``fold_in(fold_in(fold_in(PRNGKey(seed), s), m), t)``: adding trials or true
    mechanisms leaves the existing runs as they were (the default)."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), s)
    per_m = jax.vmap(lambda i: jax.random.fold_in(base, i))(m)
    return jax.vmap(lambda km: jax.vmap(lambda i: jax.random.fold_in(km, i))(t))(per_m)


def _thesis_keys(seed, s, m, t, trials):
    """``split(fold_in(PRNGKey(seed), s), M * trials)[m * trials + t]``: the chapter-3
    thesis studies' keys (``mechppl study thesis-3.5|thesis-3.6``, the bundled thesis-3.x
    configs)."""
    allk = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), s), m.size * trials)
    return allk[(m[:, None] * trials + t[None, :]).reshape(-1)].reshape(m.size, t.size, -1)


def _chapter5_keys(seed, s, m, t, trials):
    """``fold_in(fold_in(PRNGKey(seed), s), m * trials + t)``: the chapter-5 study's keys
    (``mechppl study thesis-5.4``, ``thesis-5.4.toml``)."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), s)
    r = m[:, None] * jnp.uint32(trials) + t[None, :]
    return jax.vmap(jax.vmap(lambda i: jax.random.fold_in(base, i)))(r)


def _robot_keys(seed, s, m, t, trials):
    """``split(split(PRNGKey(seed))[1], M * trials)[m * trials + t]`` for every strategy
    (paired runs: each strategy meets the same draws): the robot study's keys
    (``mechppl study thesis-5.4-robot``)."""
    allk = jax.random.split(jax.random.split(jax.random.PRNGKey(seed))[1], m.size * trials)
    return allk[(m[:, None] * trials + t[None, :]).reshape(-1)].reshape(m.size, t.size, -1)


#: the key functions by ``run.keys`` name: ``(seed, strategy key id, m (M,), t (n,),
#: trials) -> (M, n, 2)``; the one place a run's key is made
KEY_FUNCTIONS = {
    "fold_in": _fold_in_keys,
    "thesis": _thesis_keys,
    "chapter5": _chapter5_keys,
    "robot": _robot_keys,
}


def run_keys(cfg, n_truths: int, strategy_index: int, t0: int, t1: int):
    """Keys (M, t1 - t0, 2) of the runs of trials ``t0..t1-1`` of one strategy, from the
    seed and the indices alone: :data:`KEY_FUNCTIONS` ``[cfg.run.keys]`` with the strategy's
    key id (``run.strategy_keys``, default its position)."""
    ids = cfg.run.strategy_keys
    sid = int(ids[strategy_index]) if ids is not None else int(strategy_index)
    t = jnp.arange(t0, t1, dtype=jnp.uint32)
    return _keys(cfg.run.keys, int(n_truths), int(cfg.run.trials), cfg.run.seed, sid, t)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _keys(scheme: str, n_truths: int, trials: int, seed, strategy_id, t):
    """The jitted body of :func:`run_keys` (one compile per scheme and sizes)."""
    m = jnp.arange(n_truths, dtype=jnp.uint32)
    return KEY_FUNCTIONS[scheme](seed, strategy_id, m, t, trials)
