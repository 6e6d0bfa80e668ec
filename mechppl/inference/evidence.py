"""Error bars on the particle bank's log evidence, the model posterior with intervals, an
evidence / Bayes-factor table, a weighted posterior summary and ArviZ export (SPEC §5,
"Estimates").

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

Summaries of θ within a type (docs/hardening.md). The bank's sample is *weighted*; ArviZ's
``summary`` assumes equally weighted MCMC draws. Resampled to equal weights, n copies of
few particles look like n draws (``ess_bulk`` n while the bank's ESS = 1/Σ W² is far
smaller; a collapsed sample has sd 0). So:

* :func:`weighted_summary` is the summary of record: the weighted mean, sd and highest-
  density interval of every parameter, ESS = 1/Σ W² per type and the ESS over distinct θ
  (static parameters collapse onto few values under resampling), from the particles and
  their weights (replicates pooled with weights ∝ Ẑ_r);
* :func:`to_inference_data` exports independent replicates as *chains* (so ``az.summary``
  has a real ``r_hat`` and no single-chain shape warning, and the spread between
  replicates enters its ESS), and keeps the raw particles with their normalised log
  weights in a ``particles`` group.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.special import logsumexp as np_logsumexp

from mechppl.inference.bank_readout import pooled_particles, replicate_states
from mechppl.inference.circular import angles_from_unit, axis_rows, fold_axes, summarise, wrap
from mechppl.inference.pooling import (  # noqa: F401  (BOOTSTRAP_DRAWS: re-exported)
    BOOTSTRAP_DRAWS,
    _check_level,
    _np_posterior,
    pooled_log_evidence,
    pooled_posterior_interval,
)
from mechppl.inference.smc import (
    BankState,
    ParticleBank,
    _param_periods,
    _posterior_from_log_z,
)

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
        unreliable: (H,) bool, the types whose estimate is flagged unreliable in any run
            (:meth:`~mechppl.inference.smc.ParticleBank.unreliable`: the reweighting ESS
            collapsed, or a biased jitter move was used, so ``log_z`` and ``se`` are not to
            be trusted); ``None`` when unknown.
        moves: (H,) what the bank's rejuvenation did per type (``"none"``, ``"mh"``:
            exact, ``"jitter"``: Liu–West, biased;
            :attr:`~mechppl.inference.smc.ParticleBank.rejuvenation_moves`); ``None`` when
            unknown.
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
    unreliable: np.ndarray | None = None
    moves: tuple[str, ...] | None = None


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

    The posterior interval is :func:`pooled_posterior_interval`'s (the bootstrap over
    replicates of the pooled estimate, so it holds the reported posterior).
    """
    states, trace = bank.run_replicates(key, targets, observations, n_replicates)
    lz = np.asarray(trace.log_evidence[:, -1, :], dtype=float)  # (R, H)
    return evidence_from_replicates(
        bank,
        lz,
        level,
        n_unexplained=int(np.max(np.asarray(states.n_unexplained))),
        unreliable=np.any(bank.unreliable(states), axis=0),
    )


def evidence_from_replicates(
    bank: ParticleBank,
    log_z_reps,
    level: float = 0.9,
    *,
    n_unexplained: int = 0,
    unreliable=None,
) -> EvidenceEstimate:
    """An :class:`EvidenceEstimate` from replicate log evidences (R, H), or from a batched
    replicate :class:`~mechppl.inference.smc.BankState` (as ``run_replicates`` returns;
    its unexplained count and reliability flags are then taken from it).

    ``n_unexplained``: unexplained steps (the worst replicate's ``state.n_unexplained``),
    and ``unreliable`` (H,) bool (:meth:`~mechppl.inference.smc.ParticleBank.unreliable`),
    both shown by :func:`evidence_table`.
    """
    _check_level(level)
    if isinstance(log_z_reps, BankState):
        st = log_z_reps
        n_unexplained = max(int(n_unexplained), int(np.max(np.asarray(st.n_unexplained))))
        flags = np.asarray(bank.unreliable(st))
        unreliable = flags if flags.ndim == 1 else np.any(flags, axis=0)
        log_z_reps = np.asarray(bank.log_evidence(st), dtype=float)
        log_z_reps = log_z_reps[None] if log_z_reps.ndim == 1 else log_z_reps.T
    lz = np.asarray(log_z_reps, dtype=float)
    pooled, se = pooled_log_evidence(lz)
    log_prior = np.asarray(bank.log_type_prior(), dtype=float)
    post = _np_posterior(log_prior, pooled)
    lo, hi = pooled_posterior_interval(log_prior, lz, level)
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
        None if unreliable is None else np.asarray(unreliable, dtype=bool),
        bank.rejuvenation_moves,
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

    The posterior interval propagates the error bars by drawing log Ẑ_m ~ N(log Ẑ_m, se²)
    (widened where needed to hold the reported posterior).
    """
    _check_level(level)
    lz = np.asarray(bank.log_evidence(state), dtype=float)
    se = single_run_log_evidence_se(bank, state, warn=warn)
    key = jax.random.key(0) if key is None else key
    log_prior = bank.log_type_prior().astype(jnp.float32)
    lo, hi = _interval_from_lognormal(log_prior, lz, se, key, level)
    post = np.asarray(bank.posterior(state), dtype=float)
    lo, hi = np.minimum(lo, post), np.maximum(hi, post)  # the interval holds its estimate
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
        np.asarray(bank.unreliable(state), dtype=bool),
        bank.rejuvenation_moves,
    )


def evidence_table(est: EvidenceEstimate) -> str:
    """Plain-text evidence / Bayes-factor table, best type first.

    Columns: type, log Ẑ ± se, log Bayes factor against the best type, posterior with its
    interval. (ArviZ's ``compare`` ranks by LOO predictive accuracy, not evidence.) When
    some observation was explained by no hypothesis (``est.n_unexplained > 0``), the
    header is flagged and a closing note says so: the ranking then compares wrong models.
    A type whose estimate is flagged unreliable (``est.unreliable``) is marked ``[unreliable]``
    and a note says why.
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
            + ("  [unreliable]" if est.unreliable is not None and est.unreliable[h] else "")
        )
    if est.unreliable is not None and np.any(est.unreliable):
        bad = ", ".join(est.names[h] for h in np.flatnonzero(est.unreliable))
        lines.append(
            f"note: unreliable — {bad}: the ± se is not to be trusted, and log Z can be off "
            "in either direction: far below the truth when the weights collapsed onto a few "
            "particles (reweighting ESS below the bank's reliable floor; more particles help, "
            "so do proposal='adapted' and rejuvenation='mh'), above it when float32 "
            "resampling revived particles of negligible weight (only above 1.6e7 particles "
            "per type, where the resampler falls back to a float CDF; use dtype='float64')"
        )
    if est.moves is not None and est.unreliable is not None:
        jit = [
            est.names[h] for h, mv in enumerate(est.moves) if mv == "jitter" and est.unreliable[h]
        ]
        if jit:
            lines.append(
                f"note: {', '.join(jit)} rejuvenated by Liu–West jitter (no exact move for "
                "this type): the jitter targets a model whose parameters diffuse, biased by "
                "up to ~1 nat (docs/smc.md)"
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


def weighted_hdi(values, weights, prob: float = 0.94) -> tuple[float, float]:
    """Shortest interval [lo, hi] holding at least ``prob`` of the weight (weighted HDI).

    Args:
        values: (M,) sample values; weights: (M,) non-negative, positive sum.
        prob: the interval's probability, in (0, 1).

    The interval's end points are sample values; atoms count whole (a particle holding
    more than ``prob`` of the weight alone gives a zero-width interval).
    """
    _check_level(prob)
    x = np.asarray(values, dtype=float).ravel()
    w = np.asarray(weights, dtype=float).ravel()
    keep = w > 0
    x, w = x[keep], w[keep] / w[keep].sum()
    o = np.argsort(x, kind="stable")
    x, w = x[o], w[o]
    cum = np.cumsum(w)
    before = cum - w
    # for each start i, the first end j whose mass from i reaches prob (float slack 1e-12)
    j = np.searchsorted(cum, before + prob - 1e-12, side="left")
    ok = j < x.size
    i = np.nonzero(ok)[0]
    if i.size == 0:  # rounding: the whole range
        return float(x[0]), float(x[-1])
    width = x[j[ok]] - x[i]
    k = int(np.argmin(width))
    return float(x[i[k]]), float(x[j[ok][k]])


def weighted_summary(bank: ParticleBank, state, *, hdi_prob: float = 0.94):
    """The weighted posterior summary of every parameter of every type (the summary of
    record for the bank; ``az.summary`` ignores particle weights).

    Args:
        bank: the bank.
        state: its state, or replicates (a batched state from
            :meth:`ParticleBank.run_replicates`, or a list of states), pooled with
            replicate weights ∝ Ẑ_r.
        hdi_prob: probability of the highest-density interval (ArviZ's default 0.94).

    Returns:
        ``pandas.DataFrame`` indexed by ``"<type>.<param>"`` with columns ``type``,
        ``p_type`` (the type's posterior p(m | o); pooled log evidence for replicates),
        ``mean``, ``sd``, ``hdi_<a>%``, ``hdi_<b>%`` (the weighted HDI holding the MAP,
        :func:`mechppl.inference.circular.summarise`), ``ess`` = 1 / Σ W² of the (pooled)
        weights — for one state exactly :meth:`ParticleBank.ess` — and ``ess_theta`` =
        1 / Σ_k S_k², S_k the weight of the k-th *distinct* θ. Units are the parameters' (m, rad).

    θ is static and resampling copies it, so after a few resamplings many particles share
    few θ (they differ in x): ``ess`` counts particles, ``ess_theta`` counts parameter
    values, and the latter is what the θ columns rest on. With ``ess_theta`` near 1 one θ
    holds nearly all the weight: the HDI shrinks to that value and the mean, pulled by
    the rest, can lie outside it (an HDI of zero width implies ess_theta ≤ 1/hdi_prob²).
    Circular parameters (the type's ``param_periods``: π for the prismatic axis, 2π for
    α₀) are summarised on their circle by :func:`mechppl.inference.circular.summarise`:
    the circular mean (as :meth:`ParticleBank.posterior_mean`), the SD of the wrapped
    differences, and the HDI as the shortest arc holding ``hdi_prob`` and the MAP, all in
    the MAP's branch, so a bound may lie outside the prior's support by less than a
    period. Every HDI (linear ones too) holds the MAP particle's value: column ``map``
    (the particle of largest pooled weight); ``period`` is NaN for linear parameters.

    A direction on S² (the 3-D types' ``axis_params``) is folded first (n ~ −n,
    :func:`mechppl.inference.circular.fold_axes`: each particle named with the axis on the
    mean axis's side): the tilt and azimuth rows' means are the chart of the mean axis (the
    scatter matrix's principal eigenvector), not chart means, and the rows ``axis_x``,
    ``axis_y``, ``axis_z`` (the unit vector), ``tilt_deg`` (from vertical) and
    ``spread_deg`` (RMS angle to the mean axis; interval [0, the cone holding
    ``hdi_prob``]) follow (:func:`mechppl.inference.circular.axis_rows`).
    """
    import pandas as pd

    index, rows, cols = summary_rows(bank, state, hdi_prob=hdi_prob)
    return pd.DataFrame(rows, index=index, columns=cols)


def summary_rows(bank: ParticleBank, state, *, hdi_prob: float = 0.94, types=None):
    """:func:`weighted_summary`'s table as plain Python, without pandas: ``(index, rows,
    columns)`` — the row names ``"<type>.<param>"``, one dict per row (keys ``columns``),
    the column names. ``types``: the type names whose rows to compute (default every type
    with parameters); a row's numbers do not depend on which other rows are computed.
    """
    _check_level(hdi_prob)
    states = replicate_states(state)
    if len(states) == 1:
        p_type = np.asarray(bank.posterior(states[0]), dtype=float)
    else:
        lz = np.stack([np.asarray(bank.log_evidence(s), dtype=float) for s in states])
        pooled, _ = pooled_log_evidence(lz)
        p_type = np.asarray(
            _posterior_from_log_z(
                bank.log_type_prior().astype(jnp.float32), jnp.asarray(pooled, jnp.float32)
            )
        )
    rows, index = [], []
    for h, kind in enumerate(bank.types):
        if not kind.n_params or (types is not None and kind.name not in types):
            continue
        th, w, i_map = pooled_particles(bank, states, h)  # i_map: identify's MAP particle
        i, r, _ = weighted_rows(kind, bank.prior_of(h), th, w, i_map, hdi_prob, p_type[h])
        index += i
        rows += r
    return index, rows, _row_columns(hdi_prob)


def _row_columns(hdi_prob: float) -> list[str]:
    """The columns of :func:`summary_rows` and :func:`weighted_rows`."""
    a = (1 - hdi_prob) / 2
    lo_name, hi_name = f"hdi_{100 * a:g}%", f"hdi_{100 * (1 - a):g}%"
    return ["type", "p_type", "mean", "sd", lo_name, hi_name, "ess", "ess_theta", "map", "period"]


def weighted_rows(kind, prior, th, w, i_map, hdi_prob: float = 0.94, p_type: float = np.nan):
    """One type's rows of :func:`summary_rows` from weighted draws θ (n, p), w (n,) (sum
    1), the MAP draw's index ``i_map`` and the type's posterior ``p_type`` — the bank's
    pooled particles, or an importance sampler's draws (:mod:`mechppl.inference.refine`):
    ``(index, rows, columns)``."""
    cols = _row_columns(hdi_prob)
    lo_name, hi_name = cols[4], cols[5]
    ess = 1.0 / float(np.sum(w * w))
    # θ is static and inherited, so copies share it: the weight per distinct θ
    _, inv = np.unique(th, axis=0, return_inverse=True)
    s_theta = np.bincount(inv.ravel(), weights=w)
    ess_theta = 1.0 / float(np.sum(s_theta * s_theta))
    periods = _param_periods(kind, prior)
    summaries = {}
    axis = None
    if kind.axis_params is not None:  # n ~ −n: fold, then summarise (circular.py)
        th, axis = fold_axes(kind, th, w, hdi_prob)
    for j, pname in enumerate(kind.param_names):
        summaries[pname] = summarise(th[:, j], w, periods[j], mode=th[i_map, j], prob=hdi_prob)
    if axis is not None:  # the chart of the mean axis, not a mean of the chart
        for j, v in zip(kind.axis_params, angles_from_unit(axis.axis), strict=True):
            ps = summaries[kind.param_names[j]]
            v = v if ps.period is None else ps.mode + float(wrap(v - ps.mode, ps.period))
            summaries[kind.param_names[j]] = ps._replace(mean=v)
        summaries.update(axis_rows(kind, th, w, axis, i_map, hdi_prob))
    index, rows = [], []
    for pname, ps in summaries.items():
        index.append(f"{kind.name}.{pname}")
        rows.append(
            {
                "type": kind.name,
                "p_type": float(p_type),
                "mean": ps.mean,
                "sd": ps.sd,
                lo_name: ps.lo,
                hi_name: ps.hi,
                "ess": ess,
                "ess_theta": ess_theta,
                "map": ps.mode,
                "period": np.nan if ps.period is None else ps.period,
            }
        )
    return index, rows, cols


def to_inference_data(
    bank: ParticleBank,
    state,
    *,
    key=None,
    resample: bool = True,
    evidence: EvidenceEstimate | None = None,
):
    """The weighted sample as ArviZ ``InferenceData``, one chain per replicate.

    Args:
        bank: the bank.
        state: one state (one chain), or R independent replicates — the batched state of
            :meth:`ParticleBank.run_replicates` or a list of states — as R chains. With
            R ≥ 2, ``az.summary`` gives a real ``r_hat`` and no single-chain shape
            warning, and the disagreement between replicates enters its ESS.
        key: PRNG key of the resampling (default ``key(0)``).
        resample: draws are an equally weighted systematic resample of each chain's
            particles (what ArviZ's summaries assume); ``False``: the raw particles.
        evidence: optional :class:`EvidenceEstimate` whose ``se`` is exported.

    Groups:
        ``posterior``: one variable ``"<type>.<param>"`` per parameter of every type with
            parameters, dims (chain=R, draw=n).
        ``sample_stats``: ``"log_weight.<type>"`` (chain, draw), the normalised log
            weights of the draws above (uniform after resampling).
        ``particles``: the raw particles ``"<type>.<param>"`` and their normalised
            ``"log_weight.<type>"``, dims (chain, particle) — what :func:`weighted_summary`
            summarises.
        ``log_evidence``: ``log_evidence``, ``posterior``, ``ess`` (the bank's 1/Σ W²)
            over dims (chain, type), ``log_evidence_se`` over ``type`` (if ``evidence``
            is given); attribute ``n_unexplained`` (worst chain).

    A circular parameter's draws (``posterior`` group) are its values in the branch of
    the pooled MAP particle, m + wrap(θ − m) over [m − P/2, m + P/2) with the type's period
    P (variable attributes ``period``, ``branch``), so ``az.summary``'s mean and HDI are
    those of the circle for a posterior narrower than a period; the ``particles`` group
    keeps the raw values.

    ArviZ's ``ess_bulk`` of resampled draws is not the particle ESS: copies of one
    particle look like independent draws. Read ``log_evidence.ess`` or
    :func:`weighted_summary` for what the bank knows.
    """
    import arviz as az
    import xarray as xr

    from mechppl.inference.resampling import systematic

    states = replicate_states(state)
    r, n = len(states), bank.n_particles
    key = jax.random.key(0) if key is None else key
    keys = jax.random.split(key, r * bank.n_types).reshape(r, bank.n_types)
    draws, stats, raw = {}, {}, {}
    for h, kind in enumerate(bank.types):
        th_d, lw_d, th_r, lw_r = [], [], [], []
        periods = _param_periods(kind, bank.prior_of(h)) if kind.n_params else []
        if any(p is not None for p in periods):  # the pooled MAP particle's branch
            th_all, _, i_map = pooled_particles(bank, states, h)
            modes = th_all[i_map]
        for c, s in enumerate(states):
            tp = s.types[h]
            th = np.asarray(tp.theta, dtype=float)
            lw = np.asarray(tp.log_w, dtype=float)
            lw = lw - np_logsumexp(lw) if np.any(np.isfinite(lw)) else np.full(n, -math.log(n))
            th_r.append(th)
            lw_r.append(lw)
            if resample and np.isfinite(float(tp.log_z)):
                anc = np.asarray(systematic(keys[c, h], jnp.exp(tp.log_w), n))
                th_d.append(th[anc])
                lw_d.append(np.full(n, -math.log(n)))
            else:
                th_d.append(th)
                lw_d.append(lw)
        stats[f"log_weight.{kind.name}"] = (("chain", "draw"), np.stack(lw_d))
        raw[f"log_weight.{kind.name}"] = (("chain", "particle"), np.stack(lw_r))
        for j, p in enumerate(kind.param_names):
            d = np.stack([t[:, j] for t in th_d])
            if periods[j] is None:
                draws[f"{kind.name}.{p}"] = (("chain", "draw"), d)
            else:  # on its circle: read in the MAP's branch, so linear summaries hold
                per, m0 = periods[j], float(modes[j])
                attrs = {"period": per, "branch": (m0 - per / 2, m0 + per / 2)}
                draws[f"{kind.name}.{p}"] = (("chain", "draw"), m0 + wrap(d - m0, per), attrs)
            raw[f"{kind.name}.{p}"] = (("chain", "particle"), np.stack([t[:, j] for t in th_r]))
    coords = {"chain": np.arange(r), "draw": np.arange(n)}
    names = list(bank.hypothesis_names)
    ev = {
        "log_evidence": (
            ("chain", "type"),
            np.stack([np.asarray(bank.log_evidence(s), dtype=float) for s in states]),
        ),
        "posterior": (
            ("chain", "type"),
            np.stack([np.asarray(bank.posterior(s), dtype=float) for s in states]),
        ),
        "ess": (
            ("chain", "type"),
            np.stack([np.asarray(bank.ess(s), dtype=float) for s in states]),
        ),
    }
    if evidence is not None:
        ev["log_evidence_se"] = (("type",), np.asarray(evidence.se, dtype=float))
    n_unexpl = max(int(s.n_unexplained) for s in states)
    with warnings.catch_warnings():
        # ArviZ warns that the extra groups are not in its schema
        warnings.simplefilter("ignore", UserWarning)
        return az.InferenceData(
            posterior=xr.Dataset(draws, coords=coords),
            sample_stats=xr.Dataset(stats, coords=coords),
            particles=xr.Dataset(raw, coords={"chain": np.arange(r), "particle": np.arange(n)}),
            log_evidence=xr.Dataset(
                ev,
                coords={"chain": np.arange(r), "type": names},
                attrs={"n_unexplained": int(n_unexpl)},
            ),
        )


__all__ = [
    "EvidenceEstimate",
    "MIN_LINEAGES",
    "evidence_from_replicates",
    "evidence_table",
    "pooled_log_evidence",
    "pooled_posterior_interval",
    "replicate_evidence",
    "single_run_evidence",
    "single_run_log_evidence_se",
    "to_inference_data",
    "weighted_hdi",
    "summary_rows",
    "weighted_summary",
]
