"""Batched nominal transitions: the controller over any batch of states under ``jit``/``vmap``.

``batch_step(kind)(theta, x, target)`` takes θ (N, n_params), x (N, n_config) and targets
(N, d), d = ``kind.dim`` (2 in the plane, 3 in space) — or broadcastable leading shapes via
:func:`nominal_step` — and returns the nominal next configurations (N, n_config). Compiled
functions are cached per (type, controller), so repeated calls do not recompile.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from mechppl.models.base import DEFAULT_CONTROLLER, Controller, MechanismType

#: States per chunk for sub-stepped (looping) types: the loop's working set stays in cache.
CHUNK = 256


def step_all(kind: MechanismType, controller: Controller, theta, x, target):
    """Nominal next configurations of many states; traceable (use inside ``jit``/``scan``).

    Args:
        theta: (N, n_params); x: (N, n_config); target: (d,) shared or (N, d) [m],
            d = ``kind.dim``.

    Closed-form types are one ``vmap``. Sub-stepped types run ``lax.map`` over chunks of
    :data:`CHUNK` vmapped states, so each chunk's 100 sub-steps stay in cache (several
    times faster at 10^4–10^6 states than one loop over all, ``benchmarks/RESULTS.md``).
    When N is not a multiple of :data:`CHUNK`, the last chunk is filled up with copies of
    the last state and the copies are dropped: one compiled flow instead of two (``lax.map``
    would vmap the remainder as a second copy of the loop, half of a latch bank's XLA
    compile), and the same numbers bit for bit — the last chunk holds the same distinct
    states, so its early stop (:mod:`mechppl.models.latch`) comes at the same sub-step
    (``tests/models/test_simulate_chunks.py``).
    """
    n = theta.shape[0]
    target = jnp.broadcast_to(target, (n, kind.dim))

    def one(args):
        th, xx, tg = args
        return kind.step(th, xx, tg, controller)

    if kind.closed_form or n <= CHUNK:
        return jax.vmap(lambda *a: one(a))(theta, x, target)
    return padded_map(one, (theta, x, target), CHUNK)


def padded_map(f, xs, batch_size: int):
    """``lax.map(f, xs, batch_size=batch_size)`` with one compiled copy of ``f``.

    ``lax.map`` vmaps the remainder (N mod ``batch_size`` elements) as a second copy of
    ``f``'s program; here the last batch is filled up with copies of the last element and
    the copies' results are dropped. Bit for bit ``lax.map``'s results whenever ``f``'s
    batch elements are independent or, as with the latch flows' early stop (a loop that
    runs until every element of its batch has stopped), depend on the batch only through
    the set of distinct elements in it — the copies add none.

    Args:
        f: one element (a pytree of arrays) → a pytree of arrays, traceable.
        xs: a pytree of arrays with a common leading axis N ≥ 1.
        batch_size: elements per vmapped batch.

    Returns:
        f over the N elements, stacked on a leading axis of N.
    """
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    pad = -n % batch_size
    if pad == 0 or n < batch_size:
        return jax.lax.map(f, xs, batch_size=batch_size)
    xs = jax.tree_util.tree_map(
        lambda a: jnp.concatenate([a, jnp.broadcast_to(a[-1:], (pad, *a.shape[1:]))]), xs
    )
    return jax.tree_util.tree_map(lambda a: a[:n], jax.lax.map(f, xs, batch_size=batch_size))


@functools.cache
def batch_step(kind: MechanismType, controller: Controller = DEFAULT_CONTROLLER):
    """Jitted ``(theta[N,p], x[N,c], target[N,d] or [d]) -> x_next[N,c]`` (:func:`step_all`)."""
    return jax.jit(functools.partial(step_all, kind, controller))


@functools.cache
def batch_handle(kind: MechanismType):
    """Jitted ``(theta[N,p], x[N,c]) -> handle[N,d]``, d = ``kind.dim``."""
    return jax.jit(jax.vmap(kind.handle))


def _broadcast(kind, theta, x, *others):
    theta = jnp.asarray(theta, dtype=jnp.result_type(float))
    x = jnp.asarray(x, dtype=jnp.result_type(float))
    if theta.shape[-1:] != (kind.n_params,) and not (kind.n_params == 0 and theta.size == 0):
        raise ValueError(f"{kind.name}: theta must end in ({kind.n_params},); got {theta.shape}")
    if x.shape[-1:] != (kind.n_config,) and not (kind.n_config == 0 and x.size == 0):
        raise ValueError(f"{kind.name}: x must end in ({kind.n_config},); got {x.shape}")
    shapes = [theta.shape[:-1], x.shape[:-1]] + [o.shape[:-1] for o in others]
    lead = jnp.broadcast_shapes(*shapes)
    n = 1
    for s in lead:
        n *= s
    theta = jnp.broadcast_to(theta, lead + (kind.n_params,)).reshape(n, kind.n_params)
    x = jnp.broadcast_to(x, lead + (kind.n_config,)).reshape(n, kind.n_config)
    others = [jnp.broadcast_to(o, lead + o.shape[-1:]).reshape(n, o.shape[-1]) for o in others]
    return lead, theta, x, others


def nominal_step(
    kind: MechanismType, theta, x, target, controller: Controller = DEFAULT_CONTROLLER
):
    """Nominal next configuration with NumPy-style broadcasting over leading axes.

    Args:
        theta: (..., n_params); x: (..., n_config); target: (..., d) [m], d = ``kind.dim``.

    Returns:
        (..., n_config).
    """
    target = jnp.asarray(target, dtype=jnp.result_type(float))
    if target.shape[-1:] != (kind.dim,):
        raise ValueError(f"target must end in ({kind.dim},); got {target.shape}")
    lead, th, xx, (tt,) = _broadcast(kind, theta, x, target)
    return batch_step(kind, controller)(th, xx, tt).reshape(lead + (kind.n_config,))


def handles(kind: MechanismType, theta, x):
    """Handle positions (..., d) of configurations x (..., n_config), d = ``kind.dim``."""
    lead, th, xx, _ = _broadcast(kind, theta, x)
    return batch_handle(kind)(th, xx).reshape(lead + (kind.dim,))
