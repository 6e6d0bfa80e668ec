"""Read-outs of the particle bank's state (:class:`~mechppl.inference.smc.ParticleBank`).

What action selection and the user read from a :class:`~mechppl.inference.bank_core.BankState`:
one sampled observation (:func:`_sample_observation`), the one-step predictive
(:func:`_predictive_impl`), each type's noise-free nominal observation
(:func:`_nominal_observations`) — jitted with the bank as a static argument — and the
estimates: each type's highest-weight particle (:func:`map_particles`, traceable), the
bank-wide MAP particle (:func:`map_particle`), the replicates' pooled particles and MAP
(:func:`pooled_particles`) and :func:`posterior_mean` (NumPy, concrete states).

Shapes: H types, A actions; targets (A, D), observations and handles (D,) [m], D the
types' ``dim`` (2 planar, 3 spatial).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.bank_core import BankState, _posterior_from_log_z
from mechppl.inference.bank_pose import has_orientation, pose_model
from mechppl.inference.base import Predictive
from mechppl.inference.resampling import get_resampler
from mechppl.models.base import Mechanism, MechanismType
from mechppl.models.noise import perturb
from mechppl.models.registry import get_type
from mechppl.models.simulate import step_all

if TYPE_CHECKING:
    from mechppl.inference.smc import ParticleBank


def _param_periods(kind: MechanismType, prior):
    """Per parameter its period (None: linear): the type's own
    (:func:`mechppl.inference.circular.param_periods`), whatever the prior."""
    from mechppl.inference.circular import param_periods

    return list(param_periods(kind, prior))


def _pick(key, log_w):
    return jax.random.categorical(key, log_w)


def _sample_observation(bank: ParticleBank, key, state: BankState, target):
    keys = jax.random.split(key, 2 * bank.n_types + 2)
    cands, rots = [], []
    for h, (kind, tp) in enumerate(zip(bank.types, state.types, strict=True)):
        i = _pick(keys[2 * h], jnp.where(jnp.isfinite(tp.log_w), tp.log_w, -jnp.inf))
        th, xx = tp.theta[i], tp.x[i]
        if kind.n_config:
            nom = kind.step(th, xx, target, bank.controller)
            xx = perturb(kind, keys[2 * h + 1], th, nom, bank.noise.sigma_trans)
        cands.append(kind.handle(th, xx).astype(tp.log_w.dtype))
        if has_orientation(bank):
            rots.append(kind.orientation(th, xx).astype(tp.log_w.dtype))
    cands = jnp.stack(cands)
    post = _posterior_from_log_z(bank.log_type_prior(), jnp.stack([tp.log_z for tp in state.types]))
    m = jax.random.categorical(keys[-2], jnp.log(post))
    if has_orientation(bank) or getattr(bank, "force", None) is not None:
        # (D [+ 4] [+ D],): the position, the grasp's quaternion, the gripper's force
        rot = jnp.stack(rots)[m] if rots else None
        return pose_model(bank).sample(keys[-1], cands[m], rot, target=target)
    return bank.observation.sample(keys[-1], cands[m])


_sample_observation = jax.jit(_sample_observation, static_argnums=0)


def _predictive_impl(bank: ParticleBank, key, state: BankState, targets) -> Predictive:
    a = targets.shape[0]
    m = min(bank.n_predictive, bank.n_particles)
    post = _posterior_from_log_z(bank.log_type_prior(), jnp.stack([tp.log_z for tp in state.types]))
    keys = jax.random.split(key, 2 * bank.n_types)
    resampler = get_resampler("systematic")
    hs, lws, hyp, rots = [], [], [], []
    for h, (kind, tp) in enumerate(zip(bank.types, state.types, strict=True)):
        dt = tp.log_w.dtype
        anc = resampler(keys[2 * h], jnp.exp(tp.log_w), m)
        th = jnp.tile(tp.theta[anc], (a, 1))
        x = jnp.tile(tp.x[anc], (a, 1))
        tg = jnp.repeat(targets, m, axis=0)
        if kind.n_config:
            nom = step_all(kind, bank.controller, th, x, tg)
            ks = jax.random.split(keys[2 * h + 1], a * m)
            x = jax.vmap(lambda k, t_, xx, kd=kind: perturb(kd, k, t_, xx, bank.noise.sigma_trans))(
                ks, th, nom
            )
        hnd = jax.vmap(kind.handle)(th, x.astype(dt)).reshape(a, m, kind.dim).astype(dt)
        hs.append(hnd)
        if has_orientation(bank):  # the grasp's rotation at each moved point (A, M, 3, 3)
            rots.append(jax.vmap(kind.orientation)(th, x.astype(dt)).reshape(a, m, 3, 3).astype(dt))
        lw = jnp.log(post[h]).astype(dt) - math.log(m)
        lws.append(jnp.full((a, m), lw, dt))
        hyp.append(jnp.full((m,), h, jnp.int32))
    return Predictive(
        jnp.concatenate(hs, axis=1),
        jnp.concatenate(lws, axis=1),
        jnp.concatenate(hyp),
        jnp.concatenate(rots, axis=1) if rots else None,
    )


_predictive = jax.jit(_predictive_impl, static_argnums=0)


def _nominal_observations(bank: ParticleBank, state: BankState, target):
    out = []
    for kind, tp in zip(bank.types, state.types, strict=True):
        i = jnp.argmax(tp.log_w)
        th, xx = tp.theta[i], tp.x[i]
        out.append(
            kind.handle(th, kind.step(th, xx, target, bank.controller)).astype(tp.log_w.dtype)
        )
    return jnp.stack(out)


_nominal_observations = jax.jit(_nominal_observations, static_argnums=0)


def map_particles(bank: ParticleBank, state: BankState):
    """Per type h its highest-weight particle (jnp; traceable, e.g. inside a closed loop).

    Returns:
        ``(index (H,), theta (H, P_max), log_w (H,))``: the particle's index, its θ
        zero-padded to the most parameters of any type, and its normalised log weight.
    """
    p_max = max(1, max(k.n_params for k in bank.types))
    idx = [jnp.argmax(tp.log_w) for tp in state.types]
    theta = [
        jnp.pad(tp.theta[i], (0, p_max - tp.theta.shape[-1]))
        for tp, i in zip(state.types, idx, strict=True)
    ]
    log_w = [tp.log_w[i] for tp, i in zip(state.types, idx, strict=True)]
    return jnp.stack(idx), jnp.stack(theta), jnp.stack(log_w)


def map_particle(bank: ParticleBank, state: BankState):
    """:meth:`ParticleBank.map_particle <mechppl.inference.smc.ParticleBank.map_particle>`:
    (Mechanism, x (n_config,), bank-wide weight) of the particle with the largest p(m|o) W_i."""
    post = np.asarray(bank.posterior(state))
    idx, _, log_w = map_particles(bank, state)
    w = np.nan_to_num(post * np.exp(np.asarray(log_w, dtype=float)), nan=-1.0)
    h = int(np.argmax(w))  # the first of equals
    tp, i = state.types[h], int(idx[h])
    mech = Mechanism(
        bank.types[h],
        tuple(np.asarray(tp.theta[i], dtype=float)),
        label=f"MAP particle ({bank.types[h].name})",
    )
    return mech, np.asarray(tp.x[i]), float(w[h])


def take_replicate(state, i: int):
    """Replicate ``i`` of a batched state (any pytree of arrays with a leading axis R):
    each leaf's row ``i``, copied through the host, so reading a replicate out runs no
    program (indexing a JAX array, or ``jnp.asarray`` of a NumPy scalar, compiles one per
    leaf shape and dtype); the leaves are JAX arrays of the same dtype and values."""
    host = jax.device_get(state)
    return jax.tree_util.tree_map(lambda a: jax.device_put(a[i]), host)


def replicate_states(state) -> list[BankState]:
    """A list of single (unbatched) states from a state, a list of states, or a batched
    replicate state (leading axis R, as :meth:`ParticleBank.run_replicates` returns)."""
    if isinstance(state, BankState):
        if np.ndim(state.t) == 0:
            return [state]
        host = jax.device_get(state)
        return [take_replicate(host, i) for i in range(int(np.shape(state.t)[0]))]
    states = list(state)
    if not states or not all(isinstance(s, BankState) and np.ndim(s.t) == 0 for s in states):
        raise ValueError(
            "state must be a BankState, a batched replicate BankState, or a "
            "non-empty list of single BankStates"
        )
    return states


def pooled_particles(bank: ParticleBank, state, h: int):
    """Type ``h``'s particles of every replicate, pooled: ``(theta (R·n, P), weights (R·n,),
    i_map)``, ``i_map`` the MAP particle's index (the largest pooled weight; the first of
    equals). ``state``: as :func:`replicate_states` takes.

    Replicate r is weighted by Ẑ_r / Σ Ẑ and within it the particles by their W: the
    standard combination of independent SMC runs (its evidence is the log-mean-exp of
    :func:`mechppl.inference.pooling.pooled_log_evidence`). A replicate whose type is dead
    gets weight 0; if every one is, the replicates count equally.
    """
    states = replicate_states(state)
    lz = np.array([float(s.types[h].log_z) for s in states])
    if np.any(np.isfinite(lz)):
        lr = np.where(np.isfinite(lz), lz - np.max(lz[np.isfinite(lz)]), -np.inf)
        wr = np.exp(lr) / np.sum(np.exp(lr))
    else:
        wr = np.full(len(states), 1.0 / len(states))
    out = []
    for s, w_r in zip(states, wr, strict=True):
        lw = np.asarray(s.types[h].log_w, dtype=float)
        w = np.exp(lw - np.max(lw)) if np.any(np.isfinite(lw)) else np.ones_like(lw)
        out.append(w_r * w / w.sum())
    w = np.concatenate(out)
    th = np.concatenate([np.asarray(s.types[h].theta, dtype=float) for s in states])
    return th, w, int(np.argmax(w))


def _type_index(bank: ParticleBank, state: BankState, type_name: str | None) -> int:
    if type_name is None:
        return int(np.argmax(np.asarray(bank.posterior(state))))
    names = bank.hypothesis_names
    kname = get_type(type_name).name
    if kname not in names:
        raise ValueError(f"type {type_name!r} is not in this bank ({', '.join(names)})")
    return names.index(kname)


def _type_weights(state: BankState, h: int):
    tp = state.types[h]
    w = np.exp(np.asarray(tp.log_w, dtype=float))
    w = w / w.sum() if w.sum() > 0 else np.full_like(w, 1.0 / w.size)
    return np.asarray(tp.theta, dtype=float), w


def posterior_mean(bank: ParticleBank, state: BankState, type_name: str | None = None) -> Mechanism:
    """:meth:`ParticleBank.posterior_mean <mechppl.inference.smc.ParticleBank.posterior_mean>`:
    the weighted mean of θ within a type (default: the MAP type), circular parameters on
    their circle, in the branch of the type's MAP particle; a direction on S²
    (``kind.axis_params``) is the axial mean (:func:`~mechppl.inference.circular.fold_axes`:
    the chart is not averaged), the other parameters those of the folded particles."""
    from mechppl.inference.circular import angles_from_unit, circular_mean, fold_axes

    h = _type_index(bank, state, type_name)
    kind = bank.types[h]
    th, w = _type_weights(state, h)
    axis = None
    if kind.axis_params is not None and kind.n_params:
        th, axis = fold_axes(kind, th, w)
    periods = _param_periods(kind, bank.prior_of(h))
    i_map = int(np.argmax(w))
    mean = np.empty(kind.n_params)
    for j in range(kind.n_params):
        if periods[j] is None:
            mean[j] = np.sum(w * th[:, j])
        else:
            mean[j] = circular_mean(th[:, j], w, periods[j], th[i_map, j])
    if axis is not None:
        mean[list(kind.axis_params)] = angles_from_unit(axis.axis)
    return Mechanism(kind, tuple(mean), label=f"posterior mean ({kind.name})")


def axis_summary(bank: ParticleBank, state: BankState, type_name: str | None = None):
    """:meth:`ParticleBank.axis_summary <mechppl.inference.smc.ParticleBank.axis_summary>`:
    the :class:`~mechppl.inference.circular.AxisSummary` of a type's direction on S²."""
    from mechppl.inference.circular import fold_axes

    h = _type_index(bank, state, type_name)
    kind = bank.types[h]
    if kind.axis_params is None:
        raise ValueError(f"{kind.name!r} has no direction on the sphere (axis_params is None)")
    th, w = _type_weights(state, h)
    return fold_axes(kind, th, w)[1]
