"""Transition noise on the configuration (SPEC §4; thesis §3.2.4–3.2.5, §5.3.1, §5.4.2).

Transition noise is Gaussian on the configuration variables only, with angles scaled so
their noise is in metres of handle travel (σ_α = σ_trans / radius) and wrapped.
Observation noise is isotropic Gaussian on the handle position
(:mod:`mechppl.models.observation`).

The settings — :class:`Noise`, the presets and :func:`resolve_noise`, the one resolution
every command and study uses — live in :mod:`mechppl.noise_presets` (no JAX) and are
re-exported here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mechppl.models.base import MechanismType, wrap_angle
from mechppl.noise_presets import (  # noqa: F401  (re-exported: the settings)
    DEFAULT_SIGMA_OBS,
    LEARNED,
    LEARNED_SIGMA_TRANS,
    NOISE_PRESETS,
    Noise,
    NoiseSetting,
    ResolvedNoise,
    check_noise,
    get_noise,
    resolve_noise,
)


def transition_scale(kind: MechanismType, theta, x, sigma_trans):
    """Per-variable transition standard deviation (n_config,) at configuration ``x``."""
    return sigma_trans / kind.config_scale(theta, x)


def perturb(kind: MechanismType, key, theta, x, sigma_trans):
    """Sample x' ~ N(x, diag(σ_i²)) with angles wrapped; single state, (n_config,)."""
    if kind.n_config == 0:
        return x
    eps = jax.random.normal(key, x.shape, dtype=x.dtype)
    out = x + transition_scale(kind, theta, x, sigma_trans) * eps
    if any(kind.angular):
        out = jnp.where(jnp.asarray(kind.angular), wrap_angle(out), out)
    return out


def config_difference(kind: MechanismType, a, b):
    """a − b on the configuration space (angles wrapped), (n_config,)."""
    d = a - b
    if any(kind.angular):
        d = jnp.where(jnp.asarray(kind.angular), wrap_angle(d), d)
    return d
