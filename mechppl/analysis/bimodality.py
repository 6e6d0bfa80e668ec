"""The door-hinge example of thesis §4.1: one step makes the hinge posterior bimodal.

A door (revolute) of known radius r has an unknown hinge: θ = (r, α₀) with α₀ ~ U(−π, π),
pivot p = −r(cos α₀, sin α₀) on the circle of radius r about the start. The robot pushes
forward (+y) and observes the handle slightly right of straight ahead. A hinge on the left
and one on the right both have a tangent at the origin pointing (nearly) forward, so both
explain the move; hinges ahead or behind cannot move the handle forward. The posterior over
α₀ has two separated modes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from mechppl.inference.quadrature import ThetaGrid, step_terms
from mechppl.models import REVOLUTE, Noise


class HingePosterior(NamedTuple):
    """Posterior over the hinge angle α₀ on a grid.

    Attributes:
        alpha0: (G,) grid [rad]; pivots: (G, 2) hinge positions [m].
        density: (G,) posterior density over α₀ [1/rad].
        modes: list of (alpha0 [rad], pivot (2,), mass) for each local maximum holding
            at least ``min_mass`` of the posterior, sorted by mass.
        target, obs: the action and the observation (2,).
    """

    alpha0: np.ndarray
    pivots: np.ndarray
    density: np.ndarray
    modes: list
    target: np.ndarray
    obs: np.ndarray
    radius: float


def hinge_example(
    radius: float = 0.5,
    target=(0.0, 0.10),
    obs=(0.005, 0.10),
    *,
    noise=Noise(0.01, 0.01),
    cells: int = 1440,
    min_mass: float = 0.05,
) -> HingePosterior:
    """Posterior over the hinge angle after one forward move (thesis §4.1)."""
    r = float(radius)
    if not np.isfinite(r) or r <= 0:
        raise ValueError(f"radius must be positive; got {radius!r}")
    o = np.asarray(obs, float)
    a = np.asarray(target, float)
    if o.shape != (2,) or a.shape != (2,):
        raise ValueError("target and obs must be points (x, y) of shape (2,)")
    alpha = -np.pi + (np.arange(cells) + 0.5) * 2 * np.pi / cells
    theta = np.stack([np.full(cells, r), alpha], 1)
    grid = ThetaGrid(
        jnp.asarray(theta),
        jnp.full((cells,), -np.log(cells)),
        np.array([r, -np.pi]),
        np.array([r, np.pi]),
        (1, cells),
    )
    ll = np.asarray(step_terms(REVOLUTE, grid, a, o, noise).log_lik, float)
    w = np.exp(ll - ll.max())
    p = w / w.sum()
    density = p / (2 * np.pi / cells)
    # local maxima on the circle; each basin's mass runs to the neighbouring minima
    is_max = (p >= np.roll(p, 1)) & (p > np.roll(p, -1))
    idx = np.flatnonzero(is_max)
    modes = []
    is_min = (p <= np.roll(p, 1)) & (p < np.roll(p, -1))
    mins = np.flatnonzero(is_min)
    for i in idx:
        if mins.size == 0:
            mass = 1.0
        else:
            lo = mins[mins < i].max() if np.any(mins < i) else mins.max() - cells
            hi = mins[mins > i].min() if np.any(mins > i) else mins.min() + cells
            mass = float(p[np.arange(lo, hi) % cells].sum())
        if mass >= min_mass:
            piv = -r * np.array([np.cos(alpha[i]), np.sin(alpha[i])])
            modes.append((float(alpha[i]), piv, mass))
    modes.sort(key=lambda m: -m[2])
    pivots = -r * np.stack([np.cos(alpha), np.sin(alpha)], 1)
    return HingePosterior(alpha, pivots, density, modes, a, o, r)
