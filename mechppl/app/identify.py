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
  revolute, prismatic; on a 3-D log free-3d, fixed-3d, prismatic-3d); the estimate is
  each type's MAP θ cell; its check uses the exact predictive moments
  (:func:`~mechppl.analysis.model_quality.predictive_check`).

The run is a ``lax.scan`` of ``filt.update`` in chunks of :data:`CHUNK` steps (one jitted
function per filter; a progress bar per phase — the run, then each check — with an ETA
between chunks that leaves out the phase's compile, on logs longer than one
chunk). The key convention is :func:`mechppl.inference.run_filter`'s per replicate, with
replicate r on ``split(key, R)[r]`` — the convention of
:meth:`~mechppl.inference.ParticleBank.run_replicates`, so the two agree (tested).

The command line part (:func:`add_identify_parser`) is registered by :mod:`mechppl.cli`.
"""

from __future__ import annotations

import importlib
import time
import warnings
from typing import NamedTuple

import numpy as np

from mechppl._moved import deprecated
from mechppl.app.identify_reads import (  # noqa: F401  (re-exported)
    _first,
    check_log_dim,
    filter_observations,
    type_names,
    type_posterior,
)
from mechppl.app.report import (  # noqa: F401  (re-exported: the report)
    ORIENTATION_NOTE,
    TYPE_COLORS,
    check_lines,
    describe_filter,
    format_report,
    identify_figure,
    to_json,
    type_color,
)
from mechppl.app.verdict import (  # noqa: F401  (re-exported: the verdict)
    ALPHA,
    IDENTIFIED_LEVEL,
    assess,
    check_passes,
    pushes_suggested,
    verdict_of,
)
from mechppl.logs import RobotLog

#: the filters of ``mechppl identify --filter`` (any registered kind works in Python)
FILTERS = ("particle", "grid", "quadrature")
#: Types with a posterior below this are not "leading" (not checked, not drawn).
LEADING_MIN = 1e-3
HYPOTHESIS_SETS = ("table-3.3", "table-3.2")
#: the particle bank's default types on a 3-D log (docs/spatial.md)
SPATIAL_TYPE_NAMES = (
    "free-3d", "fixed-3d", "revolute-3d", "prismatic-3d", "latch-1-3d", "latch-2-3d",
)  # fmt: skip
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
    learned=None,
    dim: int = 2,
    orientation_sigma_deg: float | None = None,
    force=None,
):
    """The filter ``identify`` runs, from plain options: the
    :class:`~mechppl.inference.spec.FilterSpec` they describe, built.

    Args:
        filter: ``"particle"``, ``"grid"``, ``"quadrature"`` or a kind added with
            :func:`~mechppl.inference.spec.register_filter` (which gets ``types`` and
            ``noise``).
        types: type names (default: particle all six; grid every type of the hypothesis
            set; quadrature the types it covers, ``has_quadrature``).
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
        learned: noise learned from the log (particle only): ``True`` for the product grid
            of :data:`~mechppl.noise_presets.LEARNED_SIGMA_TRANS` ×
            :data:`~mechppl.noise_presets.DEFAULT_SIGMA_OBS`, or a
            :class:`~mechppl.inference.spec.LearnedNoise`; the filter is then the
            :class:`~mechppl.inference.noise_marginal.NoiseMarginal` of one bank per
            (σ_trans, σ_obs), run as one ``vmap`` over them (``noise`` must be ``None``).
        dim: the log's dimension D: 2 (planar), or 3 for a 3-D log, whose default types
            are the six 3-D ones (:data:`SPATIAL_TYPE_NAMES`) for the particle bank and
            the three the quadrature filter covers (free-3d, fixed-3d, prismatic-3d,
            ``has_spatial_quadrature``); the grid filter is planar.
        orientation_sigma_deg: σ_rot [°] of the observed grasp orientation: a 3-D bank of
            poses (:func:`~mechppl.app.identify_reads.orientation_model` refuses the rest).
        force: a ``GripperForce``: the bank or the grid observes the log's forces too.

    Raises:
        ValueError: an unknown filter, type or hypothesis set, or a type the filter cannot
        represent; ``learned`` with ``noise`` or with another filter than the bank; an
        ``orientation_sigma_deg`` refused.
    """
    # lazy: importing this module needs no JAX (the CLI's parsers import it)
    from mechppl.inference.spec import FilterSpec, build_filter
    from mechppl.models import Noise, get_type, resolve_noise
    from mechppl.models.registry import THESIS_TYPES

    if int(dim) not in (2, 3):
        raise ValueError(f"dim must be 2 or 3; got {dim!r}")
    if int(dim) == 3 and filter == "grid":
        raise ValueError("the grid filter works in the plane; this is a 3-D log (target_z, "
                         "obs_z): use --filter particle (any 3-D type) or quadrature")  # fmt: skip
    if types is None and int(dim) == 3:
        types = SPATIAL_TYPE_NAMES if filter != "quadrature" else _spatial_quadrature_types()
    kinds = None if types is None else tuple(get_type(t) for t in types)
    if kinds is not None and (not kinds or len({k.name for k in kinds}) != len(kinds)):
        raise ValueError(f"types must be distinct and non-empty; got {list(types)}")
    nz = None if noise is None else Noise(*noise)
    pose, lrn = None, learned not in (None, False)  # the orientation, the force: refused
    if orientation_sigma_deg is not None or force is not None:  # but where they are built
        from mechppl.app.identify_reads import orientation_model as om

        nz = nz or resolve_noise("thesis-ch3" if filter == "grid" else "thesis-ch5").filter
        pose = om(orientation_sigma_deg, nz.sigma_obs, filter=filter, dim=dim, learned=lrn,
                  force=force)  # fmt: skip
    if learned is not None and learned is not False:
        from mechppl.app.identify_reads import learned_bank

        if nz is not None or filter != "particle":
            raise ValueError("learned noise takes the particle filter and no noise=")
        opts = dict(n_particles=n_particles, proposal=proposal, rejuvenation=rejuvenation)
        opts |= dict(history=int(history), reliable_min_ess=reliable_min_ess)
        return learned_bank(kinds or THESIS_TYPES, learned, **opts)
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
            observation=pose,
        )
    elif filter == "grid":
        if hypotheses not in HYPOTHESIS_SETS:
            raise ValueError(
                f"unknown hypothesis set {hypotheses!r}; choose {', '.join(HYPOTHESIS_SETS)}"
            )
        from mechppl.models import instances  # built on first use: only the grid needs them

        pairs = instances.TABLE_3_3 if hypotheses == "table-3.3" else instances.TABLE_3_2
        if kinds is not None:
            names = {k.name for k in kinds}
            missing = names - {m.kind.name for m in pairs}
            if missing:
                raise ValueError(f"{hypotheses} has no pair of type {', '.join(sorted(missing))}")
            pairs = tuple(m for m in pairs if m.kind.name in names)
        spec = FilterSpec("grid", pairs, noise=nz, observation=pose)
    elif filter == "quadrature":
        from mechppl.inference.quadrature import has_quadrature, has_spatial_quadrature

        covers = has_quadrature if int(dim) == 2 else has_spatial_quadrature
        closed = closed_form_types() if int(dim) == 2 else _spatial_quadrature_types()
        kinds = kinds or tuple(get_type(t) for t in closed)
        bad = [k.name for k in kinds if not covers(k)]
        if bad:
            raise ValueError(
                f"the quadrature filter covers {', '.join(closed)} only; got "
                f"{', '.join(bad)} (use --filter particle: it takes every type)"
            )
        spec = FilterSpec("quadrature", kinds, noise=nz)
    else:  # a registered kind (or an unknown one: build_filter names the known)
        spec = FilterSpec(str(filter), kinds, noise=nz)
    return build_filter(spec)


def closed_form_types() -> tuple[str, ...]:
    """The registered types the quadrature filter covers (a type's closed forms,
    :func:`mechppl.inference.quadrature.has_quadrature`), in registration order."""
    return importlib.import_module("mechppl.inference.quadrature").quadrature_types()


def _spatial_quadrature_types() -> tuple[str, ...]:
    from mechppl.inference.quadrature import spatial_quadrature_types

    return spatial_quadrature_types()


def filter_kind(filt) -> str:
    """The registered kind of a filter object (``"particle"``, ``"grid"``,
    ``"quadrature"``, ...; :func:`mechppl.inference.spec.kind_of`)."""
    return importlib.import_module("mechppl.inference.spec").kind_of(filt)  # lazy: JAX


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


def _estimates(filt, states, tpost, order, leading, targets):
    from mechppl.inference import ParticleBank  # lazy, as in identify()
    from mechppl.inference.evidence import summary_rows
    from mechppl.inference.readout import map_hypothesis, param_summary
    from mechppl.metric import noise_free_handles
    from mechppl.models import Mechanism

    names = type_names(filt)
    bank = isinstance(filt, ParticleBank)
    # weighted_summary's rows of the leading types only, without pandas
    wanted = {names[k] for k in order[:leading]}
    table = summary_rows(filt, states, types=wanted) if bank else None
    state = states if bank else _first(states)
    out = []
    for k in order[:leading]:
        mech = map_hypothesis(filt, state, names[k])
        summary = {} if table is None else param_summary(table, mech.kind, names[k])
        if summary:  # the MAP in the summary's branch (the same particle)
            theta = tuple(summary[p]["map"] for p in mech.kind.param_names)
            mech = Mechanism(mech.kind, theta, label=mech.label)
        pred = noise_free_handles(mech, targets, filt.controller)
        out.append(TypeEstimate(names[k], float(tpost[k]), mech, summary, pred))
    return out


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
            ``posterior_lo/hi``; at most
            :data:`~mechppl.inference.pooling.TRACE_BANDS` steps computed, the others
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
        noise: learned noise only (else ``None``): the posterior over the noise levels
            (``levels`` (σ_trans, σ_obs) [m], ``posterior`` (K,)), its margins
            ``sigma_trans`` and ``sigma_obs`` ({value [m]: P}) and the most probable level
            (``map``, ``map_component``), at which ``estimates`` are read (a plug-in: the
            θ posterior at that level, not averaged over σ); the posterior over types, the
            evidence and the checks marginalise the noise exactly.
        identified: True only when the leading type's interval lies above
            :data:`IDENTIFIED_LEVEL`, its model-quality check passes and no type's evidence
            is flagged unreliable (:func:`verdict_of`).
        refined: the :class:`~mechppl.app.identify_refine.Refinement` of each type whose
            bank evidence a 3-D identify replaced (``refine``); ``()`` otherwise.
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
    noise: dict | None = None
    refined: tuple = ()


def identify(
    log: RobotLog,
    filt=None,
    *,
    seed: int = 0,
    replicates: int = 8,
    check_top: int = 3,
    level: float = 0.9,
    progress: bool = False,
    orientation_sigma_deg: float | None = None,
    refine: bool = True,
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
        orientation_sigma_deg: σ_rot [°]: the default bank observes the log's orientations
            too (a 3-D log with ``obs_qw..obs_qz``; :func:`make_filter`); not with ``filt``.
        refine: on a 3-D log, a bank's revolute-3d evidence and estimate by importance
            sampling at its modes and its free-3d, fixed-3d, prismatic-3d by the exact
            quadrature filter (:mod:`mechppl.app.identify_refine`; ``Identification.refined``).

    Returns:
        :class:`Identification`.
    """
    # lazy: the CLI's parsers read this module's constants and import no JAX
    import jax

    from mechppl.analysis.model_quality import model_check
    from mechppl.app.identify_reads import outliers_of, type_trace
    from mechppl.app.identify_refine import refine_bank, with_refined
    from mechppl.inference.bank_readout import take_replicate
    from mechppl.inference.evidence import (
        EvidenceEstimate,
        evidence_from_replicates,
        evidence_table,
    )
    from mechppl.inference.noise_marginal import NoiseMarginal
    from mechppl.inference.run import CHUNK, run_log

    t0 = time.perf_counter()
    if filt is None:
        filt = make_filter(
            proposal=DEFAULT_PROPOSAL, rejuvenation=DEFAULT_REJUVENATION, dim=log.dim,
            orientation_sigma_deg=orientation_sigma_deg,
        )  # fmt: skip
    elif orientation_sigma_deg is not None:
        raise ValueError("give orientation_sigma_deg or filt, not both (build the filter with it)")
    learned = isinstance(filt, NoiseMarginal)
    kind = filter_kind(filt.components[0] if learned else filt)
    if learned and kind != "particle":
        raise ValueError(f"identify learns the noise of particle banks only; got {kind} filters")
    R = int(replicates) if kind == "particle" else 1
    if kind == "particle" and R < 2:
        raise ValueError(f"replicates must be at least 2 for error bars; got {replicates}")
    if not 0 < float(level) < 1:
        raise ValueError(f"level must be in (0, 1); got {level!r}")
    check_log_dim(filt, log)
    tg = log.targets
    ob = filter_observations(filt, log.observations, log.orientations, log.forces)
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
        noise, refined = None, ()
        if learned:  # the banks' replicates pooled per noise level
            from mechppl.app.identify_reads import learned_evidence

            est, noise = learned_evidence(filt, states, level, n_unexplained)
        elif kind == "particle":  # the batched state: its unreliable flags come along
            est = evidence_from_replicates(filt, states, level, n_unexplained=n_unexplained)
            if refine:  # its own key: the run's and the checks' keys are unchanged
                est, refined = refine_bank(
                    filt, states, est, tg, ob, jax.random.fold_in(key, 1), level
                )
        else:
            final = _first(states)
            if kind == "grid":
                lz_t = np.asarray(filt.type_log_evidence(final), dtype=float)
                post = np.asarray(filt.type_posterior(final), dtype=float)
            else:
                lz_t = np.asarray(filt.log_evidence(final), dtype=float)
                post = np.asarray(filt.posterior(final), dtype=float)
            est = EvidenceEstimate(
                names, lz_t, np.zeros_like(lz_t), post, post, post, float(level),
                f"exact {kind}", 1, n_unexplained,
            )  # fmt: skip
        table = evidence_table(est)
        tpost = np.asarray(est.posterior, dtype=float)
        unreliable = (
            np.zeros(len(names), bool) if est.unreliable is None else np.asarray(est.unreliable)
        )
        trace, trace_lo, trace_hi = type_trace(filt, run, level)
        order = [int(k) for k in np.argsort(-tpost, kind="stable")]
        leading = max(1, sum(1 for k in order if tpost[k] >= LEADING_MIN))
        if learned:  # the θ estimates at the most probable noise level (a plug-in)
            k = noise["map_component"]
            at = (filt.components[k], jax.vmap(lambda st: filt.component_state(st, k))(states))
        estimates = _estimates(
            *(at if learned else (filt, states)), tpost, order, min(leading, 3), tg
        )
        estimates = with_refined(filt, estimates, refined, tg)
        checks = {}
        ck = np.asarray(jax.random.split(k_check, max(n_check, 1)))  # a row: no program
        for j, k in enumerate(order[:n_check]):
            if bar is not None:
                bar.close()
            bar = phase_bar(f"identify: check {names[k]} ({j + 1}/{n_check})")
            checks[names[k]] = model_check(filt, names[k], ck[j], tg, ob, alpha=ALPHA, bar=bar)
    finally:
        if bar is not None:
            bar.close()
    diagnosis = ""
    if n_unexp is not None:  # the replicates read one log: count its rows (worst replicate)
        worst = int(np.argmax(np.asarray(n_unexp).reshape(-1)))
        diagnosis = filt.diagnosis(take_replicate(states, worst))
    outliers = outliers_of(filt, kind, k_run, log, R, level, checks, names, tpost)
    if outliers is not None and diagnosis:
        diagnosis += "; " + outliers.note(T)
    explained, identified, verdict = verdict_of(
        names, tpost, np.asarray(est.posterior_lo, float), np.asarray(est.posterior_hi, float),
        order, checks, n_unexplained, diagnosis, unreliable=unreliable, level=float(level),
        n_steps=T,
    )  # fmt: skip
    if outliers is not None and not n_unexplained:
        verdict += "; " + outliers.note(T)
    if n_unexplained:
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
        noise,
        refined,
    )


#: the names this module re-exports from the modules that run the work (they import JAX,
#: this module's constants serve the CLI's parsers without it): loaded on first use
_LAZY = {
    "CHUNK": "mechppl.inference.run",
    "CHECK_SAMPLES": "mechppl.analysis.model_quality",
    "ReplicatedRun": "mechppl.inference.run",
    "run_log": "mechppl.inference.run",
    "model_check": "mechppl.analysis.model_quality",
    "sampled_check": "mechppl.analysis.model_quality",
    "TRACE_BANDS": "mechppl.inference.pooling",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    return _deprecated(name)


_deprecated = deprecated(  # kept one release: the closed-form types
    __name__,
    {
        "QUADRATURE_TYPES": (
            closed_form_types,
            "mechppl.app.identify.QUADRATURE_TYPES is deprecated; use closed_form_types() "
            "(mechppl.inference.quadrature.has_quadrature)",
        )
    },
    stacklevel=3,
)


__all__ = [  # noqa: F822  (CHUNK, model_check, run_log, sampled_check: in _LAZY)
    "CHUNK", "DEFAULT_PROPOSAL", "DEFAULT_REJUVENATION", "FILTERS", "IDENTIFIED_LEVEL",
    "Identification", "TypeEstimate", "describe_filter", "filter_kind", "format_report",
    "identify", "identify_figure", "assess", "check_lines", "check_passes",
    "pushes_suggested", "verdict_of", "make_filter", "model_check", "run_log",
    "sampled_check", "to_json", "type_posterior",
]  # fmt: skip
