"""Per-step likelihoods with the configuration integrated out, and the locally optimal
proposal, for the closed-form types (free, fixed, prismatic, revolute; SPEC §5).

For these types the controller's reach (0.5 m) covers every workspace move, so the nominal
next configuration does not depend on the previous one wherever the likelihood is not
negligible (``docs/smc.md``, "Oracles"), and given θ the observations are independent:

    ℓ_t(θ) = log ∫ N(x; step(θ, x₀, a_t), σ_x²) N(o_t; h(θ, x), σ_obs² I) dx.

This module computes ℓ_t(θ) for one θ (``vmap`` it) and, from the same integrand, the
locally optimal ("adapted") proposal x_t ~ p(x | θ, x_{t−1}, a_t, o_t) with its importance
weight. Both serve the particle bank (``ParticleBank(proposal="adapted")`` and
``rejuvenation="mh"``, :mod:`mechppl.inference.smc`):

* **free** — x ∈ R², h = x: Gaussian convolution, closed form; the proposal is the
  Gaussian posterior of x, the weight N(o; nominal, (σ_t² + σ_o²) I) exactly.
* **fixed** — no configuration: log N(o; 0, σ_o² I).
* **prismatic** — x = s along u = (cos φ, sin φ), h = s u: along-axis Gaussian
  convolution times the across-axis residual, closed form; the proposal is the Gaussian
  posterior of s.
* **revolute** — x = α, h = p + r(cos α, sin α): the x-integral is a von Mises × Gaussian
  integral, computed by a trapezoid rule on :data:`REVOLUTE_NODES` nodes spanning ±8
  widths about the integrand's Laplace centre (the Gaussian prior of α combined with the
  von Mises factor κ = ρ r / σ_o², ρ = |o − p|). Being centred where the integrand lives,
  it stays accurate when σ_obs ≪ σ_trans (chapter 5: 0.01 vs 0.10 m), where nodes laid over
  the prior (the quadrature filter's) would need hundreds of points (tested against a
  10⁵-node NumPy integral to 1e-6 nats). The adapted proposal draws α from the
  piecewise-constant density on these node cells; its weight f(α)/q(α) is an unbiased
  estimate of exp ℓ_t(θ).

Units: metres and radians; log-likelihoods in nats. All functions are pure JAX on one θ.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from mechppl.models.base import DEFAULT_CONTROLLER, Controller, MechanismType, wrap_angle

#: Types whose per-step likelihood given θ is available here (closed form / 1-D quadrature).
MARGINAL_TYPES: tuple[str, ...] = ("free", "fixed", "prismatic", "revolute")
#: Trapezoid nodes of the revolute integral (±8 Laplace widths).
REVOLUTE_NODES = 21
_HALF_SPAN = 8.0
_LOG2PI = math.log(2 * math.pi)


def has_marginal(kind: MechanismType) -> bool:
    """Whether :func:`step_log_lik` and :func:`adapted_move` cover ``kind``."""
    return kind.name in MARGINAL_TYPES and kind.closed_form


def _log_normal2(d2, var):
    """log N of a 2-D isotropic residual with squared norm d2 and per-axis variance var."""
    return -0.5 * d2 / var - _LOG2PI - jnp.log(var)


def _revolute_nodes(theta, nominal_alpha, obs, s_trans, s_obs):
    """Trapezoid nodes α_k (K,), log integrand log f(α_k) (K,) and spacing ()."""
    r = theta[0]
    pivot = -r * jnp.stack([jnp.cos(theta[1]), jnp.sin(theta[1])])
    d = obs - pivot
    rho = jnp.sqrt(jnp.sum(d * d))
    s_a = s_trans / r
    kappa = rho * r / s_obs**2
    a_obs = nominal_alpha + wrap_angle(jnp.arctan2(d[1], d[0]) - nominal_alpha)
    prec = 1.0 / s_a**2 + kappa
    centre = (nominal_alpha / s_a**2 + kappa * a_obs) / prec
    width = 1.0 / jnp.sqrt(prec)
    z = jnp.linspace(-_HALF_SPAN, _HALF_SPAN, REVOLUTE_NODES)
    alpha = centre + width * z
    # log N(α; nominal, s_a²) (unwrapped: the nodes span ≪ π about the nominal's branch)
    lp = -0.5 * ((alpha - nominal_alpha) / s_a) ** 2 - 0.5 * _LOG2PI - jnp.log(s_a)
    # |o − p − r u(α)|² = ρ² + r² − 2ρr cos(α − α_o)
    d2 = rho**2 + r**2 - 2.0 * rho * r * jnp.cos(alpha - a_obs)
    ll = _log_normal2(jnp.maximum(d2, 0.0), s_obs**2)
    h = 2.0 * _HALF_SPAN * width / (REVOLUTE_NODES - 1)
    return alpha, lp + ll, h


def _trapezoid_log(logf, h):
    """log of the trapezoid sum of exp(logf) with spacing h (end weights ½)."""
    k = logf.shape[0]
    lw = jnp.where((jnp.arange(k) == 0) | (jnp.arange(k) == k - 1), -math.log(2.0), 0.0)
    return jax.scipy.special.logsumexp(logf + lw) + jnp.log(h)


def step_log_lik(
    kind: MechanismType,
    theta,
    target,
    obs,
    sigma_trans,
    sigma_obs,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """ℓ_t(θ) = log p(o_t | θ, a_t) with the configuration integrated out, () [nats].

    Args:
        kind: free, fixed, prismatic or revolute (:func:`has_marginal`).
        theta: (n_params,); target, obs: (2,) [m]; sigma_trans, sigma_obs: [m].

    Raises:
        ValueError: a type this module does not cover.
    """
    if not has_marginal(kind):
        raise ValueError(
            f"no closed-form per-step likelihood for {kind.name!r} (covered: "
            f"{', '.join(MARGINAL_TYPES)})"
        )
    var_o = sigma_obs**2
    if kind.name == "fixed":
        return _log_normal2(jnp.sum(obs**2), var_o)
    x0 = kind.start(theta)
    nominal = kind.step(theta, x0, target, controller)
    if kind.name == "free":
        d = obs - nominal
        return _log_normal2(jnp.sum(d * d), sigma_trans**2 + var_o)
    if kind.name == "prismatic":
        u = jnp.stack([jnp.cos(theta[0]), jnp.sin(theta[0])])
        along = jnp.dot(u, obs) - nominal[0]
        across = u[0] * obs[1] - u[1] * obs[0]
        v = sigma_trans**2 + var_o
        return (
            -0.5 * along**2 / v
            - 0.5 * jnp.log(2 * math.pi * v)
            - 0.5 * across**2 / var_o
            - 0.5 * jnp.log(2 * math.pi * var_o)
        )
    _, logf, h = _revolute_nodes(theta, nominal[0], obs, sigma_trans, sigma_obs)
    return _trapezoid_log(logf, h)


def adapted_move(
    kind: MechanismType,
    key,
    theta,
    nominal,
    obs,
    sigma_trans,
    sigma_obs,
):
    """Draw x_t from the locally optimal proposal and return its log incremental weight.

    The weight is p(x_t | nominal) p(o_t | θ, x_t) / q(x_t): exactly
    log p(o_t | θ, nominal) for free and prismatic (Gaussian posterior), an unbiased
    one-draw estimate of it for revolute (piecewise-constant proposal on the
    :func:`step_log_lik` nodes).

    Args:
        kind: free, prismatic or revolute; key: PRNG key; theta: (n_params,);
        nominal: (n_config,) the nominal next configuration; obs: (2,) [m].

    Returns:
        ``(x (n_config,), log_weight ())``.
    """
    var_t, var_o = sigma_trans**2, sigma_obs**2
    dt = nominal.dtype
    if kind.name == "free":
        v = var_t + var_o
        d = obs - nominal
        mean = nominal + (var_t / v) * d
        sd = jnp.sqrt(var_t * var_o / v)
        x = mean + sd * jax.random.normal(key, (2,), dt)
        return x, _log_normal2(jnp.sum(d * d), v)
    if kind.name == "prismatic":
        u = jnp.stack([jnp.cos(theta[0]), jnp.sin(theta[0])])
        along = jnp.dot(u, obs) - nominal[0]
        across = u[0] * obs[1] - u[1] * obs[0]
        v = var_t + var_o
        mean = nominal[0] + (var_t / v) * along
        sd = jnp.sqrt(var_t * var_o / v)
        x = jnp.reshape(mean + sd * jax.random.normal(key, (), dt), (1,))
        lw = (
            -0.5 * along**2 / v
            - 0.5 * jnp.log(2 * math.pi * v)
            - 0.5 * across**2 / var_o
            - 0.5 * jnp.log(2 * math.pi * var_o)
        )
        return x, lw
    if kind.name == "revolute":
        alpha, logf, h = _revolute_nodes(theta, nominal[0], obs, sigma_trans, sigma_obs)
        k1, k2 = jax.random.split(key)
        # cell k covers [α_k − h/2, α_k + h/2); q = P_k / h there
        log_p = logf - jax.scipy.special.logsumexp(logf)
        i = jax.random.categorical(k1, log_p)
        a = alpha[i] + h * (jax.random.uniform(k2, (), dt) - 0.5)
        s_a = sigma_trans / theta[0]
        lp = -0.5 * ((a - nominal[0]) / s_a) ** 2 - 0.5 * _LOG2PI - jnp.log(s_a)
        pivot = -theta[0] * jnp.stack([jnp.cos(theta[1]), jnp.sin(theta[1])])
        hd = obs - pivot - theta[0] * jnp.stack([jnp.cos(a), jnp.sin(a)])
        ll = _log_normal2(jnp.sum(hd * hd), var_o)
        log_q = log_p[i] - jnp.log(h)
        return jnp.reshape(wrap_angle(a), (1,)), lp + ll - log_q
    raise ValueError(f"no adapted proposal for {kind.name!r} (covered: free, prismatic, revolute)")


__all__ = ["MARGINAL_TYPES", "REVOLUTE_NODES", "adapted_move", "has_marginal", "step_log_lik"]
