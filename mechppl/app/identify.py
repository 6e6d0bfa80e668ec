"""Identify a mechanism from a recorded robot log (``mechppl identify LOG.csv``).

:func:`identify` runs a filter over a log (:mod:`mechppl.logs`) and returns an
:class:`Identification`: the posterior over mechanism *types* with error bars, the estimated
parameters of every leading type, the one-step-ahead model-quality check of the leading
types (χ² of the standardised residuals and the PIT, as
:func:`mechppl.analysis.model_quality.filter_predictive_check`), and a plain verdict —
including "no hypothesis explains the log" when the filter's unexplained-data count
(``diagnosis``) or the check says so, and "identified" only when the numbers show it
(:func:`verdict_of`: the interval above :data:`IDENTIFIED_LEVEL`, the check passing, no
evidence unreliable; else "leading: … — not yet identified: …").

Filters (``filter=``):

* ``"particle"`` (default) — the particle bank (:class:`~mechppl.inference.ParticleBank`)
  over all six types of the thesis, ``replicates`` independent banks side by side (one
  ``vmap``); error bars from the replicates
  (:func:`~mechppl.inference.evidence.evidence_from_replicates`: pooled log Ẑ ± se, the
  pooled posterior and its 90 % bootstrap interval, the bank's unreliable flags).
  Estimates per type: the MAP particle (largest pooled weight) and the weighted posterior
  mean, sd and HDI (:func:`~mechppl.inference.evidence.weighted_summary`; circular
  parameters on their own circle, :mod:`mechppl.inference.circular`). ``mechppl
  identify``'s bank uses :data:`DEFAULT_PROPOSAL` / :data:`DEFAULT_REJUVENATION`
  (measured, docs/logs.md); ``--proposal`` / ``--rejuvenation`` choose others.
* ``"grid"`` — the exact grid filter over model-parameter pairs (Table 3.3 by default);
  exact, so the error bars are zero; the estimate is each type's MAP pair.
* ``"quadrature"`` — the exact quadrature filter over θ of the simple types (free, fixed,
  revolute, prismatic); the estimate is each type's MAP θ cell; its check uses the exact
  predictive moments (:func:`~mechppl.analysis.model_quality.predictive_check`).

The run is a ``lax.scan`` of ``filt.update`` in chunks of :data:`CHUNK` steps (one jitted
function per filter; a progress bar per phase — the run, then each check — with an ETA
between chunks that leaves out the phase's compile, on logs longer than one
chunk). The key convention is :func:`mechppl.inference.run_filter`'s per replicate, with
replicate r on ``split(key, R)[r]`` — the convention of
:meth:`~mechppl.inference.ParticleBank.run_replicates`, so the two agree (tested).

The command line part (:func:`add_identify_parser`) is registered by :mod:`mechppl.cli`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time
from typing import NamedTuple

import numpy as np

from mechppl.logs import RobotLog

#: the filters of ``mechppl identify --filter`` (any registered kind works in Python)
FILTERS = ("particle", "grid", "quadrature")
#: Steps per jitted chunk of the run; the progress bar shows on logs longer than this.
CHUNK = 128
#: Predictive draws per step of the sampled model-quality check.
CHECK_SAMPLES = 256
#: A check's p-value below this flags the type (as ``predictive_check``'s default).
ALPHA = 0.01
#: Types with a posterior below this are not "leading" (not checked, not drawn).
LEADING_MIN = 1e-3
HYPOTHESIS_SETS = ("table-3.3", "table-3.2")
#: "identified" only when the leading type's posterior interval lies above this
IDENTIFIED_LEVEL = 0.95
#: identify's bank: the proposal and rejuvenation that gave the tightest error bars whose
#: seeds agree on the documented logs (docs/logs.md, benchmarks/bench_identify_options.py)
DEFAULT_PROPOSAL = "adapted"
DEFAULT_REJUVENATION = None
#: the most pushes the MH rejuvenation's likelihood covers in identify's bank
MH_HISTORY_MAX = 256


# ------------------------------------------------------------------------ filters
def make_filter(
    filter: str = "particle",
    *,
    types=None,
    n_particles: int = 2000,
    noise=None,
    hypotheses: str = "table-3.3",
    proposal: str = "bootstrap",
    rejuvenation: str | None = None,
    history: int = 16,
    reliable_min_ess: float | None = None,
):
    """The filter ``identify`` runs, from plain options: the
    :class:`~mechppl.inference.spec.FilterSpec` they describe, built.

    Args:
        filter: ``"particle"``, ``"grid"``, ``"quadrature"`` or a kind added with
            :func:`~mechppl.inference.spec.register_filter` (which gets ``types`` and
            ``noise``).
        types: type names (default: particle all six; grid every type of the hypothesis
            set; quadrature the types with a closed form, ``MechanismType.closed_form``).
        n_particles: particles per type (particle only).
        noise: the filter's ``Noise(sigma_trans, sigma_obs)`` [m] (default: the thesis's
            ch. 5 filter noise for the bank and the quadrature filter, ch. 3 for the grid).
        hypotheses: the grid's model-parameter pairs, ``"table-3.3"`` or ``"table-3.2"``.
        proposal, rejuvenation, history: the bank's (``ParticleBank``; particle only;
            default the bank's own, bootstrap without rejuvenation). ``identify``'s default
            filter and ``mechppl identify`` use :data:`DEFAULT_PROPOSAL` /
            :data:`DEFAULT_REJUVENATION` (adapted, none: on the documented logs the tightest
            error bars that two seeds agree on; docs/logs.md).
        reliable_min_ess: the fewest particles the bank's reweighting ESS may fall to
            before a type is flagged (default the bank's own, 20: the floor is
            max(1 % of n, this); ``ParticleBank.reliable_min_ess``; docs/smc.md,
            "Evidence audit").

    Raises:
        ValueError: an unknown filter, type or hypothesis set, or a type the filter cannot
        represent.
    """
    # lazy: importing this module needs no JAX (the CLI's parsers import it)
    from mechppl.inference.spec import FilterSpec, build_filter
    from mechppl.models import TABLE_3_2, TABLE_3_3, Noise, get_type, resolve_noise
    from mechppl.models.registry import THESIS_TYPES

    kinds = None if types is None else tuple(get_type(t) for t in types)
    if kinds is not None and (not kinds or len({k.name for k in kinds}) != len(kinds)):
        raise ValueError(f"types must be distinct and non-empty; got {list(types)}")
    nz = None if noise is None else Noise(*noise)
    if nz is None and filter in FILTERS:  # the thesis's: ch. 3 for the grid, else ch. 5
        nz = resolve_noise("thesis-ch3" if filter == "grid" else "thesis-ch5").filter
    if filter == "particle":
        spec = FilterSpec(
            "particle",
            kinds or THESIS_TYPES,
            noise=nz,
            n_particles=n_particles,
            proposal=proposal,
            rejuvenation=rejuvenation,
            history=int(history),
            reliable_min_ess=reliable_min_ess,
        )
    elif filter == "grid":
        if hypotheses not in HYPOTHESIS_SETS:
            raise ValueError(
                f"unknown hypothesis set {hypotheses!r}; choose {', '.join(HYPOTHESIS_SETS)}"
            )
        pairs = TABLE_3_3 if hypotheses == "table-3.3" else TABLE_3_2
        if kinds is not None:
            names = {k.name for k in kinds}
            missing = names - {m.kind.name for m in pairs}
            if missing:
                raise ValueError(f"{hypotheses} has no pair of type {', '.join(sorted(missing))}")
            pairs = tuple(m for m in pairs if m.kind.name in names)
        spec = FilterSpec("grid", pairs, noise=nz)
    elif filter == "quadrature":
        closed = closed_form_types()
        kinds = kinds or tuple(get_type(t) for t in closed)
        bad = [k.name for k in kinds if not k.closed_form]
        if bad:
            raise ValueError(
                f"the quadrature filter covers {', '.join(closed)} only; got "
                f"{', '.join(bad)} (use --filter particle for latches)"
            )
        spec = FilterSpec("quadrature", kinds, noise=nz)
    else:  # a registered kind (or an unknown one: build_filter names the known)
        spec = FilterSpec(str(filter), kinds, noise=nz)
    return build_filter(spec)


def closed_form_types() -> tuple[str, ...]:
    """The registered types with a closed-form transition (``MechanismType.closed_form``):
    what the quadrature filter covers, in registration order."""
    from mechppl.models import get_type, type_names

    return tuple(t for t in type_names() if get_type(t).closed_form)


def filter_kind(filt) -> str:
    """The registered kind of a filter object (``"particle"``, ``"grid"``,
    ``"quadrature"``, ...; :func:`mechppl.inference.spec.kind_of`)."""
    from mechppl.inference.spec import kind_of

    return kind_of(filt)


def __getattr__(name: str):
    if name == "QUADRATURE_TYPES":  # kept one release: the closed-form types
        import warnings

        warnings.warn(
            "mechppl.app.identify.QUADRATURE_TYPES is deprecated; use closed_form_types() "
            "(MechanismType.closed_form)",
            DeprecationWarning,
            stacklevel=2,
        )
        return closed_form_types()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def type_names(filt) -> tuple[str, ...]:
    """The distinct mechanism types of a filter's hypotheses, in first-seen order."""
    return tuple(dict.fromkeys(filt.hypothesis_types))


def type_posterior(filt, posterior) -> np.ndarray:
    """Sum a posterior over hypotheses (..., H) into one over types (..., K)."""
    p = np.asarray(posterior, dtype=float)
    names = type_names(filt)
    idx = np.array([names.index(t) for t in filt.hypothesis_types])
    out = np.zeros(p.shape[:-1] + (len(names),))
    for h, k in enumerate(idx):
        out[..., k] += p[..., h]
    return out


# ---------------------------------------------------------------------- the run
def _jitted():
    """The jitted chunk functions (made once, lazily: importing this module needs no JAX)."""
    global _CHUNK_RUN, _CHUNK_CHECK
    if _CHUNK_RUN is not None:
        return _CHUNK_RUN, _CHUNK_CHECK
    import jax
    import jax.numpy as jnp

    def keep(mask, new, old):
        return jax.tree_util.tree_map(lambda a, b: jnp.where(mask, a, b), new, old)

    def run_chunk(filt, keys, state, targets, observations, mask):
        """One replicate: ``filt.update`` over a chunk; masked steps keep the state. Per
        step: the posterior over hypotheses and (the bank) each type's log Ẑ."""
        from mechppl.inference import ParticleBank

        with_evidence = isinstance(filt, ParticleBank)

        def body(s, inp):
            k, tg, ob, m = inp
            s2 = keep(m, filt.update(k, s, tg, ob), s)
            le = filt.log_evidence(s2) if with_evidence else jnp.zeros(())
            return s2, (filt.posterior(s2), le)

        return jax.lax.scan(body, state, (keys, targets, observations, mask))

    def check_chunk(filt, num_samples, carry, targets, observations, mask):
        """The sampled one-step-ahead predictive check over a chunk (one hypothesis space).

        Per step: ``key, ks, ku = split(key, 3)``; ``num_samples`` draws of
        ``sample_observation`` on ``split(ks, num_samples)`` give the predictive's mean,
        covariance and empirical CDF; then ``update`` on ``ku`` — the key use of
        :func:`~mechppl.analysis.model_quality.filter_predictive_check`, whose numbers this
        reproduces (tested)."""

        def body(c, inp):
            key, s = c
            tg, ob, m = inp
            key2, ks, ku = jax.random.split(key, 3)
            draws = jax.vmap(lambda k: filt.sample_observation(k, s, tg))(
                jax.random.split(ks, num_samples)
            )
            draws = draws.astype(ob.dtype)
            mu = jnp.mean(draws, 0)
            d = draws - mu
            cov = d.T @ d / (num_samples - 1)
            chol = jnp.linalg.cholesky(cov)
            res = jax.scipy.linalg.solve_triangular(chol, ob - mu, lower=True)
            pit = jnp.mean(draws < ob, 0)
            s2 = filt.update(ku, s, tg, ob)
            step = _log_marginal(filt, s2) - _log_marginal(filt, s)
            new = keep(m, (key2, s2), (key, s))
            return new, (res, pit, step)

        return jax.lax.scan(body, carry, (targets, observations, mask))

    def run_chunks(filt, keys, states, targets, observations, mask):
        """``run_chunk`` vmapped over replicates (keys and states (R, ...))."""
        one = functools.partial(run_chunk, filt)
        return jax.vmap(one, in_axes=(0, 0, None, None, None))(
            keys, states, targets, observations, mask
        )

    _CHUNK_RUN = jax.jit(run_chunks, static_argnums=0)
    _CHUNK_CHECK = jax.jit(check_chunk, static_argnums=(0, 1))
    return _CHUNK_RUN, _CHUNK_CHECK


_CHUNK_RUN = None
_CHUNK_CHECK = None


def _log_marginal(filt, state):
    """log p(o_1:t) of the filter's whole hypothesis space (its prior over hypotheses)."""
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    from mechppl.inference.base import HasLogMarginal, HasTypePrior

    if isinstance(filt, HasLogMarginal):
        return filt.log_marginal_likelihood(state)
    le = filt.log_evidence(state)
    lp = filt.log_type_prior() if isinstance(filt, HasTypePrior) else -jnp.log(le.shape[0])
    return logsumexp(lp + le)


def _advance(bar, n: int, *, compiled: bool) -> None:
    """Advance the progress ``bar`` by ``n`` steps. The first chunk of a phase includes
    its compile (seconds to a minute): those steps are counted but not timed, and the bar's
    rate restarts after them, so its ETA is the steady rate's, not hours."""
    if bar is None:
        return
    if not compiled:
        bar.update(n)
        return
    bar.n += n
    with contextlib.suppress(AttributeError, ImportError):  # tqdm's rate: its EMAs
        from tqdm.std import EMA

        bar.last_print_n = bar.n
        bar.last_print_t = bar._time()
        bar._ema_dn, bar._ema_dt = EMA(bar.smoothing), EMA(bar.smoothing)


def _chunks(n: int, chunk: int):
    """(start, stop) of each chunk; the last is padded to ``chunk`` by the caller."""
    return [(a, min(a + chunk, n)) for a in range(0, n, chunk)]


def _pad(a: np.ndarray, size: int) -> np.ndarray:
    if a.shape[0] == size:
        return a
    pad = np.zeros((size - a.shape[0],) + a.shape[1:], dtype=a.dtype)
    return np.concatenate([a, pad])


class ReplicatedRun(NamedTuple):
    """What :func:`run_log` returns.

    Attributes:
        states: the final states, batched (R, ...).
        posterior: (R, T+1, H) posterior over hypotheses, row 0 the prior.
        log_evidence: (R, T+1, H) each type's log Ẑ after each step (the bank; row 0 is
            0), ``None`` for the exact filters.
    """

    states: object
    posterior: np.ndarray
    log_evidence: np.ndarray | None = None


def run_log(
    filt, key, targets, observations, replicates: int = 1, *, chunk=CHUNK, bar=None, skip=()
):
    """Run ``filt`` over a recorded sequence, ``replicates`` times (vmapped), in chunks.

    Replicate r uses ``split(key, replicates)[r]`` as :func:`mechppl.inference.run_filter`'s
    key (``k_init, k_steps = split(key_r)``; step t on ``split(k_steps, T)[t]``), so it
    reaches the states of ``run_filter`` (and of ``ParticleBank.run_replicates``).

    Args:
        filt: any filter (a hashable ``BeliefFilter``).
        key: PRNG key.
        targets, observations: (T, 2) [m].
        replicates: R ≥ 1.
        chunk: steps per jitted call (static: one compile serves every chunk).
        bar: optional ``tqdm`` bar advanced by the steps done.
        skip: 0-based rows whose update is skipped (the state kept; the same keys and
            compiled shapes as the full run: the posterior without those rows).

    Returns:
        :class:`ReplicatedRun`.
    """
    import jax
    import jax.numpy as jnp

    run_chunk, _ = _jitted()
    dt = jnp.dtype(getattr(filt, "dtype", None) or jnp.result_type(float))
    tg = np.asarray(targets, dtype=dt)
    ob = np.asarray(observations, dtype=dt)
    T = tg.shape[0]
    c = int(min(chunk, T))
    keys = jax.random.split(key, int(replicates))
    k0, ks = jax.vmap(jax.random.split, out_axes=1)(keys)
    states = jax.vmap(filt.init)(k0)
    step_keys = np.asarray(jax.vmap(lambda k: jax.random.split(k, T))(ks))  # (R, T, 2)
    first = np.asarray(jax.vmap(filt.posterior)(states))[:, None]
    posts, evs = [first], [np.zeros(first.shape)]
    use = np.ones(T, bool)
    use[list(skip)] = False
    for a, b in _chunks(T, c):
        mask = _pad(use[a:b], c)
        states, (p, le) = run_chunk(
            filt,
            jnp.asarray(np.stack([_pad(k[a:b], c) for k in step_keys])),
            states,
            jnp.asarray(_pad(tg[a:b], c)),
            jnp.asarray(_pad(ob[a:b], c)),
            jnp.asarray(mask),
        )
        posts.append(np.asarray(p)[:, : b - a])
        evs.append(np.asarray(le, dtype=float)[:, : b - a])
        _advance(bar, b - a, compiled=a == 0)
    from mechppl.inference import ParticleBank

    ev = np.concatenate(evs, axis=1) if isinstance(filt, ParticleBank) else None
    return ReplicatedRun(states, np.concatenate(posts, axis=1).astype(float), ev)


# ------------------------------------------------------------- model-quality check
def sampled_check(
    filt,
    key,
    targets,
    observations,
    *,
    num_samples=CHECK_SAMPLES,
    alpha=ALPHA,
    chunk=CHUNK,
    bar=None,
):
    """The one-step-ahead predictive check of one hypothesis space (e.g. one type).

    The numbers of :func:`~mechppl.analysis.model_quality.filter_predictive_check` (same key
    use), as one jitted scan in chunks instead of a Python loop over steps.

    Returns:
        :class:`~mechppl.analysis.model_quality.ModelCheck`.
    """
    import jax
    import jax.numpy as jnp
    from scipy import stats

    from mechppl.analysis.model_quality import ModelCheck

    _, check_chunk = _jitted()
    dt = jnp.dtype(getattr(filt, "dtype", None) or jnp.result_type(float))
    tg = np.asarray(targets, dtype=dt)
    ob = np.asarray(observations, dtype=dt)
    T = tg.shape[0]
    c = int(min(chunk, T))
    key, k0 = jax.random.split(key)
    carry = (key, filt.init(k0))
    res, pit, steps = [], [], []
    for a, b in _chunks(T, c):
        carry, (r, p, s) = check_chunk(
            filt,
            int(num_samples),
            carry,
            jnp.asarray(_pad(tg[a:b], c)),
            jnp.asarray(_pad(ob[a:b], c)),
            jnp.asarray(_pad(np.ones(b - a, bool), c)),
        )
        res.append(np.asarray(r, float)[: b - a])
        pit.append(np.asarray(p, float)[: b - a])
        steps.append(np.asarray(s, float)[: b - a])
        _advance(bar, b - a, compiled=a == 0)
    res, pit, steps = np.concatenate(res), np.concatenate(pit), np.concatenate(steps)
    chi2 = float(np.sum(res**2))
    p = float(stats.chi2.sf(chi2, res.size)) if np.isfinite(chi2) else 0.0
    pk = float(stats.kstest(pit.reshape(-1), "uniform").pvalue)
    return ModelCheck(
        res, pit, chi2, res.size, p, pk, float(steps.sum()), steps, bool(p < alpha or pk < alpha)
    )


def _single_type_filter(filt, type_name: str):
    """The filter restricted to one type's hypotheses (what the check runs)."""
    from mechppl.inference import GridFilter, ParticleBank

    if isinstance(filt, ParticleBank):
        h = filt.hypothesis_names.index(type_name)
        pri = None if filt.priors is None else (filt.priors[h],)
        return dataclasses.replace(filt, types=(filt.types[h],), priors=pri, type_prior=None)
    if isinstance(filt, GridFilter):
        pairs = [m for m in filt.hypotheses if m.kind.name == type_name]
        return GridFilter(
            pairs,
            noise=filt.noise,
            resolution=filt.resolution,
            margin=filt.margin,
            controller=filt.controller,
            observation=filt.observation,
            transition=filt.transition,
        )
    raise ValueError(f"no single-type form of {filt!r}")


def model_check(filt, type_name: str, key, targets, observations, *, bar=None):
    """The model-quality check of one type of ``filt`` on a log (a ``ModelCheck``)."""
    from mechppl.inference import QuadratureFilter

    if isinstance(filt, QuadratureFilter):
        from mechppl.analysis.model_quality import predictive_check

        i = filt.hypothesis_names.index(type_name)
        out = predictive_check(
            [type_name],
            targets,
            observations,
            filt.noise,
            grids={type_name: filt.grids[i]},
            nodes=filt.nodes,
            alpha=ALPHA,
        )[type_name]
        if bar is not None:
            bar.update(len(targets))
        return out
    return sampled_check(_single_type_filter(filt, type_name), key, targets, observations, bar=bar)


# ------------------------------------------------------------------ estimates
class TypeEstimate(NamedTuple):
    """The estimate of one type.

    Attributes:
        type: the type's name; probability: its posterior p(type | log).
        map: the most probable single hypothesis of the type (a ``Mechanism``): the MAP
            particle (bank), the MAP pair (grid), the MAP θ cell (quadrature).
        summary: per parameter ``{"mean", "sd", "hdi_lo", "hdi_hi", "map", "unit",
            "period"}`` — the weighted posterior summary in the parameter's unit (bank only;
            ``{}`` otherwise): circular parameters on their own circle (``period``: π for
            the prismatic axis, 2π for α₀; ``None`` for linear ones), everything in the
            MAP's branch, the 94 % HDI the shortest interval holding the MAP
            (:func:`mechppl.inference.circular.summarise`).
        predicted: (T, 2) the noise-free motion of ``map`` under the log's targets [m].
    """

    type: str
    probability: float
    map: object
    summary: dict
    predicted: np.ndarray


def _bank_map(bank, states, h: int):
    """The particle of type ``h`` with the largest pooled weight over replicates."""
    from mechppl.models import Mechanism

    lz = np.array([float(v) for v in np.asarray(states.types[h].log_z)])  # (R,)
    fin = np.isfinite(lz)
    wr = np.where(fin, np.exp(lz - (np.max(lz[fin]) if fin.any() else 0.0)), 0.0)
    wr = wr / wr.sum() if wr.sum() > 0 else np.full(lz.shape, 1.0 / lz.size)
    lw = np.asarray(states.types[h].log_w, dtype=float)  # (R, n)
    w = np.exp(lw - np.max(lw, axis=1, keepdims=True))
    w = w / w.sum(axis=1, keepdims=True) * wr[:, None]
    r, i = np.unravel_index(int(np.argmax(w)), w.shape)
    theta = np.asarray(states.types[h].theta, dtype=float)[r, i]
    return Mechanism(bank.types[h], tuple(theta), label=f"MAP particle ({bank.types[h].name})")


def _estimates(filt, kind: str, states, tpost, order, leading, targets):
    from mechppl.metric import noise_free_handles
    from mechppl.models import Mechanism

    names = type_names(filt)
    out = []
    summary_table = None
    if kind == "particle":
        from mechppl.inference.evidence import weighted_summary

        summary_table = weighted_summary(filt, states)
    final = _first(states) if kind != "particle" else None
    for k in order[:leading]:
        name = names[k]
        summary = {}
        if kind == "particle":
            h = filt.hypothesis_names.index(name)
            mech = _bank_map(filt, states, h)
            rows = summary_table[summary_table["type"] == name]
            cols = list(summary_table.columns)
            units = dict(zip(mech.kind.param_names, mech.kind.param_units, strict=True))
            for idx, row in rows.iterrows():
                pname = idx.split(".", 1)[1]
                summary[pname] = {
                    "mean": float(row["mean"]),
                    "sd": float(row["sd"]),
                    "hdi_lo": float(row[cols[4]]),
                    "hdi_hi": float(row[cols[5]]),
                    "map": float(row["map"]),
                    "unit": units[pname],
                    "period": None if not np.isfinite(row["period"]) else float(row["period"]),
                }
            if summary:  # the MAP in the summary's branch (the same particle)
                theta = [summary[p]["map"] for p in mech.kind.param_names]
                mech = Mechanism(mech.kind, tuple(theta), label=mech.label)
        elif kind == "grid":
            post = np.asarray(filt.posterior(final), dtype=float)
            cand = [h for h, t in enumerate(filt.hypothesis_types) if t == name]
            mech = filt.hypotheses[max(cand, key=lambda h: post[h])]
        else:
            i = filt.hypothesis_names.index(name)
            j = int(np.argmax(np.asarray(final.log_w[i])))
            theta = np.asarray(filt.grids[i].theta[j], dtype=float)
            mech = Mechanism(filt.kinds[i], tuple(theta), label=f"MAP cell ({name})")
        pred = noise_free_handles(mech, targets, filt.controller)
        out.append(TypeEstimate(name, float(tpost[k]), mech, summary, pred))
    return out


def _first(states):
    import jax

    return jax.tree_util.tree_map(lambda a: a[0], states)


# ------------------------------------------------------------------ the result
class Identification(NamedTuple):
    """The result of :func:`identify`.

    Attributes:
        log: the :class:`~mechppl.logs.RobotLog`.
        filter: ``"particle"``, ``"grid"`` or ``"quadrature"``; filt: the filter object.
        types: (K,) type names.
        posterior, posterior_lo, posterior_hi: (K,) p(type | log) and its interval
            (``level``; lo = hi = posterior for the exact filters).
        log_evidence, log_evidence_se: (K,) log p(log | type) [nats] and its standard error.
        level: the interval's probability; replicates: R.
        trace: (T+1, K) the type posterior after each step, pooled as ``posterior`` is
            (the posterior of the replicates' pooled evidence; row T is ``posterior``).
        trace_lo, trace_hi: (T+1, K) its ``level`` interval (the same bootstrap as
            ``posterior_lo/hi``; at most :data:`TRACE_BANDS` steps computed, the others
            interpolated; equal to ``trace`` for the exact filters).
        estimates: :class:`TypeEstimate` of each leading type, most probable first.
        checks: type -> :class:`~mechppl.analysis.model_quality.ModelCheck`.
        n_unexplained: steps no hypothesis explained (worst replicate); diagnosis: the
            filter's one-line reading ("" for the quadrature filter, which has none).
        explained: False when no hypothesis explains the log; verdict: the plain sentence.
        table: the evidence table (text); seed; seconds: wall time of the work.
        outliers: :class:`~mechppl.analysis.outliers.Outliers` (rows no checked type
            explains, the posterior with and without them) or None.
        unreliable: (K,) bool, the types whose evidence the bank flagged unreliable in some
            replicate (:meth:`~mechppl.inference.ParticleBank.unreliable`; all False for
            the exact filters).
        identified: True only when the leading type's interval lies above
            :data:`IDENTIFIED_LEVEL`, its model-quality check passes and no type's evidence
            is flagged unreliable (:func:`verdict_of`).
    """

    log: RobotLog
    filter: str
    filt: object
    types: tuple
    posterior: np.ndarray
    posterior_lo: np.ndarray
    posterior_hi: np.ndarray
    log_evidence: np.ndarray
    log_evidence_se: np.ndarray
    level: float
    replicates: int
    trace: np.ndarray
    estimates: list
    checks: dict
    n_unexplained: int
    diagnosis: str
    explained: bool
    verdict: str
    table: str
    seed: int
    seconds: float
    outliers: object = None
    trace_lo: np.ndarray | None = None
    trace_hi: np.ndarray | None = None
    unreliable: np.ndarray | None = None
    identified: bool = False


def identify(
    log: RobotLog,
    filt=None,
    *,
    seed: int = 0,
    replicates: int = 8,
    check_top: int = 3,
    level: float = 0.9,
    progress: bool = False,
) -> Identification:
    """Identify the mechanism behind a recorded log.

    Args:
        log: a validated :class:`~mechppl.logs.RobotLog` (:func:`mechppl.logs.read_log`).
        filt: the filter (default :func:`make_filter`'s particle bank over the six types,
            with :data:`DEFAULT_PROPOSAL` and :data:`DEFAULT_REJUVENATION`).
        seed: PRNG seed (the same seed gives the same result).
        replicates: independent banks for the error bars (particle: ≥ 2; the exact filters
            run once).
        check_top: run the model-quality check on this many leading types (0: none).
        level: the posterior interval's probability.
        progress: show a progress bar (stderr) on logs longer than :data:`CHUNK` steps.

    Returns:
        :class:`Identification`.
    """
    import jax

    from mechppl.inference.evidence import (
        EvidenceEstimate,
        evidence_from_replicates,
        evidence_table,
    )

    t0 = time.perf_counter()
    if filt is None:
        filt = make_filter(proposal=DEFAULT_PROPOSAL, rejuvenation=DEFAULT_REJUVENATION)
    kind = filter_kind(filt)
    R = int(replicates) if kind == "particle" else 1
    if kind == "particle" and R < 2:
        raise ValueError(f"replicates must be at least 2 for error bars; got {replicates}")
    if not 0 < float(level) < 1:
        raise ValueError(f"level must be in (0, 1); got {level!r}")
    tg, ob = log.targets, log.observations
    T = tg.shape[0]
    names = type_names(filt)
    n_check = max(0, min(int(check_top), len(names)))

    def phase_bar(desc):  # one bar per phase: each ETA is its phase's, after its compile
        if not (progress and T > CHUNK):
            return None
        from tqdm.auto import tqdm

        return tqdm(total=T, unit="step", desc=desc, leave=False)

    bar = phase_bar("identify: filter")
    try:
        key = jax.random.PRNGKey(int(seed))
        k_run, k_check = jax.random.split(key)
        run = run_log(filt, k_run, tg, ob, R, bar=bar)
        states = run.states
        n_unexp = getattr(states, "n_unexplained", None)
        n_unexplained = 0 if n_unexp is None else int(np.max(np.asarray(n_unexp)))
        if kind == "particle":  # the batched state: its unreliable flags come along
            est = evidence_from_replicates(filt, states, level, n_unexplained=n_unexplained)
        else:
            final = _first(states)
            if kind == "grid":
                lz_t = np.asarray(filt.type_log_evidence(final), dtype=float)
                post = np.asarray(filt.type_posterior(final), dtype=float)
            else:
                lz_t = np.asarray(filt.log_evidence(final), dtype=float)
                post = np.asarray(filt.posterior(final), dtype=float)
            est = EvidenceEstimate(
                names,
                lz_t,
                np.zeros_like(lz_t),
                post,
                post,
                post,
                float(level),
                f"exact {kind}",
                1,
                n_unexplained,
            )
        table = evidence_table(est)
        tpost = np.asarray(est.posterior, dtype=float)
        unreliable = (
            np.zeros(len(names), bool) if est.unreliable is None else np.asarray(est.unreliable)
        )
        trace, trace_lo, trace_hi = _pooled_trace(filt, run, level)
        order = [int(k) for k in np.argsort(-tpost, kind="stable")]
        leading = max(1, sum(1 for k in order if tpost[k] >= LEADING_MIN))
        estimates = _estimates(filt, kind, states, tpost, order, min(leading, 3), tg)
        checks = {}
        ck = jax.random.split(k_check, max(n_check, 1))
        for j, k in enumerate(order[:n_check]):
            if bar is not None:
                bar.close()
            bar = phase_bar(f"identify: check {names[k]} ({j + 1}/{n_check})")
            checks[names[k]] = model_check(filt, names[k], ck[j], tg, ob, bar=bar)
    finally:
        if bar is not None:
            bar.close()
    diagnosis = ""
    if n_unexp is not None:  # the replicates read one log: count its rows (worst replicate)
        worst = int(np.argmax(np.asarray(n_unexp).reshape(-1)))
        diagnosis = filt.diagnosis(jax.tree_util.tree_map(lambda a: a[worst], states))
    outliers = _outliers(filt, kind, k_run, log, R, level, checks, names, tpost)
    if outliers is not None and diagnosis:
        diagnosis += "; " + outliers.note(T)
    explained, identified, verdict = verdict_of(
        names,
        tpost,
        np.asarray(est.posterior_lo, float),
        np.asarray(est.posterior_hi, float),
        order,
        checks,
        n_unexplained,
        diagnosis,
        unreliable=unreliable,
        level=float(level),
        n_steps=T,
    )
    if outliers is not None and not n_unexplained:
        verdict += "; " + outliers.note(T)
    if n_unexplained:
        import warnings

        from mechppl.inference.base import NoHypothesisExplainsData

        warnings.warn(verdict, NoHypothesisExplainsData, stacklevel=2)
    return Identification(
        log,
        kind,
        filt,
        names,
        tpost,
        np.asarray(est.posterior_lo, float),
        np.asarray(est.posterior_hi, float),
        np.asarray(est.log_z, float),
        np.asarray(est.se, float),
        float(level),
        R,
        trace,
        estimates,
        checks,
        n_unexplained,
        diagnosis,
        explained,
        verdict,
        table,
        int(seed),
        time.perf_counter() - t0,
        outliers,
        trace_lo,
        trace_hi,
        unreliable,
        identified,
    )


#: the figure's interval band is computed at most at this many steps (interpolated between)
TRACE_BANDS = 200


def _pooled_trace(filt, run, level):
    """(T+1, K) pooled type posterior after each step and its interval (the bank: the
    pooled evidence of the replicates at each step; the exact filters: the one run)."""
    if run.log_evidence is None:
        tr = type_posterior(filt, run.posterior)[0]
        return tr, tr.copy(), tr.copy()
    from mechppl.inference.evidence import (
        _np_posterior,
        pooled_log_evidence,
        pooled_posterior_interval,
    )

    lp = np.asarray(filt.log_type_prior(), dtype=float)
    ev = run.log_evidence  # (R, T+1, H)
    steps = ev.shape[1]
    trace = np.stack([_np_posterior(lp, pooled_log_evidence(ev[:, t])[0]) for t in range(steps)])
    at = np.unique(np.linspace(0, steps - 1, min(steps, TRACE_BANDS)).round().astype(int))
    band = np.stack([np.stack(pooled_posterior_interval(lp, ev[:, t], level)) for t in at])
    lo = np.stack([np.interp(np.arange(steps), at, band[:, 0, k]) for k in range(lp.size)], 1)
    hi = np.stack([np.interp(np.arange(steps), at, band[:, 1, k]) for k in range(lp.size)], 1)
    trace = type_posterior(filt, trace)
    return (
        trace,
        np.minimum(type_posterior(filt, lo), trace),
        np.maximum(type_posterior(filt, hi), trace),
    )


def _outliers(filt, kind, key, log, R, level, checks, names, tpost):
    """:class:`~mechppl.analysis.outliers.Outliers` of the log, or None."""
    import jax

    from mechppl.analysis.outliers import Outliers, outlier_rows

    rows, pv = outlier_rows(checks, ALPHA)
    if not rows or len(rows) >= log.n_steps:
        return None
    run = run_log(filt, key, log.targets, log.observations, R, skip=rows)
    if kind == "particle":
        from mechppl.inference.evidence import evidence_from_replicates

        lz = np.asarray(jax.vmap(filt.log_evidence)(run.states), dtype=float)
        without = evidence_from_replicates(filt, lz, level).posterior
    elif kind == "grid":
        without = filt.type_posterior(_first(run.states))
    else:
        without = filt.posterior(_first(run.states))
    return Outliers(
        tuple(r + 1 for r in rows), tuple(pv), tpost, np.asarray(without, float), tuple(names)
    )


def _fmt_p(p: float) -> str:
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.1e}"


def _check_note(name: str, c) -> str:
    return (
        f"{name}: χ² = {c.chi2:.1f} on {c.dof} dof (p = {_fmt_p(c.p_value)}), "
        f"PIT p = {_fmt_p(c.pit_p_value)}"
    )


def assess(check) -> str:
    """Read a ``ModelCheck``: ``"fits"``, ``"misfit"`` or ``"overdispersed"``.

    * ``"misfit"`` — the residuals are larger than the model's predictive allows (χ²
      upper-tail p < :data:`ALPHA`), or the PIT values are not uniform (KS p < ALPHA)
      while χ² is not small: the type does not explain the log;
    * ``"overdispersed"`` — χ² lower-tail p < ALPHA: the predictive is *wider* than the
      data (the filter's noise exceeds the world's, e.g. the ch. 5 filter's σ_trans
      0.10 m against a world's 0.025 m). The PIT then piles up in the middle and its KS
      test rejects too, but the type is not contradicted by the log: conservative, not
      wrong;
    * ``"fits"`` — neither.
    """
    from scipy import stats

    if check.p_value < ALPHA:
        return "misfit"
    if float(stats.chi2.cdf(check.chi2, check.dof)) < ALPHA:
        return "overdispersed"
    return "misfit" if check.pit_p_value < ALPHA else "fits"


def check_passes(check) -> bool:
    """Whether a ``ModelCheck`` *passes*: neither its χ² upper-tail p nor its PIT's KS p is
    below :data:`ALPHA` (``ModelCheck.flagged``). An overdispersed check whose PIT is
    uniform passes (the ch. 5 filter's conservative noise on a door); one whose PIT is not
    (a sinusoid through the free body: χ² = 0.8 on 64 dof, PIT p = 4.3e-12) does not: the
    check then cannot say the type explains the log, so nothing is claimed — the type is
    not a misfit either (it is not "no hypothesis explains")."""
    return not (check.p_value < ALPHA or check.pit_p_value < ALPHA)


def _logit(p: float) -> float:
    p = min(max(float(p), 1e-300), 1 - 1e-16)
    return math.log(p) - math.log1p(-p)


def pushes_suggested(p: float, n_steps: int, level: float = IDENTIFIED_LEVEL) -> int | None:
    """About how many more pushes bring the leading type's posterior ``p`` to ``level``,
    extrapolating its log-odds linearly in the pushes (log-odds of a right type grow
    about linearly with the data); ``None`` when the log-odds are not yet in its favour
    (p ≤ 1/2) or there are no pushes. A rough guide, not a guarantee."""
    if n_steps < 1 or p <= 0.5:
        return None
    if p >= level:
        return 0
    return max(1, math.ceil(n_steps * _logit(level) / _logit(p)) - n_steps)


def verdict_of(
    names,
    tpost,
    lo,
    hi,
    order,
    checks,
    n_unexplained,
    diagnosis,
    *,
    unreliable=None,
    level: float = 0.9,
    n_steps: int = 0,
) -> tuple[bool, bool, str]:
    """The plain verdict: ``(explained, identified, sentence)``.

    * "no hypothesis explains the log: …" — the filter counted observations no hypothesis
      explains, or every checked type fails the model-quality check;
    * "identified: X (p, interval) …" — only when the interval's lower bound clears
      :data:`IDENTIFIED_LEVEL` (0.95), X's model-quality check ran and passes
      (:func:`check_passes`: neither p-value below :data:`ALPHA`), and no type's evidence
      is flagged unreliable;
    * otherwise "leading: X (p, interval) — not yet identified: <why>", with the remedy:
      N more pushes (:func:`pushes_suggested`) when p is below the level, more particles or
      replicates when only the error bars are too wide or an evidence is unreliable.
    """
    best = names[order[0]]
    b = order[0]
    pct = f"{100 * level:g}%"
    pb = f"p = {tpost[b]:.3g}, {pct} interval [{lo[b]:.3f}, {hi[b]:.3f}]"
    if n_unexplained > 0:
        return False, False, f"no hypothesis explains the log: {diagnosis}"
    reading = {n: assess(c) for n, c in checks.items()}
    failed = [n for n in checks if reading[n] == "misfit"]
    if checks and len(failed) == len(checks):
        which = "the one checked type" if len(checks) == 1 else f"all {len(checks)} leading types"
        verb = "fails" if len(checks) == 1 else "fail"
        return (
            False,
            False,
            (
                f"no hypothesis explains the log: {which} {verb} the model-quality check "
                f"({'; '.join(_check_note(n, checks[n]) for n in failed)}; p < {ALPHA}); the "
                "posterior only ranks wrong models — check the units, the noise setting "
                "(--sigma-obs, --sigma-trans) or add a mechanism type"
            ),
        )
    flagged = [] if unreliable is None else [names[k] for k in np.flatnonzero(unreliable)]
    why = []
    if lo[b] < IDENTIFIED_LEVEL:
        n_more = pushes_suggested(float(tpost[b]), n_steps)
        if tpost[b] >= IDENTIFIED_LEVEL:
            why.append(
                f"the interval's lower bound {lo[b]:.3f} is below {IDENTIFIED_LEVEL:g}: the "
                "error bars are too wide — more particles (--particles) or replicates "
                "(--replicates) suggested"
            )
        elif n_more is None:
            why.append(
                f"p is below {IDENTIFIED_LEVEL:g} and the log does not yet favour {best}: "
                "more pushes suggested"
            )
        else:
            why.append(
                f"the interval's lower bound {lo[b]:.3f} is below {IDENTIFIED_LEVEL:g}: "
                f"about {n_more} more pushes suggested"
            )
    if flagged:
        why.append(
            f"the evidence of {', '.join(flagged)} is unreliable (the weights collapsed): "
            "more particles (--particles) suggested"
        )
    if not checks:
        why.append("no model-quality check run (--check-top)")
    elif best in failed:
        ok = [n for n in checks if n not in failed]
        why.append(
            f"{best} fails the model-quality check ({_check_note(best, checks[best])}) while "
            f"{', '.join(ok)} pass(es)"
        )
    elif best not in checks:
        why.append(f"{best}'s model-quality check not run (--check-top)")
    elif not check_passes(checks[best]):
        why.append(
            f"{best}'s model-quality check does not pass ({_check_note(best, checks[best])}; "
            f"p < {ALPHA}): the predictive is far wider than the data and the PIT is not "
            "uniform, so the check cannot confirm that it explains the log — check the "
            "noise setting (--sigma-trans, --sigma-obs)"
        )
    if why:
        return True, False, f"leading: {best} ({pb}) — not yet identified: {'; '.join(why)}"
    note = _check_note(best, checks[best])
    if reading[best] == "overdispersed":
        note += "; the predictive is wider than the data: the filter's noise is conservative"
    return (
        True,
        True,
        (f"identified: {best} ({pb}); it explains the log (model-quality check {note})"),
    )


# ------------------------------------------------------------------ reporting
def format_report(ident: Identification) -> str:
    """The human-readable report: the evidence table, estimates, checks and the verdict."""
    lines = [
        f"log: {ident.log.source}, {ident.log.n_steps} pushes",
        f"filter: {describe_filter(ident.filt)}"
        + (f"; {ident.replicates} replicates" if ident.replicates > 1 else "")
        + f"; seed {ident.seed}",
        "",
        "posterior over types"
        + (f" ({100 * ident.level:g}% interval over replicates):" if ident.replicates > 1 else ":"),
        ident.table,
        "",
        "estimated parameters (leading types):",
    ]
    for e in ident.estimates:
        lines.append(f"  {e.type} (p = {e.probability:.3g}): {e.map.describe()}")
        for pname, s in e.summary.items():
            lines.append("      " + _param_line(pname, s))
    if ident.checks:
        lines += ["", f"model-quality check (one-step-ahead predictive; at p < {ALPHA}):"]
        lines += [f"  {c}" for c in check_lines(ident)]
    if ident.n_unexplained:
        lines += ["", f"diagnosis: {ident.diagnosis}"]
    lines += ["", ident.verdict]
    return "\n".join(lines)


def _param_line(pname: str, s: dict) -> str:
    """One parameter's summary line, with its unit (angles also in degrees) and, for a
    circular one, its period."""
    unit = s.get("unit") or ""
    line = (
        f"{pname + (f' [{unit}]' if unit else ''):<16} MAP {s['map']:+.4f}  posterior mean "
        f"{s['mean']:+.4f} ± {s['sd']:.4f}  94% HDI [{s['hdi_lo']:+.4f}, {s['hdi_hi']:+.4f}]"
    )
    if unit == "rad":
        d = np.degrees
        line += (
            f"  (= MAP {d(s['map']):+.1f}°, mean {d(s['mean']):+.1f}° ± {d(s['sd']):.1f}°, "
            f"HDI [{d(s['hdi_lo']):+.1f}°, {d(s['hdi_hi']):+.1f}°]"
        )
        per = s.get("period")
        line += f"; period {'π' if per and abs(per - math.pi) < 1e-9 else '2π'})"
    if not s["hdi_lo"] - 1e-12 <= s["mean"] <= s["hdi_hi"] + 1e-12:
        line += "  [mean outside the HDI: the weight sits on few distinct θ]"
    return line


def check_lines(ident: Identification) -> list[str]:
    """The model-quality check, one line per checked type (the report's and the figure's)."""
    return [f"{_check_note(n, c)}  [{assess(c)}]" for n, c in ident.checks.items()]


def describe_filter(filt) -> str:
    kind = filter_kind(filt)
    nz = filt.noise
    noise = f"sigma_trans {nz.sigma_trans:g} m, sigma_obs {nz.sigma_obs:g} m"
    if kind == "particle":
        return (
            f"particle bank over {', '.join(filt.hypothesis_names)}, "
            f"{filt.n_particles} particles per type, proposal {filt.proposal}, rejuvenation "
            f"{filt.rejuvenation or 'none'}; {noise}"
        )
    if kind == "grid":
        return f"grid filter over {len(filt.hypothesis_names)} pairs; {noise}"
    return f"{kind} filter over {', '.join(filt.hypothesis_names)}; {noise}"


def _finite(v):
    v = float(v)
    return v if math.isfinite(v) else None


def to_json(ident: Identification) -> dict:
    """A JSON-ready dict of the result (``mechppl identify --json``); non-finite
    numbers (a dead type's −∞ log evidence) are ``null``."""
    from mechppl import __version__

    return {
        "mechppl_version": __version__,
        "log": {"source": ident.log.source, "n_steps": ident.log.n_steps},
        "filter": {
            "kind": ident.filter,
            "description": describe_filter(ident.filt),
            "replicates": ident.replicates,
            "seed": ident.seed,
        },
        "types": list(ident.types),
        "posterior": {
            t: {
                "p": _finite(ident.posterior[k]),
                "lo": _finite(ident.posterior_lo[k]),
                "hi": _finite(ident.posterior_hi[k]),
                "log_evidence": _finite(ident.log_evidence[k]),
                "log_evidence_se": _finite(ident.log_evidence_se[k]),
                "unreliable": bool(ident.unreliable[k]) if ident.unreliable is not None else False,
            }
            for k, t in enumerate(ident.types)
        },
        "level": ident.level,
        "identified_level": IDENTIFIED_LEVEL,
        "identified": bool(ident.identified),
        "unreliable": [
            t
            for k, t in enumerate(ident.types)
            if ident.unreliable is not None and ident.unreliable[k]
        ],
        "best": ident.estimates[0].type,
        "estimates": [
            {
                "type": e.type,
                "p": e.probability,
                "map": {
                    "label": e.map.name,
                    "theta": {k: float(v) for k, v in e.map.params.items()},
                },
                "summary": e.summary,
            }
            for e in ident.estimates
        ],
        "checks": {
            n: {
                "chi2": _finite(c.chi2),
                "dof": int(c.dof),
                "p_value": _finite(c.p_value),
                "pit_p_value": _finite(c.pit_p_value),
                "log_score": _finite(c.log_score),
                "flagged": bool(c.flagged),
                "reading": assess(c),
            }
            for n, c in ident.checks.items()
        },
        "n_unexplained": ident.n_unexplained,
        "diagnosis": ident.diagnosis,
        "explained": ident.explained,
        "verdict": ident.verdict,
        "seconds": ident.seconds,
    }


#: one colour per type, the same in every panel of the figure
TYPE_COLORS = {
    "free": "tab:gray",
    "fixed": "tab:brown",
    "revolute": "tab:blue",
    "prismatic": "tab:orange",
    "latch-1": "tab:green",
    "latch-2": "tab:purple",
}
_SPARE_COLORS = ("tab:red", "tab:pink", "tab:olive", "tab:cyan")


def type_color(ident: Identification, name: str) -> str:
    """The colour of type ``name`` in every panel of :func:`identify_figure`."""
    if name in TYPE_COLORS:
        return TYPE_COLORS[name]
    others = [t for t in ident.types if t not in TYPE_COLORS]
    return _SPARE_COLORS[others.index(name) % len(_SPARE_COLORS)] if name in others else "k"


def _param_title(e) -> str:
    """The MAP's parameters with units (angles in rad and degrees)."""
    parts = []
    for (k, v), u in zip(e.map.params.items(), e.map.kind.param_units, strict=True):
        parts.append(
            f"{k} = {v:.3g} rad ({np.degrees(v):.1f}°)" if u == "rad" else f"{k} = {v:.3g} {u}"
        )
    return ", ".join(parts)


def identify_figure(ident: Identification):
    """The verdict and the model-quality check (the report's own sentences, on top); the
    observed path over the workspace; each leading type's predicted motion (its MAP
    hypothesis, noise-free, under the log's targets) with the observations, its pivot or
    axis, and its MAP parameters with units; and the pooled type posterior over the
    pushes with its interval band (``Identification.trace``, ``trace_lo/hi``). One colour
    per type in every panel (:func:`type_color`). The verdict and check Text artists have
    ``gid`` ``"verdict"`` and ``"check"``. Returns a pyplot-free ``Figure``."""
    from mechppl.plotting import draw_mechanism, draw_workspace, new_figure, outside_legend

    est = ident.estimates
    n = 2 + len(est)
    checks = check_lines(ident)
    head = 0.55 + 0.16 * len(checks)  # inches for the verdict and the check
    fig = new_figure((4.2 * n, 4.8 + head))
    top, body = fig.subfigures(2, 1, height_ratios=[head, 4.8])
    top.text(
        0.01,
        0.95,
        ident.verdict,
        ha="left",
        va="top",
        fontsize=9,
        wrap=True,
        gid="verdict",
        weight="bold" if ident.identified else "normal",
    )
    if checks:
        top.text(
            0.01,
            0.95 - 0.4 / head,
            "model-quality check: " + "\n".join(checks),
            ha="left",
            va="top",
            fontsize=7.5,
            gid="check",
        )
    axes = body.subplots(1, n)
    tg, ob = ident.log.targets, ident.log.observations
    path = np.concatenate([np.zeros((1, 2)), ob])
    ax = axes[0]
    draw_workspace(ax, targets=None)
    ax.plot(tg[:, 0], tg[:, 1], "s", mfc="none", mec="r", ms=5, ls="none", label="targets")
    ax.plot(path[:, 0], path[:, 1], "k.-", lw=0.8, ms=4, label="observed path")
    ax.plot([0], [0], "o", mfc="k", mec="g", ms=8, mew=2, ls="none", label="start")
    ax.set_title(f"{ident.log.source}\n{ident.log.n_steps} pushes", fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    outside_legend(ax, where="below", ncol=2)
    k_of = {t: k for k, t in enumerate(ident.types)}
    for j, e in enumerate(est):
        ax = axes[1 + j]
        col = type_color(ident, e.type)
        pred = np.concatenate([np.zeros((1, 2)), e.predicted])
        draw_mechanism(ax, e.map, trajectory=pred, observations=ob, color=col, label=e.type)
        ex = e.map.kind.explicit(np.asarray(e.map.theta))
        if "pivot" in ex:
            px, py = (float(v) for v in ex["pivot"])
            ax.plot(
                [px],
                [py],
                "P",
                color=col,
                mec="k",
                ms=11,
                ls="none",
                label=f"pivot ({px:.3f}, {py:.3f}) m",
            )
        if "angle" in ex and "point" in ex:
            a = float(ex["angle"])
            ax.annotate(
                "",
                xy=(0.25 * np.cos(a), 0.25 * np.sin(a)),
                xytext=(0, 0),
                arrowprops={"arrowstyle": "->", "color": col, "lw": 2},
            )
            ax.plot([], [], color=col, lw=2, label=f"axis {np.degrees(a):.1f}° (mod 180°)")
        k = k_of[e.type]
        ax.set_title(
            f"{e.type}: p = {ident.posterior[k]:.3g} [{ident.posterior_lo[k]:.3f}, "
            f"{ident.posterior_hi[k]:.3f}]"
            + (" [unreliable]" if _flag(ident, k) else "")
            + f"\nMAP: {_param_title(e)}",
            fontsize=8,
        )
        ax.set_xlabel("x [m]")
        outside_legend(ax, where="below", ncol=2)
    ax = axes[-1]
    steps = np.arange(ident.trace.shape[0])
    lo = ident.trace if ident.trace_lo is None else ident.trace_lo
    hi = ident.trace if ident.trace_hi is None else ident.trace_hi
    pct = f"{100 * ident.level:g}%"
    for k, t in enumerate(ident.types):
        col = type_color(ident, t)
        ax.plot(
            steps,
            ident.trace[:, k],
            "-o",
            ms=2,
            lw=1,
            color=col,
            label=t + (" [unreliable]" if _flag(ident, k) else ""),
        )
        if ident.replicates > 1:
            ax.fill_between(steps, lo[:, k], hi[:, k], color=col, alpha=0.15, lw=0)
    ax.axhline(IDENTIFIED_LEVEL, color="k", ls=":", lw=0.8)
    ax.set_xlabel("pushes")
    ax.set_ylabel("p(type | log)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(
        "type posterior over the log"
        + (
            f"\n(pooled over {ident.replicates} replicates, {pct} band)"
            if ident.replicates > 1
            else ""
        )
        + f"; dotted: {IDENTIFIED_LEVEL:g}",
        fontsize=8,
    )
    outside_legend(ax, where="below", ncol=3)
    return fig


def _flag(ident, k) -> bool:
    return ident.unreliable is not None and bool(ident.unreliable[k])


__all__ = [
    "CHUNK",
    "DEFAULT_PROPOSAL",
    "DEFAULT_REJUVENATION",
    "FILTERS",
    "IDENTIFIED_LEVEL",
    "Identification",
    "TypeEstimate",
    "describe_filter",
    "filter_kind",
    "format_report",
    "identify",
    "identify_figure",
    "assess",
    "check_lines",
    "check_passes",
    "pushes_suggested",
    "verdict_of",
    "make_filter",
    "model_check",
    "run_log",
    "sampled_check",
    "to_json",
    "type_posterior",
]
