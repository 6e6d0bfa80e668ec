"""Dimension and concentration diagnostics: why did a lower-dimensional type win? (§4.2.2)

For each type the log evidence of a finished run splits *exactly* into a fit term and an
Occam term (MacKay ch. 28, in its information form):

    log p(o_1:T | M) = E_post[log p(o_1:T | θ, x_1:T)]  −  KL(posterior ‖ prior)
                        `---------- fit -----------´      `------ Occam ------´

and the Occam term splits into a *parameter* part KL(p(θ | o) ‖ p(θ)) (prior volume of θ
ruled out) and a *configuration* part E_θ Σ_t KL(p(x_t | θ, o_t) ‖ p(x_t | θ, a_t)) (how far
each step's predictive spread had to shrink — larger for a type with more configuration
dimensions: the free model pays about twice the prismatic model's configuration price).
We also report MacKay's classical form: best fit max_θ log p(o | θ) plus the log Occam
factor log p(o | M) − max_θ log p(o | θ) ≤ 0.

The terms are computed with the exact quadrature of :mod:`mechppl.inference.quadrature`
(simple types). A filter's own log evidence (any :class:`~mechppl.inference.base.BeliefFilter`,
e.g. ``filt.log_evidence(state)`` after :func:`~mechppl.inference.run_filter`) can be
passed in and is shown next to the quadrature's for comparison.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

from mechppl.inference.quadrature import ThetaGrid, sequence_terms, theta_grid
from mechppl.models import Noise, get_type


class TypeDiagnostics(NamedTuple):
    """One type's split of the log evidence [nats]; ``log_evidence = fit − occam``.

    Attributes:
        log_evidence: log p(o_1:T | M) (reference).
        fit: posterior-expected log-likelihood.
        occam: total KL(posterior ‖ prior) = occam_parameter + occam_config.
        occam_parameter: KL over θ.
        occam_config: expected KL over the configurations, summed over steps.
        best_fit: max_θ log p(o_1:T | θ, M) (configurations integrated).
        occam_factor: log_evidence − best_fit (MacKay's log Occam factor, ≤ 0).
        n_params, n_config: the type's dimensions.
        filter_log_evidence: the filter's log evidence if given, else NaN.
    """

    log_evidence: float
    fit: float
    occam: float
    occam_parameter: float
    occam_config: float
    best_fit: float
    occam_factor: float
    n_params: int
    n_config: int
    filter_log_evidence: float


def occam_decomposition(
    types,
    targets,
    observations,
    noise: Noise,
    *,
    grids=None,
    nodes: int = 256,
    filter_log_evidence=None,
) -> dict:
    """Per-type :class:`TypeDiagnostics` for a recorded run.

    Args:
        types: type names (free, fixed, revolute, prismatic).
        targets, observations: (T, 2) [m].
        noise: the filter's :class:`~mechppl.models.noise.Noise`.
        grids: optional dict name -> :class:`~mechppl.inference.quadrature.ThetaGrid`.
        filter_log_evidence: optional dict name -> float, or an (H,) array in ``types`` order
            (e.g. from a grid filter or particle bank) shown alongside.
    """
    grids = grids or {}
    names = [get_type(t).name for t in types]
    if filter_log_evidence is not None and not isinstance(filter_log_evidence, dict):
        arr = np.asarray(filter_log_evidence, float).reshape(-1)
        if arr.shape != (len(names),):
            raise ValueError(f"filter_log_evidence must have one value per type ({len(names)})")
        filter_log_evidence = dict(zip(names, arr, strict=True))
    out = {}
    for name in names:
        kind = get_type(name)
        g: ThetaGrid = grids.get(name) or theta_grid(kind)
        st = sequence_terms(kind, g, targets, observations, noise, nodes=nodes)
        lp = np.asarray(g.log_prior, float)
        ll = np.asarray(st.log_lik, float).sum(0)  # (G,)
        lz = float(logsumexp(lp + ll))
        post = np.exp(lp + ll - lz)
        logpost = lp + ll - lz
        kl_theta = float(np.sum(np.where(post > 0, post * (logpost - lp), 0.0)))
        fit = float(np.sum(post * np.asarray(st.fit, float).sum(0)))
        kl_x = float(np.sum(post * np.asarray(st.kl, float).sum(0)))
        best = float(ll.max())
        fle = (
            float("nan")
            if filter_log_evidence is None
            else float(filter_log_evidence.get(name, np.nan))
        )
        out[name] = TypeDiagnostics(
            lz,
            fit,
            kl_theta + kl_x,
            kl_theta,
            kl_x,
            best,
            lz - best,
            kind.n_params,
            kind.n_config,
            fle,
        )
    return out


def format_decomposition(diag: dict) -> str:
    """A plain-text table of :func:`occam_decomposition`'s result."""
    rows = [
        f"{'type':10s} {'dims':>5s} {'log Z':>10s} {'fit':>10s} {'Occam':>9s} "
        f"{'(θ':>8s} {'+ x)':>8s} {'best fit':>10s} {'log OF':>8s} {'filter':>9s}"
    ]
    for k, d in diag.items():
        rows.append(
            f"{k:10s} {d.n_params}+{d.n_config:<3d} {d.log_evidence:10.3f} {d.fit:10.3f} "
            f"{d.occam:9.3f} {d.occam_parameter:8.3f} {d.occam_config:8.3f} "
            f"{d.best_fit:10.3f} {d.occam_factor:8.3f} {d.filter_log_evidence:9.3f}"
        )
    return "\n".join(rows)
