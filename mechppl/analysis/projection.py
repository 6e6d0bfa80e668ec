"""Projection (thesis §4.2.3, Figs. 4-5 and 4-6; SPEC §8).

Free model M1: (θ1, θ2) ~ U[−1, 1]², o* = (θ1, θ2). Scaled free model M2 (a pantograph):
(θ3, θ4) ~ U[−1, 1]², o* = (θ3, θ4)/2. Both are two-dimensional, but M2 packs its prior
mass into [−½, ½]² of the observation plane, so an observation near the origin favours it
and one far from the origin (o = (0.75, 0.75)) favours the free model.

With the disc model (Eq. 4.7) p(o | M) = area(disc_M ∩ square) / (4πρ²), where disc_M
is the pull-back of the observation disc into configuration space: radius ρ about o for
M1, radius 2ρ about 2o for M2 (:func:`projection_ratios`).
"""

from __future__ import annotations

import numpy as np

from mechppl.analysis.occam import FREE_MODEL
from mechppl.analysis.static import (
    Comparison,
    StaticModel,
    check_observation,
    circle_rectangle_area,
    compare,
    observation_model,
)

#: the scaled free model M2 of §4.2.3
SCALED_FREE_MODEL = StaticModel(
    "scaled_free", (-1.0, -1.0), (1.0, 1.0), matrix=((0.5, 0.0), (0.0, 0.5))
)


def projection_models(scale: float = 0.5) -> tuple[StaticModel, StaticModel]:
    """(free, scaled_free) with o* = scale·θ for the scaled model."""
    s = float(scale)
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"scale must be positive; got {scale!r}")
    return FREE_MODEL, StaticModel(
        "scaled_free", (-1.0, -1.0), (1.0, 1.0), matrix=((s, 0.0), (0.0, s))
    )


def projection_example(
    obs, observation: str = "disc", *, rho: float | None = None, cov=None, method: str = "auto"
) -> Comparison:
    """Free vs scaled free given one observation ``obs`` (2,) (thesis §4.2.3).

    ``observation``: ``"disc"`` (the thesis's choice here; radius ``rho``, default 0.5 m) or
    ``"gaussian"`` (covariance ``cov``, default I). Returns a
    :class:`~mechppl.analysis.static.Comparison` keyed ``"free"`` and ``"scaled_free"``.
    """
    return compare(
        projection_models(), obs, observation_model(observation, rho=rho, cov=cov), method=method
    )


def projection_ratios(obs, rho: float) -> dict:
    """Closed-form configuration-space areas of Figs. 4-5/4-6 as fractions of the square:
    ``"free"`` = area(disc(o, ρ) ∩ [−1, 1]²)/4, ``"scaled_free"`` = area(disc(2o, 2ρ) ∩
    [−1, 1]²)/4. p(o | M) = fraction / (πρ²) for both."""
    o = check_observation(obs)
    rho = observation_model("disc", rho=rho).radius
    sq = ((-1.0, -1.0), (1.0, 1.0))
    return {
        "free": circle_rectangle_area(o, rho, *sq) / 4.0,
        "scaled_free": circle_rectangle_area(2 * o, 2 * rho, *sq) / 4.0,
    }
