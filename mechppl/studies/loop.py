"""The closed loop robot ⇄ world ⇄ filter, as one ``lax.scan`` (vmap it over runs).

Each step: the robot's gripper estimate (last observation; the origin before the first
action) gives the candidate targets and the workspace mask; the strategy picks an action;
the simulated true world (thesis §3.2.5) moves and returns a noisy observation; the filter
updates. The true world may be any of several mechanisms, selected per run by an index
through ``lax.switch`` — so one compiled function serves every true pair. Works with any
:class:`~mechppl.inference.base.BeliefFilter`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mechppl.actions import ActionSet, candidate_targets, check_strategy, select_action
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism
from mechppl.models.noise import Noise
from mechppl.models.world import world_transition

#: the simulated world's noise in thesis ch. 3: observation noise 0.01 m, no transition noise
WORLD_NOISE_CH3 = Noise(0.0, 0.01)


class LoopRecord(NamedTuple):
    """One closed-loop run (leading axis R when vmapped).

    Attributes:
        action: (T,) chosen action index; targets: (T, 2) commanded targets [m];
        valid: (T, A) workspace mask; observations: (T, 2) [m];
        true_handles: (T, 2) noiseless true handle after each action [m];
        posterior: (T+1, H) posterior over hypotheses, before the first action and after
        each; log_evidence: (T+1, H) [nats].
    """

    action: jax.Array
    targets: jax.Array
    valid: jax.Array
    observations: jax.Array
    true_handles: jax.Array
    posterior: jax.Array
    log_evidence: jax.Array


def world_step_fn(
    mech: Mechanism, noise: Noise = WORLD_NOISE_CH3, controller: Controller = DEFAULT_CONTROLLER
):
    """``(key, x_pad (2,), target (2,)) -> (x_pad', obs (2,), handle (2,))`` of one true
    mechanism; configurations padded to 2 dims. Same draws as ``World.step`` (bias 1)."""
    kind, theta, c = mech.kind, mech.theta_array, mech.kind.n_config
    s_trans, s_obs = float(noise[0]), float(noise[1])

    def f(key, xpad, target):
        x_next, obs = world_transition(
            kind, controller, key, theta, xpad[:c], target, s_trans, s_obs
        )
        return jnp.pad(x_next, (0, 2 - c)), obs, kind.handle(theta, x_next)

    return f


def make_closed_loop(
    filt,
    worlds: Sequence[Mechanism],
    *,
    strategy: str | Sequence[str],
    action_set: ActionSet,
    steps: int,
    k: int = 10,
    over: str = "hypothesis",
    world_noise: Noise = WORLD_NOISE_CH3,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """Build ``run(key, world_index) -> LoopRecord`` (pure; jit/vmap it).

    With several strategies (a tuple of names) it builds
    ``run(key, world_index, strategy_index) -> LoopRecord`` instead: the selection is a
    ``lax.switch`` over the strategies, so one compile serves all of them (vmap with
    ``in_axes=(0, 0, None)`` keeps the switch a real branch); the rest of the loop — the
    filter update and the true worlds, most of the compile — is traced once.

    Args:
        filt: a ``BeliefFilter``.
        worlds: candidate true mechanisms; ``world_index`` picks one per run.
        strategy / k / over: see :func:`mechppl.actions.select_action`.
        action_set: absolute or relative actions.
        steps: actions per run T.
        world_noise: the true world's noise.
    """
    strategies = (strategy,) if isinstance(strategy, str) else tuple(strategy)
    if not strategies:
        raise ValueError("no strategy given")
    for name in strategies:
        check_strategy(name)
    if int(steps) < 1:
        raise ValueError(f"steps must be a positive integer; got {steps!r}")
    worlds = tuple(worlds)
    if not worlds:
        raise ValueError("no true mechanisms given")
    fns = [world_step_fn(m, world_noise, controller) for m in worlds]
    x0 = jnp.stack([jnp.pad(m.start(), (0, 2 - m.kind.n_config)) for m in worlds])

    selectors = [
        (lambda ka, st, tg, va, name=name: select_action(filt, ka, st, tg, va, name, k, over))
        for name in strategies
    ]

    def run(key, world_index, strategy_index=0):
        state = filt.init(key)

        def body(carry, key_t):
            st, x, pos = carry
            ka, kw, kf = jax.random.split(key_t, 3)
            targets, valid = candidate_targets(action_set, pos)
            if len(selectors) == 1:
                a, _ = selectors[0](ka, st, targets, valid)
            else:
                a, _ = jax.lax.switch(strategy_index, selectors, ka, st, targets, valid)
            target = targets[a]
            if len(fns) == 1:
                x2, obs, h = fns[0](kw, x, target)
            else:
                x2, obs, h = jax.lax.switch(world_index, fns, kw, x, target)
            st2 = filt.update(kf, st, target, obs)
            out = (a, target, valid, obs, h, filt.posterior(st2), filt.log_evidence(st2))
            return (st2, x2, obs), out

        keys = jax.random.split(key, int(steps))
        carry0 = (state, x0[world_index], jnp.zeros((2,)))
        _, (a, tg, valid, obs, h, post, le) = jax.lax.scan(body, carry0, keys)
        post = jnp.concatenate([filt.posterior(state)[None], post])
        le = jnp.concatenate([filt.log_evidence(state)[None], le])
        return LoopRecord(a, tg, valid, obs, h, post, le)

    if isinstance(strategy, str):
        return lambda key, world_index: run(key, world_index)
    return run
