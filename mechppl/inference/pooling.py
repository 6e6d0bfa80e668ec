"""Pooling independent replicates of the particle bank: the evidence, the model posterior
and its interval (the machinery behind :mod:`mechppl.inference.evidence`).

Ẑ is unbiased, log Ẑ is not (E log Ẑ < log Z), so R replicates pool as the log of the
mean of the Ẑ_r (log-mean-exp, :func:`pooled_log_evidence`); the posterior of the pooled
evidence is the one reported, and its interval is the bootstrap over replicates of that
same estimate (:func:`pooled_posterior_interval`); :func:`pooled_trace` follows both over
the steps of a log. NumPy, float64. Shapes: R replicates, H hypotheses (types).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp as np_logsumexp


def pooled_log_evidence(log_z_reps) -> tuple[np.ndarray, np.ndarray]:
    """Log-mean-exp pooling of replicate log evidences (R, H) -> (log_z (H,), se (H,)).

    A type that is −∞ in every replicate stays −∞ with se 0.
    """
    lz = np.asarray(log_z_reps, dtype=float)
    if lz.ndim == 1:
        lz = lz[:, None]
    r = lz.shape[0]
    if r < 1:
        raise ValueError("need at least one replicate")
    with np.errstate(invalid="ignore", divide="ignore"):
        pooled = np_logsumexp(lz, axis=0) - math.log(r)
        rel = np.exp(lz - np.where(np.isfinite(pooled), pooled, 0.0))
        se = np.where(
            np.isfinite(pooled),
            np.std(rel, axis=0, ddof=1) / math.sqrt(r) if r > 1 else np.inf,
            0.0,
        )
    return pooled, se


#: bootstrap resamples behind :func:`pooled_posterior_interval` (a fixed seed: the
#: interval is a deterministic function of the replicates)
BOOTSTRAP_DRAWS = 2000


def _np_posterior(log_prior, log_z) -> np.ndarray:
    """p(m | o) ∝ prior · Ẑ in float64 (…, H); the prior where every type is dead."""
    lp = np.asarray(log_prior, dtype=float) + np.asarray(log_z, dtype=float)
    m = np.max(lp, axis=-1, keepdims=True)
    alive = np.isfinite(m)
    with np.errstate(invalid="ignore"):
        p = np.exp(lp - np.where(alive, m, 0.0))
        p = p / np.where(alive, np.sum(p, axis=-1, keepdims=True), 1.0)
    return np.where(alive, p, np.exp(np.asarray(log_prior, dtype=float)))


def pooled_posterior_interval(log_prior, log_z_reps, level: float = 0.9):
    """The ``level`` interval of the *pooled* model posterior, (lo (H,), hi (H,)).

    The reported posterior is that of the pooled evidence (log-mean-exp of the R
    replicates' Ẑ, :func:`pooled_log_evidence`), so its interval is the bootstrap over
    replicates of that same estimate: :data:`BOOTSTRAP_DRAWS` resamples of the R rows with
    replacement (fixed seed), each pooled and turned into a posterior; the interval is
    their ``level`` quantile range, widened where needed to hold the estimate itself (a
    percentile interval need not, e.g. when one replicate holds most of Ẑ). The quantile
    range of the *per-replicate* posteriors is a different quantity — the spread of one
    run of this size, wider by about √R — and reported beside a pooled estimate it can
    exclude it (p = 0.94 with [0.00, 0.85]). With R = 1 the interval is the point.
    """
    _check_level(level)
    lz = np.asarray(log_z_reps, dtype=float)
    lz = lz[:, None] if lz.ndim == 1 else lz
    r = lz.shape[0]
    pooled, _ = pooled_log_evidence(lz)
    post = _np_posterior(log_prior, pooled)
    if r < 2:
        return post.copy(), post.copy()
    idx = np.random.default_rng(0).integers(0, r, size=(BOOTSTRAP_DRAWS, r))
    with np.errstate(divide="ignore"):
        boot = np_logsumexp(lz[idx], axis=1) - math.log(r)  # (B, H)
    per = _np_posterior(log_prior, boot)
    a = (1 - level) / 2
    lo, hi = np.quantile(per, [a, 1 - a], axis=0)
    return np.minimum(lo, post), np.maximum(hi, post)


def _check_level(level):
    if not (0 < float(level) < 1):
        raise ValueError(f"level must be in (0, 1); got {level!r}")


#: :func:`pooled_trace` computes the interval at most at this many steps (interpolated
#: between)
TRACE_BANDS = 200


def pooled_trace(log_prior, log_z_steps, level: float = 0.9, bands: int = TRACE_BANDS):
    """The pooled posterior after each step and its ``level`` interval, each (S, H).

    Args:
        log_prior: (H,) log prior over hypotheses.
        log_z_steps: (R, S, H) each replicate's log Ẑ after each of S steps (row 0 the
            prior's: zeros).
        level: the interval's probability.
        bands: the interval is :func:`pooled_posterior_interval` at most at this many
            evenly spaced steps, linearly interpolated between.

    Returns:
        ``(trace, lo, hi)``: the posterior of the pooled evidence at each step and the
        interval's bounds.
    """
    lp = np.asarray(log_prior, dtype=float)
    ev = np.asarray(log_z_steps, dtype=float)
    steps = ev.shape[1]
    trace = np.stack([_np_posterior(lp, pooled_log_evidence(ev[:, t])[0]) for t in range(steps)])
    at = np.unique(np.linspace(0, steps - 1, min(steps, bands)).round().astype(int))
    band = np.stack([np.stack(pooled_posterior_interval(lp, ev[:, t], level)) for t in at])
    lo = np.stack([np.interp(np.arange(steps), at, band[:, 0, k]) for k in range(lp.size)], 1)
    hi = np.stack([np.interp(np.arange(steps), at, band[:, 1, k]) for k in range(lp.size)], 1)
    return trace, lo, hi


__all__ = [
    "BOOTSTRAP_DRAWS",
    "TRACE_BANDS",
    "pooled_log_evidence",
    "pooled_posterior_interval",
    "pooled_trace",
]
