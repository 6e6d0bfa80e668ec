"""Checks of the grid filter's options and inputs (:class:`~mechppl.inference.grid.GridFilter`).

The defaults and floors of the filter's noise (:data:`DEFAULT_NOISE`, :data:`MIN_SIGMA`,
:data:`SIGMA_TRANS_MIN_FRACTION`), its transition kernels (:data:`TRANSITIONS`), and the
checks of a noise level (:func:`_check_sigma`), of a prior (:func:`_check_prior`) and of a
target or observation point (:func:`_check_point`). Units: metres.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.models.noise import Noise

#: Default filter noise (thesis §3.2.4): σ_trans = 0.01 m, σ_obs = 0.10 m.
DEFAULT_NOISE: Noise = Noise(0.01, 0.10)
#: Smallest filter noise accepted, σ_trans, σ_obs and a disc radius [m] (0.1 mm). Below it a float32
#: log-likelihood of a workspace-sized distance (d²/2σ² ≳ 4e6 nats for d = 0.3 m) carries a
#: rounding error of ≳ 0.25 nats, so the posterior would be decided by rounding; no sensor
#: or controller in the thesis's setting is that precise (the world's noise is 1 cm).
MIN_SIGMA: float = 1e-4
#: Warn when σ_trans is below this fraction of the grid resolution: the transition then
#: puts (nearly) all of a cell's mass on the cell nearest its nominal next handle, and any
#: motion shorter than half a cell is rounded away.
SIGMA_TRANS_MIN_FRACTION: float = 0.1

#: transition kernels of :class:`GridFilter` (the second is a labelled ablation only)
TRANSITIONS = ("normalised", "unnormalised-ablation")


def _check_point(v, name: str, width: int = 2) -> jax.Array:
    """Shape (width,) (default (2,)) always; finiteness when the value is concrete."""
    shape = jnp.shape(v)
    if tuple(shape) != (width,):
        raise ValueError(f"{name} must have shape ({width},); got {tuple(shape)}")
    if not isinstance(v, jax.core.Tracer):
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or infinite values: {arr}")
    return jnp.asarray(v, dtype=jnp.result_type(float))


def _check_sigma(v, name: str) -> float:
    """A filter noise level [m]: finite and at least ``MIN_SIGMA``, else ``ValueError``."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number of metres; got {v!r}") from None
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"{name} must be finite and positive; got {v!r}")
    if f < MIN_SIGMA:
        raise ValueError(
            f"{name} = {f:.3g} m is below the grid filter's floor of {MIN_SIGMA:g} m: float32 "
            "log-likelihoods at that noise cannot resolve workspace-sized distances, so the "
            "posterior would be decided by rounding"
        )
    return f


def _check_prior(prior, H: int) -> np.ndarray:
    """The prior probability per pair (H,), normalised; ``None`` is uniform.

    Raises:
        ValueError: not H non-negative finite numbers with a positive sum.
    """
    if prior is None:
        return np.full(H, 1.0 / H)
    p = np.asarray(prior, dtype=float)
    if p.shape != (H,) or not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"prior must be {H} non-negative finite numbers; got {prior!r}")
    return p / p.sum()
