"""Particle marginal Metropolis–Hastings for the types without a closed form (the latches):
a bootstrap particle filter's unbiased likelihood estimate inside a random-walk MH chain
(Andrieu, Doucet & Holenstein 2010), with a pilot mixture from SIR for the start and the
proposal scale (:func:`mechppl.inference.mcmc.sample_posterior`, ``method="pmmh"``)."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.inference.circular import centred as _centred
from mechppl.inference.collapsed import (
    _pf_log_lik,
    param_specs,
    prior_box,
)
from mechppl.models.observation import Gaussian


def _propose(key, theta, chol, lo, hi, periodic):
    step = chol @ jax.random.normal(key, theta.shape, theta.dtype)
    t = theta + step
    width = hi - lo
    wrapped = lo + jnp.mod(t - lo, width)
    # reflection at the box (symmetric): fold into [lo, lo + 2 width) then mirror
    f = jnp.mod(t - lo, 2 * width)
    reflected = lo + jnp.where(f > width, 2 * width - f, f)
    return jnp.where(periodic, wrapped, reflected)


class _Mixture(NamedTuple):
    """The independence proposal: (1 − ε) · KDE of pilot draws + ε · the uniform prior.

    centres (C, p); chol (p, p) of the kernel covariance; shifts (S, p): the period images
    of the wrapped kernel (every combination of −P, 0, +P over the periodic parameters);
    lo, hi (p,) the prior box; periodic (p,) bool; eps the prior's weight.
    """

    centres: jax.Array
    chol: jax.Array
    shifts: jax.Array
    lo: jax.Array
    hi: jax.Array
    periodic: jax.Array
    eps: float


def _mixture_log_q(q: _Mixture, theta):
    """log density of the proposal at θ (p,) in the box (kernel wrapped over the periods)."""
    p = theta.shape[-1]
    d = theta[None, None, :] - q.centres[:, None, :] - q.shifts[None, :, :]  # (C, S, p)
    z = jax.scipy.linalg.solve_triangular(q.chol, d.reshape(-1, p).T, lower=True)
    log_det = jnp.sum(jnp.log(jnp.diag(q.chol)))
    lk = -0.5 * jnp.sum(z**2, 0) - log_det - 0.5 * p * jnp.log(2 * jnp.pi)
    kde = logsumexp(lk) - jnp.log(q.centres.shape[0])
    log_prior = -jnp.sum(jnp.log(q.hi - q.lo))
    return jnp.logaddexp(jnp.log1p(-q.eps) + kde, jnp.log(q.eps) + log_prior)


def _mixture_draw(key, q: _Mixture):
    """One θ (p,) from the proposal; angles wrapped into the box, others may leave it."""
    k_c, k_z, k_u, k_p = jax.random.split(key, 4)
    c = q.centres[jax.random.randint(k_c, (), 0, q.centres.shape[0])]
    t = c + q.chol @ jax.random.normal(k_z, c.shape, c.dtype)
    t = jnp.where(q.periodic, q.lo + jnp.mod(t - q.lo, q.hi - q.lo), t)
    prior = q.lo + (q.hi - q.lo) * jax.random.uniform(k_p, c.shape, c.dtype)
    return jnp.where(jax.random.uniform(k_u) < q.eps, prior, t)


@partial(jax.jit, static_argnums=(0, 1, 2, 3, 4, 5))
def _pmmh_chains(kind, controller, n_particles, observation, n_iter, thin, keys, theta0, args):
    """Random-scan mixture of two MH kernels on θ, each exact for p(θ) p̂(o | θ): a random
    walk (reflected / wrapped, symmetric) and an independence proposal (:class:`_Mixture`)."""
    tg, ob, s_trans, chol, lo, hi, periodic, q, p_ind = args

    def loglik(k, th):
        return _pf_log_lik(kind, controller, n_particles, observation, k, th, tg, ob, s_trans)

    def in_box(th):
        return jnp.all(periodic | ((th >= lo) & (th <= hi)))

    def one_chain(key, th0):
        k0, key = jax.random.split(key)
        inc0 = loglik(k0, th0)

        def body(carry, k):
            th, inc, lq = carry
            kp, ki, kc, kl, ka = jax.random.split(k, 5)
            use_ind = jax.random.uniform(kc) < p_ind
            walk = _propose(kp, th, chol, lo, hi, periodic)
            prop = jnp.where(use_ind, _mixture_draw(ki, q), walk)
            lq_p = _mixture_log_q(q, prop)
            inc_p = loglik(kl, prop)
            log_a = inc_p.sum() - inc.sum() + jnp.where(use_ind, lq - lq_p, 0.0)
            ok = jnp.isfinite(log_a) & in_box(prop)
            acc = jnp.log(jax.random.uniform(ka)) < jnp.where(ok, log_a, -jnp.inf)
            th = jnp.where(acc, prop, th)
            inc = jnp.where(acc, inc_p, inc)
            lq = jnp.where(acc, lq_p, lq)
            return (th, inc, lq), (th, inc, acc, use_ind)

        init = (th0, inc0, _mixture_log_q(q, th0))
        _, (ths, incs, accs, inds) = jax.lax.scan(body, init, jax.random.split(key, n_iter))
        return ths[::thin], incs[::thin], accs, inds

    return jax.vmap(one_chain)(keys, theta0)


@partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _pf_batch(kind, controller, n_particles, observation, keys, theta, tg, ob, s_trans):
    """Σ_t log p̂(o_t | o_<t, θ) for many θ (M, p): one fixed-θ filter each, 64 at a time."""

    def one(kt):
        k, th = kt
        return _pf_log_lik(kind, controller, n_particles, observation, k, th, tg, ob, s_trans)

    return jax.lax.map(lambda kt: one(kt).sum(), (keys, theta), batch_size=64)


def _pmmh_pilot(kind, key, tg, ob, noise, n_chains, n_init, n_particles, controller):
    """Chain starts, random-walk Cholesky factor and independence proposal from a pilot.

    ``n_init`` prior draws weighted by the fixed-θ filter's likelihood estimate (the same
    filter PMMH runs) and resampled: the chains start in the posterior's modes in
    proportion to their mass; the weighted covariance (angles centred on their circular
    mean) scales the random walk by 2.38²/p; 256 resampled draws are the centres of a
    Gaussian-kernel density (Scott's bandwidth at the pilot's ESS), mixed with 10 % of the
    prior so the independence proposal's tails are never lighter than the target's.
    """
    specs = param_specs(kind)
    lo, hi = prior_box(kind)
    k_th, k_ll, k_start, k_c, k_sd = jax.random.split(key, 5)
    fdt = jnp.result_type(float)
    th = np.asarray(kind.default_prior().sample(k_th, (int(n_init),)), float)
    ll = np.asarray(
        _pf_batch(
            kind,
            controller,
            n_particles,
            Gaussian(noise.sigma_obs),
            jax.random.split(k_ll, th.shape[0]),
            jnp.asarray(th, fdt),
            jnp.asarray(tg, fdt),
            jnp.asarray(ob, fdt),
            noise.sigma_trans,
        ),
        float,
    )
    ll = np.where(np.isfinite(ll), ll, -np.inf)
    if not np.isfinite(ll).any():
        raise ValueError(
            f"{kind.name}: every one of the {th.shape[0]} pilot draws has zero likelihood "
            "estimate (the data are impossible under this type, or pmmh_particles is too small)"
        )
    w = np.exp(ll - ll.max())
    w /= w.sum()
    ess = float(1.0 / np.sum(w**2))
    k_s, k_c = jax.random.split(k_c)
    pw = jnp.asarray(w)
    starts = th[np.asarray(jax.random.choice(k_s, th.shape[0], (n_chains,), p=pw))]
    cen = np.stack([_centred(th[:, j], s.period) for j, s in enumerate(specs)], 1)
    mean = w @ cen
    cov = (w[:, None] * (cen - mean)).T @ (cen - mean)
    cov = cov + np.diag((0.005 * (hi - lo)) ** 2)  # a pilot with one dominant draw
    d = kind.n_params
    chol_rw = np.linalg.cholesky((2.38**2 / d) * cov)
    h = max(ess, 1.0) ** (-1.0 / (d + 4))  # Scott's factor
    periodic = np.array([s.period is not None for s in specs])
    per = np.where(periodic, hi - lo, 0.0)
    grids = np.meshgrid(*[(-1.0, 0.0, 1.0) if pj else (0.0,) for pj in periodic], indexing="ij")
    shifts = np.stack([g.ravel() for g in grids], 1) * per
    q = _Mixture(
        centres=jnp.asarray(th[np.asarray(jax.random.choice(k_c, th.shape[0], (256,), p=pw))], fdt),
        chol=jnp.asarray(np.linalg.cholesky(h**2 * cov), fdt),
        shifts=jnp.asarray(shifts, fdt),
        lo=jnp.asarray(lo, fdt),
        hi=jnp.asarray(hi, fdt),
        periodic=jnp.asarray(periodic),
        eps=0.1,
    )
    # the likelihood estimate's spread at the pilot's best draw (PMMH mixes when ≲ 2 nats)
    best = th[np.argmax(w)]
    rep = np.asarray(
        _pf_batch(
            kind,
            controller,
            n_particles,
            Gaussian(noise.sigma_obs),
            jax.random.split(k_sd, 16),
            jnp.broadcast_to(jnp.asarray(best, fdt), (16, d)),
            jnp.asarray(tg, fdt),
            jnp.asarray(ob, fdt),
            noise.sigma_trans,
        ),
        float,
    )
    info = {"pilot_ess": ess, "loglik_sd": float(np.std(rep[np.isfinite(rep)]))}
    return starts, chol_rw, q, info
