"""Transition and observation noise (SPEC §4; thesis §3.2.4–3.2.5, §5.3.1, §5.4.2).

Transition noise is Gaussian on the configuration variables only, with angles scaled so
their noise is in metres of handle travel (σ_α = σ_trans / radius) and wrapped.
Observation noise is isotropic Gaussian on the handle position.
"""

from __future__ import annotations

import difflib
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from mechppl.models.base import MechanismType, wrap_angle


class Noise(NamedTuple):
    """Standard deviations [m]: ``sigma_trans`` of handle travel, ``sigma_obs`` per axis."""

    sigma_trans: float
    sigma_obs: float


class NoiseSetting(NamedTuple):
    """A named pairing of the filter's noise model and the simulated world's noise."""

    name: str
    filter: Noise
    world: Noise


#: The thesis's two settings (SPEC §4 table), a noiseless world, and
#: ``thesis-ch3-effective``: the ch. 3 world with a filter σ_obs of 0.055 m, which
#: reproduces Table 3.4 within 0.04 (docs/grid.md, "the observation-noise finding") — a
#: measured effective value, *not* the thesis's stated σ_obs (0.10 m, §3.2.5).
NOISE_PRESETS: dict[str, NoiseSetting] = {
    "thesis-ch3": NoiseSetting("thesis-ch3", filter=Noise(0.01, 0.10), world=Noise(0.0, 0.01)),
    "thesis-ch3-effective": NoiseSetting(
        "thesis-ch3-effective", filter=Noise(0.01, 0.055), world=Noise(0.0, 0.01)
    ),
    "thesis-ch5": NoiseSetting("thesis-ch5", filter=Noise(0.10, 0.01), world=Noise(0.025, 0.01)),
    "none": NoiseSetting("none", filter=Noise(0.01, 0.10), world=Noise(0.0, 0.0)),
}


def get_noise(name: str) -> NoiseSetting:
    """A noise preset by name (``thesis-ch3``, ``thesis-ch5``, ``none``)."""
    if name in NOISE_PRESETS:
        return NOISE_PRESETS[name]
    close = difflib.get_close_matches(name, list(NOISE_PRESETS), n=2)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"unknown noise setting {name!r}{hint} (known: {', '.join(NOISE_PRESETS)})")


def check_noise(noise: Noise, *, positive: bool = False) -> Noise:
    """Validate a :class:`Noise` (finite, non-negative; strictly positive if asked)."""
    for field, v in zip(noise._fields, noise, strict=True):
        v = float(v)
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            need = "positive" if positive else "non-negative"
            raise ValueError(f"{field} must be finite and {need}; got {v!r}")
    return Noise(float(noise[0]), float(noise[1]))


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
