"""What :class:`~mechppl.app.identifier.Identifier` answers, as functions of its filter
and state: the most probable type and hypothesis (:func:`estimate_of`), the summary by the
rule of ``mechppl identify`` (:func:`summarise`), and the predictive of the next push for
candidate targets (:func:`predict_next`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.analysis.model_quality import model_check
from mechppl.app.identify import LEADING_MIN, type_names, type_posterior
from mechppl.app.report import param_line
from mechppl.app.verdict import verdict_of
from mechppl.inference import ParticleBank
from mechppl.inference.evidence import evidence_table, single_run_evidence, weighted_summary
from mechppl.inference.readout import map_hypothesis, param_summary


class Estimate(NamedTuple):
    """:meth:`Identifier.estimate`'s answer.

    Attributes:
        type: the most probable mechanism type; probability: its posterior.
        mechanism: its most probable hypothesis (a :class:`~mechppl.models.Mechanism`):
            the MAP particle within the type (bank), the MAP pair (grid), the MAP θ cell
            (quadrature).
        mean: the weighted posterior mean of θ within the type (bank only, else ``None``).
    """

    type: str
    probability: float
    mechanism: object
    mean: object | None


class Summary(NamedTuple):
    """:meth:`Identifier.summary`'s answer: what a user reads, by the rule of
    ``mechppl identify`` (:func:`mechppl.app.identify.verdict_of`).

    Attributes:
        posterior, lo, hi: ``{type: value}`` the type posterior and its ``level`` interval
            (the bank: one run's Lee–Whiteley error bars propagated, widened to hold the
            estimate; the exact filters: lo = hi = posterior).
        unreliable: ``{type: bool}`` the bank's unreliable-evidence flags (all False for
            the exact filters).
        level: the interval's probability.
        parameters: the leading type's parameters (the bank), each ``{"map", "mean",
            "sd", "hdi_lo", "hdi_hi", "unit", "period"}`` on its circle in the MAP's branch
            (:func:`mechppl.inference.circular.summarise`); ``{}`` otherwise.
        checks: ``{type: ModelCheck}`` (``check=True``: the leading type's; else empty).
        explained, identified, verdict: as :class:`mechppl.app.identify.Identification`.
        text: the lines a user reads (the table with ``[unreliable]`` marks, the
            parameters, the verdict).
    """

    posterior: dict
    lo: dict
    hi: dict
    unreliable: dict
    level: float
    parameters: dict
    checks: dict
    explained: bool
    identified: bool
    verdict: str
    text: str


class Prediction(NamedTuple):
    """:meth:`Identifier.predict`'s answer for N targets.

    Attributes:
        mean: (N, D) mean of the next observation under the belief's predictive [m]
            (D = 2, or 3 over the 3-D types).
        cov: (N, D, D) its covariance [m²].
        nominal: (N, H, D) each hypothesis's noise-free prediction (its most probable
            state moved toward the target; what statistical racing compares) [m].
        hypotheses: (H,) the hypotheses' names.
    """

    mean: np.ndarray
    cov: np.ndarray
    nominal: np.ndarray
    hypotheses: tuple


def estimate_of(filt, state, posterior: dict) -> Estimate:
    """The most probable type of ``posterior`` (``{type: p}``) and its most probable
    hypothesis (:func:`~mechppl.inference.readout.map_hypothesis`); the bank's weighted
    posterior mean within the type (``None`` where it leaves the type's valid θ)."""
    best = max(posterior, key=posterior.get)
    mean = None
    if isinstance(filt, ParticleBank):
        try:
            mean = filt.posterior_mean(state, best)
        except ValueError:  # a mean outside the type's valid θ (e.g. a latch's catch)
            mean = None
    return Estimate(best, float(posterior[best]), map_hypothesis(filt, state, best), mean)


def summarise(filt, state, level: float, diagnosis: str, n_steps: int, check, key, log):
    """:meth:`Identifier.summary <mechppl.app.identifier.Identifier.summary>` of ``state``.

    Args:
        level: the posterior interval's probability.
        diagnosis: the filter's reading of the pushes so far; n_steps: their number.
        check: whether the model-quality check was asked for; it runs on ``log`` (the
            pushes, a ``RobotLog``; ``None``: none yet) with ``key``
            (:func:`~mechppl.analysis.model_quality.model_check`).

    Returns:
        :class:`Summary`.
    """
    if not 0 < float(level) < 1:
        raise ValueError(f"level must be in (0, 1); got {level!r}")
    names = type_names(filt)
    params = {}
    if isinstance(filt, ParticleBank):
        est = single_run_evidence(filt, state, level=float(level), warn=False)
        post, lo, hi = (
            np.asarray(a, float) for a in (est.posterior, est.posterior_lo, est.posterior_hi)
        )
        flags = np.asarray(est.unreliable, bool)
        table = evidence_table(est)
    else:
        post = type_posterior(filt, np.asarray(filt.posterior(state)))
        lo, hi, flags = post.copy(), post.copy(), np.zeros(len(names), bool)
        how = _posterior_kind(filt)
        table = "\n".join(f"{t:<12} p = {post[k]:.4f} ({how})" for k, t in enumerate(names))
    order = [int(k) for k in np.argsort(-post, kind="stable")]
    best = names[order[0]]
    if isinstance(filt, ParticleBank) and post[order[0]] >= LEADING_MIN:
        h = filt.hypothesis_names.index(best)
        rows = param_summary(weighted_summary(filt, state), filt.types[h], best)
        params = {pn: {"map": v["map"], **v} for pn, v in rows.items()}  # the MAP first
    checks = {}
    if check and log is not None:
        from mechppl.app.identify_reads import filter_observations

        ob = filter_observations(filt, log.observations, log.orientations)
        checks[best] = model_check(filt, best, key, log.targets, ob)
    n_unexp = getattr(state, "n_unexplained", None)
    n_unexp = 0 if n_unexp is None else int(np.max(np.asarray(n_unexp)))
    explained, identified, verdict = verdict_of(
        names,
        post,
        lo,
        hi,
        order,
        checks,
        n_unexp,
        diagnosis,
        unreliable=flags,
        level=float(level),
        n_steps=n_steps,
    )
    if not check and not identified and explained:
        verdict += " (Identifier.summary(check=True) runs it)"
    lines = [table, ""]
    if params:
        lines.append(f"{best} parameters:")
        lines += ["  " + param_line(pn, v) for pn, v in params.items()]
        lines.append("")
    lines.append(verdict)
    d = lambda a: dict(zip(names, np.asarray(a).tolist(), strict=True))  # noqa: E731
    return Summary(
        d(post),
        d(lo),
        d(hi),
        d(flags),
        float(level),
        params,
        checks,
        explained,
        identified,
        verdict,
        "\n".join(lines),
    )


@functools.partial(jax.jit, static_argnums=(0, 1))
def _predict(filt, num_samples, key, state, targets):
    def one(k, target):
        draws = jax.vmap(lambda kk: filt.sample_observation(kk, state, target))(
            jax.random.split(k, num_samples)
        )
        if draws.shape[-1] != target.shape[-1]:  # a pose bank's (D + 4): the position's
            draws = draws[:, : target.shape[-1]]
        mu = jnp.mean(draws, 0)
        d = draws - mu
        return mu, d.T @ d / (num_samples - 1), filt.nominal_observations(state, target)

    keys = jax.random.split(key, targets.shape[0])
    return jax.vmap(one)(keys, targets)


def predict_next(filt, num_samples: int, key, state, targets) -> Prediction:
    """:meth:`Identifier.predict <mechppl.app.identifier.Identifier.predict>`: per target
    ((N, D) or (D,) [m], D the filter's dimension) the predictive's mean and covariance
    from ``num_samples`` (≥ 2) draws of ``filt.sample_observation`` (target i on
    ``split(key, N)[i]``) and each hypothesis's nominal observation.

    Raises:
        ValueError: targets of another shape or not finite, or ``num_samples`` below 2.
    """
    from mechppl.inference.base import filter_dim

    D = filter_dim(filt)  # 2, or 3 over the 3-D types
    tg = np.asarray(targets, dtype=float) if not isinstance(targets, str) else None
    if tg is None or tg.ndim not in (1, 2) or tg.shape[-1] != D or tg.size == 0:
        raise ValueError(f"targets must have shape (N, {D}) or ({D},) [m]; got {targets!r}")
    tg = tg.reshape(-1, D)
    if not np.all(np.isfinite(tg)):
        raise ValueError("targets contain NaN or infinite values")
    s = int(num_samples)
    if s < 2:
        raise ValueError(f"num_samples must be at least 2; got {num_samples!r}")
    dt = jnp.dtype(getattr(filt, "dtype", None) or jnp.result_type(float))
    mean, cov, nominal = _predict(filt, s, key, state, jnp.asarray(tg, dt))
    return Prediction(
        np.asarray(mean, float),
        np.asarray(cov, float),
        np.asarray(nominal, float),
        tuple(filt.hypothesis_names),
    )


__all__ = ["Estimate", "Prediction", "Summary", "estimate_of", "predict_next", "summarise"]


def _posterior_kind(filt) -> str:
    """How the summary's type posterior was reached, for a filter that is not one bank:
    ``"exact"`` (the grid and quadrature filters), or, for noise learned over several
    filters, the marginal over their noise levels — a Monte Carlo estimate when the
    components are particle banks (a single run's; no interval), exact otherwise."""
    from mechppl.inference.noise_marginal import NoiseMarginal

    if not isinstance(filt, NoiseMarginal):
        return "exact"
    if isinstance(filt.components[0], ParticleBank):
        return f"marginal over {len(filt.components)} noise levels, particle estimate"
    return f"exact marginal over {len(filt.components)} noise levels"
