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


class Exact(NamedTuple):
    """The quadrature route's result: log Z, whether the two lattices agreed, the cells'
    θ (G, p) and posterior weights (G,), and the cell count."""

    log_z: float
    converged: bool
    theta: np.ndarray
    weights: np.ndarray
    cells: int


def _position_gaussian_bank(filt) -> bool:
    """A particle bank whose observation model is a position-only isotropic Gaussian (what
    both routes integrate against)."""
    from mechppl.inference import ParticleBank
    from mechppl.models.observation import Gaussian, has_convolution

    obs = getattr(filt, "observation", None)
    return isinstance(filt, ParticleBank) and isinstance(obs, Gaussian) and has_convolution(obs)


def refinable(filt, h: int) -> bool:
    """Whether type ``h`` of ``filt`` is refined (module docstring)."""
    from mechppl.models.spatial import Revolute3D
    from mechppl.models.sphere import AxisPrior

    if not _position_gaussian_bank(filt) or not isinstance(filt.types[h], Revolute3D):
        return False
    prior = filt.prior_of(h)
    if not isinstance(prior, AxisPrior) or np.asarray(prior.box_low).shape != (2,):
        return False
    a_lo, a_hi = float(prior.box_low[1]), float(prior.box_high[1])
    return abs(a_lo + math.pi) < 1e-6 and abs(a_hi - math.pi) < 1e-6


#: the sphere cells of the exact route, and the coarser lattice it is checked against: a
#: difference above QUADRATURE_TOL [nats] flags the type (a posterior sharper than the cells)
QUADRATURE_CELLS = (2**16, 2**14)
QUADRATURE_TOL = 0.05


def exact_route(filt, h: int) -> bool:
    """Whether type ``h`` of a bank has the exact quadrature route: a 3-D type the
    quadrature filter covers (free-3d, fixed-3d, prismatic-3d) under a position-only
    Gaussian observation model."""
    from mechppl.inference.quadrature import has_spatial_quadrature

    return _position_gaussian_bank(filt) and has_spatial_quadrature(filt.types[h])


def exact_evidence(filt, h: int, targets, observations):
    """Type ``h``'s log evidence by the quadrature filter over its θ on equal-area sphere
    cells (the bank's prior as a density per unit area), at each of
    :data:`QUADRATURE_CELLS`: ``(log_z, converged, theta (G, p), weights (G,))``."""
    import jax

    from mechppl.inference.quadrature import QuadratureFilter, theta_grid
    from mechppl.inference.run import run_filter

    kind, prior = filt.types[h], filt.prior_of(h)
    lz, out = [], None
    for cells in QUADRATURE_CELLS:
        grids = None
        if kind.n_params:
            dens = lambda th: np.asarray(prior.log_prob(th)) - np.log(np.sin(th[:, 0]))  # noqa: E731
            grids = {kind.name: theta_grid(kind, (cells,), log_density=dens)}
        q = QuadratureFilter((kind,), noise=filt.noise, grids=grids, controller=filt.controller)
        st, _ = run_filter(q, jax.random.key(0), targets, observations)
        lz.append(float(q.log_evidence(st)[0]))
        if out is None:
            lw = np.asarray(st.log_w[0], float)
            w = np.exp(lw - np.max(lw))
            out = (np.asarray(q.grids[0].theta, float), w / w.sum())
        if not kind.n_params:
            return lz[0], True, *out
    return lz[0], abs(lz[0] - lz[1]) <= QUADRATURE_TOL, *out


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
    exact = [h for h in range(len(filt.types)) if exact_route(filt, h)]
    if not hs and not exact:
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
    for h in exact:
        lz, ok, th, w = exact_evidence(filt, h, targets, observations)
        quad = Exact(lz, ok, th, w, QUADRATURE_CELLS[0])
        out.append(Refinement(filt.types[h].name, quad, float(log_z[h]), float(se[h])))
        log_z[h], se[h], unrel[h] = lz, 0.0, not ok
        lz_reps[:, h] = lz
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
    if isinstance(r, Exact):  # the cells, weighted; the MAP the heaviest cell
        if not kind.n_params:
            return None
        th, w, i_map, label = r.theta, r.weights, int(np.argmax(r.weights)), "MAP cell, exact"
    else:
        lw = np.asarray(r.log_w, float)
        w = np.where(np.isfinite(lw), np.exp(lw - np.max(lw)), 0.0)
        # the MAP is the best mode (an importance weight is p / q, not the posterior
        # density): appended with weight 0
        th = np.concatenate([np.asarray(r.theta, float), np.asarray(r.modes[:1], float)])
        w = np.concatenate([w / w.sum(), [0.0]])
        i_map, label = len(w) - 1, "MAP, refined"
    table = weighted_rows(kind, filt.prior_of(h), th, w, i_map, 0.94, probability)
    summary = param_summary(table, kind, refinement.type)
    theta = tuple(summary[p]["map"] for p in kind.param_names)
    mech = Mechanism(kind, theta, label=f"{label} ({refinement.type})")
    return mech, summary, noise_free_handles(mech, targets, filt.controller)


def with_refined(filt, estimates, refinements, targets) -> list:
    """``estimates`` (identify's :class:`~mechppl.app.identify.TypeEstimate` list) with each
    refined type's MAP, summary and prediction from :func:`refined_estimate`."""
    done = {r.type: r for r in refinements}
    out = []
    for e in estimates:
        fields = done.get(e.type) and refined_estimate(filt, done[e.type], e.probability, targets)
        if fields:
            e = e._replace(map=fields[0], summary=fields[1], predicted=fields[2])
        out.append(e)
    return out
