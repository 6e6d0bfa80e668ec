"""What :func:`~mechppl.app.identify.identify` reads from its replicated runs: the type
posterior's trace, the outliers' re-run, and noise learned from the log (issue #24 item 4)
— the bank's learned-noise filter and its pooled evidence.

The filter is the :class:`~mechppl.inference.noise_marginal.NoiseMarginal` of one particle
bank per (σ_trans, σ_obs) of a product grid (default
:data:`~mechppl.noise_presets.LEARNED_SIGMA_TRANS` ×
:data:`~mechppl.noise_presets.DEFAULT_SIGMA_OBS`, 27 levels), run as one ``vmap`` over the
levels. ``identify`` pools the R replicates' evidence per level (:func:`learned_evidence`):
the posterior over types and each type's evidence marginalise the noise exactly (for the
particle estimate), the model check runs the type's own learned-noise marginal, and the
parameter estimates are read at the most probable level (a plug-in, stated in the report).
"""

from __future__ import annotations

import numpy as np

from mechppl.app.verdict import ALPHA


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


def observed_orientation(filt) -> float | None:
    """σ_rot [°] of the grasp orientation ``filt`` observes (a particle bank with
    ``orientation_sigma_deg``, or learned noise over such banks), or None."""
    from mechppl.inference.bank_pose import orientation_sigma  # lazy: JAX

    return orientation_sigma(filt)


def observed_force(filt):
    """The :class:`~mechppl.models.force.GripperForce` ``filt`` observes (a particle bank's
    or a grid filter's ``force``), or None."""
    return getattr(filt, "force", None)


def orientation_model(sigma_deg, sigma_obs, *, filter="particle", dim=3, learned=False, force=None):
    """The :class:`~mechppl.models.pose.Pose` of ``identify``'s bank for
    ``orientation_sigma_deg`` (``None``: ``None``, the position alone), or ``ValueError``
    naming what refuses it: a filter other than the particle bank (the grid and quadrature
    filters observe positions only), a planar log (the option is for 3-D logs), learned
    noise (not built: the learned-noise marginal's banks run over traced position noise
    levels and it has no pose observation width, ``obs_dim``), a σ_rot that is not a
    positive finite number of degrees at most :data:`~mechppl.models.pose.MAX_SIGMA_DEG`
    (the model's own message). ``force`` (a :class:`~mechppl.models.force.GripperForce`)
    observes the gripper's force too: the particle bank or the grid filter, not
    learned noise (docs/physics_types.md, "Force observations")."""
    from mechppl.models.observation import Gaussian
    from mechppl.models.pose import Pose

    if force is not None:
        if filter not in ("particle", "grid") or learned:
            what = "learned noise (--noise learned)" if learned else f"the {filter} filter"
            raise ValueError(
                f"{what} does not take the gripper's force (--force-sigma): the particle bank "
                "and the grid filter do, at a fixed noise"
            )
        if sigma_deg is None:
            return Pose(Gaussian(float(sigma_obs)), force=force)
    if sigma_deg is None:
        return None

    if filter != "particle":
        raise ValueError(
            f"the {filter} filter observes handle positions only: an observed orientation "
            "(orientation_sigma_deg, --orientation-sigma-deg) takes the particle bank "
            "(--filter particle)"
        )
    if int(dim) != 3:
        raise ValueError(
            "orientation_sigma_deg (--orientation-sigma-deg) is for 3-D logs with "
            "orientations (obs_z and obs_qw..obs_qz); this log is planar"
        )
    if learned:
        raise ValueError(
            "learned noise (--noise learned) with an observed orientation is not built: the "
            "learned-noise marginal runs its banks over traced position-noise levels and "
            "takes positions only; give the noise (a preset, --sigma-obs, --sigma-trans) or "
            "drop --orientation-sigma-deg"
        )
    return Pose(Gaussian(float(sigma_obs)), sigma_deg=sigma_deg, force=force)


def filter_observations(filt, positions, orientations=None, forces=None):
    """The observations (T, d_obs) a filter is handed for a log's positions (T, D) [m] and
    its optional orientations (T, 4) (unit quaternions w, x, y, z): the one place where the
    orientations reach the filters.

    A filter that observes the orientation (:func:`observed_orientation`: a bank with
    ``orientation_sigma_deg``) gets ``Pose.pack(positions, orientations)``, (T, D + 4);
    every other filter reads the positions alone (the orientations are then carried, the
    log and the saved ``Identifier``, but not used: the report says so). ``ValueError``
    when the filter observes the orientation and there are none. A filter that observes
    the gripper's force (:func:`observed_force`) gets the ``forces`` (T, D) [N] appended.
    """
    pose = _with_orientation(filt, positions, orientations)
    if observed_force(filt) is None:
        return pose
    if forces is None:
        raise ValueError(
            "the filter observes the gripper's force but the log has none (columns "
            "force_x, force_y[, force_z]); identify it by position (drop --force-sigma)"
        )
    return np.concatenate([np.asarray(pose, float), np.asarray(forces, float)], axis=-1)


def _with_orientation(filt, positions, orientations):
    if observed_orientation(filt) is None:
        return positions
    if orientations is None:
        raise ValueError(
            f"the filter observes the grasp's orientation (sigma_rot = "
            f"{observed_orientation(filt):g}°) but the log has none (columns obs_qw, obs_qx, "
            "obs_qy, obs_qz); identify it by position (drop orientation_sigma_deg)"
        )
    pos = np.asarray(positions, dtype=float)
    q = np.asarray(orientations, dtype=float).reshape(pos.shape[:-1] + (4,))
    return np.concatenate([pos, q], axis=-1)


def check_log_dim(filt, log) -> None:
    """ValueError when the filter's dimension is not the log's (a planar filter on a 3-D
    log, or 3-D types on a planar one), naming both and the way out; or when the filter
    observes the orientation and the log has none."""
    from mechppl.app.report import describe_filter
    from mechppl.inference.base import filter_dim

    d, D = filter_dim(filt), log.dim
    if d != D:
        fix = "3-D types (--types free-3d,revolute-3d,...)" if D == 3 else "planar types"
        raise ValueError(
            f"{log.source} is a {D}-D log but the filter ({describe_filter(filt)}) is {d}-D; "
            f"use {fix}"
        )
    s = observed_orientation(filt)
    if s is not None and log.orientations is None:
        raise ValueError(
            f"{log.source} has no orientations (columns obs_qw, obs_qx, obs_qy, obs_qz) but "
            f"the filter observes the orientation (sigma_rot = {s:g}°): identify it by "
            "position (drop --orientation-sigma-deg)"
        )
    if observed_force(filt) is not None and getattr(log, "forces", None) is None:
        raise ValueError(
            f"{log.source} has no force columns (force_x, force_y[, force_z] [N]) but the "
            "filter observes the gripper's force: identify it by position (drop --force-sigma)"
        )


def _first(states):
    from mechppl.inference.bank_readout import take_replicate  # lazy: JAX

    return take_replicate(states, 0)


def learned_bank(kinds, learned, **bank_options):
    """The NoiseMarginal of particle banks over ``kinds`` (types) with ``bank_options``
    (``ParticleBank``'s), over ``learned``: ``True`` (the default grid) or a
    :class:`~mechppl.inference.spec.LearnedNoise` (or its fields)."""
    from mechppl.inference.spec import FilterSpec, LearnedNoise, build_filter
    from mechppl.noise_presets import DEFAULT_SIGMA_OBS, LEARNED_SIGMA_TRANS

    ln = (
        LearnedNoise(DEFAULT_SIGMA_OBS, LEARNED_SIGMA_TRANS)
        if learned is True
        else LearnedNoise(*learned)
    )
    return build_filter(FilterSpec("particle", tuple(kinds), learned=ln, **bank_options))


def learned_evidence(filt, states, level: float, n_unexplained: int):
    """``(EvidenceEstimate, noise)`` of R replicates of learned noise over banks: each
    type's evidence from the replicates' marginal log evidence (R, H) (component 0 gives
    the names, the prior and the moves), the unreliable flags and the noise posterior of
    :func:`learned_noise_readout`."""
    import jax  # lazy: the CLI's parsers import this module's names without JAX

    from mechppl.inference.evidence import evidence_from_replicates

    noise, unrel = learned_noise_readout(filt, states)
    lz = np.asarray(jax.vmap(filt.log_evidence)(states), dtype=float)  # (R, H)
    est = evidence_from_replicates(
        filt.components[0], lz, level, n_unexplained=n_unexplained, unreliable=unrel
    )
    return est, noise


def learned_noise_readout(filt, states):
    """Learned noise over R replicates of banks: ``(noise, unreliable)``.

    ``noise``: the posterior over the noise levels from the replicates' pooled evidence
    per level (``P(σ_k | log) ∝ π_k Σ_h P(h) mean_r Ẑ_{r,k,h}``), its margins over σ_trans
    and σ_obs (:meth:`~mechppl.inference.noise_marginal.NoiseMarginal.level_posteriors`)
    and the most probable level (``map_component``, ``map`` its ``Noise``).
    ``unreliable`` (H,): a type flagged by a component bank holding at least 1 % of that
    posterior (the others carry no weight in the marginal).
    """
    import jax  # lazy, as above
    from scipy.special import logsumexp

    cle = np.asarray(jax.vmap(filt.component_log_evidence)(states), dtype=float)  # (R,K,H)
    R = cle.shape[0]
    with np.errstate(invalid="ignore"):
        pooled = logsumexp(cle, axis=0) - np.log(R)  # (K, H)
        joint = np.asarray(filt.log_weights)[:, None] + np.asarray(filt.log_type_prior()) + pooled
        lk = logsumexp(joint, axis=1)
    post = np.exp(lk - logsumexp(lk))
    k_map = int(np.argmax(post))
    flags = np.zeros(len(filt.hypothesis_names), bool)
    for k, c in enumerate(filt.components):
        if post[k] >= 0.01:
            f = np.asarray(
                c.unreliable(jax.vmap(lambda st, k=k: filt.component_state(st, k))(states))
            )
            flags |= f if f.ndim == 1 else np.any(f, axis=0)
    noise = {
        "levels": [tuple(lv) for lv in filt.levels],
        "posterior": post,
        "map_component": k_map,
        "map": filt.levels[k_map],
        **filt.level_posteriors(post),
    }
    return noise, flags


def type_trace(filt, run, level):
    """(T+1, K) pooled type posterior after each step and its interval (the bank: the
    pooled evidence of the replicates at each step,
    :func:`~mechppl.inference.pooling.pooled_trace`; the exact filters: the one run)."""
    if run.log_evidence is None:
        tr = type_posterior(filt, run.posterior)[0]
        return tr, tr.copy(), tr.copy()
    from mechppl.inference.pooling import pooled_trace

    trace, lo, hi = pooled_trace(filt.log_type_prior(), run.log_evidence, level)
    trace = type_posterior(filt, trace)
    return (
        trace,
        np.minimum(type_posterior(filt, lo), trace),
        np.maximum(type_posterior(filt, hi), trace),
    )


def outliers_of(filt, kind, key, log, R, level, checks, names, tpost):
    """:class:`~mechppl.analysis.outliers.Outliers` of the log, or None."""
    import jax  # lazy, as above

    from mechppl.analysis.outliers import Outliers, outlier_rows
    from mechppl.inference.evidence import evidence_from_replicates
    from mechppl.inference.noise_marginal import NoiseMarginal
    from mechppl.inference.run import run_log

    rows, pv = outlier_rows(checks, ALPHA)
    if not rows or len(rows) >= log.n_steps:
        return None
    ob = filter_observations(filt, log.observations, log.orientations, log.forces)
    run = run_log(filt, key, log.targets, ob, R, skip=rows)
    if kind == "particle":
        lz = np.asarray(jax.vmap(filt.log_evidence)(run.states), dtype=float)
        one = filt.components[0] if isinstance(filt, NoiseMarginal) else filt
        without = evidence_from_replicates(one, lz, level).posterior
    elif kind == "grid":
        without = filt.type_posterior(_first(run.states))
    else:
        without = filt.posterior(_first(run.states))
    return Outliers(
        tuple(r + 1 for r in rows), tuple(pv), tpost, np.asarray(without, float), tuple(names)
    )
