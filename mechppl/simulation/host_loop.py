"""The closed loop robot ⇄ world ⇄ filter for a world that cannot be traced.

:mod:`mechppl.simulation.loop` runs the loop inside one ``jit`` (the kinematic world is pure
JAX); a :class:`~mechppl.physics.PhysicsWorld` is stepped on the host (MuJoCo), so here
each step is: the action chosen by the jitted selector
(:func:`mechppl.actions.make_selector`), the world stepped on the host
(``world.step(key, x, target)``), the filter updated by its jitted ``update``. Any world
with the interface ``start() -> x``, ``step(key, x, target) -> (x', obs)`` works, the
kinematic :class:`~mechppl.models.World` included.

Keys are the jitted loop's (``make_loop_step``): ``init`` uses the run's key for the
filter's prior; step t uses ``split(key, T)[t]``, split into (action, world, filter) keys
— so with a kinematic world this loop and ``make_closed_loop`` choose the same actions
and see the same observations (tested).

Targets, observations and the gripper estimate are (D,), D the filter's (2, or 3 over the
3-D types; :func:`mechppl.simulation.loop.check_dimensions` refuses a world or an action
set of another D before anything is traced).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.actions import candidate_targets, get_action_set, make_selector
from mechppl.simulation.loop import LoopRecord, check_dimensions


class HostCarry(NamedTuple):
    """What the host loop carries: the filter's state, the true configuration (n_config,)
    (NumPy), and the gripper estimate (D,) [m] (the last observation)."""

    state: object
    x: np.ndarray
    position: np.ndarray


class HostStep(NamedTuple):
    """One step (NumPy): action index, target (D,), valid (A,), observation (D,),
    true handle (D,), true configuration (n_config,), posterior (H,), log evidence (H,)."""

    action: int
    target: np.ndarray
    valid: np.ndarray
    observation: np.ndarray
    true_handle: np.ndarray
    true_config: np.ndarray
    posterior: np.ndarray
    log_evidence: np.ndarray


def make_host_step(filt, world, *, strategy: str = "random", action_set="relative", k: int = 10):
    """``(init, step)`` of the host loop.

    * ``init(key) -> HostCarry`` — the filter's prior, the world's x₀, the gripper at the
      origin;
    * ``step(key, carry) -> (carry', HostStep)``.

    Args:
        filt: any ``BeliefFilter``.
        world: a world with ``start()`` and ``step(key, x, target)`` (e.g. a
            :class:`~mechppl.physics.PhysicsWorld`); its ``mechanism`` (if any) gives the
            true handle of a configuration.
        strategy / k: the action selection (:func:`mechppl.actions.make_selector`).
        action_set: ``"relative"``, ``"absolute"`` (their ``-3d`` sets for a 3-D filter) or
            an ``ActionSet``.

    Raises:
        ValueError: a world or an action set of another dimension than the filter.
    """
    dim = check_dimensions(filt, [world], action_set)
    aset = get_action_set(action_set)
    select = make_selector(filt, strategy, k=int(k))
    update = jax.jit(filt.update)
    read = jax.jit(lambda s: (filt.posterior(s), filt.log_evidence(s)))
    targets_of = jax.jit(lambda pos: candidate_targets(aset, pos))
    handle_of = _handle_fn(world, dim)

    def init(key) -> HostCarry:
        return HostCarry(filt.init(key), np.asarray(world.start(), float), np.zeros(dim))

    def step(key, carry: HostCarry):
        st, x, pos = carry
        ka, kw, kf = jax.random.split(key, 3)
        targets, valid = targets_of(jnp.asarray(pos, jnp.float32))
        a, _ = select(ka, st, targets, valid)
        a = int(a)
        target = np.asarray(targets[a], float)
        res = world.step(kw, x, target)
        x2, obs = np.asarray(res[0], float), np.asarray(res[1], float)
        st2 = update(kf, st, jnp.asarray(target, jnp.float32), jnp.asarray(obs, jnp.float32))
        post, le = read(st2)
        rec = HostStep(
            a,
            target,
            np.asarray(valid),
            obs,
            handle_of(x2),
            x2,
            np.asarray(post, float),
            np.asarray(le, float),
        )
        return HostCarry(st2, x2, obs[:dim]), rec  # the position (a pose's first D)

    return init, step


def _handle_fn(world, dim: int = 2):
    if hasattr(world, "_handle_of"):  # the physics world's own kinematics
        return world._handle_of
    mech = getattr(world, "mechanism", None)
    if mech is None:
        return lambda x: np.full(dim, np.nan)
    return lambda x: np.asarray(mech.handle(jnp.asarray(x)), float)


def run_host_loop(
    filt,
    world,
    key,
    *,
    steps: int,
    strategy: str = "random",
    action_set="relative",
    k: int = 10,
    on_step=None,
):
    """One closed-loop run on the host.

    Args:
        filt, world, strategy, action_set, k: see :func:`make_host_step`.
        key: the run's PRNG key.
        steps: actions T.
        on_step: optional ``callback(t, HostStep)`` after each step (printing).

    Returns:
        ``(final filter state, LoopRecord)`` with NumPy arrays; ``posterior`` and
        ``log_evidence`` are (T+1, H) (the prior first), ``true_configs`` (T, C) padded
        to C = max(2, n_config).
    """
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps}")
    init, step = make_host_step(filt, world, strategy=strategy, action_set=action_set, k=k)
    carry = init(key)
    post0 = np.asarray(filt.posterior(carry.state), float)
    le0 = np.asarray(filt.log_evidence(carry.state), float)
    recs = []
    for t, kt in enumerate(jax.random.split(key, steps)):
        carry, rec = step(kt, carry)
        recs.append(rec)
        if on_step is not None:
            on_step(t, rec)

    width = max([2] + [np.shape(r.true_config)[0] for r in recs])

    def pad(x):
        x = np.asarray(x, float)
        return np.pad(x, (0, width - x.shape[0]))

    record = LoopRecord(
        np.array([r.action for r in recs]),
        np.array([r.target for r in recs]),
        np.array([r.valid for r in recs]),
        np.array([r.observation for r in recs]),
        np.array([r.true_handle for r in recs]),
        np.concatenate([post0[None], np.array([r.posterior for r in recs])]),
        np.concatenate([le0[None], np.array([r.log_evidence for r in recs])]),
        np.array([pad(r.true_config) for r in recs]),
    )
    return carry.state, record


def run_host_loops(
    filt,
    worlds,
    keys,
    *,
    steps: int,
    strategy: str = "random",
    action_set="relative",
    k: int = 10,
    over: str = "hypothesis",
    workers: int = 1,
    progress=None,
):
    """R closed-loop runs side by side: the filters and the selection ``vmap``-ed over runs
    (one jitted call per step for all of them), the worlds stepped on the host (in a
    thread pool when ``workers`` > 1).

    Run i has the keys of :func:`run_host_loop` with ``keys[i]``, so it is that run.

    Args:
        filt: any ``BeliefFilter``.
        worlds: R worlds (``start``, ``step(key, x, target)``).
        keys: (R,) PRNG keys, one per run.
        steps, strategy, action_set, k: as :func:`run_host_loop`.
        over: ``"hypothesis"`` or ``"state"`` (:func:`mechppl.actions.select_action`).
        workers: threads stepping the worlds.
        progress: optional ``callback(t)`` after each step.

    Returns:
        ``(final states, batched over R, LoopRecord with a leading R axis, NumPy)``.
    """
    from concurrent.futures import ThreadPoolExecutor

    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps}")
    worlds = list(worlds)
    r = len(worlds)
    keys = jnp.asarray(keys)
    if keys.shape[0] != r:
        raise ValueError(f"give one key per world: {r} worlds, {keys.shape[0]} keys")
    dim = check_dimensions(filt, worlds, action_set)
    init, select, update, read0 = _batched_fns(filt, strategy, action_set, int(k), over)
    handles = [_handle_fn(w, dim) for w in worlds]
    states = init(keys)
    post0, le0 = read0(states)
    xs = [np.asarray(w.start(), float) for w in worlds]
    pos = np.zeros((r, dim))
    step_keys = jax.vmap(lambda kk: jax.random.split(kk, steps))(keys)  # (R, T)
    cols = {n: [] for n in ("a", "tg", "va", "ob", "h", "x", "p", "le")}
    pool = ThreadPoolExecutor(int(workers)) if int(workers) > 1 else None
    try:
        for t in range(steps):
            kk = _split3(step_keys[:, t])
            ka, kw, kf = kk[:, 0], kk[:, 1], kk[:, 2]
            a, tg, valid = select(ka, states, jnp.asarray(pos, jnp.float32))
            tg_np = np.asarray(tg, float)

            def one_world(i, kw=kw, tg_np=tg_np, xs=xs):
                res = worlds[i].step(kw[i], xs[i], tg_np[i])
                return np.asarray(res[0], float), np.asarray(res[1], float)

            out = list(pool.map(one_world, range(r))) if pool else [one_world(i) for i in range(r)]
            xs = [o[0] for o in out]
            obs = np.array([o[1] for o in out])
            states, post, le = update(
                kf, states, jnp.asarray(tg_np, jnp.float32), jnp.asarray(obs, jnp.float32)
            )
            pos = obs[:, :dim]  # the gripper estimate: a pose's position
            cols["a"].append(np.asarray(a))
            cols["tg"].append(tg_np)
            cols["va"].append(np.asarray(valid))
            cols["ob"].append(obs)
            cols["h"].append(np.array([handles[i](xs[i]) for i in range(r)]))
            width = max([2] + [x.shape[0] for x in xs])
            cols["x"].append(np.array([np.pad(x, (0, width - x.shape[0])) for x in xs]))
            cols["p"].append(np.asarray(post, float))
            cols["le"].append(np.asarray(le, float))
            if progress is not None:
                progress(t)
    finally:
        if pool is not None:
            pool.shutdown()

    def stack(name):
        return np.stack(cols[name], axis=1)  # (R, T, ...)

    record = LoopRecord(
        stack("a"),
        stack("tg"),
        stack("va"),
        stack("ob"),
        stack("h"),
        np.concatenate([np.asarray(post0, float)[:, None], stack("p")], axis=1),
        np.concatenate([np.asarray(le0, float)[:, None], stack("le")], axis=1),
        stack("x"),
    )
    return states, record


@jax.jit
@jax.vmap
def _split3(key):
    return jax.random.split(key, 3)


#: the jitted pieces of :func:`run_host_loops`, kept per (filter, strategy, action set
#: name, k, over) so that a study's batches compile once (a filter that cannot be hashed,
#: or an ``ActionSet`` object, builds them afresh)
_BATCHED: dict = {}


def _batched_fns(filt, strategy, action_set, k: int, over: str):
    """(init, select, update, read) of :func:`run_host_loops`, jitted and ``vmap``-ed."""
    cache_key = (filt, strategy, action_set, k, over) if isinstance(action_set, str) else None
    try:
        if cache_key is not None and cache_key in _BATCHED:
            return _BATCHED[cache_key]
    except (TypeError, ValueError):  # unhashable, or an equality that is no bool
        cache_key = None
    from mechppl.actions import select_action

    aset = get_action_set(action_set)

    def one_select(key, st, pos):
        targets, valid = candidate_targets(aset, pos)
        a, _ = select_action(filt, key, st, targets, valid, strategy, k, over)
        return a, targets[a], valid

    def one_update(key, st, target, obs):
        st2 = filt.update(key, st, target, obs)
        return st2, filt.posterior(st2), filt.log_evidence(st2)

    fns = (
        jax.jit(jax.vmap(filt.init)),
        jax.jit(jax.vmap(one_select)),
        jax.jit(jax.vmap(one_update)),
        jax.jit(jax.vmap(lambda s: (filt.posterior(s), filt.log_evidence(s)))),
    )
    if cache_key is not None:
        _BATCHED[cache_key] = fns
    return fns
