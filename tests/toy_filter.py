"""A test-only filter: one module and one ``register_filter`` line make it a filter kind.

The toy model has two hypotheses, ``fixed`` (the handle never moves: o ~ N(0, σ² I)) and
``free`` (the handle is where it was commanded: o ~ N(target, σ² I)), with σ the
filter's ``noise.sigma_obs``. Its filter is exact: the log evidence of each hypothesis is
the sum of its Gaussian log densities, the posterior their softmax under a uniform prior.

Besides :class:`~mechppl.inference.base.BeliefFilter`, it names its MAP hypothesis of a
type (:class:`~mechppl.inference.base.HasMapHypothesis`) and has a ``controller``, so
``identify`` reports its estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mechppl.inference.spec import FilterSpec, register_filter
from mechppl.models import DEFAULT_CONTROLLER, Mechanism, Noise, get_type
from mechppl.models.observation import Gaussian


class ToyState(NamedTuple):
    log_w: tuple  # per hypothesis, (1,): the log evidence of its one cell


@dataclass(frozen=True)
class ToyFilter:
    noise: Noise = Noise(0.01, 0.02)
    hypothesis_names = ("fixed", "free")
    hypothesis_types = ("fixed", "free")
    controller = DEFAULT_CONTROLLER

    @classmethod
    def from_spec(cls, spec: FilterSpec) -> ToyFilter:
        if spec.hypotheses is not None and tuple(spec.hypotheses) != cls.hypothesis_types:
            raise ValueError(f"the toy filter's hypotheses are {cls.hypothesis_types}")
        return cls() if spec.noise is None else cls(Noise(*spec.noise))

    def spec(self) -> FilterSpec:
        return FilterSpec("toy", self.hypothesis_types, noise=self.noise)

    def _means(self, target):
        return jnp.stack([jnp.zeros(2), jnp.asarray(target, jnp.float32)])

    def init(self, key) -> ToyState:
        return ToyState((jnp.zeros(1), jnp.zeros(1)))

    def update(self, key, state, target, obs) -> ToyState:
        ll = Gaussian(self.noise.sigma_obs).log_prob(jnp.asarray(obs), self._means(target))
        return ToyState(tuple(w + ll[h] for h, w in enumerate(state.log_w)))

    def log_evidence(self, state):
        return jnp.concatenate(state.log_w)

    def posterior(self, state):
        return jax.nn.softmax(self.log_evidence(state))

    def sample_observation(self, key, state, target):
        k1, k2 = jax.random.split(key)
        h = jax.random.categorical(k1, self.log_evidence(state))
        return Gaussian(self.noise.sigma_obs).sample(k2, self._means(target)[h])

    def map_hypothesis(self, state, type_name):
        return Mechanism(get_type(type_name), (), label=f"toy ({type_name})")

    def nominal_observations(self, state, target):
        return self._means(target)


FIELDS = ("hypotheses", "noise")  # the FilterSpec fields the toy reads
register_filter("toy", ToyFilter.from_spec, fields=FIELDS, describe=ToyFilter.spec, cls=ToyFilter)
