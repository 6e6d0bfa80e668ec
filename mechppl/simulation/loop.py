"""The closed loop robot ⇄ world ⇄ filter: the one place where they meet.

Each step: the robot's gripper estimate (last observation; the origin before the first
action) gives the candidate targets and the workspace mask; the strategy picks an action;
the simulated true world (thesis §3.2.5) moves and returns a noisy observation; the filter
updates. The true world may be any of several, selected per run by an index — so one
compiled function serves every true mechanism. Works with any
:class:`~mechppl.inference.base.BeliefFilter`.

The worlds are simulated by *group*, not one by one: worlds that share everything static
(the mechanism type, the controller, the observation model's structure — an isotropic
Gaussian of any σ is one structure; a ``Disc`` or a full-covariance Gaussian is its own)
share one traced simulator, whose θ, σ_trans, σ_obs and bias are rows of per-world arrays
read at ``world_index`` (a value all the group's worlds share, and the θ of a group of one,
stay compile-time constants, as in a simulator of that one world). A ``lax.switch`` over
the groups (none when there is one) picks the simulator: under a ``vmap`` with a batched
index every branch runs for every run, so a study with ten true worlds of six types runs
six simulators, not ten.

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
an argument of the step, traced, so a sweep over biases is a ``vmap``, not a recompile; so
are the world's noise levels, ``world_sigma_trans`` (σ_trans [m of handle travel]) and
``world_sigma_obs`` (σ_obs [m] of an isotropic Gaussian world).

**Dimension.** Targets, observations, handles and the gripper estimate are (D,): D = 2 in
the plane, 3 for a filter over :mod:`mechppl.models.spatial`'s types, a 3-D world and a
3-D action set (``"relative-3d"``, ``"absolute-3d"``). Worlds whose observation model is a
:class:`~mechppl.models.pose.Pose` with ``sigma_deg`` report (D + 4,) observations (the
position, then the grasp's unit quaternion) for a filter that observes the orientation
(``ParticleBank(orientation_sigma_deg=...)``); the gripper estimate is their first D.
:func:`check_dimensions` refuses a
loop whose filter, worlds and action set do not share one D, before anything is traced.
True configurations are zero-padded to ``max(2, n_config)`` of the worlds (2 in the plane).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mechppl.actions import (
    ActionSet,
    candidate_targets,
    check_action_dim,
    check_strategy,
    select_action,
)
from mechppl.inference.base import filter_dim
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism
from mechppl.models.noise import Noise
from mechppl.models.observation import Gaussian
from mechppl.models.world import World, world_transition

#: the simulated world's noise in thesis ch. 3: observation noise 0.01 m, no transition noise
WORLD_NOISE_CH3 = Noise(0.0, 0.01)


class LoopCarry(NamedTuple):
    """What the loop carries from step to step.

    Attributes:
        state: the filter's state.
        x: (C,) the true configuration, zero-padded to C = max(2, the worlds' n_config).
        position: (D,) the robot's gripper estimate [m] (the last observation).
    """

    state: object
    x: jax.Array
    position: jax.Array


class LoopStep(NamedTuple):
    """One step of the loop (a leading axis T when scanned).

    Attributes:
        action: () chosen action index; target: (D,) commanded target [m];
        valid: (A,) workspace mask; observation: (D,) [m];
        true_handle: (D,) noiseless true handle after the action [m];
        true_config: (C,) true configuration after the action (zero-padded, C ≥ 2);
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
        action: (T,) chosen action index; targets: (T, D) commanded targets [m] (D = 2
        in the plane, 3 in space); valid: (T, A) workspace mask; observations: (T, D) [m];
        true_handles: (T, D) noiseless true handle after each action [m];
        posterior: (T+1, H) posterior over hypotheses, before the first action and after
        each; log_evidence: (T+1, H) [nats];
        true_configs: (T, C) true configuration after each action (zero-padded to
        C = max(2, n_config); 2 in the plane).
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


def _describe_filter(filt) -> str:
    """The filter in words for a dimension error: its class and (up to four) types."""
    types = list(dict.fromkeys(str(t) for t in getattr(filt, "hypothesis_types", ())))
    listed = ", ".join(map(repr, types[:4])) + (", ..." if len(types) > 4 else "")
    return f"the filter ({type(filt).__name__}{' over ' + listed if listed else ''})"


def _world_dim(world) -> int | None:
    """A world's D (``world.dim``, else its mechanism's type's), ``None`` if it says none."""
    dim = getattr(world, "dim", None)
    if dim is None:
        kind = getattr(world, "kind", None) or getattr(
            getattr(world, "mechanism", None), "kind", None
        )
        dim = getattr(kind, "dim", None)
    return None if dim is None else int(dim)


def check_dimensions(filt, worlds=(), action_set=None) -> int:
    """The one D (2 or 3) of a loop's filter, true worlds and action set.

    Runs before anything is traced (:func:`make_loop_step`,
    :func:`mechppl.simulation.host_loop.make_host_step`, the study builder).

    Args:
        filt: the filter (its D: :func:`mechppl.inference.base.filter_dim`).
        worlds: the true worlds (``World``, ``Mechanism`` or any world with a
            ``mechanism``; one that names no dimension is not checked).
        action_set: an action-set name or ``ActionSet`` (``None``: not checked).

    Returns:
        D, the size of targets and observations.

    Raises:
        ValueError: a world or the action set of another dimension than the filter, saying
        which is which.
    """
    d = filter_dim(filt)
    for i, w in enumerate(worlds):
        wd = _world_dim(w)
        if wd is not None and wd != d:
            kind = getattr(getattr(w, "mechanism", w), "kind", None)
            name = f" {kind.name!r}" if kind is not None else ""
            raise ValueError(
                f"true world {i}{name} is {wd}-D but {_describe_filter(filt)} is {d}-D: "
                f"targets and observations must have one dimension; give the filter "
                f"{wd}-D types or the world a {d}-D mechanism"
            )
    want = int(getattr(filt, "obs_dim", d))  # D + 4 when the filter observes orientation
    for i, w in enumerate(worlds):
        pose = getattr(w, "observation", None)
        got = d + 4 if bool(getattr(pose, "orientation", False)) else d
        if _world_dim(w) is not None and got != want:
            says = "reports" if got > d else "does not report"
            fix = (
                "give the filter orientation_sigma_deg"
                if got > d
                else "give the world observation=Pose(..., sigma_deg=...)"
            )
            raise ValueError(
                f"true world {i} {says} the grasp's orientation but {_describe_filter(filt)} "
                f"{'does not observe' if got > d else 'observes'} it (observations of "
                f"width {got} against {want}): {fix}, or neither"
            )
    if action_set is not None:
        check_action_dim(action_set, d, _describe_filter(filt))
    return d


def _config_width(worlds) -> int:
    """C = max(2, n_config) over the worlds: the zero-padded width of true configurations."""
    return max([2] + [w.mechanism.kind.n_config for w in worlds])


def world_step_fn(
    world, noise: Noise = WORLD_NOISE_CH3, controller: Controller = DEFAULT_CONTROLLER
) -> Callable:
    """``(key, x_pad (C,), target (D,), bias=None) -> (x_pad', obs (D,), handle (D,))`` of
    one true world (a ``World``, or a ``Mechanism`` with ``noise``/``controller``);
    configurations zero-padded to C = max(2, n_config) dims. ``bias`` None uses the
    world's own; a (traced) value overrides it. Same draws as ``World.step``."""
    w = as_world(world, noise, controller)
    kind, theta, c = w.mechanism.kind, w.mechanism.theta_array, w.mechanism.kind.n_config
    s_trans = w.noise.sigma_trans
    width = _config_width([w])

    def f(key, xpad, target, bias=None):
        b = w.bias if bias is None else bias
        x_next, obs = world_transition(
            kind, w.controller, key, theta, xpad[:c], target, s_trans, w.observation, b
        )
        return jnp.pad(x_next, (0, width - c)), obs, kind.handle(theta, x_next)

    return f


def _traced_sigma(observation) -> bool:
    """Whether a world's observation model is an isotropic :class:`Gaussian`, whose σ the
    grouped simulator reads from a per-world array (any other model is static)."""
    return isinstance(observation, Gaussian) and observation.isotropic


class _WorldGroup(NamedTuple):
    """Worlds that share one traced simulator.

    Attributes:
        kind, controller: the mechanism type and the controller (static).
        observation: the observation model; for an isotropic Gaussian a template whose σ
            is replaced by the world's (traced), else the group's model itself.
        traced_sigma: whether σ_obs is traced (an isotropic Gaussian).
        thetas: (n_members, n_params) the members' θ, in world order.
    """

    kind: object
    controller: Controller
    observation: object
    traced_sigma: bool
    thetas: jax.Array


def group_worlds(worlds: Sequence[World]) -> tuple[tuple[_WorldGroup, ...], list, list]:
    """Group ``worlds`` by everything static about them: ``(groups, group_of, slot_of)``.

    Worlds share a group when their mechanism type, controller and observation structure
    (an isotropic Gaussian of any σ; else the model itself) are equal; groups are in the
    order of their first world. ``group_of[i]`` is world ``i``'s group and ``slot_of[i]``
    its row in that group's ``thetas``.
    """
    keys: dict = {}
    members: list[list[World]] = []
    group_of, slot_of = [], []
    for w in worlds:
        obs = w.observation
        key = (w.mechanism.kind, w.controller, "isotropic-gaussian" if _traced_sigma(obs) else obs)
        if key not in keys:
            keys[key] = len(members)
            members.append([])
        g = keys[key]
        group_of.append(g)
        slot_of.append(len(members[g]))
        members[g].append(w)
    groups = tuple(
        _WorldGroup(
            ws[0].mechanism.kind,
            ws[0].controller,
            ws[0].observation,
            _traced_sigma(ws[0].observation),
            jnp.stack([w.mechanism.theta_array for w in ws]),
        )
        for ws in members
    )
    return groups, group_of, slot_of


def _shared(values: list):
    """The one value all of ``values`` equal, or ``None`` when they differ."""
    return values[0] if all(v == values[0] for v in values) else None


def _group_step_fn(
    group: _WorldGroup, members: Sequence[World], slot, per_world, width: int = 2
) -> Callable:
    """``(key, x_pad (C,), target (D,), world_index, bias, s_trans, s_obs)
    -> (x_pad', obs (D,), handle (D,))`` of one group (``members`` its worlds in order;
    ``per_world`` the (M,) arrays of every world's bias, σ_trans and σ_obs; ``width`` C
    the padded configuration's size).

    θ is the group's row ``slot[world_index]``, or the one member's θ as a constant; bias,
    σ_trans and σ_obs (used only for an isotropic Gaussian) are the given traced overrides,
    else the members' shared value as a constant, else the world's entry of ``per_world``.
    So a group of one world without overrides is exactly that world's simulator. Same
    draws as ``World.step``."""
    kind, c = group.kind, group.kind.n_config
    treedef = jax.tree_util.tree_structure(group.observation) if group.traced_sigma else None
    biases, s_trans_all, s_obs_all = per_world
    own_bias = _shared([w.bias for w in members])
    own_trans = _shared([w.noise.sigma_trans for w in members])
    own_obs = _shared([w.observation for w in members])

    def f(key, xpad, target, world_index, bias, s_trans, s_obs):
        if len(members) == 1:
            theta = members[0].mechanism.theta_array
        else:
            theta = group.thetas[slot[world_index]]
        if bias is None:
            bias = biases[world_index] if own_bias is None else own_bias
        if s_trans is None:
            s_trans = s_trans_all[world_index] if own_trans is None else own_trans
        if not group.traced_sigma or (s_obs is None and own_obs is not None):
            observation = group.observation if own_obs is None else own_obs
        else:
            s_obs = s_obs_all[world_index] if s_obs is None else s_obs
            observation = jax.tree_util.tree_unflatten(treedef, [s_obs])
        x_next, obs = world_transition(
            kind, group.controller, key, theta, xpad[:c], target, s_trans, observation, bias
        )
        return jnp.pad(x_next, (0, width - c)), obs, kind.handle(theta, x_next)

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
    * ``step(key, carry, world_index, strategy_index=0, bias=None, filter_key=None, *,
      world_sigma_trans=None, world_sigma_obs=None) -> (carry', LoopStep)``.

    ``bias``, ``world_sigma_trans`` [m] and ``world_sigma_obs`` [m], when given (traced
    scalars; ``vmap`` over them), override the world's own bias, σ_trans and σ_obs;
    ``world_sigma_obs`` needs every world's observation model to be an isotropic
    ``Gaussian`` (``ValueError`` otherwise).

    Args:
        filt: a ``BeliefFilter``.
        worlds: candidate true worlds (``World`` or ``Mechanism``); ``world_index`` picks one.
            Worlds sharing type, controller and observation structure share one simulator
            (:func:`group_worlds`).
        strategy: a strategy name, or a tuple of names selected by ``strategy_index``
            (a ``lax.switch``; one compile serves all).
        action_set: absolute or relative actions (planar, or ``"-3d"`` for a 3-D filter).
        k / over: see :func:`mechppl.actions.select_action`.
        world_noise / controller: for worlds given as a ``Mechanism``.

    Raises:
        ValueError: no strategy or world, an unknown strategy, or worlds or an action set
        of another dimension than the filter (:func:`check_dimensions`).
    """
    strategies = (strategy,) if isinstance(strategy, str) else tuple(strategy)
    if not strategies:
        raise ValueError("no strategy given")
    for name in strategies:
        check_strategy(name)
    worlds = tuple(as_world(w, world_noise, controller) for w in worlds)
    if not worlds:
        raise ValueError("no true mechanisms given")
    dim = check_dimensions(filt, worlds, action_set)
    width = _config_width(worlds)
    groups, group_of, slot_of = group_worlds(worlds)
    dt = jnp.result_type(float)
    group_index = jnp.asarray(group_of, dtype=jnp.int32)
    slot = jnp.asarray(slot_of, dtype=jnp.int32)
    biases = jnp.asarray([w.bias for w in worlds], dtype=dt)
    s_trans_all = jnp.asarray([w.noise.sigma_trans for w in worlds], dtype=dt)
    s_obs_all = jnp.asarray(
        [w.observation.sigma if _traced_sigma(w.observation) else 0.0 for w in worlds], dtype=dt
    )
    all_gaussian = all(g.traced_sigma for g in groups)
    per_world = (biases, s_trans_all, s_obs_all)
    fns = [
        _group_step_fn(
            g,
            [w for w, gi in zip(worlds, group_of, strict=True) if gi == n],
            slot,
            per_world,
            width,
        )
        for n, g in enumerate(groups)
    ]
    x0 = jnp.stack([jnp.pad(w.start(), (0, width - w.mechanism.kind.n_config)) for w in worlds])
    selectors = [
        (lambda ka, st, tg, va, name=name: select_action(filt, ka, st, tg, va, name, k, over))
        for name in strategies
    ]

    def init(key, world_index) -> LoopCarry:
        return LoopCarry(filt.init(key), x0[world_index], jnp.zeros((dim,)))

    def step(
        key,
        carry: LoopCarry,
        world_index,
        strategy_index=0,
        bias=None,
        filter_key=None,
        *,
        world_sigma_trans=None,
        world_sigma_obs=None,
    ):
        if world_sigma_obs is not None and not all_gaussian:
            others = sorted({repr(g.observation) for g in groups if not g.traced_sigma})
            raise ValueError(
                "world_sigma_obs overrides the sigma of an isotropic Gaussian world; some "
                f"true world here has another observation model ({', '.join(others)})"
            )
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
        ops = (kw, x, target, world_index, bias, world_sigma_trans, world_sigma_obs)
        if len(fns) == 1:
            x2, obs, h = fns[0](*ops)
        else:
            x2, obs, h = jax.lax.switch(group_index[world_index], fns, *ops)
        st2 = filt.update(kf, st, target, obs)
        rec = LoopStep(a, target, valid, obs, h, x2, filt.posterior(st2), filt.log_evidence(st2))
        return LoopCarry(st2, x2, obs[:dim]), rec  # the position (a pose's first D)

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
    """Build ``run(key, world_index, *, bias=None, filter_key=None, world_sigma_trans=None,
    world_sigma_obs=None) -> LoopRecord`` (pure; jit/vmap it).

    With several strategies (a tuple of names) it builds
    ``run(key, world_index, strategy_index, *, ...)`` (the same keywords) instead: the
    selection is a ``lax.switch`` over the strategies, so one compile serves all of them
    (vmap with ``in_axes=(0, 0, None)`` keeps the switch a real branch); the rest of the
    loop — the filter update and the true worlds, most of the compile — is traced once,
    the worlds one simulator per group of worlds with equal static structure
    (:func:`group_worlds`).

    Args:
        filt: a ``BeliefFilter``.
        worlds: candidate true worlds (``World`` or ``Mechanism``); ``world_index`` picks one.
        strategy / k / over: see :func:`mechppl.actions.select_action`.
        action_set: absolute or relative actions.
        steps: actions per run T.
        world_noise / controller: for worlds given as a ``Mechanism``.

    ``run``'s keyword arguments: ``bias`` a world bias in [0, 1] overriding the worlds'
    own (traced: vmap over it); ``filter_key`` a separate key for the filter's prior and
    its per-step keys (replicate filters on one world and one action sequence);
    ``world_sigma_trans`` / ``world_sigma_obs`` the world's σ_trans / σ_obs [m] overriding
    the worlds' own (traced: a sweep over them is a vmap; σ_obs only for isotropic
    Gaussian worlds). Given the worlds' own values, each gives the same bits as leaving it
    out.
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

    def run(
        key,
        world_index,
        strategy_index=0,
        *,
        bias=None,
        filter_key=None,
        world_sigma_trans=None,
        world_sigma_obs=None,
    ):
        carry0 = init(key if filter_key is None else filter_key, world_index)
        keys = jax.random.split(key, steps)
        fkeys = None if filter_key is None else jax.random.split(filter_key, steps)

        def body(carry, inp):
            kt, kf = inp if fkeys is not None else (inp, None)
            return step(
                kt,
                carry,
                world_index,
                strategy_index,
                bias,
                kf,
                world_sigma_trans=world_sigma_trans,
                world_sigma_obs=world_sigma_obs,
            )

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

        def run_one(
            key,
            world_index,
            *,
            bias=None,
            filter_key=None,
            world_sigma_trans=None,
            world_sigma_obs=None,
        ):
            return run(
                key,
                world_index,
                bias=bias,
                filter_key=filter_key,
                world_sigma_trans=world_sigma_trans,
                world_sigma_obs=world_sigma_obs,
            )

        return run_one
    return run
