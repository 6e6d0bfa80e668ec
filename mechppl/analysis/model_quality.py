"""Transition-model quality (thesis §4.2.1, §5.3.1; SPEC §8).

(a) :func:`tangent_study` — a true revolute and a prismatic tangent to it at the origin act
    alike near the origin. The log-likelihood ratio log p(o | revolute) − log p(o | prismatic)
    of one step's observation is computed for actions near and far along the shared tangent,
    once with a perfect revolute model and once with a biased one (it predicts only a fraction
    ``model_bias`` of the move). Perfect: the revolute wins; biased: the prismatic wins.
(b) :func:`bias_sweep` — the world moves a fraction f of the way (``World(bias=f)``); for each
    true type, misclassification rate and evidence ratio versus f, for several filter σ_trans
    (larger σ_trans buys robustness back).
(c) :func:`predictive_check` — one-step-ahead predictive residuals per model on recorded data:
    PIT values, standardised-residual χ² against χ²(2T) with a p-value, predictive log score;
    exact for the quadrature filter, sampled through any filter by :func:`sampled_check`
    (:func:`filter_predictive_check` per type, :func:`model_check` per type of a filter).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp as jax_logsumexp
from scipy import stats
from scipy.special import logsumexp

from mechppl.inference.base import HasLogMarginal, HasTypePrior
from mechppl.inference.grid import GridFilter
from mechppl.inference.quadrature import (
    QuadratureFilter,
    log_lik_observations,
    sequence_terms,
    theta_grid,
)
from mechppl.inference.run import CHUNK, advance, chunk_size, chunks, keep, pad
from mechppl.inference.smc import ParticleBank
from mechppl.models import PRISMATIC, REVOLUTE, Mechanism, Noise, World, get_instance, get_type


@functools.cache
def _tangent_pair() -> tuple[Mechanism, Mechanism]:
    # built on first use: a Mechanism's anchoring check runs JAX programs, which importing
    # this module (``mechppl identify``) does not
    return (
        get_instance("table-3.2/revolute"),
        Mechanism(PRISMATIC, (3 * np.pi / 4,), label="tangent prismatic"),
    )


def __getattr__(name: str):
    # TANGENT_REVOLUTE, TANGENT_PRISMATIC: the §4.2.1 pair, Table 3.2's revolute and the
    # prismatic tangent to it at the origin (built on first use, :func:`_tangent_pair`)
    if name in ("TANGENT_REVOLUTE", "TANGENT_PRISMATIC"):
        value = _tangent_pair()[name == "TANGENT_PRISMATIC"]
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


TANGENT_DIRECTION = np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4)])


class TangentStudy(NamedTuple):
    """Per action (A,) and model bias (B,): expected and sampled log-likelihood ratios.

    Attributes:
        distances: (A,) action distances along the tangent [m].
        model_bias: (B,) revolute-model biases (1 = perfect).
        expected_llr: (B, A) E_o[log p(o|rev) − log p(o|pris)] over the world's observation
            noise (Gauss–Hermite, exact to quadrature).
        sampled_llr: (B, A, N) the ratio for N sampled world observations.
        revolute_wins: (B, A) fraction of sampled observations with a positive ratio.
    """

    distances: np.ndarray
    model_bias: np.ndarray
    expected_llr: np.ndarray
    sampled_llr: np.ndarray
    revolute_wins: np.ndarray


#: Predictive draws per step of the sampled model-quality check.
CHECK_SAMPLES = 256


def tangent_study(
    key,
    distances=(0.03, 0.06, 0.09, 0.12),
    model_bias=(1.0, 0.5),
    *,
    filter_noise=Noise(0.01, 0.01),
    world_sigma_obs: float = 0.01,
    num_obs: int = 500,
) -> TangentStudy:
    """The §4.2.1 likelihood-ratio study (one step from the origin, known parameters)."""
    d = np.asarray(distances, float)
    b = np.asarray(model_bias, float)
    if d.ndim != 1 or np.any(d <= 0) or np.any(d > 0.15 * np.sqrt(2)):
        raise ValueError("distances must be positive and reach at most the workspace corner")
    if np.any((b < 0) | (b > 1)):
        raise ValueError("model_bias must be fractions in [0, 1]")
    if not world_sigma_obs > 0:
        raise ValueError("world_sigma_obs must be positive")
    rev, pri = _tangent_pair()
    gh_z, gh_w = np.polynomial.hermite_e.hermegauss(24)
    gz = np.stack(np.meshgrid(gh_z, gh_z, indexing="ij"), -1).reshape(-1, 2)
    gw = np.outer(gh_w, gh_w).reshape(-1) / (2 * np.pi)
    exp_llr = np.zeros((b.size, d.size))
    samp = np.zeros((b.size, d.size, int(num_obs)))
    for j, dist_j in enumerate(d):
        target = dist_j * TANGENT_DIRECTION
        truth = np.asarray(rev.handle(rev.step(rev.start(), target)))
        key, sub = jax.random.split(key)
        obs_s = truth + world_sigma_obs * np.asarray(jax.random.normal(sub, (int(num_obs), 2)))
        obs_q = truth + world_sigma_obs * gz
        lp_q = np.asarray(log_lik_observations(PRISMATIC, pri.theta, target, obs_q, filter_noise))
        lp_s = np.asarray(log_lik_observations(PRISMATIC, pri.theta, target, obs_s, filter_noise))
        for i, bi in enumerate(b):
            lr_q = np.asarray(
                log_lik_observations(
                    REVOLUTE, rev.theta, target, obs_q, filter_noise, model_bias=bi
                )
            )
            lr_s = np.asarray(
                log_lik_observations(
                    REVOLUTE, rev.theta, target, obs_s, filter_noise, model_bias=bi
                )
            )
            exp_llr[i, j] = float(gw @ (lr_q - lp_q))
            samp[i, j] = lr_s - lp_s
    return TangentStudy(d, b, exp_llr, samp, (samp > 0).mean(-1))


# --------------------------------------------------------------------------- bias sweep
def bias_sweep(
    key,
    fractions=(1.0, 0.75, 0.5, 0.25),
    sigma_trans=(0.01, 0.05, 0.10),
    *,
    types=("free", "fixed", "revolute", "prismatic"),
    n_trials: int = 5,
    n_actions: int = 10,
    sigma_obs: float = 0.01,
    world_noise=Noise(0.0, 0.01),
    make_filter=None,
    true_instances=None,
):
    """Misclassification rate and evidence ratio versus world bias f (§5.3.1).

    Args:
        key: PRNG key (same key, same result).
        fractions: world biases f ∈ [0, 1] (1 = unbiased).
        sigma_trans: filter transition noises to compare [m].
        types: hypothesis types, also the true types (Table 3.2 instances by default).
        n_trials, n_actions: runs per cell and random absolute actions per run.
        make_filter: callable (types, Noise) -> BeliefFilter; default
            :class:`~mechppl.inference.quadrature.QuadratureFilter` (swap in the grid filter or
            the particle bank here).
        true_instances: optional dict type -> Mechanism.

    Returns:
        ``xarray.Dataset`` with dims (fraction, sigma_trans, true_type, trial) holding
        ``misclassified`` (bool), ``log_evidence_ratio`` (true type minus the best other
        [nats]) and ``p_true``; plus ``misclassification_rate`` averaged over trials.
    """
    import xarray as xr

    f = np.asarray(fractions, float)
    s = np.asarray(sigma_trans, float)
    if np.any((f < 0) | (f > 1)):
        raise ValueError("fractions must be in [0, 1]")
    if np.any(s <= 0):
        raise ValueError("sigma_trans must be positive")
    names = tuple(get_type(t).name for t in types)
    inst = true_instances or {n: get_instance(f"table-3.2/{n}") for n in names}
    if make_filter is None:
        coarse = {
            "revolute": theta_grid("revolute", (48, 96)),
            "prismatic": theta_grid("prismatic", (360,)),
        }

        def make_filter(ts, nz):
            return QuadratureFilter(ts, nz, nodes=64, grids=coarse)

    from mechppl.simulation.loop import make_closed_loop

    # every run through the one closed loop (random absolute actions): one compile per
    # filter, vmapped over trials x true types x biases. A (trial, true type) shares its key
    # — so its actions and world noise — across biases and filters (common random numbers).
    worlds = [World(inst[name], world_noise) for name in names]
    R = int(n_trials) * len(names)
    keys = jax.random.split(key, R)
    world_index = jnp.tile(jnp.arange(len(names)), int(n_trials))
    shape = (f.size, s.size, int(n_trials), len(names))
    le = np.zeros(shape + (len(names),))
    post = np.zeros(shape + (len(names),))
    for j, si in enumerate(s):
        filt = make_filter(names, Noise(float(si), sigma_obs))
        run = make_closed_loop(
            filt, worlds, strategy="random", action_set="absolute", steps=int(n_actions)
        )
        runs = jax.vmap(lambda kk, w, b, run=run: run(kk, w, bias=b), in_axes=(0, 0, None))
        sweep = jax.jit(jax.vmap(runs, in_axes=(None, None, 0)))
        rec = sweep(keys, world_index, jnp.asarray(f, jnp.float32))
        shp = (f.size, int(n_trials), len(names), len(names))
        le[:, j] = np.asarray(rec.log_evidence[:, :, -1], float).reshape(shp)
        post[:, j] = np.asarray(rec.posterior[:, :, -1], float).reshape(shp)
    h = np.arange(len(names))
    le_true = np.take_along_axis(le, h[None, None, None, :, None], -1)[..., 0]
    others = np.where(np.eye(len(names), dtype=bool)[None, None, None], -np.inf, le)
    ratio = np.moveaxis(le_true - others.max(-1), 3, 2)  # (fraction, sigma, type, trial)
    ptrue = np.moveaxis(np.take_along_axis(post, h[None, None, None, :, None], -1)[..., 0], 3, 2)
    mis = np.moveaxis(post.argmax(-1) != h, 3, 2)
    coords = {
        "fraction": f,
        "sigma_trans": s,
        "true_type": list(names),
        "trial": np.arange(int(n_trials)),
    }
    dims = ("fraction", "sigma_trans", "true_type", "trial")
    ds = xr.Dataset(
        {
            "misclassified": (dims, mis),
            "log_evidence_ratio": (dims, ratio),
            "p_true": (dims, ptrue),
        },
        coords=coords,
    )
    ds["misclassification_rate"] = ds["misclassified"].mean("trial")
    ds.attrs["sigma_obs"] = sigma_obs
    ds.attrs["n_actions"] = int(n_actions)
    return ds


# --------------------------------------------------------------------- predictive check
class ModelCheck(NamedTuple):
    """One model's one-step-ahead predictive check on a recorded run.

    Attributes:
        residuals: (T, C) standardised residuals Σ_t^{-1/2}(o_t − μ_t), C = D the
            position's coordinates, or D + 3 when the filter observes the orientation (the
            rotation vector in the tangent space, :func:`tangent_coordinates`).
        pit: (T, C) probability integral transforms F_t(o_t) per coordinate.
        chi2: Σ_t ‖residual_t‖²; under a calibrated model ≈ χ²(dof).
        dof: C·T (2T planar).
        p_value: P(χ²(dof) ≥ chi2).
        pit_p_value: two-sided Kolmogorov–Smirnov p-value of the PIT values against
            U(0, 1) (reported; not the rule's test).
        log_score: Σ_t log p(o_t | o_<t, M) (= the log evidence).
        log_score_steps: (T,) the per-step terms.
        flagged: the verdict's rule: the check's p-value (the Bonferroni of its three
            one-sided PIT tests, :func:`mechppl.analysis.pit_tests.misfit_p`) below
            ``alpha`` — a misfit (:func:`mechppl.app.verdict.assess`).
    """

    residuals: np.ndarray
    pit: np.ndarray
    chi2: float
    dof: int
    p_value: float
    pit_p_value: float
    log_score: float
    log_score_steps: np.ndarray
    flagged: bool


def predictive_check(
    types, targets, observations, noise: Noise, *, grids=None, nodes: int = 256, alpha: float = 0.01
) -> dict:
    """:class:`ModelCheck` per type from the exact quadrature filter's one-step predictives.

    The predictive of step t mixes each θ cell's predictive with the posterior after
    o_<t; its mean and covariance standardise the residual and its marginal CDFs give PIT.
    """
    grids = grids or {}
    tg = np.asarray(targets, float)
    ob = np.asarray(observations, float)
    out = {}
    for t in types:
        kind = get_type(t)
        g = grids.get(kind.name) or theta_grid(kind)
        st = sequence_terms(kind, g, tg, ob, noise, nodes=nodes)
        ll = np.asarray(st.log_lik, float)  # (T, G)
        T = ll.shape[0]
        logw = np.asarray(g.log_prior, float) + np.concatenate(
            [np.zeros((1, ll.shape[1])), np.cumsum(ll, 0)[:-1]], 0
        )
        logw = logw - logsumexp(logw, axis=1, keepdims=True)  # (T, G) prior of step t
        w = np.exp(logw)
        mean_c = np.asarray(st.mean, float)
        cov_c = np.asarray(st.cov, float)
        mu = np.einsum("tg,tgi->ti", w, mean_c)
        second = np.einsum("tg,tgij->tij", w, cov_c + np.einsum("tgi,tgj->tgij", mean_c, mean_c))
        cov = second - np.einsum("ti,tj->tij", mu, mu)
        chol = np.linalg.cholesky(cov)
        res = np.linalg.solve(chol, (ob - mu)[..., None])[..., 0]
        pit = np.einsum("tg,tgi->ti", w, np.asarray(st.cdf, float))
        steps = logsumexp(logw + ll, axis=1)
        chi2 = float(np.sum(res**2))
        dof = int(ob.shape[-1]) * T  # D per step: 2 in the plane, 3 in space
        p = float(stats.chi2.sf(chi2, dof))
        pk = float(stats.kstest(np.clip(pit.reshape(-1), 0, 1), "uniform").pvalue)
        out[kind.name] = _flagged(
            ModelCheck(res, pit, chi2, dof, p, pk, float(steps.sum()), steps, False), alpha
        )
    return out


def _flagged(check: ModelCheck, alpha: float) -> ModelCheck:
    """``check`` with ``flagged`` set by the verdict's rule at ``alpha``."""
    from mechppl.analysis.pit_tests import misfit_p

    return check._replace(flagged=bool(misfit_p(check) < alpha))


def _log_marginal(filt, state):
    """log p(o_1:t) of the filter's whole hypothesis space (its prior over hypotheses)."""
    if isinstance(filt, HasLogMarginal):
        return filt.log_marginal_likelihood(state)
    le = filt.log_evidence(state)
    lp = filt.log_type_prior() if isinstance(filt, HasTypePrior) else -jnp.log(le.shape[0])
    return jax_logsumexp(lp + le)


def observes_orientation(filt) -> bool:
    """Whether ``filt`` observes the grasp's orientation (a particle bank with
    ``orientation_sigma_deg`` set: its observations are (D + 4,), the position and then the
    unit quaternion; :func:`~mechppl.inference.bank_pose.orientation_sigma`)."""
    from mechppl.inference.bank_pose import orientation_sigma

    return orientation_sigma(filt) is not None


def tangent_coordinates(draws, ob, dim: int):
    """Pose draws (N, D + 4) and an observation (D + 4,) as (D + 3) Euclidean coordinates:
    the position [m], then the rotation vector [rad] of each quaternion relative to a
    reference orientation, the predictive's mean.

    The reference q̄ is the normalised mean of the draws' quaternions, each first given the
    sign of the observed one (q and −q are the same rotation; the chordal mean); the
    coordinates are v = Log(q̄* q) (``quat_log``: either sign of q gives the same v).
    Returns ``(draws' (N, D + 3), observation's (D + 3,))``."""
    from mechppl.models.rotation import quat_conjugate, quat_log, quat_multiply

    qd, qo = draws[:, dim:], ob[dim:]
    qo = qo / jnp.sqrt(jnp.sum(qo * qo))
    qd = qd * jnp.where(qd @ qo < 0, -1.0, 1.0).astype(qd.dtype)[:, None]
    ref = jnp.mean(qd, 0)
    ref = quat_conjugate(ref / jnp.sqrt(jnp.sum(ref * ref)))
    vd = quat_log(quat_multiply(ref[None], qd)).astype(draws.dtype)
    vo = quat_log(quat_multiply(ref, qo)).astype(ob.dtype)
    return (
        jnp.concatenate([draws[:, :dim], vd], -1),
        jnp.concatenate([ob[:dim], vo], -1),
    )


@functools.partial(jax.jit, static_argnums=(0, 1))
def _check_chunk(filt, num_samples, carry, targets, observations, mask):
    """The sampled one-step-ahead predictive check over a chunk (masked steps keep the
    carry). Per step: ``key, ks, ku = split(key, 3)``; ``num_samples`` draws of
    ``sample_observation`` on ``split(ks, num_samples)`` give the predictive's mean,
    covariance and empirical CDF; then ``update`` on ``ku``. A filter that observes the
    orientation: the draws and the observation in :func:`tangent_coordinates` first
    (position-only filters trace exactly the program of before)."""
    pose = observes_orientation(filt)
    dim = targets.shape[-1]

    def body(c, inp):
        key, s = c
        tg, ob, m = inp
        key2, ks, ku = jax.random.split(key, 3)
        draws = jax.vmap(lambda k: filt.sample_observation(k, s, tg))(
            jax.random.split(ks, num_samples)
        )
        draws = draws.astype(ob.dtype)
        ob_raw = ob
        if pose:  # the orientation's residual in the tangent space at the predictive mean
            draws, ob = tangent_coordinates(draws, ob, dim)
        mu = jnp.mean(draws, 0)
        d = draws - mu
        cov = d.T @ d / (num_samples - 1)
        chol = jnp.linalg.cholesky(cov)
        res = jax.scipy.linalg.solve_triangular(chol, ob - mu, lower=True)
        pit = jnp.mean(draws < ob, 0)
        s2 = filt.update(ku, s, tg, ob_raw)
        step = _log_marginal(filt, s2) - _log_marginal(filt, s)
        return keep(m, (key2, s2), (key, s)), (res, pit, step)

    return jax.lax.scan(body, carry, (targets, observations, mask))


def _sampled_check(filt, key, targets, observations, num_samples, alpha, chunk, bar):
    """:func:`sampled_check` and the key after the log's last step."""
    dt = jnp.dtype(getattr(filt, "dtype", None) or jnp.result_type(float))
    tg = np.asarray(targets, dtype=dt)
    ob = np.asarray(observations, dtype=dt)
    T = tg.shape[0]
    c = chunk_size(T, chunk)
    key, k0 = jax.random.split(key)
    carry = (key, filt.init(k0))
    res, pit, steps = [], [], []
    for a, b in chunks(T, c):
        carry, (r, p, s) = _check_chunk(
            filt,
            int(num_samples),
            carry,
            jax.device_put(pad(tg[a:b], c)),  # device_put: no program (jnp.asarray runs one)
            jax.device_put(pad(ob[a:b], c)),
            jax.device_put(pad(np.ones(b - a, bool), c)),
        )
        res.append(np.asarray(r, float)[: b - a])
        pit.append(np.asarray(p, float)[: b - a])
        steps.append(np.asarray(s, float)[: b - a])
        advance(bar, b - a, compiled=a == 0)
    res, pit, steps = np.concatenate(res), np.concatenate(pit), np.concatenate(steps)
    chi2 = float(np.sum(res**2))
    p = float(stats.chi2.sf(chi2, res.size)) if np.isfinite(chi2) else 0.0
    pk = float(stats.kstest(pit.reshape(-1), "uniform").pvalue)
    check = ModelCheck(res, pit, chi2, res.size, p, pk, float(steps.sum()), steps, False)
    return _flagged(check, alpha), carry[0]


def sampled_check(
    filt,
    key,
    targets,
    observations,
    *,
    num_samples: int = CHECK_SAMPLES,
    alpha: float = 0.01,
    chunk: int = CHUNK,
    bar=None,
) -> ModelCheck:
    """The one-step-ahead predictive check of one hypothesis space (e.g. one type) through
    any :class:`~mechppl.inference.base.BeliefFilter`, as one jitted ``lax.scan`` in chunks
    of ``chunk`` steps.

    ``key, k0 = split(key)``; the prior is ``filt.init(k0)``; then per step
    ``key, ks, ku = split(key, 3)``: ``num_samples`` draws of ``sample_observation`` on
    ``split(ks, num_samples)`` give the predictive's mean and covariance (the standardised
    residual, by its Cholesky factor) and its empirical CDF (the PIT), and ``update`` runs
    on ``ku``. The log score is the sum of the increments of log p(o_1:t) of the whole
    hypothesis space. ``bar``: an optional ``tqdm`` bar advanced by the steps done.

    A filter that observes the orientation (:func:`observes_orientation`; observations
    (T, D + 4)) is checked in (D + 3) coordinates per step: the position, then the rotation
    vector of the observed and each drawn quaternion relative to the draws' mean
    orientation (:func:`tangent_coordinates`; q and −q alike); χ² on (D + 3)·T dof, a PIT
    per coordinate. Position-only filters run the program of before.

    Returns:
        :class:`ModelCheck` (dof D·T, or (D + 3)·T with the orientation).
    """
    return _sampled_check(filt, key, targets, observations, num_samples, alpha, chunk, bar)[0]


def filter_predictive_check(
    make_filter,
    types,
    key,
    targets,
    observations,
    *,
    num_samples: int = CHECK_SAMPLES,
    alpha: float = 0.01,
) -> dict:
    """The same check as :func:`predictive_check` through any
    :class:`~mechppl.inference.base.BeliefFilter`: :func:`sampled_check` of
    ``make_filter(type_name)`` (a single-hypothesis filter) for each type in turn, the key
    running on from one type to the next.
    """
    out = {}
    for t in types:
        out[get_type(t).name], key = _sampled_check(
            make_filter(t), key, targets, observations, num_samples, alpha, CHUNK, None
        )
    return out


def _single_type_filter(filt, type_name: str):
    """The filter restricted to one type's hypotheses (what the check runs); learned
    noise: the marginal over the same noise levels of each component restricted (the
    predictive of the type with its noise marginalised given that type)."""
    from mechppl.inference.noise_marginal import NoiseMarginal  # lazy: it imports the filters

    if isinstance(filt, NoiseMarginal):
        comps = tuple(_single_type_filter(c, type_name) for c in filt.components)
        return NoiseMarginal(comps, filt.log_weights, filt.labels, batch=filt.batch)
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


def model_check(
    filt, type_name: str, key, targets, observations, *, alpha: float = 0.01, bar=None
) -> ModelCheck:
    """The model-quality check of one type of ``filt`` (a particle bank, grid or quadrature
    filter) on a log: the quadrature filter's exact predictive (:func:`predictive_check`),
    else :func:`sampled_check` of the filter restricted to the type."""
    if isinstance(filt, QuadratureFilter):
        i = filt.hypothesis_names.index(type_name)
        out = predictive_check(
            [type_name],
            targets,
            observations,
            filt.noise,
            grids={type_name: filt.grids[i]},
            nodes=filt.nodes,
            alpha=alpha,
        )[type_name]
        if bar is not None:
            bar.update(len(targets))
        return out
    single = _single_type_filter(filt, type_name)
    return sampled_check(single, key, targets, observations, alpha=alpha, bar=bar)
