"""Error bars on the particle bank's log evidence, the model posterior with intervals, an
evidence / Bayes-factor table, and ArviZ export (SPEC §5, "Estimates").

Two ways to put an error bar on log Ẑ_m:

* **Replicates** (:func:`replicate_evidence`): R independent runs (one ``vmap``). Ẑ is
  unbiased, log Ẑ is not (E log Ẑ < log Z), so the pooled estimate is the log of the mean
  of the Ẑ_r (log-mean-exp); its standard error is the delta-method
  sd(Ẑ_r / Ẑ_pool) / √R on the log scale.
* **Single run** (:func:`single_run_log_evidence_se`): the Chan–Lai / Lee–Whiteley
  estimator from the particles' Eve indices (each particle's initial ancestor). With k
  multinomial resampling events and S_j the final weight descending from prior draw j,
  the relative variance of Ẑ is estimated by
  ``v = 1 − (N/(N−1))^(k+1) · (1 − Σ_j S_j²)``, and se(log Ẑ) ≈ √log(1 + v).
  With no resampling this is the importance-sampling estimate (N Σ W² − 1)/(N − 1). It is
  derived for multinomial resampling (approximate for the others) and degenerates once
  the lineages have collapsed onto few Eves — then it warns.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp as np_logsumexp

from mechppl.inference.smc import BankState, ParticleBank, _posterior_from_log_z

#: fewer distinct Eves than this (with non-zero weight) counts as collapsed lineages
MIN_LINEAGES = 20


class EvidenceEstimate(NamedTuple):
    """Log evidence per type with its error bar and the model posterior with an interval.

    Attributes:
        names: (H,) type names.
        log_z: (H,) log evidence estimate (pooled over replicates when R > 1).
        se: (H,) standard error of ``log_z``.
        posterior: (H,) model posterior from ``log_z``.
        posterior_lo, posterior_hi: (H,) interval on the posterior at ``level``.
        level: interval probability (e.g. 0.9).
        method: ``"replicates"`` or ``"single-run"``.
        n_runs: number of runs behind the estimate.
        n_unexplained: steps at which no hypothesis explained the observation (worst
            run; see :meth:`~mechppl.inference.smc.ParticleBank.diagnosis`); 0 when unknown.
    """

    names: tuple[str, ...]
    log_z: np.ndarray
    se: np.ndarray
    posterior: np.ndarray
    posterior_lo: np.ndarray
    posterior_hi: np.ndarray
    level: float
    method: str
    n_runs: int
    n_unexplained: int = 0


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


def _interval_from_lognormal(log_prior, log_z, se, key, level, n_draws=4000):
    """Posterior interval by drawing log Ẑ_m ~ N(log_z, se²) independently per type."""
    lz = jnp.asarray(np.where(np.isfinite(log_z), log_z, -np.inf))
    eps = jax.random.normal(key, (n_draws, lz.shape[0]))
    draws = lz + jnp.asarray(np.where(np.isfinite(se), se, 0.0)) * eps
    post = jax.vmap(lambda z: _posterior_from_log_z(log_prior, z))(draws)
    a = (1 - level) / 2
    return np.quantile(np.asarray(post), [a, 1 - a], axis=0)


def replicate_evidence(
    bank: ParticleBank, key, targets, observations, n_replicates: int = 8, level: float = 0.9
) -> EvidenceEstimate:
    """Log evidence with error bars from ``n_replicates`` independent vmapped runs.

    The posterior interval is the ``level`` quantile range of the per-replicate posteriors.
    """
    states, trace = bank.run_replicates(key, targets, observations, n_replicates)
    lz = np.asarray(trace.log_evidence[:, -1, :], dtype=float)  # (R, H)
    return evidence_from_replicates(
        bank, lz, level, n_unexplained=int(np.max(np.asarray(states.n_unexplained)))
    )


def evidence_from_replicates(
    bank: ParticleBank, log_z_reps, level: float = 0.9, *, n_unexplained: int = 0
) -> EvidenceEstimate:
    """An :class:`EvidenceEstimate` from replicate log evidences (R, H).

    ``n_unexplained``: unexplained steps (the worst replicate's ``state.n_unexplained``),
    shown by :func:`evidence_table`.
    """
    _check_level(level)
    lz = np.asarray(log_z_reps, dtype=float)
    pooled, se = pooled_log_evidence(lz)
    log_prior = bank.log_type_prior().astype(jnp.float32)
    per = np.asarray(
        jax.vmap(lambda z: _posterior_from_log_z(log_prior, z))(jnp.asarray(lz, jnp.float32))
    )
    a = (1 - level) / 2
    lo, hi = np.quantile(per, [a, 1 - a], axis=0)
    post = np.asarray(_posterior_from_log_z(log_prior, jnp.asarray(pooled, jnp.float32)))
    return EvidenceEstimate(
        bank.hypothesis_names,
        pooled,
        se,
        post,
        lo,
        hi,
        float(level),
        "replicates",
        lz.shape[0],
        int(n_unexplained),
    )


def single_run_log_evidence_se(
    bank: ParticleBank, state: BankState, *, warn: bool = True
) -> np.ndarray:
    """Lee–Whiteley single-run standard error of each type's log Ẑ, (H,).

    Warns (``RuntimeWarning``) for every type whose weighted lineages have collapsed to
    fewer than :data:`MIN_LINEAGES` Eves; its error bar is then unreliable.
    """
    out = []
    for kind, tp in zip(bank.types, state.types, strict=True):
        n = tp.log_w.shape[0]
        if not np.isfinite(float(tp.log_z)):
            out.append(0.0)
            continue
        w = np.exp(np.asarray(tp.log_w, dtype=float))
        w = w / w.sum()
        s = np.bincount(np.asarray(tp.eve), weights=w, minlength=n)
        k = int(tp.n_resampled)
        distinct = int(np.count_nonzero(s > 0))
        if warn and distinct < min(MIN_LINEAGES, n) and (kind.n_config or kind.n_params):
            warnings.warn(
                f"{kind.name}: lineages have collapsed onto {distinct} initial particle(s); "
                "the single-run error bar is unreliable — use replicates",
                RuntimeWarning,
                stacklevel=2,
            )
        if n == 1:
            out.append(np.inf)
            continue
        v = 1.0 - math.exp((k + 1) * math.log(n / (n - 1))) * (1.0 - float(np.sum(s * s)))
        out.append(math.sqrt(math.log1p(max(v, 0.0))))
    return np.asarray(out)


def single_run_evidence(
    bank: ParticleBank, state: BankState, key=None, level: float = 0.9, *, warn: bool = True
) -> EvidenceEstimate:
    """An :class:`EvidenceEstimate` from one run (Lee–Whiteley error bars).

    The posterior interval propagates the error bars by drawing log Ẑ_m ~ N(log Ẑ_m, se²).
    """
    _check_level(level)
    lz = np.asarray(bank.log_evidence(state), dtype=float)
    se = single_run_log_evidence_se(bank, state, warn=warn)
    key = jax.random.key(0) if key is None else key
    log_prior = bank.log_type_prior().astype(jnp.float32)
    lo, hi = _interval_from_lognormal(log_prior, lz, se, key, level)
    post = np.asarray(bank.posterior(state), dtype=float)
    return EvidenceEstimate(
        bank.hypothesis_names,
        lz,
        se,
        post,
        lo,
        hi,
        float(level),
        "single-run",
        1,
        int(state.n_unexplained),
    )


def _check_level(level):
    if not (0 < float(level) < 1):
        raise ValueError(f"level must be in (0, 1); got {level!r}")


def evidence_table(est: EvidenceEstimate) -> str:
    """Plain-text evidence / Bayes-factor table, best type first.

    Columns: type, log Ẑ ± se, log Bayes factor against the best type, posterior with its
    interval. (ArviZ's ``compare`` ranks by LOO predictive accuracy, not evidence.) When
    some observation was explained by no hypothesis (``est.n_unexplained > 0``), the
    header is flagged and a closing note says so: the ranking then compares wrong models.
    """
    order = np.argsort(-np.where(np.isfinite(est.log_z), est.log_z, -np.inf), kind="stable")
    best = est.log_z[order[0]]
    pct = int(round(100 * est.level))
    lines = [
        f"{'type':<12} {'log Z':>10} {'± se':>7} {'log BF':>9} {'p(m|o)':>8} "
        f"{pct}% interval   ({est.method}, {est.n_runs} run(s))"
    ]
    for h in order:
        lz, se = est.log_z[h], est.se[h]
        bf = lz - best if np.isfinite(lz) and np.isfinite(best) else -np.inf
        lines.append(
            f"{est.names[h]:<12} {lz:>10.3f} {se:>7.3f} {bf:>9.3f} "
            f"{est.posterior[h]:>8.4f} [{est.posterior_lo[h]:.4f}, "
            f"{est.posterior_hi[h]:.4f}]"
        )
    k = int(est.n_unexplained)
    if k:
        lines[0] += "  [!] no hypothesis explains the data"
        lines.append(
            f"note: no hypothesis explains the data — at {k} step(s) every type's "
            "best particle lay beyond the 1e-6 tail of the observation noise; the "
            "posterior only ranks wrong models"
        )
    return "\n".join(lines)


def to_inference_data(
    bank: ParticleBank,
    state: BankState,
    *,
    key=None,
    resample: bool = True,
    evidence: EvidenceEstimate | None = None,
):
    """The weighted sample as ArviZ ``InferenceData``.

    Groups:
        ``posterior``: one variable ``"<type>.<param>"`` per parameter of every type with
            parameters, dims (chain=1, draw=n). With ``resample=True`` (default) the
            draws are an equally weighted systematic resample (what ArviZ's summaries
            assume); otherwise the raw particles.
        ``sample_stats``: ``"log_weight.<type>"`` (chain, draw) for the draws above
            (uniform after resampling).
        ``log_evidence``: variables ``log_evidence``, ``log_evidence_se`` (if ``evidence``
            is given), ``posterior``, ``ess`` over dim ``type``.
    """
    import arviz as az
    import xarray as xr

    from mechppl.inference.resampling import systematic

    key = jax.random.key(0) if key is None else key
    keys = jax.random.split(key, bank.n_types)
    post_vars, stats_vars = {}, {}
    n = bank.n_particles
    for h, (kind, tp) in enumerate(zip(bank.types, state.types, strict=True)):
        th = np.asarray(tp.theta, dtype=float)
        lw = np.asarray(tp.log_w, dtype=float)
        if resample and np.isfinite(float(tp.log_z)):
            anc = np.asarray(systematic(keys[h], jnp.exp(tp.log_w), n))
            th = th[anc]
            lw = np.full(n, -math.log(n))
        stats_vars[f"log_weight.{kind.name}"] = (("chain", "draw"), lw[None])
        for j, p in enumerate(kind.param_names):
            post_vars[f"{kind.name}.{p}"] = (("chain", "draw"), th[None, :, j])
    coords = {"chain": [0], "draw": np.arange(n)}
    names = list(bank.hypothesis_names)
    ev = {
        "log_evidence": (("type",), np.asarray(bank.log_evidence(state), dtype=float)),
        "posterior": (("type",), np.asarray(bank.posterior(state), dtype=float)),
        "ess": (("type",), np.asarray(bank.ess(state), dtype=float)),
    }
    if evidence is not None:
        ev["log_evidence_se"] = (("type",), np.asarray(evidence.se, dtype=float))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return az.InferenceData(
            posterior=xr.Dataset(post_vars, coords=coords),
            sample_stats=xr.Dataset(stats_vars, coords=coords),
            log_evidence=xr.Dataset(ev, coords={"type": names}),
        )


__all__ = [
    "EvidenceEstimate",
    "MIN_LINEAGES",
    "evidence_from_replicates",
    "evidence_table",
    "pooled_log_evidence",
    "replicate_evidence",
    "single_run_evidence",
    "single_run_log_evidence_se",
    "to_inference_data",
]
