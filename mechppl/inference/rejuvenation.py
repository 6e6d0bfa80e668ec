"""Rejuvenation moves on θ for the particle bank (:class:`~mechppl.inference.smc.ParticleBank`).

After a type resamples, ``rejuvenation="mh"`` or ``"jitter"`` moves its θ (resample-move;
``docs/smc.md``): random-walk Metropolis–Hastings whose target is the filter's own
(:func:`_mh_rejuvenate`, exact for the types with a closed-form per-step likelihood under
an observation model with the Gaussian convolution, :func:`_exact_mh`) or Liu–West kernel shrinkage
(:func:`_jitter`, biased). Circular parameters (angles whose prior covers a full period)
are averaged and wrapped on their circle (:func:`_circular_periods`,
:func:`_cloud_moments`, :func:`_wrap_into`).

Pure functions of the bank (a static ``jit`` argument, passed first) and arrays; they run
inside the bank's jitted update (:mod:`mechppl.inference.bank_core`). Shapes: θ (n, p),
x (n, n_config). Units: metres and radians.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.bank_pose import (
    constant_rotation_log_lik,
    has_force,
    has_orientation,
    one_log_lik,
    split,
)
from mechppl.inference.marginal import has_marginal, step_log_lik
from mechppl.models.base import MechanismType
from mechppl.models.noise import perturb

if TYPE_CHECKING:
    from mechppl.inference.bank_core import BankState, TypeParticles
    from mechppl.inference.smc import ParticleBank


def _support_low(prior, j):
    """The prior's lower support bound of parameter ``j`` (read through ``to_event``), or
    None."""
    from mechppl.inference.circular import _support_bounds

    return _support_bounds(prior, j)[0]


def _support_high(prior, j):
    """The prior's upper support bound of parameter ``j`` (read through ``to_event``), or
    None."""
    from mechppl.inference.circular import _support_bounds

    return _support_bounds(prior, j)[1]


def _circular_periods(bank: ParticleBank, h: int) -> tuple:
    """Per parameter: the period of a circular (wrapped, full-support) angle, else None.
    A direction's tilt (``kind.axis_params``) is not circular: it folds with its azimuth
    (:func:`_fold_axis`)."""
    kind = bank.types[h]
    prior = bank.prior_of(h)
    tilt = None if kind.axis_params is None else kind.axis_params[0]
    out = []
    for j, unit in enumerate(kind.param_units):
        if j == tilt:
            out.append(None)
            continue
        lo, hi = _support_low(prior, j), _support_high(prior, j)
        if unit == "rad" and lo is not None and hi is not None:
            width = hi - lo
            if abs(width - np.pi) < 1e-6 or abs(width - 2 * np.pi) < 1e-6:
                out.append((lo, width))
                continue
        out.append(None)
    return tuple(out)


def _cloud_moments(theta, w, periods):
    """Weighted mean and SD of θ (n, p), circular parameters on their circle."""
    cols_m, cols_s = [], []
    for j, per in enumerate(periods):
        v = theta[:, j]
        if per is None:
            m = jnp.sum(w * v)
            d = v - m
        else:
            lo, p = per
            ang = 2 * jnp.pi * (v - lo) / p
            m_ang = jnp.arctan2(jnp.sum(w * jnp.sin(ang)), jnp.sum(w * jnp.cos(ang)))
            m = lo + (m_ang % (2 * jnp.pi)) * p / (2 * jnp.pi)
            d = _wrap_diff(v - m, p)
        cols_m.append(m)
        cols_s.append(jnp.sqrt(jnp.sum(w * d * d)))
    return jnp.stack(cols_m), jnp.stack(cols_s)


def _wrap_diff(d, p):
    return (d + p / 2) % p - p / 2


def _wrap_into(theta, periods):
    cols = []
    for j, per in enumerate(periods):
        v = theta[..., j]
        if per is not None:
            lo, p = per
            v = lo + (v - lo) % p
        cols.append(v)
    return jnp.stack(cols, axis=-1)


def _fold_axis(theta, kind: MechanismType):
    """Fold a direction's chart (tilt, azimuth) (``kind.axis_params``) of θ (..., p) back into
    tilt ∈ [0, π] with R(−t, a) = R(t, a + π) and R(t + 2π, a) = R(t, a)
    (``docs/spatial.md``): the same mechanism, nothing else changed; the azimuth is left
    for :func:`_wrap_into`. The folds are isometries of the chart plane that keep a
    diagonal Gaussian step, so a random walk folded this way stays symmetric."""
    if kind.axis_params is None:
        return theta
    i, j = kind.axis_params
    t, a = theta[..., i], theta[..., j]
    two_pi = 2 * math.pi
    t = jnp.where((t < -math.pi) | (t > two_pi), jnp.mod(t, two_pi), t)
    low = t < 0
    t = jnp.where(low, -t, t)
    high = t > math.pi
    t = jnp.where(high, two_pi - t, t)
    a = a + jnp.where(low ^ high, math.pi, 0.0).astype(a.dtype)
    return theta.at[..., i].set(t).at[..., j].set(a)


def _fold_to_mean_axis(theta, w, kind: MechanismType):
    """θ (n, p) with every particle's direction (``kind.axis_params``) named on the side of
    the cloud's mean axis (the principal eigenvector of Σ w n nᵀ; ``kind.flip_axis``: the
    same mechanism), so that the cloud's moments are those of one mode, not of the two
    antipodal copies a prior symmetric in n ~ −n leaves (whose SD in the chart is ~π/2)."""
    if kind.axis_params is None:
        return theta
    from mechppl.models.sphere import axis_from_angles

    i, j = kind.axis_params
    n = axis_from_angles(theta[:, i], theta[:, j])
    _, vecs = jnp.linalg.eigh((n * w[:, None]).T @ n)
    flip = (n @ vecs[:, -1]) < 0
    return jnp.where(flip[:, None], kind.flip_axis(theta).astype(theta.dtype), theta)


def _jitter(bank: ParticleBank, h: int, key, theta, w):
    """Liu–West shrinkage kernel on θ (n, p); moves leaving the prior's support are undone."""
    periods = _circular_periods(bank, h)
    theta = _fold_to_mean_axis(theta, w, bank.types[h])
    mean, sd = _cloud_moments(theta, w, periods)
    a = bank.jitter_shrink
    d = jnp.stack(
        [
            (theta[:, j] - mean[j]) if per is None else _wrap_diff(theta[:, j] - mean[j], per[1])
            for j, per in enumerate(periods)
        ],
        axis=1,
    )
    eps = jax.random.normal(key, theta.shape, theta.dtype)
    prop = mean + a * d + math.sqrt(1 - a * a) * sd * eps
    prop = _wrap_into(_fold_axis(prop, bank.types[h]), periods)
    ok = jnp.isfinite(bank.prior_of(h).log_prob(prop))
    return jnp.where(ok[:, None], prop, theta).astype(theta.dtype)


def _mh_rejuvenate(
    bank: ParticleBank, h: int, key, tp: TypeParticles, state: BankState, *, importance: bool
):
    """``mh_moves`` random-walk MH moves on (θ, x) of freshly resampled particles.

    Target (past configurations integrated out; ``docs/smc.md``):
    log p(θ) + Σ_{s < t−1} ℓ_s(θ) + log p(o_{t−1} | θ, x), with x ~ p(x | θ, a_{t−1}) in
    the proposal (so its density cancels). θ' = θ + (2.38/√p) s ε, s the cloud's SD.
    When the type moves by an importance proposal (``importance``: the adapted one) the
    target is the θ-posterior log p(θ) + Σ_{s ≤ t−1} ℓ_s(θ) (every configuration integrated
    out: the particles' x enters no later increment) and x is kept.
    """
    kind = bank.types[h]
    prior = bank.prior_of(h)
    periods = _circular_periods(bank, h)
    n, p = tp.theta.shape
    dt = tp.theta.dtype
    s_t, obs_model = bank.noise.sigma_trans, bank.observation
    hist_len = bank.history
    t = state.t  # observations so far; the latest is index t − 1
    last = jnp.clip(t - 1, 0, hist_len - 1)
    a_last, o_last = state.targets_hist[last], state.obs_hist[last]
    # an adapted type's particles carry θ only (their configuration enters no later
    # increment), so its target is the θ-posterior with every step integrated out
    marginal = importance
    n_hist = t if marginal else t - 1
    mask = (jnp.arange(hist_len) < jnp.minimum(n_hist, hist_len)).astype(dt)

    def one_ll(a, o, th):
        # ℓ_s(θ): the position's closed form, plus the orientation's factor, a constant
        # where MH is exact (a grasp that does not turn: bank_pose); 0 with it off
        pos, _ = split(bank, o)
        ll = step_log_lik(kind, th, a, pos, s_t, obs_model, bank.controller)
        return ll if not has_orientation(bank) else ll + constant_rotation_log_lik(bank, o)

    def hist_ll(th):
        ll = jax.vmap(lambda a, o: one_ll(a, o, th))(state.targets_hist, state.obs_hist)
        return jnp.sum(jnp.where(mask > 0, ll, 0.0))

    def log_target(th, x):
        lp = prior.log_prob(th)
        if marginal:
            return lp + hist_ll(th)
        if has_orientation(bank) or has_force(bank):
            last_ll = one_log_lik(bank, kind, th, x, o_last, a_last)
        else:
            last_ll = obs_model.log_prob(o_last, kind.handle(th, x))
        return lp + hist_ll(th) + last_ll

    cur = jax.vmap(log_target)(tp.theta, tp.x).astype(dt)
    uniform = jnp.full((n,), 1.0 / n, dt)
    _, sd = _cloud_moments(_fold_to_mean_axis(tp.theta, uniform, kind), uniform, periods)
    scale = (2.38 / math.sqrt(p)) * sd

    def one_move(carry, k):
        th, x, lt, acc = carry
        k1, k2, k3 = jax.random.split(k, 3)
        step = th + scale * jax.random.normal(k1, th.shape, dt)
        th_p = _wrap_into(_fold_axis(step, kind), periods)
        if marginal:
            x_p = x
        else:
            nom = jax.vmap(lambda a: kind.step(a, kind.start(a), a_last, bank.controller))(th_p)
            kx = jax.random.split(k2, n)
            x_p = jax.vmap(lambda kk, a, xx: perturb(kind, kk, a, xx, s_t))(kx, th_p, nom)
            x_p = x_p.astype(dt).reshape(x.shape)
        lt_p = jax.vmap(log_target)(th_p, x_p).astype(dt)
        log_u = jnp.log(jax.random.uniform(k3, (n,), dt))
        ok = jnp.isfinite(lt_p) & (log_u < lt_p - lt)
        th = jnp.where(ok[:, None], th_p, th)
        x = jnp.where(ok[:, None], x_p, x)
        lt = jnp.where(ok, lt_p, lt)
        return (th, x, lt, acc + jnp.sum(ok).astype(jnp.int32)), None

    keys = jax.random.split(key, bank.mh_moves)
    (th, x, _, acc), _ = jax.lax.scan(
        one_move, (tp.theta, tp.x, cur, jnp.zeros((), jnp.int32)), keys
    )
    within = t <= hist_len
    th = jnp.where(within, th, tp.theta)
    x = jnp.where(within, x, tp.x)
    acc = jnp.where(within, acc, 0)
    return tp._replace(
        theta=th,
        x=x,
        n_accepted=tp.n_accepted + acc,
        n_proposed=tp.n_proposed + jnp.where(within, jnp.int32(n * bank.mh_moves), 0),
    )


def _exact_mh(bank: ParticleBank, kind: MechanismType) -> bool:
    """Whether ``rejuvenation="mh"`` has an exact move for ``kind``: its target needs the
    closed-form per-step likelihood, which the type gives and the bank's observation model
    integrates (:func:`~mechppl.inference.marginal.has_marginal` of both; without it, e.g.
    under the disc, the type is jittered and flagged, as the latches are)."""
    from mechppl.inference.bank_pose import exact_closed_form

    return has_marginal(kind, bank.observation) and exact_closed_form(bank, kind)
