"""Leave-one-out cross-validation beside the evidence (thesis §4.2; docs/analysis.md).

The evidence and LOO score different predictive questions about the same observations:

* log p(o_1:T | M) = Σ_t log p(o_t | o_<t, M) — every observation predicted from the ones
  *before* it, the first from the prior alone. The prior predictive terms are where the
  Occam factor lives (thesis §4.2.2): a model that spreads its prior over more observation
  space pays for it, however well it fits once it has seen data.
* elpd_loo = Σ_t log p(o_t | o_−t, M) — every observation predicted from *all the others*.
  With T ≥ 2 no term is a prior predictive, so prior width barely matters; what is left of
  complexity is the small extra predictive spread of a posterior over more parameters
  (≈ 1/2 nat per parameter, the AIC-like p_loo).

So they agree when one model fits and the other does not, and disagree when the models fit
alike but differ in prior volume: the evidence then prefers the model whose prior wastes
less of the observation space (the projection example, a tangent prismatic against a
revolute door near the origin), LOO calls it a tie. With a single observation (SPEC §8's
worked examples) LOO's leave-one-out predictive *is* the prior predictive, so
elpd_loo = log p(o | M) exactly and the two cannot disagree — the chapter-4 examples are
therefore made sequential here: T repeated observations of the same static configuration
(:func:`static_iid_fit`), and short push sequences of the closed-form mechanism types
(:func:`grid_loo` for the exact numbers, :func:`mechppl.inference.mcmc.sample_posterior` for
the NUTS fits that ``az.loo`` reads).

:func:`loo_beside_evidence` puts PSIS-LOO (``az.loo``, ``az.compare``) of fitted models beside
their log evidence in one table, with the exact leave-one-out value where it is known.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from scipy import stats
from scipy.special import log_ndtr, logsumexp

from mechppl.analysis.static import StaticModel


class StaticFit(NamedTuple):
    """A static model fitted to T observations (exact posterior draws).

    Attributes:
        idata: ArviZ ``InferenceData``: ``posterior`` ``theta`` (chain, draw, d),
            ``log_likelihood`` ``obs`` (chain, draw, T) = log p(o_t | θ).
        log_evidence: log p(o_1:T | M) [nats; densities in m⁻²ᵀ], closed form.
        exact_loo: (T,) log p(o_t | o_−t, M), closed form (log Z − log Z_−t).
    """

    idata: object
    log_evidence: float
    exact_loo: np.ndarray


# ---------------------------------------------------------------- static, T observations
def _axis_aligned(model: StaticModel) -> np.ndarray:
    if not model.affine or model.weight is not None:
        raise ValueError(f"{model.name}: static_iid_fit needs an affine model with a uniform prior")
    a = np.asarray(model.matrix, float)
    if np.any((a != 0).sum(1) > 1):
        raise ValueError(
            f"{model.name}: each observation coordinate must depend on at most one parameter"
        )
    return a


def _check_iid(observations, sigma) -> tuple[np.ndarray, float]:
    o = np.asarray(observations, float)
    if o.ndim != 2 or o.shape[1] != 2 or o.shape[0] < 1 or not np.all(np.isfinite(o)):
        raise ValueError(f"observations must be finite with shape (T, 2); got {o.shape}")
    s = float(sigma)
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"sigma must be positive; got {sigma!r}")
    return o, s


def _static_parts(model: StaticModel, o: np.ndarray, sigma: float):
    """Per parameter j: (precision-sum S_j, B_j, C_j, scalar count m_j); and the constant
    log likelihood of the coordinates no parameter reaches."""
    a = _axis_aligned(model)
    r = o - np.asarray(model.offset)  # (T, 2) residual before A θ
    parts = []
    for j in range(model.dim):
        k = np.nonzero(a[:, j])[0]
        s_j = o.shape[0] * float(np.sum(a[k, j] ** 2))
        b_j = float(np.sum(r[:, k] * a[k, j]))
        c_j = float(np.sum(r[:, k] ** 2))
        parts.append((s_j, b_j, c_j, o.shape[0] * k.size))
    free_rows = np.nonzero(~np.any(a != 0, axis=1))[0]
    const = float(stats.norm.logpdf(r[:, free_rows], 0.0, sigma).sum())
    return parts, const


def static_log_evidence(model: StaticModel, observations, sigma: float) -> float:
    """log p(o_1:T | M) for T i.i.d. observations o_t ~ N(Aθ + b, σ² I), θ ~ U(box).

    Closed form (each θ_j is a truncated Gaussian integral; ``model`` axis-aligned: every
    observation coordinate depends on at most one θ_j). Observations (T, 2) [m], σ [m].
    """
    o, s = _check_iid(observations, sigma)
    parts, const = _static_parts(model, o, s)
    total = const - math.log(model.volume)
    for j, (s_j, b_j, c_j, m_j) in enumerate(parts):
        lo, hi = model.lower[j], model.upper[j]
        mu, sd = b_j / s_j, s / math.sqrt(s_j)
        mass = _log_diff_ndtr((lo - mu) / sd, (hi - mu) / sd)
        total += (
            -0.5 * m_j * math.log(2 * math.pi * s**2)
            - (c_j - b_j**2 / s_j) / (2 * s**2)
            + 0.5 * math.log(2 * math.pi * sd**2)
            + mass
        )
    return float(total)


def _log_diff_ndtr(a: float, b: float) -> float:
    """log(Φ(b) − Φ(a)), a < b, stable in both tails."""
    if a > 0:  # upper tail: Φ(b) − Φ(a) = Φ(−a) − Φ(−b)
        a, b = -b, -a
    lb, la = log_ndtr(b), log_ndtr(a)
    return float(lb + np.log1p(-np.exp(la - lb)))


def static_iid_fit(
    model: StaticModel,
    observations,
    sigma: float,
    *,
    num_chains: int = 4,
    num_draws: int = 1000,
    seed: int = 0,
) -> StaticFit:
    """Exact posterior draws of a static model given T i.i.d. observations, for ``az.loo``.

    The posterior of an axis-aligned affine model with a uniform box prior factorises into
    truncated Gaussians, drawn exactly (``scipy.stats.truncnorm``; no MCMC error beyond the
    draws). Observations (T, 2) [m]; σ [m] the Gaussian observation SD (Σ = σ² I).
    """
    o, s = _check_iid(observations, sigma)
    parts, _ = _static_parts(model, o, s)
    rng = np.random.default_rng(seed)
    n = int(num_chains) * int(num_draws)
    cols = []
    for j, (s_j, b_j, _, _) in enumerate(parts):
        mu, sd = b_j / s_j, s / math.sqrt(s_j)
        lo, hi = (model.lower[j] - mu) / sd, (model.upper[j] - mu) / sd
        cols.append(stats.truncnorm.rvs(lo, hi, loc=mu, scale=sd, size=n, random_state=rng))
    theta = np.stack(cols, 1)  # (n, d)
    pred = model.nominal(theta)  # (n, 2)
    ll = stats.norm.logpdf(o[None, :, :], pred[:, None, :], s).sum(-1)  # (n, T)
    import arviz as az

    shape = (int(num_chains), int(num_draws))
    idata = az.from_dict(
        posterior={"theta": theta.reshape(shape + (model.dim,))},
        log_likelihood={"obs": ll.reshape(shape + (o.shape[0],))},
        observed_data={"obs": o},
        dims={"theta": ["param"], "obs": ["step"]},
    )
    log_z = static_log_evidence(model, o, s)
    exact = np.array(
        [
            log_z - static_log_evidence(model, np.delete(o, t, 0), s) if o.shape[0] > 1 else log_z
            for t in range(o.shape[0])
        ]
    )
    return StaticFit(idata, log_z, exact)


# ---------------------------------------------------------------- sequential, exact on a grid
def grid_loo(kind, targets, observations, noise, *, cells=None, nodes: int = 128):
    """Exact log evidence and leave-one-out terms of a closed-form type on θ's grid.

    The quadrature filter's per-step likelihoods ℓ_t(θ_c) (steps independent given θ,
    ``docs/analysis.md``) on the midpoint grid of :func:`mechppl.inference.quadrature.theta_grid`:
    log Z = log Σ_c π_c Π_t e^{ℓ_t(c)}, log p(o_t | o_−t) = log Z − log Z_−t.

    Args:
        kind: free, fixed, revolute or prismatic (or a type).
        targets, observations: (T, 2) [m]; noise: :class:`mechppl.models.Noise`.

    Returns:
        (log_z, loo (T,)) in nats.
    """
    from mechppl.inference.quadrature import sequence_terms, theta_grid

    g = theta_grid(kind, cells)
    ll = np.asarray(
        sequence_terms(kind, g, targets, observations, noise, nodes=nodes).log_lik, float
    )  # (T, G)
    lp = np.asarray(g.log_prior, float)
    tot = ll.sum(0) + lp
    log_z = float(logsumexp(tot))
    loo = np.array([log_z - logsumexp(tot - ll[t]) for t in range(ll.shape[0])])
    return log_z, loo


# ---------------------------------------------------------------- the table
def loo_beside_evidence(
    fits: Mapping,
    log_evidence: Mapping,
    *,
    log_evidence_se: Mapping | None = None,
    exact_loo: Mapping | None = None,
):
    """PSIS-LOO of each fitted model beside its log evidence, one row per model.

    Args:
        fits: name -> ArviZ ``InferenceData`` with a ``log_likelihood`` group (one variable,
            per-observation, (chain, draw, T)), e.g. :func:`static_iid_fit` ``.idata`` or a
            :func:`mechppl.inference.mcmc.sample_posterior` result. Same T for all.
        log_evidence: name -> log p(o | M) [nats]; log_evidence_se: optional name -> se.
        exact_loo: optional name -> (T,) exact log p(o_t | o_−t) (:func:`grid_loo`,
            :class:`StaticFit`), shown as ``exact_loo`` beside the PSIS estimate.

    Returns:
        ``pandas.DataFrame`` indexed by model, sorted by evidence: ``log_evidence``,
        ``log_evidence_se``, ``evidence_rank``, ``d_log_evidence`` (best − this),
        ``elpd_loo``, ``loo_se``, ``p_loo``, ``pareto_k_max``, ``loo_rank``, ``d_loo``
        (``az.compare``'s elpd_diff), ``dse`` (its se), ``exact_loo``; and
        ``.attrs["same_winner"]`` (bool), ``.attrs["compare"]`` (the ``az.compare`` frame).
    """
    import arviz as az
    import pandas as pd

    names = list(fits)
    if len(names) < 2 or set(names) != set(log_evidence):
        raise ValueError("fits and log_evidence must name the same models (at least two)")
    fits = {n: _with_posterior(fits[n]) for n in names}
    cmp = az.compare(fits, ic="loo", method="stacking")
    rows = {}
    for n in names:
        lo = az.loo(fits[n], pointwise=True)
        k = np.asarray(lo.pareto_k, float)
        rows[n] = {
            "log_evidence": float(log_evidence[n]),
            "log_evidence_se": float((log_evidence_se or {}).get(n, 0.0)),
            "elpd_loo": float(lo.elpd_loo),
            "loo_se": float(lo.se),
            "p_loo": float(lo.p_loo),
            "pareto_k_max": float(np.nanmax(k)) if np.any(np.isfinite(k)) else float("nan"),
            "loo_rank": int(cmp.loc[n, "rank"]) + 1,
            "d_loo": float(cmp.loc[n, "elpd_diff"]),
            "dse": float(cmp.loc[n, "dse"]),
            "exact_loo": float(np.sum(exact_loo[n])) if exact_loo and n in exact_loo else np.nan,
        }
    df = pd.DataFrame.from_dict(rows, orient="index")
    best = df["log_evidence"].max()
    df["d_log_evidence"] = best - df["log_evidence"]
    df["evidence_rank"] = df["log_evidence"].rank(ascending=False, method="min").astype(int)
    df = df.sort_values("log_evidence", ascending=False)
    cols = ["log_evidence", "log_evidence_se", "evidence_rank", "d_log_evidence"]
    cols += ["elpd_loo", "loo_se", "exact_loo", "p_loo", "pareto_k_max", "loo_rank", "d_loo"]
    df = df[cols + ["dse"]]
    df.attrs["same_winner"] = bool(
        df.index[df["evidence_rank"] == 1][0] == df.index[df["loo_rank"] == 1][0]
    )
    df.attrs["compare"] = cmp
    return df


def _with_posterior(idata):
    """ArviZ's loo needs a posterior group; a parameter-free fit (fixed: ``method="exact"``)
    has none — give it a constant placeholder with the log likelihood's (chain, draw)."""
    if "posterior" in idata.groups() and len(idata.posterior.data_vars):
        return idata
    import arviz as az

    var = next(iter(idata.log_likelihood.data_vars))
    c, d = idata.log_likelihood[var].shape[:2]
    out = idata.copy()
    if "posterior" in out.groups():
        del out.posterior
    out.add_groups(posterior={"_none": np.zeros((c, d))})
    return out if isinstance(out, az.InferenceData) else idata


def markdown(df, title: str = "") -> str:
    """A :func:`loo_beside_evidence` table as markdown (nats)."""
    head = "| model | log Z | Δ log Z | elpd_loo ± se | exact LOO | p_loo | k̂ max | Δ elpd ± dse |"
    out = ([f"**{title}**", ""] if title else []) + [head, "|---|---|---|---|---|---|---|---|"]
    for n, r in df.iterrows():
        se = f" ± {r.log_evidence_se:.2f}" if r.log_evidence_se > 0 else ""
        ex = f"{r.exact_loo:.2f}" if np.isfinite(r.exact_loo) else "—"
        out.append(
            f"| {n} | {r.log_evidence:.2f}{se} | {r.d_log_evidence:.2f} | "
            f"{r.elpd_loo:.2f} ± {r.loo_se:.2f} | {ex} | {r.p_loo:.2f} | "
            f"{r.pareto_k_max:.2f} | {r.d_loo:.2f} ± {r.dse:.2f} |"
        )
    return "\n".join(out)


__all__ = [
    "StaticFit",
    "grid_loo",
    "loo_beside_evidence",
    "markdown",
    "static_iid_fit",
    "static_log_evidence",
]
