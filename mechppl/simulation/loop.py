"""The closed loop robot ⇄ world ⇄ filter: the one place where they meet.

Each step: the robot's gripper estimate (last observation; the origin before the first
action) gives the candidate targets and the workspace mask; the strategy picks an action;
the simulated true world (thesis §3.2.5) moves and returns a noisy observation; the filter
updates. The true world may be any of several, selected per run by an index through
``lax.switch`` — so one compiled function serves every true mechanism. Works with any
:class:`~mechppl.inference.base.BeliefFilter`.

Two entry points over the same step:

* :func:`make_closed_loop` — ``run(key, world_index, ...) -> LoopRecord``, one
  ``lax.scan`` (the thesis studies and the bias sweep ``vmap`` it over runs);
* :func:`make_loop_step` — ``(init, step)``, the scan's body as a pure jittable function,
  for the demos, which print the posterior as they go. ``run`` is exactly
  ``init`` followed by ``step`` on ``jax.random.split(key, steps)`` (tested).

Keys follow the package's order (description, key, state, inputs; ``docs/decisions.md``):
``init(key, world_index)`` and ``step(key, carry, world_index, ...)``. Each step splits its
key into (action, world, filter) keys; ``filter_key`` replaces the filter's share with an
independent stream, so replicated filters can watch one world and one action sequence
(the particle demo's error bars).

The world's *bias* (thesis §5.3.1: the world moves only a fraction of the nominal step) is
an argument of the step, traced, so a sweep over biases is a ``vmap``, not a recompile.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mechppl.actions import ActionSet, candidate_targets, check_strategy, select_action
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism
from mechppl.models.noise import Noise
from mechppl.models.world import World, world_transition

#: the simulated world's noise in thesis ch. 3: observation noise 0.01 m, no transition noise
WORLD_NOISE_CH3 = Noise(0.0, 0.01)


class LoopCarry(NamedTuple):
    """What the loop carries from step to step.

    Attributes:
        state: the filter's state.
        x: (2,) the true configuration, zero-padded to 2 dims.
        position: (2,) the robot's gripper estimate [m] (the last observation).
    """

    state: object
    x: jax.Array
    position: jax.Array


class LoopStep(NamedTuple):
    """One step of the loop (a leading axis T when scanned).

    Attributes:
        action: () chosen action index; target: (2,) commanded target [m];
        valid: (A,) workspace mask; observation: (2,) [m];
        true_handle: (2,) noiseless true handle after the action [m];
        true_config: (2,) true configuration after the action (zero-padded);
        posterior: (H,) after the update; log_evidence: (H,) [nats].
    """

    action: jax.Array
    target: jax.Array
    valid: jax.Array
    observation: jax.Array
    true_handle: jax.Array
    true_config: jax.Array
    posterior: jax.Array
    log_evidence: jax.Array


class LoopRecord(NamedTuple):
    """One closed-loop run (leading axis R when vmapped).

    Attributes:
        action: (T,) chosen action index; targets: (T, 2) commanded targets [m];
        valid: (T, A) workspace mask; observations: (T, 2) [m];
        true_handles: (T, 2) noiseless true handle after each action [m];
        posterior: (T+1, H) posterior over hypotheses, before the first action and after
        each; log_evidence: (T+1, H) [nats];
        true_configs: (T, 2) true configuration after each action (zero-padded to 2).
    """

    action: jax.Array
    targets: jax.Array
    valid: jax.Array
    observations: jax.Array
    true_handles: jax.Array
    posterior: jax.Array
    log_evidence: jax.Array
    true_configs: jax.Array | None = None


def as_world(world, noise: Noise = WORLD_NOISE_CH3, controller: Controller = DEFAULT_CONTROLLER):
    """A :class:`~mechppl.models.world.World` (kept) or a ``Mechanism`` (wrapped with
    ``noise`` and ``controller``)."""
    if isinstance(world, World):
        return world
    if isinstance(world, Mechanism):
        return World(world, noise=noise, controller=controller)
    raise TypeError(f"a true world must be a World or a Mechanism; got {type(world).__name__}")


def world_step_fn(
    world, noise: Noise = WORLD_NOISE_CH3, controller: Controller = DEFAULT_CONTROLLER
) -> Callable:
    """``(key, x_pad (2,), target (2,), bias=None) -> (x_pad', obs (2,), handle (2,))`` of
    one true world (a ``World``, or a ``Mechanism`` with ``noise``/``controller``);
    configurations zero-padded to 2 dims. ``bias`` None uses the world's own; a (traced)
    value overrides it. Same draws as ``World.step``."""
    w = as_world(world, noise, controller)
    kind, theta, c = w.mechanism.kind, w.mechanism.theta_array, w.mechanism.kind.n_config
    s_trans = w.noise.sigma_trans

    def f(key, xpad, target, bias=None):
        b = w.bias if bias is None else bias
        x_next, obs = world_transition(
            kind, w.controller, key, theta, xpad[:c], target, s_trans, w.observation, b
        )
        return jnp.pad(x_next, (0, 2 - c)), obs, kind.handle(theta, x_next)

    return f


def make_loop_step(
    filt,
    worlds: Sequence[Mechanism | World],
    *,
    strategy: str | Sequence[str],
    action_set: ActionSet | str,
    k: int = 10,
    over: str = "hypothesis",
    world_noise: Noise = WORLD_NOISE_CH3,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """The loop's pure pieces: ``(init, step)``.

    * ``init(key, world_index) -> LoopCarry`` — the filter's prior (``filt.init(key)``),
      the world's x₀, the gripper at the origin;
    * ``step(key, carry, world_index, strategy_index=0, bias=None, filter_key=None)
      -> (carry', LoopStep)``.

    Args:
        filt: a ``BeliefFilter``.
        worlds: candidate true worlds (``World`` or ``Mechanism``); ``world_index`` picks one.
        strategy: a strategy name, or a tuple of names selected by ``strategy_index``
            (a ``lax.switch``; one compile serves all).
        action_set: absolute or relative actions.
        k / over: see :func:`mechppl.actions.select_action`.
        world_noise / controller: for worlds given as a ``Mechanism``.
    """
    strategies = (strategy,) if isinstance(strategy, str) else tuple(strategy)
    if not strategies:
        raise ValueError("no strategy given")
    for name in strategies:
        check_strategy(name)
    worlds = tuple(as_world(w, world_noise, controller) for w in worlds)
    if not worlds:
        raise ValueError("no true mechanisms given")
    fns = [world_step_fn(w) for w in worlds]
    x0 = jnp.stack([jnp.pad(w.start(), (0, 2 - w.mechanism.kind.n_config)) for w in worlds])
    selectors = [
        (lambda ka, st, tg, va, name=name: select_action(filt, ka, st, tg, va, name, k, over))
        for name in strategies
    ]

    def init(key, world_index) -> LoopCarry:
        return LoopCarry(filt.init(key), x0[world_index], jnp.zeros((2,)))

    def step(key, carry: LoopCarry, world_index, strategy_index=0, bias=None, filter_key=None):
        st, x, pos = carry
        ka, kw, kf = jax.random.split(key, 3)
        if filter_key is not None:
            kf = filter_key
        targets, valid = candidate_targets(action_set, pos)
        if len(selectors) == 1:
            a, _ = selectors[0](ka, st, targets, valid)
        else:
            a, _ = jax.lax.switch(strategy_index, selectors, ka, st, targets, valid)
        target = targets[a]
        ops = (kw, x, target) if bias is None else (kw, x, target, bias)
        if len(fns) == 1:
            x2, obs, h = fns[0](*ops)
        else:
            x2, obs, h = jax.lax.switch(world_index, fns, *ops)
        st2 = filt.update(kf, st, target, obs)
        rec = LoopStep(a, target, valid, obs, h, x2, filt.posterior(st2), filt.log_evidence(st2))
        return LoopCarry(st2, x2, obs), rec

    return init, step


def make_closed_loop(
    filt,
    worlds: Sequence[Mechanism | World],
    *,
    strategy: str | Sequence[str],
    action_set: ActionSet | str,
    steps: int,
    k: int = 10,
    over: str = "hypothesis",
    world_noise: Noise = WORLD_NOISE_CH3,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """Build ``run(key, world_index, *, bias=None, filter_key=None) -> LoopRecord`` (pure;
    jit/vmap it).

    With several strategies (a tuple of names) it builds
    ``run(key, world_index, strategy_index, *, bias=None, filter_key=None)`` instead: the
    selection is a ``lax.switch`` over the strategies, so one compile serves all of them
    (vmap with ``in_axes=(0, 0, None)`` keeps the switch a real branch); the rest of the
    loop — the filter update and the true worlds, most of the compile — is traced once.

    Args:
        filt: a ``BeliefFilter``.
        worlds: candidate true worlds (``World`` or ``Mechanism``); ``world_index`` picks one.
        strategy / k / over: see :func:`mechppl.actions.select_action`.
        action_set: absolute or relative actions.
        steps: actions per run T.
        world_noise / controller: for worlds given as a ``Mechanism``.

    ``run``'s keyword arguments: ``bias`` a world bias in [0, 1] overriding the worlds'
    own (traced: vmap over it); ``filter_key`` a separate key for the filter's prior and
    its per-step keys (replicate filters on one world and one action sequence).
    """
    if int(steps) < 1:
        raise ValueError(f"steps must be a positive integer; got {steps!r}")
    steps = int(steps)
    init, step = make_loop_step(
        filt,
        worlds,
        strategy=strategy,
        action_set=action_set,
        k=k,
        over=over,
        world_noise=world_noise,
        controller=controller,
    )

    def run(key, world_index, strategy_index=0, *, bias=None, filter_key=None):
        carry0 = init(key if filter_key is None else filter_key, world_index)
        keys = jax.random.split(key, steps)
        fkeys = None if filter_key is None else jax.random.split(filter_key, steps)

        def body(carry, inp):
            kt, kf = inp if fkeys is not None else (inp, None)
            return step(kt, carry, world_index, strategy_index, bias, kf)

        _, recs = jax.lax.scan(body, carry0, keys if fkeys is None else (keys, fkeys))
        state0 = carry0.state
        post = jnp.concatenate([filt.posterior(state0)[None], recs.posterior])
        le = jnp.concatenate([filt.log_evidence(state0)[None], recs.log_evidence])
        return LoopRecord(
            recs.action,
            recs.target,
            recs.valid,
            recs.observation,
            recs.true_handle,
            post,
            le,
            recs.true_config,
        )

    if isinstance(strategy, str):
        return lambda key, world_index, *, bias=None, filter_key=None: run(
            key, world_index, bias=bias, filter_key=filter_key
        )
    return run
