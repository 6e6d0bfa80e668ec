"""An isotropic Gaussian observation model whose σ is traced: what a filter's step sees
inside a ``vmap`` over noise levels (:class:`~mechppl.inference.noise_marginal.NoiseMarginal`).

:func:`sigma_constants` reads the σ-dependent constants of a static
:class:`~mechppl.models.observation.Gaussian` as it folds them; :class:`TracedGaussian`
takes them as traced scalars (a pytree of the four) and computes bit for bit what each
static model computes. Units: metres; densities in nats.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mechppl.models.observation import Gaussian, _diff


def sigma_constants(model: Gaussian) -> tuple[float, float, float, float]:
    """The σ-dependent constants of an isotropic :class:`Gaussian` with a density, as its
    own static methods fold them: ``(σ, σ², log 2πσ², unexplained_floor())`` — σ² in
    float64, ``log 2πσ²`` and the floor in the default float dtype (Python floats).

    :class:`TracedGaussian` takes them (stacked over K models, a ``vmap`` over σ) and
    computes bit for bit what each static model computes.
    """
    s = model._need_density()
    s2 = s**2
    with jax.ensure_compile_time_eval():
        log_norm = float(jnp.log(2 * jnp.pi * s2))
    return (s, s2, log_norm, model.unexplained_floor())


class TracedGaussian(Gaussian):
    """An isotropic Gaussian N(h, σ² I) whose constants are *traced* scalars: what a
    filter's step sees inside a ``vmap`` over noise levels
    (:class:`~mechppl.inference.noise_marginal.NoiseMarginal`).

    Built from :func:`sigma_constants` of a static model, cast to the default float dtype
    (the dtype the static model's Python floats take against float arrays); ``log_prob``,
    ``sample``, ``variance``, ``log_prob_sq``, ``log_prob_convolved``, ``axis_cdf`` and
    ``unexplained_floor`` then repeat the static model's expressions on the traced values.
    NumPy methods (``logpdf``) and descriptions need a concrete σ. A pytree whose leaves
    are the four constants.
    """

    def __init__(self, sigma, s2, log_norm, floor):
        object.__setattr__(self, "_sigma", sigma)
        object.__setattr__(self, "_cov", None)
        object.__setattr__(self, "_s2", s2)
        object.__setattr__(self, "_log_norm", log_norm)
        object.__setattr__(self, "_floor", floor)

    def _need_density(self):
        return self._sigma

    def log_prob(self, obs, handle):
        """log N(obs; handle, σ² I) [nats], (…,): ``−½ d² / σ² − log 2πσ²``."""
        d2 = jnp.sum(_diff(obs, handle) ** 2, axis=-1)
        return -0.5 * d2 / self._s2 - self._log_norm

    @property
    def variance(self):
        return self._s2

    def unexplained_floor(self):
        return self._floor

    def logpdf(self, obs, handle):
        raise ValueError("a traced Gaussian has no concrete sigma for NumPy; use log_prob")

    def __repr__(self) -> str:
        return "TracedGaussian(<traced sigma>)"


jax.tree_util.register_pytree_node(
    TracedGaussian,
    lambda g: ((g._sigma, g._s2, g._log_norm, g._floor), None),
    lambda _, c: TracedGaussian(*c),
)
