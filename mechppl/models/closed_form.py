"""The closed forms of the four simple types (free, fixed, prismatic, revolute; SPEC §5):
the per-step likelihood with the configuration integrated out, the locally optimal
proposal, and the free body's quadrature cell — the functions of their
:class:`~mechppl.models.base.Marginal` members.

For these types the controller's reach (0.5 m) covers every workspace move, so the nominal
next configuration does not depend on the previous one wherever the likelihood is not
negligible (``docs/smc.md``, "Oracles"), and given θ the observations are independent:

    ℓ_t(θ) = log ∫ N(x; step(θ, x₀, a_t), σ_x²) N(o_t; h(θ, x), σ_obs² I) dx.

Each ``*_log_lik`` computes ℓ_t(θ) for one θ (``vmap`` it) and each ``*_adapted``, from
the same integrand, the locally optimal ("adapted") proposal
x_t ~ p(x | θ, x_{t−1}, a_t, o_t) with its importance weight. Both serve the particle bank
(``ParticleBank(proposal="adapted")`` and ``rejuvenation="mh"``, through
:mod:`mechppl.inference.marginal`):

* **free** — x ∈ R², h = x: Gaussian convolution, closed form; the proposal is the
  Gaussian posterior of x, the weight N(o; nominal, (σ_t² + σ_o²) I) exactly.
* **fixed** — no configuration: log N(o; 0, σ_o² I).
* **prismatic** — x = s along u = (cos φ, sin φ), h = s u: along-axis Gaussian
  convolution times the across-axis residual, closed form; the proposal is the Gaussian
  posterior of s.
* **revolute** — x = α, h = p + r(cos α, sin α): the x-integral is a wrapped normal ×
  von Mises-like integral on the circle (the transition wraps the angle, SPEC §4),
  computed by a trapezoid rule on :data:`REVOLUTE_NODES` nodes spanning ±min(8 widths, π)
  about the integrand's Laplace centre (the Gaussian prior of α combined with the von Mises
  factor κ = ρ r / σ_o², ρ = |o − p|), with the transition density evaluated as the
  wrapped normal (its 2π images, or its Fourier series when σ_α = σ_trans / r > 2). Being
  centred where the integrand lives, it stays accurate when σ_obs ≪ σ_trans (chapter 5:
  0.01 vs 0.10 m), where nodes laid over the prior (the quadrature filter's) would need
  hundreds of points; where the integrand is broad (σ_α ≳ 0.4 rad: r near the prior's
  lower end 0.05 m at the chapter-5 noise, σ_α = 2) the nodes cover the whole circle and
  the periodic trapezoid rule is spectrally accurate. Tested against brute-force NumPy
  integrals on the line and on the circle across the prior, σ_trans/r up to 5: 1e-6 nats
  in float64, 2e-3 in float32 (one branch without the wrap-around was 0.05–0.9 nats low
  there; ``docs/decisions.md``). The adapted proposal draws α from the piecewise-constant
  density on these node cells (half cells at the two ends, so a full-circle span is
  covered once); its weight f(α)/q(α) is an unbiased estimate of exp ℓ_t(θ).

Units: metres and radians; log-likelihoods in nats. All functions are pure JAX on one θ.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mechppl.models.base import wrap_angle

#: Trapezoid nodes of the revolute integral (±min(8 Laplace widths, π)).
REVOLUTE_NODES = 21
_HALF_SPAN = 8.0
_LOG2PI = math.log(2 * math.pi)


def _log_wrapped_normal(d, s):
    """log of the wrapped normal density Σ_k N(d + 2πk; 0, s²) on the circle, at d (any
    shape; wrapped here) with scale s () [rad].

    Exact to ~1e-8 relative: for s ≤ 2 the five images k = −2..2 of the wrapped difference
    (the next ones are ≥ 5π/s ≥ 7.9 s away, e^{−31}); for s > 2 the Fourier series
    (1/2π)(1 + 2 Σ_{n≤3} e^{−n²s²/2} cos nd) (the n = 4 term is e^{−32}).
    """
    d = wrap_angle(d)
    k = jnp.arange(-2, 3, dtype=d.dtype) * (2 * math.pi)
    s_img = jnp.minimum(s, 2.0)  # the branch not taken must stay finite
    img = jax.scipy.special.logsumexp(-0.5 * ((d[..., None] + k) / s_img) ** 2, axis=-1)
    img = img - 0.5 * _LOG2PI - jnp.log(s_img)
    s_f = jnp.maximum(s, 2.0)
    n = jnp.arange(1, 4, dtype=d.dtype)
    series = 1.0 + 2.0 * jnp.sum(jnp.exp(-0.5 * (n * s_f) ** 2) * jnp.cos(n * d[..., None]), -1)
    four = jnp.log(series) - _LOG2PI
    return jnp.where(s <= 2.0, img, four)


def _revolute_nodes(theta, nominal_alpha, obs, s_trans, observation):
    """Trapezoid nodes α_k (K,), log integrand log f(α_k) (K,) and spacing ().

    f(α) = WN(α; nominal, σ_α²) p(o | p + r u(α)) on the circle, σ_α = σ_trans / r,
    WN the wrapped normal of the transition (SPEC §4: angles wrapped). The nodes span
    ±min(8 Laplace widths, π) about the Laplace centre: where the integrand is narrow they
    sit where it lives; where it is broad (σ_α or the observation's angular spread ≳ 0.4
    rad, e.g. r near 0.05 m at the chapter-5 noise) they cover the whole circle, where the
    trapezoid rule on a periodic integrand is spectrally accurate.
    """
    r = theta[0]
    pivot = -r * jnp.stack([jnp.cos(theta[1]), jnp.sin(theta[1])])
    d = obs - pivot
    rho = jnp.sqrt(jnp.sum(d * d))
    s_a = s_trans / r
    kappa = rho * r / observation.variance
    a_obs = nominal_alpha + wrap_angle(jnp.arctan2(d[1], d[0]) - nominal_alpha)
    prec = 1.0 / s_a**2 + kappa
    centre = (nominal_alpha / s_a**2 + kappa * a_obs) / prec
    half = jnp.minimum(_HALF_SPAN / jnp.sqrt(prec), math.pi)
    z = jnp.linspace(-1.0, 1.0, REVOLUTE_NODES)
    alpha = centre + half * z
    lp = _log_wrapped_normal(alpha - nominal_alpha, s_a)
    # |o − p − r u(α)|² = ρ² + r² − 2ρr cos(α − α_o)
    d2 = rho**2 + r**2 - 2.0 * rho * r * jnp.cos(alpha - a_obs)
    ll = observation.log_prob_sq(jnp.maximum(d2, 0.0))
    h = 2.0 * half / (REVOLUTE_NODES - 1)
    return alpha, lp + ll, h


def convolved(observation, obs, mean, var=None):
    """log N(obs; mean, (var + σ²) I_D) [nats] of a D-point (D = ``obs.shape[-1]``): the
    observation model's ``log_prob_convolved`` itself in the plane (the planar expression,
    unchanged), its per-axis form (one ½ log 2π v per axis) in space, where the isotropic
    density factorises over any orthonormal frame. ``var``: per-axis spread [m²] or None."""
    d = obs.shape[-1]
    if d == 2:
        return observation.log_prob_convolved(obs, mean, var)
    return observation.log_prob_convolved(obs, mean, (var,) * d)


def _trapezoid_log(logf, h):
    """log of the trapezoid sum of exp(logf) with spacing h (end weights ½)."""
    k = logf.shape[0]
    lw = jnp.where((jnp.arange(k) == 0) | (jnp.arange(k) == k - 1), -math.log(2.0), 0.0)
    return jax.scipy.special.logsumexp(logf + lw) + jnp.log(h)


# ------------------------------------------------------------------ per-step likelihoods
# (kind, θ (n_params,), target (2,), obs (2,), σ_trans, observation, controller) -> ()
# [nats]; ``observation`` an isotropic model with the Gaussian convolution
# (mechppl.models.observation.has_convolution)
# (target, obs: (D,), D = 2 in the plane; the free and fixed bodies' in space too)
def fixed_log_lik(kind, theta, target, obs, sigma_trans, observation, controller):
    if obs.shape[-1] == 2:
        return observation.log_prob_sq(jnp.sum(obs**2))
    return convolved(observation, obs, jnp.zeros_like(obs))


def free_log_lik(kind, theta, target, obs, sigma_trans, observation, controller):
    nominal = kind.step(theta, kind.start(theta), target, controller)
    return convolved(observation, obs, nominal, sigma_trans**2)


def _prismatic_terms(theta, nominal, obs, var_t, observation):
    """(along-axis residual, across-axis residual, log weight) of the prismatic joint: the
    observation in the (axis, normal) frame, whose handle spread is diag(σ_t², 0)."""
    u = jnp.stack([jnp.cos(theta[0]), jnp.sin(theta[0])])
    o_along = jnp.dot(u, obs)
    along = o_along - nominal[0]
    across = u[0] * obs[1] - u[1] * obs[0]
    lw = observation.log_prob_convolved(
        jnp.stack([o_along, across]), jnp.stack([nominal[0], jnp.zeros_like(across)]), (var_t, None)
    )
    return along, across, lw


def prismatic_log_lik(kind, theta, target, obs, sigma_trans, observation, controller):
    nominal = kind.step(theta, kind.start(theta), target, controller)
    return _prismatic_terms(theta, nominal, obs, sigma_trans**2, observation)[2]


def revolute_log_lik(kind, theta, target, obs, sigma_trans, observation, controller):
    nominal = kind.step(theta, kind.start(theta), target, controller)
    _, logf, h = _revolute_nodes(theta, nominal[0], obs, sigma_trans, observation)
    return _trapezoid_log(logf, h)


# ------------------------------------------------------------------ adapted proposals
# (kind, key, θ, nominal (n_config,), obs (2,), σ_trans, observation) -> (x (n_config,),
# log_w ())
def free_adapted(kind, key, theta, nominal, obs, sigma_trans, observation):
    """The Gaussian posterior of x (D,); the weight N(o; nominal, (σ_t² + σ_o²) I) exactly."""
    var_t, var_o = sigma_trans**2, observation.variance
    v = var_t + var_o
    d = obs - nominal
    mean = nominal + (var_t / v) * d
    sd = jnp.sqrt(var_t * var_o / v)
    x = mean + sd * jax.random.normal(key, nominal.shape, nominal.dtype)
    return x, convolved(observation, obs, nominal, var_t)


def prismatic_adapted(kind, key, theta, nominal, obs, sigma_trans, observation):
    """The Gaussian posterior of β; the weight is exactly ℓ_t(θ)."""
    var_t, var_o = sigma_trans**2, observation.variance
    along, _, lw = _prismatic_terms(theta, nominal, obs, var_t, observation)
    v = var_t + var_o
    mean = nominal[0] + (var_t / v) * along
    sd = jnp.sqrt(var_t * var_o / v)
    x = jnp.reshape(mean + sd * jax.random.normal(key, (), nominal.dtype), (1,))
    return x, lw


def revolute_adapted(kind, key, theta, nominal, obs, sigma_trans, observation):
    """The piecewise-constant proposal on the :func:`revolute_log_lik` nodes; the weight
    f(α)/q(α) is an unbiased one-draw estimate of exp ℓ_t(θ)."""
    dt = nominal.dtype
    alpha, logf, h = _revolute_nodes(theta, nominal[0], obs, sigma_trans, observation)
    k1, k2 = jax.random.split(key)
    # the cells partition [α_0, α_{K−1}]: interior cell k is [α_k − h/2, α_k + h/2),
    # the end cells are half cells (so a full-circle span is covered once); P_k ∝
    # f(α_k) × cell width, hence q = f(α_k) / T there, T the trapezoid sum
    k = logf.shape[0]
    idx = jnp.arange(k)
    end = (idx == 0) | (idx == k - 1)
    log_t = _trapezoid_log(logf, h)
    log_p = logf + jnp.where(end, -math.log(2.0), 0.0)
    i = jax.random.categorical(k1, log_p)
    lo = alpha[i] - jnp.where(i > 0, 0.5 * h, 0.0)
    hi = alpha[i] + jnp.where(i < k - 1, 0.5 * h, 0.0)
    a = lo + (hi - lo) * jax.random.uniform(k2, (), dt)
    s_a = sigma_trans / theta[0]
    lp = _log_wrapped_normal(a - nominal[0], s_a)
    pivot = -theta[0] * jnp.stack([jnp.cos(theta[1]), jnp.sin(theta[1])])
    hd = obs - pivot - theta[0] * jnp.stack([jnp.cos(a), jnp.sin(a)])
    ll = observation.log_prob_sq(jnp.sum(hd * hd))
    log_q = logf[i] - log_t
    return jnp.reshape(wrap_angle(a), (1,)), lp + ll - log_q


# ------------------------------------------------------------------ quadrature cells
def free_cell(kind, theta, nominal, obs, sigma_trans, observation):
    """The free body's quadrature cell: the Gaussian convolution in closed form.

    Returns ``(log_lik, fit, kl, mean (D,), cov (D, D), cdf (D,))`` of o_t (D = 2, or 3 for
    the free body in space; the fields of :class:`mechppl.inference.quadrature.StepTerms`).
    """
    var_o = observation.variance
    var_t = sigma_trans**2
    v = var_t + var_o
    d = obs - nominal
    ll = convolved(observation, obs, nominal, var_t)
    vp = var_t * var_o / v  # posterior variance per axis
    mp = nominal + var_t / v * d
    kl = jnp.sum(0.5 * jnp.log(var_t / vp) + (vp + (mp - nominal) ** 2) / (2 * var_t) - 0.5)
    return ll, ll + kl, kl, nominal, v * jnp.eye(obs.shape[-1]), observation.axis_cdf(d, var_t)
