"""Collapsed mechanism programs: θ only, the configuration integrated out.

The full program (:func:`mechppl.models.program.mechanism_program`) samples θ *and* the
latent path x (T, n_config). For the closed-form types the controller's reach exceeds
every in-workspace move, so the nominal next configuration does not depend on the
previous one and, given θ, the steps are independent (``docs/smc.md``,
:mod:`mechppl.inference.quadrature`)::

    p(o_1:T | θ, m) = Π_t ∫ N(x; step(θ, x₀, a_t), σ_trans² / scale²) p(o_t | h(θ, x)) dx.

The per-step factor is the quadrature filter's cell log-likelihood
(:func:`mechppl.inference.quadrature._one_cell`; the types it covers,
:func:`~mechppl.inference.quadrature.has_quadrature`, are the collapsible ones) —
exact for free (Gaussian convolution), fixed and prismatic (the handle is linear in β, so
the K-node rule on the standardised noise is exact up to its ±7σ truncation and node
spacing), and the quadrature filter's own K-node rule for revolute. The collapsed program
is a NumPyro model of θ alone with that factor, which NUTS can sample.

**Parameterisation** (what NUTS sees):

* a bounded parameter with a uniform prior is a ``Uniform(lo, hi)`` site; NumPyro samples
  it in the unconstrained space through the logit transform (no hard edges);
* an angle whose prior is uniform over a full period (revolute α₀ over 2π, the prismatic
  axis φ over π) is an *unwrapped* variable a ~ U(lo − P, hi + P) over three periods P
  (site ``"<name>_unwrapped"``, through the logit transform too) and θ_j = lo + (a − lo)
  mod P: the wrapped value is exactly uniform on [lo, hi), and a chain crosses ±π (or
  0/π) without meeting an edge — the wrapping is in the likelihood. Each mode has three
  copies in a; the chains start in the middle period and the diagnostics are on the
  wrapped angle. (The direction of a 2-vector u ~ N(0, I₂), the other usual trick, was
  measured worse here: a concentrated angle makes a thin curved ring in u with a funnel
  at u = 0 — 182 of 4,000 transitions divergent on the revolute data of
  ``tests/inference/test_mcmc.py``, and 3× slower.)

Sites: one per parameter as above, the deterministic ``"theta"`` (n_params,) and, when
data are given, the factor ``"obs"`` (T,) = log p(o_t | θ, a_t). Without data the program
draws the collapsed generative model: ``"x"`` (T, n_config) independently around
step(θ, x₀, a_t) and ``"obs"`` (T, 2).

Latches are out of scope here (they carry no ``Marginal``): their contact flow depends on
the previous configuration and is not differentiable; :mod:`mechppl.inference.mcmc` samples
them by particle-marginal Metropolis–Hastings on a fixed-θ particle filter instead
(:func:`fixed_theta_log_lik`).
"""

from __future__ import annotations

import functools
import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from jax.scipy.special import logsumexp

from mechppl._moved import deprecated
from mechppl.inference.quadrature import _one_cell, has_quadrature
from mechppl.inference.resampling import get_resampler
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, MechanismType
from mechppl.models.noise import Noise, check_noise, perturb
from mechppl.models.observation import Gaussian
from mechppl.models.registry import get_type

#: configuration quadrature nodes of the collapsed likelihood (the quadrature filter's)
DEFAULT_NODES = 128

#: an angle's unwrapped site spans its period and this many periods on either side
ANGLE_PERIODS = 1


class ParamSpec(NamedTuple):
    """How one parameter of a type is sampled.

    Attributes:
        name: parameter name (``kind.param_names[j]``).
        lo, hi: its uniform prior's box [m or rad].
        period: ``hi - lo`` when the parameter is a full-period angle (sampled as a
            direction), else ``None`` (sampled through the logit transform).
    """

    name: str
    lo: float
    hi: float
    period: float | None


def prior_box(kind) -> tuple[np.ndarray, np.ndarray]:
    """The (lower, upper) box of ``kind``'s uniform default prior, two (n_params,) arrays."""
    kind = get_type(kind)
    if kind.n_params == 0:
        return np.zeros(0), np.zeros(0)
    lo, hi = _box(kind)
    return np.array(lo), np.array(hi)


@functools.cache
def _box(kind: MechanismType) -> tuple[tuple, tuple]:
    with jax.ensure_compile_time_eval():  # concrete even when first asked inside a trace
        prior = kind.default_prior()
        base = getattr(prior, "base_dist", prior)
        if not hasattr(base, "low"):
            raise ValueError(f"{kind.name}: the default prior is not a uniform box")
        lo = np.broadcast_to(np.asarray(base.low, float), (kind.n_params,))
        hi = np.broadcast_to(np.asarray(base.high, float), (kind.n_params,))
    return tuple(map(float, lo)), tuple(map(float, hi))


def param_specs(kind) -> tuple[ParamSpec, ...]:
    """One :class:`ParamSpec` per parameter of ``kind`` (angles over π or 2π are periodic)."""
    kind = get_type(kind)
    lo, hi = prior_box(kind)
    out = []
    for j, (name, unit) in enumerate(zip(kind.param_names, kind.param_units, strict=True)):
        width = float(hi[j] - lo[j])
        periodic = unit == "rad" and any(abs(width - p) < 1e-6 for p in (math.pi, 2 * math.pi))
        out.append(ParamSpec(name, float(lo[j]), float(hi[j]), width if periodic else None))
    return tuple(out)


def _check_collapsible(kind: MechanismType) -> None:
    if not has_quadrature(kind):
        raise ValueError(
            f"{kind.name}: no collapsed likelihood (its configuration depends on the previous "
            "one through contacts); sample it with method='pmmh' (particle-marginal "
            "Metropolis-Hastings on a fixed-theta particle filter)"
        )


@partial(jax.jit, static_argnums=(0, 1, 2))
def _log_lik_steps(kind, controller, nodes, theta, targets, observations, s_trans, observation):
    f = jax.vmap(_one_cell, in_axes=(None, None, None, None, 0, 0, None, None, None))
    return f(
        kind, controller, nodes, theta, targets, observations, s_trans, observation, 1.0
    ).log_lik


def exact_log_lik(kind, controller, nodes, targets, observations, noise):
    """Per-step log-likelihood (T,) of a type with no parameters (nothing to draw: the
    evidence is exact), from the collapsed likelihood at θ = ()."""
    return _log_lik_steps(
        kind,
        controller,
        int(nodes),
        jnp.zeros((0,)),
        jnp.asarray(targets),
        jnp.asarray(observations),
        noise.sigma_trans,
        Gaussian(noise.sigma_obs),
    )


def collapsed_log_lik(
    kind,
    theta,
    targets,
    observations,
    noise: Noise,
    *,
    nodes: int = DEFAULT_NODES,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """Per-step log p(o_t | θ, a_t) [nats], (T,), the configuration integrated out.

    Pure JAX and differentiable in θ (traceable: call it under ``jit``/``vmap``/``grad``).

    Args:
        kind: a collapsible type (:func:`~mechppl.inference.quadrature.has_quadrature`;
            free, fixed, revolute, prismatic) or its name.
        theta: (n_params,) parameters.
        targets, observations: (T, 2) [m].
        noise: the filter's :class:`Noise` (both σ > 0).
        nodes: quadrature nodes for one-configuration types.
    """
    kind = get_type(kind)
    _check_collapsible(kind)
    noise = check_noise(Noise(*noise), positive=True)
    return _log_lik_steps(
        kind,
        controller,
        int(nodes),
        jnp.asarray(theta, dtype=jnp.result_type(float)),
        jnp.asarray(targets, dtype=jnp.result_type(float)),
        jnp.asarray(observations, dtype=jnp.result_type(float)),
        noise.sigma_trans,
        Gaussian(noise.sigma_obs),
    )


def _theta_sites(kind: MechanismType):
    parts = []
    for s in param_specs(kind):
        if s.period is None:
            parts.append(numpyro.sample(s.name, dist.Uniform(s.lo, s.hi)))
        else:
            a = numpyro.sample(
                f"{s.name}_unwrapped",
                dist.Uniform(s.lo - ANGLE_PERIODS * s.period, s.hi + ANGLE_PERIODS * s.period),
            )
            parts.append(s.lo + jnp.mod(a - s.lo, s.period))
    theta = jnp.stack(parts) if parts else jnp.zeros((0,))
    if parts:
        numpyro.deterministic("theta", theta)
    return theta


def collapsed_program(
    kind,
    targets,
    noise: Noise,
    obs=None,
    *,
    nodes: int = DEFAULT_NODES,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """NumPyro model of θ alone for a collapsible type (module docstring).

    Args:
        kind: the type or its name.
        targets: (T, 2) absolute action targets [m].
        noise: the filter's :class:`Noise` (σ_trans > 0, σ_obs > 0).
        obs: optional (T, 2) observations; given, the factor site ``"obs"`` (T,) adds
            log p(o_t | θ, a_t); ``None`` draws ``"x"`` and ``"obs"`` from the collapsed
            generative model.
        nodes: configuration quadrature nodes (revolute, prismatic).
        controller: the compliant controller.

    The prior is the type's default uniform box (a user prior is not supported here).
    """
    kind = get_type(kind)
    _check_collapsible(kind)
    noise = check_noise(Noise(*noise), positive=True)
    targets = jnp.asarray(targets)
    theta = _theta_sites(kind)
    if obs is not None:
        obs = jnp.asarray(obs)
        if obs.shape != targets.shape:
            raise ValueError(f"obs must have the targets' shape {targets.shape}; got {obs.shape}")
        observation = Gaussian(noise.sigma_obs)
        ll = _log_lik_steps(
            kind, controller, int(nodes), theta, targets, obs, noise.sigma_trans, observation
        )
        numpyro.factor("obs", ll)
        return
    x0 = kind.start(theta)
    nominal = jax.vmap(lambda a: kind.step(theta, x0, a, controller))(targets)
    if kind.n_config:
        scale = noise.sigma_trans / jax.vmap(lambda x: kind.config_scale(theta, x))(nominal)
        x = numpyro.sample("x", dist.Normal(nominal, scale).to_event(2))
        x = jax.vmap(lambda xi: kind.project(theta, xi))(x)
    else:
        x = nominal
    h = jax.vmap(lambda xi: kind.handle(theta, xi))(x)
    numpyro.sample("obs", Gaussian(noise.sigma_obs).distribution(h).to_event(1))


def unconstrained_init(kind, theta) -> dict:
    """The collapsed program's unconstrained site values at θ (..., n_params).

    For ``MCMC.run(init_params=...)``: a leading batch axis of θ gives one start per chain.
    Bounded parameters map to logit((θ − lo)/(hi − lo)), angles to the logit of their
    unwrapped site in the middle period; clipped 1e-6 inside the box.
    """
    kind = get_type(kind)
    th = jnp.asarray(theta, dtype=jnp.result_type(float))
    out = {}
    for j, s in enumerate(param_specs(kind)):
        v = th[..., j]
        if s.period is None:
            p = jnp.clip((v - s.lo) / (s.hi - s.lo), 1e-6, 1 - 1e-6)
            out[s.name] = jnp.log(p) - jnp.log1p(-p)
        else:
            w = s.period * (2 * ANGLE_PERIODS + 1)
            p = jnp.clip((v - s.lo + ANGLE_PERIODS * s.period) / w, 1e-6, 1 - 1e-6)
            out[f"{s.name}_unwrapped"] = jnp.log(p) - jnp.log1p(-p)
    return out


# ----------------------------------------------------------- fixed-θ particle filter
def _systematic(key, log_w, n):
    w = jnp.exp(log_w - logsumexp(log_w))
    return get_resampler("systematic")(key, w, n)


@partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _pf_log_lik(kind, controller, n, observation, key, theta, targets, observations, s_trans):
    x0 = jnp.broadcast_to(kind.start(theta), (n, kind.n_config))

    def body(carry, inp):
        x, log_w, k = carry
        target, o = inp
        k, k_res, k_mv = jax.random.split(k, 3)
        anc = _systematic(k_res, log_w, n)
        x = x[anc]
        nominal = jax.vmap(lambda xi: kind.step(theta, xi, target, controller))(x)
        keys = jax.random.split(k_mv, n)
        x = jax.vmap(lambda kk, xi: perturb(kind, kk, theta, xi, s_trans))(keys, nominal)
        xp = jax.vmap(lambda xi: kind.project(theta, xi))(x)
        h = jax.vmap(lambda xi: kind.handle(theta, xi))(xp)
        ll = observation.log_prob(o, h)
        inc = logsumexp(ll) - jnp.log(n)
        return (x, ll, k), inc

    log_w0 = jnp.zeros((n,), x0.dtype)
    _, inc = jax.lax.scan(body, (x0, log_w0, key), (targets, observations))
    return inc


def fixed_theta_log_lik(
    kind,
    key,
    theta,
    targets,
    observations,
    noise: Noise,
    *,
    n_particles: int = 256,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """Bootstrap-particle-filter estimate of the per-step log p(o_t | o_<t, θ) [nats], (T,).

    The particle bank's transition and observation model (the same ``step``, ``perturb``
    and Gaussian observation) with θ held fixed: ``n_particles`` configurations,
    systematic resampling before every move. ``exp(sum)`` is an unbiased estimate of
    p(o_1:T | θ) — the likelihood of particle-marginal Metropolis–Hastings. Traceable (any
    type, latches included); the same ``key`` for every θ gives common random numbers.
    """
    kind = get_type(kind)
    noise = check_noise(Noise(*noise), positive=True)
    n = int(n_particles)
    if n < 1:
        raise ValueError(f"n_particles must be a positive integer; got {n_particles!r}")
    fdt = jnp.result_type(float)
    return _pf_log_lik(
        kind,
        controller,
        n,
        Gaussian(noise.sigma_obs),
        key,
        jnp.asarray(theta, fdt),
        jnp.asarray(targets, fdt),
        jnp.asarray(observations, fdt),
        noise.sigma_trans,
    )


__getattr__ = deprecated(  # the name list has_quadrature replaces
    __name__,
    {
        "COLLAPSIBLE": (
            lambda: ("free", "fixed", "revolute", "prismatic"),
            "COLLAPSIBLE is deprecated: a type is collapsible when has_quadrature(kind)",
        )
    },
)
