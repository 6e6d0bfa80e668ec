"""Bayesian Occam's razor (thesis §4.2.2, Figs. 4-3 and 4-4; SPEC §8).

Free model M1: (θ1, θ2) ~ U[−1, 1]², o* = (θ1, θ2). Prismatic M2: θ3 ~ U[−1, 1],
o* = (θ3, 0). P(M1) = P(M2) = ½. With the Gaussian N(o*, I) observation model the thesis
prints, for o = (0.1, 0.1), the evidence terms P(M)p(o|M) = 0.058 (free) and 0.068
(prismatic), hence P(free | o) = 0.46; for o = (0.1, 1.5), 0.026 and 0.022, P(free | o) = 0.54.

With the disc model of Eq. 4.7 the comparison reduces to ratios of prior volume:
p(o | free) = area(disc ∩ square) / (4πρ²), p(o | prismatic) = chord / (2πρ²), see
:func:`occam_ratios`.
"""

from __future__ import annotations

import math

import numpy as np

from mechppl.analysis.static import (
    Comparison,
    StaticModel,
    check_observation,
    chord_length,
    circle_rectangle_area,
    compare,
    observation_model,
)

#: the free model M1 of §4.2.2
FREE_MODEL = StaticModel("free", (-1.0, -1.0), (1.0, 1.0), matrix=((1.0, 0.0), (0.0, 1.0)))
#: the prismatic model M2 of §4.2.2 (axis = the x axis through the origin)
PRISMATIC_MODEL = StaticModel("prismatic", (-1.0,), (1.0,), matrix=((1.0,), (0.0,)))


def occam_models(prior_free: float = 0.5) -> tuple[StaticModel, StaticModel]:
    """(free, prismatic) with P(free) = ``prior_free``."""
    if not 0 < prior_free < 1:
        raise ValueError(f"prior_free must be in (0, 1); got {prior_free}")
    return (
        StaticModel(
            "free",
            FREE_MODEL.lower,
            FREE_MODEL.upper,
            matrix=FREE_MODEL.matrix,
            prior_probability=prior_free,
        ),
        StaticModel(
            "prismatic",
            PRISMATIC_MODEL.lower,
            PRISMATIC_MODEL.upper,
            matrix=PRISMATIC_MODEL.matrix,
            prior_probability=1 - prior_free,
        ),
    )


def occam_example(
    obs, observation: str = "gaussian", *, rho: float | None = None, cov=None, method: str = "auto"
) -> Comparison:
    """Free vs prismatic given one observation ``obs`` (2,) (thesis §4.2.2).

    Args:
        obs: the observation o (2,) [m].
        observation: ``"gaussian"`` (covariance ``cov``, default I) or ``"disc"`` (Eq. 4.7,
            radius ``rho``, default 0.5 m — the radius of Figs. 4-3/4-4).
        method: ``"auto"``/``"closed"``/``"quad"``, see :func:`mechppl.analysis.static.compare`.

    Returns:
        :class:`~mechppl.analysis.static.Comparison`: ``.evidence`` = P(M)p(o|M) (what the
        thesis prints), ``.marginal_likelihood`` = p(o|M), ``.posterior`` = P(M|o), keyed
        ``"free"`` and ``"prismatic"``.
    """
    return compare(
        occam_models(), obs, observation_model(observation, rho=rho, cov=cov), method=method
    )


def occam_ratios(obs, rho: float) -> dict:
    """The disc-model prior-volume fractions of Figs. 4-3/4-4, in closed form.

    Returns a dict: ``"free"`` = area(disc(o, ρ) ∩ [−1, 1]²) / 4 (fraction of the free
    configuration square), ``"prismatic"`` = chord length of the disc on [−1, 1] × {0} / 2
    (fraction of the prismatic configuration segment).
    """
    o = check_observation(obs)
    rho = observation_model("disc", rho=rho).radius
    area = circle_rectangle_area(o, rho, (-1.0, -1.0), (1.0, 1.0))
    d = abs(o[1])
    half = math.sqrt(max(rho**2 - d**2, 0.0))
    chord = max(min(1.0, o[0] + half) - max(-1.0, o[0] - half), 0.0)
    assert np.isclose(chord, chord_length(o, rho, (1.0, 0.0), (0.0, 0.0), -1.0, 1.0)[0])
    return {"free": area / 4.0, "prismatic": chord / 2.0}
