"""Noise learned from the data: a filter whose noise level is one more unknown.

Measured in the studies: ``docs/grid.md``, "Noise learned from the data".

The thesis fixes the filter's noise (σ_obs = 0.10 m, σ_trans = 0.01 m in ch. 3) while the
world's observation noise is 0.01 m (§3.2.5): the posterior is then exact for the wrong
model, and under-confident. Here the noise level is put in the hypothesis space: K
component filters, identical but for their noise (a grid of σ values with prior weights
π_k), each run on the same data, and the noise *marginalised exactly*:

    p(o_1:t | h)      = Σ_k π_k p(o_1:t | h, σ_k)            (the evidence averages over σ)
    P(h | o_1:t)      ∝ P(h) p(o_1:t | h)
    P(σ_k | o_1:t)    ∝ π_k Σ_h P(h) p(o_1:t | h, σ_k)

so the evidence of each hypothesis is its own average over noise levels (a door's data may
favour another σ than a latch's). Any :class:`~mechppl.inference.base.BeliefFilter`
serves as the components — grid filters (thesis ch. 3) or particle banks (ch. 5) — as long
as they share their hypotheses and their prior over them. The result is itself a
``BeliefFilter`` (hashable, pure methods), so :func:`~mechppl.inference.run_filter`, the
strategies and the closed loop take it unchanged.

Build one over σ_obs with :func:`learned_noise` (e.g.
``learned_noise(lambda n: GridFilter(TABLE_3_3, noise=n), sigma_obs=(0.01, ..., 0.15))``).

**One traced step, not K.** When the components are grid filters equal but for their
isotropic Gaussian σ_obs (checked once, at construction: ``NoiseMarginal.batched``), the
hot methods (``init``, ``update``, ``sample_observation``, ``nominal_observations``) run
as *one* computation ``jax.vmap``-ped over the K noise levels: component 0's un-jitted
step (:func:`~mechppl.inference.grid_core._update_impl`, …) on a copy of it whose
observation model is a :class:`~mechppl.models.observation_traced.TracedGaussian` carrying the
k-th σ's constants, over the K component states stacked. The state stays the K-tuple
(stacked on entry, unstacked on return), and each constant is the one the static model
folds (:func:`~mechppl.models.observation_traced.sigma_constants`); the result agrees with the
loop's to float32 rounding, not bit for bit: XLA fuses and vectorises the batched step
otherwise than K separate ones (even the σ-free prediction differs in the last ulp; a
``lax.map`` over σ differs more), measured in ``tests/inference/test_noise_marginal.py``.
Other components (particle banks, disc models, differing cells) keep the loop over
components.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.base import warn_if_newly_unexplained
from mechppl.inference.grid import GridFilter
from mechppl.inference.grid_checks import _check_point
from mechppl.inference.grid_core import _update_impl as _grid_update_impl
from mechppl.models.noise import DEFAULT_SIGMA_OBS, Noise
from mechppl.models.observation import Gaussian
from mechppl.models.observation_traced import TracedGaussian, sigma_constants


class NoiseMarginalState(NamedTuple):
    """The K component states (a tuple, one per noise level)."""

    components: tuple

    @property
    def t(self):
        return self.components[0].t

    @property
    def n_unexplained(self):
        """Observations no (hypothesis, noise level) explains: the fewest of any component
        (a component with a wider noise explains at least as much)."""
        ns = [getattr(c, "n_unexplained", None) for c in self.components]
        if any(n is None for n in ns):
            return None
        return jnp.min(jnp.stack(ns), axis=0)


@dataclass(frozen=True, eq=True)
class NoiseMarginal:
    """Exact marginal over K noise levels of K otherwise identical filters.

    Args:
        components: K filters with the same ``hypothesis_names`` and prior over them.
        log_weights: (K,) log prior weights of the noise levels (normalised here).
        labels: K labels, e.g. ``"sigma_obs=0.01"``.
    """

    components: tuple
    log_weights: tuple
    labels: tuple
    _log_prior_h: tuple = field(default=(), repr=False)
    #: (K, 4) σ constants of the components when they batch (:attr:`batched`), else ()
    _sigma_consts: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self):
        comps = tuple(self.components)
        if len(comps) < 1:
            raise ValueError("a noise marginal needs at least one component filter")
        names = comps[0].hypothesis_names
        for c in comps[1:]:
            if c.hypothesis_names != names:
                raise ValueError("every component must have the same hypotheses, in order")
        lw = np.asarray(self.log_weights, dtype=float)
        if lw.shape != (len(comps),) or not np.all(np.isfinite(lw)):
            raise ValueError(f"log_weights must be {len(comps)} finite numbers; got {lw}")
        lw = lw - np.logaddexp.reduce(lw)
        if len(self.labels) != len(comps):
            raise ValueError(f"need {len(comps)} labels; got {len(self.labels)}")
        priors = [np.asarray(c.posterior(c.init(jax.random.key(0))), float) for c in comps]
        for p in priors[1:]:
            if not np.allclose(p, priors[0], rtol=1e-5, atol=1e-7):
                raise ValueError("every component must have the same prior over hypotheses")
        object.__setattr__(self, "components", comps)
        object.__setattr__(self, "log_weights", tuple(float(v) for v in lw))
        object.__setattr__(self, "labels", tuple(str(s) for s in self.labels))
        with np.errstate(divide="ignore"):
            object.__setattr__(self, "_log_prior_h", tuple(float(v) for v in np.log(priors[0])))
        consts = _batchable_sigmas(comps)
        object.__setattr__(self, "_sigma_consts", () if consts is None else consts)

    # ------------------------------------------------------------------ description
    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        return self.components[0].hypothesis_names

    @property
    def hypothesis_types(self) -> tuple[str, ...]:
        return self.components[0].hypothesis_types

    @property
    def dtype(self):
        return getattr(self.components[0], "dtype", None)

    @property
    def n_components(self) -> int:
        return len(self.components)

    def __repr__(self):
        return (
            f"NoiseMarginal({len(self.hypothesis_names)} hypotheses x {self.n_components} "
            f"noise levels: {', '.join(self.labels)})"
        )

    # ------------------------------------------------------------------ filter
    @property
    def batched(self) -> bool:
        """Whether the hot methods run as one ``vmap`` over the K noise levels: K ≥ 2 grid
        filters equal but for their isotropic Gaussian σ_obs (else a loop over the
        components)."""
        return bool(self._sigma_consts)

    def init(self, key) -> NoiseMarginalState:
        keys = jax.random.split(key if key is not None else jax.random.key(0), self.n_components)
        if self.batched:
            return NoiseMarginalState(_JITTED["init"](self, keys))
        return NoiseMarginalState(
            tuple(c.init(k) for c, k in zip(self.components, keys, strict=True))
        )

    def update(self, key, state: NoiseMarginalState, target, obs) -> NoiseMarginalState:
        """Every component updates on the same (target, obs)."""
        keys = jax.random.split(key if key is not None else jax.random.key(0), self.n_components)
        if self.batched:
            target, obs = _check_point(target, "target"), _check_point(obs, "observation")
            new = _JITTED["update"](self, keys, state.components, target, obs)
            for c, s0, s1 in zip(self.components, state.components, new, strict=True):
                warn_if_newly_unexplained(c, s0, s1, obs, stacklevel=2)
            return NoiseMarginalState(new)
        return NoiseMarginalState(
            tuple(
                c.update(k, s, target, obs)
                for c, k, s in zip(self.components, keys, state.components, strict=True)
            )
        )

    # ------------------------------------------------------------------ one vmap over σ
    def _unstack(self, stacked) -> tuple:
        return tuple(
            jax.tree_util.tree_map(lambda x, k=k: x[k], stacked) for k in range(self.n_components)
        )

    def _over_sigma(self, fn, *batched):
        """``vmap`` of ``fn(component_k, *batched_k)`` over the K noise levels, where
        component_k is component 0 carrying the k-th σ (a :class:`TracedGaussian`)."""
        c0 = self.components[0]
        consts = jnp.asarray(np.asarray(self._sigma_consts), jnp.result_type(float))

        def one(ck, *args):
            return fn(_with_observation(c0, TracedGaussian(*ck)), *args)

        return jax.vmap(one)(consts, *batched)

    def _init_batched(self, keys):
        return self._over_sigma(lambda c, k: c.init(k), keys)

    def _update_batched(self, keys, states, target, obs):
        return self._over_sigma(
            lambda c, k, s: _grid_update_impl(c, k, s, target, obs), keys, _stack(states)
        )

    def _sample_batched(self, keys, states, target):
        return self._over_sigma(
            lambda c, k, s: c._sample_observation(k, s, target), keys, _stack(states)
        )

    def _nominal_batched(self, states, target):
        return self._over_sigma(lambda c, s: c._nominal_observations(s, target), _stack(states))

    def component_log_evidence(self, state: NoiseMarginalState) -> jax.Array:
        """(K, H) log p(o_1:t | h, σ_k)."""
        return jnp.stack(
            [c.log_evidence(s) for c, s in zip(self.components, state.components, strict=True)]
        )

    def log_evidence(self, state: NoiseMarginalState) -> jax.Array:
        """(H,) log Σ_k π_k p(o_1:t | h, σ_k)."""
        lw = jnp.asarray(self.log_weights)[:, None]
        return jax.scipy.special.logsumexp(lw + self.component_log_evidence(state), axis=0)

    def posterior(self, state: NoiseMarginalState) -> jax.Array:
        """(H,) P(h | o_1:t), the noise marginalised."""
        return jax.nn.softmax(jnp.asarray(self._log_prior_h) + self.log_evidence(state))

    def noise_posterior(self, state: NoiseMarginalState) -> jax.Array:
        """(K,) P(σ_k | o_1:t), the hypotheses marginalised."""
        joint = (
            jnp.asarray(self.log_weights)[:, None]
            + jnp.asarray(self._log_prior_h)[None]
            + self.component_log_evidence(state)
        )
        return jax.nn.softmax(jax.scipy.special.logsumexp(joint, axis=1))

    def _map_component(self, state):
        return jnp.argmax(self.noise_posterior(state))

    def sample_observation(self, key, state: NoiseMarginalState, target) -> jax.Array:
        """σ_k ~ P(σ | o), then a draw (2,) from that component's predictive.

        Every component draws and the chosen one is indexed — not a ``lax.switch``, whose
        batched index (under the entropy strategy's ``vmap`` over samples) would batch
        every operand, the whole state, and multiply the work by the number of samples.
        """
        k1, k2 = jax.random.split(key)
        k = jax.random.categorical(k1, jnp.log(self.noise_posterior(state)))
        keys = jax.random.split(k2, self.n_components)
        if self.batched:
            target = _check_point(target, "target")
            return _JITTED["sample"](self, keys, state.components, target)[k]
        draws = jnp.stack(
            [
                c.sample_observation(kk, s, target)
                for c, kk, s in zip(self.components, keys, state.components, strict=True)
            ]
        )
        return draws[k]

    def nominal_observations(self, state: NoiseMarginalState, target) -> jax.Array:
        """(H, 2) nominal handles of the most probable noise level's component."""
        if self.batched:
            target = _check_point(target, "target")
            noms = _JITTED["nominal"](self, state.components, target)
            return noms[self._map_component(state)]
        noms = jnp.stack(
            [
                c.nominal_observations(s, target)
                for c, s in zip(self.components, state.components, strict=True)
            ]
        )
        return noms[self._map_component(state)]

    # ------------------------------------------------------------------ unexplained data
    def _widest(self) -> int:
        return int(np.argmax([_sigma_of(c) for c in self.components]))

    def explains_data(self, state: NoiseMarginalState) -> bool:
        return bool(np.all(np.asarray(state.n_unexplained) == 0))

    def diagnosis(self, state: NoiseMarginalState) -> str:
        i = self._widest()
        return self.components[i].diagnosis(state.components[i])

    def warn_if_unexplained(self, state: NoiseMarginalState, *, stacklevel: int = 2) -> bool:
        i = self._widest()
        return self.components[i].warn_if_unexplained(
            state.components[i], stacklevel=stacklevel + 1
        )


def _stack(states: tuple):
    """K states (one pytree structure) as one with a leading K axis."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *states)


def _sans_sigma(filt) -> tuple:
    """A grid filter's content key without its σ_obs: what must be equal for components
    to run as one ``vmap`` over σ (cells, θ, prior, σ_trans, controller, transition)."""
    groups, prior, noise, _, controller, transition = filt._key
    return (groups, prior, noise[0], controller, transition)  # noise: (σ_trans, σ_obs)


def _batchable_sigmas(comps: tuple):
    """``sigma_constants`` (K, 4) of K ≥ 2 grid filters equal but for an isotropic
    Gaussian σ_obs, else ``None`` (the loop over components)."""
    if len(comps) < 2 or any(type(c) is not GridFilter for c in comps):
        return None
    obs = [c.observation for c in comps]
    if any(type(o) is not Gaussian or not o.isotropic for o in obs):
        return None
    key = _sans_sigma(comps[0])
    if any(_sans_sigma(c) != key for c in comps[1:]):
        return None
    return tuple(sigma_constants(o) for o in obs)


def _with_observation(filt, observation):
    """A shallow copy of grid filter ``filt`` whose observation model (and the
    unexplained floor precomputed from it) is ``observation`` — for use inside a trace
    only (its hash and equality are still ``filt``'s)."""
    out = copy.copy(filt)
    out.observation = observation
    out._floor = observation.unexplained_floor()
    return out


#: The batched methods under ``jax.jit`` with the noise marginal static (hashable by its
#: components): one compile per marginal, shared by equal marginals; ``init`` and
#: ``update`` return the K-tuple of component states (unstacked inside the program, not
#: by K × leaves eager slices per call).
_JITTED = {
    "init": jax.jit(lambda m, keys: m._unstack(m._init_batched(keys)), static_argnums=0),
    "update": jax.jit(lambda m, *a: m._unstack(m._update_batched(*a)), static_argnums=0),
    "sample": jax.jit(lambda m, *a: m._sample_batched(*a), static_argnums=0),
    "nominal": jax.jit(lambda m, *a: m._nominal_batched(*a), static_argnums=0),
}


def _sigma_of(filt) -> float:
    obs = getattr(filt, "observation", None)
    for attr in ("sigma", "radius"):
        try:
            return float(getattr(obs, attr))
        except (AttributeError, TypeError, ValueError):
            pass
    return float(filt.noise.sigma_obs)


def learned_noise(
    make_filter: Callable[[Noise], object],
    sigma_obs: Sequence[float] = DEFAULT_SIGMA_OBS,
    sigma_trans: Sequence[float] | float = 0.01,
    *,
    log_weights: Sequence[float] | None = None,
) -> NoiseMarginal:
    """A :class:`NoiseMarginal` over a grid of σ_obs (and optionally σ_trans) values.

    Args:
        make_filter: ``Noise -> filter``, e.g. ``lambda n: GridFilter(TABLE_3_3, noise=n)``.
        sigma_obs: observation-noise levels [m] (default: :data:`DEFAULT_SIGMA_OBS`).
        sigma_trans: one transition-noise level [m] or several (the grid is their product).
        log_weights: log prior weights, one per (σ_trans, σ_obs) pair in row-major order
            (default uniform: a log-uniform prior on a log-spaced grid).
    """
    so = [float(v) for v in np.atleast_1d(np.asarray(sigma_obs, float))]
    st = [float(v) for v in np.atleast_1d(np.asarray(sigma_trans, float))]
    for name, vals in (("sigma_obs", so), ("sigma_trans", st)):
        if not vals or not all(math.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"{name} values must be positive and finite; got {vals}")
        if len(set(vals)) != len(vals):
            raise ValueError(f"{name} values must be distinct; got {vals}")
    pairs = [(a, b) for a in st for b in so]
    comps = tuple(make_filter(Noise(a, b)) for a, b in pairs)
    labels = tuple(
        f"sigma_obs={b:g}" if len(st) == 1 else f"sigma_trans={a:g},sigma_obs={b:g}"
        for a, b in pairs
    )
    lw = np.zeros(len(pairs)) if log_weights is None else np.asarray(log_weights, float)
    return NoiseMarginal(comps, tuple(lw), labels)


__all__ = ["DEFAULT_SIGMA_OBS", "NoiseMarginal", "NoiseMarginalState", "learned_noise"]
