"""How a filter's step runs with its noise traced: the batching rules of
:class:`~mechppl.inference.noise_marginal.NoiseMarginal` (one ``vmap`` over noise levels).

A :class:`Batcher` says, for one kind of filter, which filters may share one traced step
(:attr:`Batcher.key`: everything but the noise, equal), the noise constants that step
takes per level (:attr:`Batcher.consts`, Python floats read from the static filter) and
how to make a copy of the filter that carries them traced (:attr:`Batcher.traced`), plus
the un-jitted hot methods to run on that copy. :func:`batcher` returns the rule of a
filter, or ``None`` (the filter runs as itself, in the loop over components).

* :class:`~mechppl.inference.grid.GridFilter` with an isotropic Gaussian observation model:
  σ_obs traced (a :class:`~mechppl.models.observation_traced.TracedGaussian`); σ_trans is
  part of the key (it is baked into the precomputed transition table: tracing it would
  rebuild that table inside every step).
* :class:`~mechppl.inference.smc.ParticleBank` (planar) with an isotropic Gaussian
  observation model: σ_obs traced as for the grid, and σ_trans a traced scalar in the
  copy's ``noise`` — the one place the transition ``perturb``, the adapted proposal, the
  MH move and the read-outs read it (``bank.noise.sigma_trans``). The copy is marked
  ``_noise_traced`` so that :func:`~mechppl.inference.bank_kernels.type_kernel` builds its
  kernels inside the trace instead of caching them by the (unhashable) bank.

Units: metres. Shapes: as each filter's own methods.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

from mechppl.inference import bank_core, bank_readout
from mechppl.inference.bank_checks import _check_point as _bank_check_point
from mechppl.inference.bank_checks import bank_dim
from mechppl.inference.grid import GridFilter
from mechppl.inference.grid_checks import _check_point as _grid_point
from mechppl.inference.grid_core import _update_impl as _grid_update_impl
from mechppl.inference.smc import ParticleBank
from mechppl.models.noise import Noise
from mechppl.models.observation import Gaussian
from mechppl.models.observation_traced import TracedGaussian, sigma_constants


class Batcher(NamedTuple):
    """One kind of filter's rule for a ``vmap`` over noise levels.

    Attributes:
        key: ``filt -> hashable``: filters with equal keys differ in their noise only.
        consts: ``filt -> tuple[float, ...]``: its noise constants (one row per level).
        traced: ``(filt, row) -> filt'``: a copy carrying the (traced) row, for use inside
            a trace only (its hash and equality are still ``filt``'s, or unusable).
        init, update, sample, nominal: the un-jitted ``init(filt, key)``,
            ``update(filt, key, state, target, obs)``, ``sample(filt, key, state, target)``
            and ``nominal(filt, state, target)``.
        point: ``(filt, v, name) -> array``: a target or observation checked and cast as
            the filter's own ``update`` does.
    """

    key: Callable
    consts: Callable
    traced: Callable
    init: Callable
    update: Callable
    sample: Callable
    nominal: Callable
    point: Callable


def _isotropic_gaussian(obs) -> bool:
    return type(obs) is Gaussian and obs.isotropic


# ------------------------------------------------------------------ grid filters
def _grid_key(filt):
    groups, prior, noise, _, controller, transition = filt._key
    return ("grid", groups, prior, noise[0], controller, transition)  # noise: (σ_t, σ_o)


def with_observation(filt, observation):
    """A shallow copy of grid filter ``filt`` whose observation model (and the unexplained
    floor precomputed from it) is ``observation`` — for use inside a trace only (its hash
    and equality are still ``filt``'s)."""
    out = copy.copy(filt)
    out.observation = observation
    out._floor = observation.unexplained_floor()
    return out


GRID = Batcher(
    key=_grid_key,
    consts=lambda f: sigma_constants(f.observation),
    traced=lambda f, row: with_observation(f, TracedGaussian(*row)),
    init=lambda f, k: f.init(k),
    update=lambda f, *a: _grid_update_impl(f, *a),  # looked up per call (tests patch it)
    sample=lambda f, k, s, tg: f._sample_observation(k, s, tg),
    nominal=lambda f, s, tg: f._nominal_observations(s, tg),
    point=lambda f, v, name: _grid_point(v, name),
)


# ------------------------------------------------------------------ particle banks
_BANK_NOISE_FIELDS = ("noise", "observation")


def _bank_key(bank):
    return ("bank",) + tuple(
        getattr(bank, f.name) for f in dataclasses.fields(bank) if f.name not in _BANK_NOISE_FIELDS
    )


def with_noise(bank, sigma_trans, observation):
    """A shallow copy of particle bank ``bank`` whose transition noise is ``sigma_trans``
    [m] and whose observation model is ``observation`` (both may be traced) — for use
    inside a trace only: it is unhashable once traced, and its kernels are built afresh
    (``_noise_traced``; :func:`~mechppl.inference.bank_kernels.type_kernel`)."""
    out = copy.copy(bank)
    object.__setattr__(out, "noise", Noise(sigma_trans, observation._sigma))
    object.__setattr__(out, "observation", observation)
    object.__setattr__(out, "_noise_traced", True)
    return out


def _bank_point(bank, v, name):
    _bank_check_point(v, name, bank.dim)
    return jnp.asarray(v, bank.dtype)


BANK = Batcher(
    key=_bank_key,
    consts=lambda b: (float(b.noise.sigma_trans), *sigma_constants(b.observation)),
    traced=lambda b, row: with_noise(b, row[0], TracedGaussian(*row[1:])),
    init=lambda b, k: bank_core._init_impl(b, k),
    update=lambda b, *a: bank_core._update_impl(b, *a),
    sample=lambda b, *a: bank_readout._sample_observation.__wrapped__(b, *a),
    nominal=lambda b, *a: bank_readout._nominal_observations.__wrapped__(b, *a),
    point=_bank_point,
)


def batcher(filt) -> Batcher | None:
    """The batching rule of ``filt``, or ``None`` when it runs as itself (another class,
    a non-Gaussian or anisotropic observation model, a 3-D bank)."""
    if type(filt) is GridFilter and _isotropic_gaussian(filt.observation):
        return GRID
    if type(filt) is ParticleBank and _isotropic_gaussian(filt.observation) and bank_dim(filt) == 2:
        return BANK
    return None
