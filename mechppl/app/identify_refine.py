"""identify's refinement of revolute-3d after the particle bank (issue #23; the sampler:
:mod:`mechppl.inference.refine`; docs/spatial.md, "revolute-3d refined").

On a 3-D log the bank's revolute-3d θ particles are prior draws that it never moves
(without rejuvenation): its evidence comes out low and flagged, its MAP a draw's spacing
off. :func:`refine_bank` starts the Laplace importance sampler from the bank's
:data:`STARTS` heaviest distinct particles (replicates pooled) and puts its evidence, se
and reliability flag in place of the bank's, and its weighted draws in place of the bank's
particles for the estimate. It applies where the sampler is exact: a particle bank of
fixed noise (not learned) holding revolute-3d with a position-only isotropic Gaussian
observation model and an :class:`~mechppl.models.sphere.AxisPrior` prior (the type's
default, or a TOML/``prior`` axis cone) whose α₀ spans the circle.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: the bank's heaviest distinct particles the mode search starts from
STARTS = 16


class Refinement(NamedTuple):
    """What :func:`refine_bank` did to one type: its name, the sampler's
    :class:`~mechppl.inference.refine.Refined`, and the bank's own log Ẑ ± se it replaced."""

    type: str
    refined: object
    bank_log_z: float
    bank_se: float


def refinable(filt, h: int) -> bool:
    """Whether type ``h`` of ``filt`` is refined (module docstring)."""
    from mechppl.inference import ParticleBank
    from mechppl.models.observation import Gaussian
    from mechppl.models.spatial import Revolute3D
    from mechppl.models.sphere import AxisPrior

    if not isinstance(filt, ParticleBank) or not isinstance(filt.types[h], Revolute3D):
        return False
    obs = filt.observation
    if not isinstance(obs, Gaussian) or getattr(obs, "covariance", None) is not None:
        return False
    prior = filt.prior_of(h)
    if not isinstance(prior, AxisPrior) or np.asarray(prior.box_low).shape != (2,):
        return False
    a_lo, a_hi = float(prior.box_low[1]), float(prior.box_high[1])
    return abs(a_lo + math.pi) < 1e-6 and abs(a_hi - math.pi) < 1e-6


def _starts(filt, states, h: int) -> np.ndarray:
    from mechppl.inference.bank_readout import pooled_particles

    th, w, _ = pooled_particles(filt, states, h)
    out = []
    for i in np.argsort(-w, kind="stable"):
        if len(out) == STARTS or w[i] <= 0:
            break
        if not any(np.array_equal(th[i], s) for s in out):
            out.append(th[i])
    return np.asarray(out if out else th[:1])


def refine_bank(filt, states, est, targets, observations, key, level: float):
    """``(est, refinements)``: the :class:`~mechppl.inference.evidence.EvidenceEstimate`
    with every refinable type's log Ẑ, se and flag replaced (the posterior recomputed and
    its interval the replicates' bootstrap with the refined types held at their estimate,
    whose se is 0.003–0.03 nats where measured), and the :class:`Refinement` per type."""
    import jax

    from mechppl.inference.pooling import _np_posterior, pooled_posterior_interval
    from mechppl.inference.refine import refine_revolute_3d

    hs = [h for h in range(len(filt.types)) if refinable(filt, h)]
    if not hs:
        return est, ()
    lz_reps = np.asarray(filt.log_evidence(states), dtype=float)
    lz_reps = lz_reps[None] if lz_reps.ndim == 1 else lz_reps.T  # (R, H)
    log_z, se = np.array(est.log_z, float), np.array(est.se, float)
    unrel = np.zeros(len(log_z), bool) if est.unreliable is None else np.array(est.unreliable, bool)
    out = []
    for h, k in zip(hs, jax.random.split(key, len(hs)), strict=True):
        kind = filt.types[h]
        r = refine_revolute_3d(
            kind, _starts(filt, states, h), targets, observations,
            float(filt.noise.sigma_trans), filt.observation, k,
            prior=filt.prior_of(h), controller=filt.controller,
        )  # fmt: skip
        out.append(Refinement(kind.name, r, float(log_z[h]), float(se[h])))
        log_z[h], se[h], unrel[h] = r.log_z, r.se, r.unreliable
        lz_reps[:, h] = r.log_z
    log_prior = np.asarray(filt.log_type_prior(), dtype=float)
    post = _np_posterior(log_prior, log_z)
    lo, hi = pooled_posterior_interval(log_prior, lz_reps, level)
    est = est._replace(log_z=log_z, se=se, posterior=post, posterior_lo=lo, posterior_hi=hi)
    return est._replace(unreliable=unrel), tuple(out)


def refined_estimate(filt, refinement: Refinement, probability: float, targets):
    """The :class:`~mechppl.app.identify.TypeEstimate` fields of a refined type from the
    sampler's weighted draws: ``(map, summary, predicted)``, the MAP its best mode (the
    proposal's mode of the largest log density)."""
    from mechppl.inference.evidence import weighted_rows
    from mechppl.inference.readout import param_summary
    from mechppl.metric import noise_free_handles
    from mechppl.models import Mechanism

    h = filt.hypothesis_names.index(refinement.type)
    kind, r = filt.types[h], refinement.refined
    lw = np.asarray(r.log_w, float)
    w = np.where(np.isfinite(lw), np.exp(lw - np.max(lw)), 0.0)
    # the MAP is the best mode (an importance weight is p / q, not the posterior density):
    # appended with weight 0
    th = np.concatenate([np.asarray(r.theta, float), np.asarray(r.modes[:1], float)])
    w = np.concatenate([w / w.sum(), [0.0]])
    table = weighted_rows(kind, filt.prior_of(h), th, w, len(w) - 1, 0.94, probability)
    summary = param_summary(table, kind, refinement.type)
    theta = tuple(summary[p]["map"] for p in kind.param_names)
    mech = Mechanism(kind, theta, label=f"MAP, refined ({refinement.type})")
    return mech, summary, noise_free_handles(mech, targets, filt.controller)


def with_refined(filt, estimates, refinements, targets) -> list:
    """``estimates`` (identify's :class:`~mechppl.app.identify.TypeEstimate` list) with each
    refined type's MAP, summary and prediction from :func:`refined_estimate`."""
    done = {r.type: r for r in refinements}
    out = []
    for e in estimates:
        if e.type in done:
            mech, summary, pred = refined_estimate(filt, done[e.type], e.probability, targets)
            e = e._replace(map=mech, summary=summary, predicted=pred)
        out.append(e)
    return out
