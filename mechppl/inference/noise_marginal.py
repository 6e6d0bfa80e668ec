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

**One traced step, not K.** Components equal but for their noise run their hot methods
(``init``, ``update``, ``sample_observation``, ``nominal_observations``) as *one*
computation ``jax.vmap``-ped over the noise levels (checked once, at construction; the
groups in :attr:`NoiseMarginal.groups`): a component's un-jitted step on a copy of it whose
noise is traced — its observation model a
:class:`~mechppl.models.observation_traced.TracedGaussian` carrying the k-th σ_obs's
constants (:func:`~mechppl.models.observation_traced.sigma_constants`, the ones the static
model folds) and, for particle banks, its σ_trans a traced scalar too (what the transition
``perturb``, the adapted proposal, the MH move and the read-outs read as
``bank.noise.sigma_trans``) — over the component states stacked. So

* grid filters (:class:`~mechppl.inference.grid.GridFilter`) equal but for an isotropic
  Gaussian σ_obs are one group; their σ_trans is baked into the precomputed transition
  table, so each σ_trans level of a product grid is a group of its own (3 programs for
  3 × 9 levels, not 27);
* particle banks (:class:`~mechppl.inference.smc.ParticleBank`, planar) equal but for
  their (σ_trans, σ_obs) under the Gaussian observation model are one group: one program
  for any product grid.

A group's states stay stacked (:class:`NoiseMarginalState`: one part per group, a leading
axis of its levels, then one per component run alone): into and out of its one program
without a slice per level (unstacking 27 banks' states inside the program tripled its
compile, ``benchmarks/RESULTS.md``); :meth:`NoiseMarginal.component_state` reads one
level's. The result agrees with
the loop's to float32 rounding, not bit for bit: XLA fuses and vectorises the batched step
otherwise than K separate ones (even the σ-free prediction differs in the last ulp; a
``lax.map`` over σ differs more), measured in ``tests/inference/test_noise_marginal.py``
and ``tests/inference/test_noise_marginal_bank.py``. Other components (disc models,
differing cells or options, 3-D banks) keep the loop over components; a single component
always runs as itself, so a fixed-noise filter's bits never change.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.base import is_concrete, warn_if_newly_unexplained
from mechppl.inference.noise_batch import batcher
from mechppl.models.noise import DEFAULT_SIGMA_OBS, Noise


@jax.tree_util.register_pytree_node_class
class NoiseMarginalState:
    """The component states: one per group of components run as one step, *stacked* over
    its members (a leading axis of the group's size), then one per component run alone
    (:attr:`NoiseMarginal.groups`; a component's own state:
    :meth:`NoiseMarginal.component_state`). A pytree; ``stacked`` (which parts are
    stacked) is static.
    """

    def __init__(self, parts: tuple, stacked: tuple):
        self.parts = tuple(parts)
        self.stacked = tuple(bool(v) for v in stacked)

    def tree_flatten(self):
        return (self.parts,), self.stacked

    @classmethod
    def tree_unflatten(cls, stacked, children):
        return cls(children[0], stacked)

    def __repr__(self):
        return f"NoiseMarginalState({len(self.parts)} parts, stacked={self.stacked})"

    def _per_part(self, name):
        """A per-component scalar field of each part (a stacked part: its first member's
        for ``t``, all members for the rest), or ``None`` if a part lacks it."""
        out = []
        for p, st in zip(self.parts, self.stacked, strict=True):
            v = getattr(p, name, None)
            if v is None:
                return None
            out.append((v, st))
        return out

    @property
    def t(self):
        p, st = self.parts[0], self.stacked[0]
        return p.t[..., 0] if st else p.t

    @property
    def n_unexplained(self):
        """Observations no (hypothesis, noise level) explains: the fewest of any component
        (a component with a wider noise explains at least as much)."""
        vs = self._per_part("n_unexplained")
        if vs is None:
            return None
        mins = [jnp.min(v, axis=-1) if st else v for v, st in vs]
        return jnp.min(jnp.stack(mins), axis=0)


class _Group(NamedTuple):
    """Components run as one traced step: their indices and noise-constant rows."""

    members: tuple
    consts: tuple


@dataclass(frozen=True, eq=True)
class NoiseMarginal:
    """Exact marginal over K noise levels of K otherwise identical filters.

    Args:
        components: K filters with the same ``hypothesis_names`` and prior over them.
        log_weights: (K,) log prior weights of the noise levels (normalised here).
        labels: K labels, e.g. ``"sigma_obs=0.01"``.
        batch: run components equal but for their noise as one ``vmap`` (default; the
            :attr:`groups`); ``False`` runs every component as itself (the loop: K
            programs — the reference the batched step is measured against).
    """

    components: tuple
    log_weights: tuple
    labels: tuple
    batch: bool = True
    _log_prior_h: tuple = field(default=(), repr=False)
    #: the components run as one ``vmap`` over their noise (:attr:`groups`), else ()
    _groups: tuple = field(default=(), repr=False, compare=False)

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
        groups = _batch_groups(comps) if self.batch else ()
        # the prior of one member per group: the others are equal but for their noise
        # (no init compiled per noise level)
        leaders = sorted({g.members[0] for g in groups} | set(_loose(groups, len(comps))))
        priors = [np.asarray(_prior(comps[i]), float) for i in leaders]
        for p in priors[1:]:
            if not np.allclose(p, priors[0], rtol=1e-5, atol=1e-7):
                raise ValueError("every component must have the same prior over hypotheses")
        object.__setattr__(self, "components", comps)
        object.__setattr__(self, "log_weights", tuple(float(v) for v in lw))
        object.__setattr__(self, "labels", tuple(str(s) for s in self.labels))
        with np.errstate(divide="ignore"):
            object.__setattr__(self, "_log_prior_h", tuple(float(v) for v in np.log(priors[0])))
        object.__setattr__(self, "_groups", groups)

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
    def controller(self):
        return self.components[0].controller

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
        """Whether some of the hot methods run as one ``vmap`` over noise levels
        (:attr:`groups`; else a loop over the components)."""
        return bool(self._groups)

    @property
    def groups(self) -> tuple[tuple[int, ...], ...]:
        """The components run as one traced step each (indices, each group ≥ 2): grid
        filters equal but for σ_obs (one group per σ_trans), particle banks equal but for
        (σ_trans, σ_obs) (one group); the components in none run one by one."""
        return tuple(g.members for g in self._groups)

    def _loose(self) -> tuple[int, ...]:
        return _loose(self._groups, self.n_components)

    def _state(self, per_group, loose) -> NoiseMarginalState:
        return NoiseMarginalState(
            (*per_group, *loose), (True,) * len(per_group) + (False,) * len(loose)
        )

    def _scatter(self, per_group, loose) -> list:
        """K results in component order from the groups' (stacked) and the loose ones'."""
        out = [None] * self.n_components
        for g, res in zip(self._groups, per_group, strict=True):
            for j, i in enumerate(g.members):
                out[i] = res[j]
        for i, res in zip(self._loose(), loose, strict=True):
            out[i] = res
        return out

    def _where(self, k: int) -> tuple[int, int | None]:
        """(part, position in it) of component ``k`` (position ``None``: a loose part)."""
        for g, gr in enumerate(self._groups):
            if k in gr.members:
                return g, gr.members.index(k)
        return len(self._groups) + self._loose().index(k), None

    def component_state(self, state: NoiseMarginalState, k: int):
        """Component ``k``'s own state (unstacked from its group's part; under a ``vmap``
        over replicates, ``jax.vmap`` this)."""
        part, j = self._where(int(k))
        p = state.parts[part]
        return p if j is None else jax.tree_util.tree_map(lambda x: x[j], p)

    def component_states(self, state: NoiseMarginalState) -> tuple:
        """The K component states, in order (:meth:`component_state` of each)."""
        return tuple(self.component_state(state, k) for k in range(self.n_components))

    def _keys(self, key):
        return jax.random.split(key if key is not None else jax.random.key(0), self.n_components)

    def _point(self, g: int, v, name):
        c = self.components[self._groups[g].members[0]]
        return batcher(c).point(c, v, name)

    def init(self, key) -> NoiseMarginalState:
        keys = self._keys(key)
        per = [
            _JITTED["init"](self, g, _take(keys, gr.members)) for g, gr in enumerate(self._groups)
        ]
        loose = [self.components[i].init(keys[i]) for i in self._loose()]
        return self._state(per, loose)

    def update(self, key, state: NoiseMarginalState, target, obs) -> NoiseMarginalState:
        """Every component updates on the same (target, obs)."""
        keys = self._keys(key)
        parts, per = state.parts, []
        for g, gr in enumerate(self._groups):
            tg, ob = self._point(g, target, "target"), self._point(g, obs, "observation")
            new = _JITTED["update"](self, g, _take(keys, gr.members), parts[g], tg, ob)
            self._warn_group(g, parts[g], new, obs)
            per.append(new)
        n = len(self._groups)
        loose = [
            self.components[i].update(keys[i], parts[n + j], target, obs)
            for j, i in enumerate(self._loose())
        ]
        return self._state(per, loose)

    def _warn_group(self, g: int, old, new, obs) -> None:
        """After a concrete update of group ``g``: warn as its first member whose
        ``n_unexplained`` went up (one warning per group, not per noise level)."""
        a, b = getattr(old, "n_unexplained", None), getattr(new, "n_unexplained", None)
        if a is None or not (is_concrete(a) and is_concrete(b)):
            return
        up = np.flatnonzero(np.asarray(b) > np.asarray(a))
        if up.size == 0 or np.ndim(a) != 1:
            return
        j = int(up[0])
        c = self.components[self._groups[g].members[j]]
        one = (
            jax.tree_util.tree_map(lambda x: x[j], old),
            jax.tree_util.tree_map(lambda x: x[j], new),
        )
        warn_if_newly_unexplained(c, one[0], one[1], obs, stacklevel=3)

    # ------------------------------------------------------------------ one vmap over σ
    def _over_noise(self, g: int, fn, *batched):
        """``vmap`` of ``fn(method table, component_k, *batched_k)`` over group ``g``'s
        noise levels, component_k its first member carrying the k-th noise traced."""
        gr = self._groups[g]
        c0 = self.components[gr.members[0]]
        rule = batcher(c0)
        consts = jnp.asarray(np.asarray(gr.consts), jnp.result_type(float))

        def one(row, *args):
            return fn(rule, rule.traced(c0, tuple(row)), *args)

        return jax.vmap(one)(consts, *batched)

    def _init_batched(self, g, keys):
        return self._over_noise(g, lambda r, c, k: r.init(c, k), keys)

    def _update_batched(self, g, keys, states, target, obs):
        return self._over_noise(g, lambda r, c, k, s: r.update(c, k, s, target, obs), keys, states)

    def _sample_batched(self, g, keys, states, target):
        return self._over_noise(g, lambda r, c, k, s: r.sample(c, k, s, target), keys, states)

    def _nominal_batched(self, g, states, target):
        return self._over_noise(g, lambda r, c, s: r.nominal(c, s, target), states)

    def component_log_evidence(self, state: NoiseMarginalState) -> jax.Array:
        """(K, H) log p(o_1:t | h, σ_k)."""
        n = len(self._groups)
        per = [
            jax.vmap(self.components[gr.members[0]].log_evidence)(state.parts[g])
            for g, gr in enumerate(self._groups)
        ]
        loose = [
            self.components[i].log_evidence(state.parts[n + j]) for j, i in enumerate(self._loose())
        ]
        return jnp.stack(self._scatter(per, loose))

    def log_evidence(self, state: NoiseMarginalState) -> jax.Array:
        """(H,) log Σ_k π_k p(o_1:t | h, σ_k)."""
        lw = jnp.asarray(self.log_weights)[:, None]
        return jax.scipy.special.logsumexp(lw + self.component_log_evidence(state), axis=0)

    def log_type_prior(self) -> jax.Array:
        """(H,) log P(h), the components' prior over hypotheses."""
        return jnp.asarray(self._log_prior_h)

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

    @property
    def levels(self) -> tuple:
        """The components' ``Noise(sigma_trans, sigma_obs)`` [m], in order."""
        return tuple(Noise(*c.noise) for c in self.components)

    def level_posteriors(self, noise_posterior) -> dict:
        """The posterior over each noise parameter from (K,) P(σ_k | o) (e.g.
        :meth:`noise_posterior`): ``{"sigma_trans": {value: P}, "sigma_obs": {value: P}}``
        [m], each summed over the other's levels (the product grid's margins)."""
        p = np.asarray(noise_posterior, dtype=float)
        out = {"sigma_trans": {}, "sigma_obs": {}}
        for lv, pk in zip(self.levels, p, strict=True):
            for name in out:
                v = float(getattr(lv, name))
                out[name][v] = out[name].get(v, 0.0) + float(pk)
        return {k: dict(sorted(v.items())) for k, v in out.items()}

    def _map_component(self, state):
        return jnp.argmax(self.noise_posterior(state))

    def sample_observation(self, key, state: NoiseMarginalState, target) -> jax.Array:
        """σ_k ~ P(σ | o), then a draw (D,) from that component's predictive.

        Every component draws and the chosen one is indexed — not a ``lax.switch``, whose
        batched index (under the entropy strategy's ``vmap`` over samples) would batch
        every operand, the whole state, and multiply the work by the number of samples.
        """
        k1, k2 = jax.random.split(key)
        k = jax.random.categorical(k1, jnp.log(self.noise_posterior(state)))
        keys = jax.random.split(k2, self.n_components)
        parts, n = state.parts, len(self._groups)
        per = [
            _JITTED["sample"](
                self, g, _take(keys, gr.members), parts[g], self._point(g, target, "target")
            )
            for g, gr in enumerate(self._groups)
        ]
        loose = [
            self.components[i].sample_observation(keys[i], parts[n + j], target)
            for j, i in enumerate(self._loose())
        ]
        return jnp.stack(self._scatter(per, loose))[k]

    def nominal_observations(self, state: NoiseMarginalState, target) -> jax.Array:
        """(H, D) nominal handles of the most probable noise level's component."""
        parts, n = state.parts, len(self._groups)
        per = [
            _JITTED["nominal"](self, g, parts[g], self._point(g, target, "target"))
            for g, gr in enumerate(self._groups)
        ]
        loose = [
            self.components[i].nominal_observations(parts[n + j], target)
            for j, i in enumerate(self._loose())
        ]
        return jnp.stack(self._scatter(per, loose))[self._map_component(state)]

    # ------------------------------------------------------------------ unexplained data
    def _widest(self) -> int:
        return int(np.argmax([_sigma_of(c) for c in self.components]))

    def explains_data(self, state: NoiseMarginalState) -> bool:
        return bool(np.all(np.asarray(state.n_unexplained) == 0))

    def diagnosis(self, state: NoiseMarginalState) -> str:
        i = self._widest()
        return self.components[i].diagnosis(self.component_state(state, i))

    def warn_if_unexplained(self, state: NoiseMarginalState, *, stacklevel: int = 2) -> bool:
        i = self._widest()
        return self.components[i].warn_if_unexplained(
            self.component_state(state, i), stacklevel=stacklevel + 1
        )


def _take(keys, members: tuple):
    """The keys of a group's members (all of them: no gather)."""
    if members == tuple(range(keys.shape[0])):
        return keys
    return keys[np.asarray(members)]


def _prior(filt):
    return filt.posterior(filt.init(jax.random.key(0)))


def _batch_groups(comps: tuple) -> tuple:
    """The groups of ≥ 2 components equal but for their noise (:mod:`noise_batch`), each
    with its (|g|, C) noise-constant rows; ``()`` when none (the loop over components)."""
    by_key: dict = {}
    for i, c in enumerate(comps):
        rule = batcher(c)
        if rule is not None:
            by_key.setdefault((id(rule), rule.key(c)), []).append(i)
    groups = []
    for members in by_key.values():
        if len(members) >= 2:
            rule = batcher(comps[members[0]])
            groups.append(_Group(tuple(members), tuple(rule.consts(comps[i]) for i in members)))
    return tuple(sorted(groups, key=lambda g: g.members[0]))


def _loose(groups: tuple, k: int) -> tuple[int, ...]:
    """The components in no group (run one by one), in order."""
    grouped = {i for g in groups for i in g.members}
    return tuple(i for i in range(k) if i not in grouped)


#: The batched methods under ``jax.jit`` with the noise marginal and the group static (the
#: marginal hashable by its components): one compile per group, shared by equal
#: marginals; the group's states go in and come out stacked (no per-member slices).
_JITTED = {
    "init": jax.jit(lambda m, g, keys: m._init_batched(g, keys), static_argnums=(0, 1)),
    "update": jax.jit(lambda m, g, *a: m._update_batched(g, *a), static_argnums=(0, 1)),
    "sample": jax.jit(lambda m, g, *a: m._sample_batched(g, *a), static_argnums=(0, 1)),
    "nominal": jax.jit(lambda m, g, *a: m._nominal_batched(g, *a), static_argnums=(0, 1)),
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
