"""The exact quadrature filter over θ for the types whose steps are independent given θ.

:class:`QuadratureFilter` is a :class:`~mechppl.inference.base.BeliefFilter` over *types*
with θ integrated exactly on a midpoint grid; it runs through the one run function
:func:`mechppl.inference.run_filter` like the grid filter and the particle bank. The
per-cell helpers here (:func:`theta_grid`, :func:`step_terms`, :func:`sequence_terms`,
:func:`log_lik_observations`) serve the chapter-4 diagnostics, model-quality studies and
the hinge example (:mod:`mechppl.analysis`).

**Why it is exact.** The controller's reach (0.5 m by default) exceeds every move inside
the workspace, so the nominal next configuration step(θ, x_{t−1}, a) does not depend on
x_{t−1} (free: the target; prismatic: the target's projection on the axis; revolute: the
angle of the target about the pivot, whenever the arc is < 0.5 m). Given θ the observations
are then independent across steps:

    p(o_1:T | θ, M) = Π_t ∫ N(x; step(θ, x₀, a_t), σ_trans²/scale²) N(o_t; h(θ, x), σ_obs² I) dx,

and p(o_1:T | M) = Σ_cells p(θ_cell | M) p(o_1:T | θ_cell, M) on a midpoint grid over the
prior box. The x-integral is closed form for free (Gaussian convolution) and fixed, and a
K-node quadrature in the standardised configuration noise for one-configuration types.
A type is in scope when it carries a :class:`~mechppl.models.base.Marginal` (the four
simple types do; :func:`has_quadrature`), with its own ``marginal.cell`` if it has two or
more configuration variables (free: the Gaussian convolution). Latches (contacts: the
next configuration depends on the previous one) are out of scope here.

Everything is pure JAX: ``vmap`` over grid cells, jitted per (type, K).

A model *bias* b (the filter's model moves only a fraction b of the way, §4.2.1) is
supported for one-step studies from x₀ (where x_{t−1} = x₀ is exact).
"""

from __future__ import annotations

import hashlib
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.domain import check_targets
from mechppl.inference.base import jitted_methods
from mechppl.models import DEFAULT_CONTROLLER, Noise, get_type, type_names
from mechppl.models.base import check_planar
from mechppl.models.noise import check_noise, config_difference
from mechppl.models.observation import (
    Gaussian,
    has_convolution,
    jit_argument,
    resolve_observation,
)


class ThetaGrid(NamedTuple):
    """A midpoint grid over a type's prior box.

    Attributes:
        theta: (G, n_params) cell centres (G = 1 with shape (1, 0) for free/fixed).
        log_prior: (G,) log prior mass of each cell (logsumexp = 0).
        lower, upper: (n_params,) the box.
        shape: cells per parameter.
    """

    theta: jnp.ndarray
    log_prior: jnp.ndarray
    lower: np.ndarray
    upper: np.ndarray
    shape: tuple


def has_quadrature(kind) -> bool:
    """Whether the quadrature filter (and the collapsed programs built on its cells) cover
    ``kind``: a type with a :class:`~mechppl.models.base.Marginal` (steps independent given
    θ) whose cell is its own ``marginal.cell`` or the generic rule (no configuration, or
    K nodes over one configuration variable) — a planar one (the 3-D types' closed forms
    serve the particle bank; the filter's cells are planar, ``docs/spatial.md``)."""
    kind = get_type(kind)
    if getattr(kind, "dim", 2) != 2:
        return False
    return kind.marginal is not None and (kind.marginal.cell is not None or kind.n_config <= 1)


def has_spatial_quadrature(kind) -> bool:
    """Whether the quadrature filter covers ``kind`` as a 3-D type: a spatial type with a
    :class:`~mechppl.models.base.Marginal` whose θ is nothing (``free-3d``, ``fixed-3d``) or
    a direction on S² alone (``prismatic-3d``: the cells an equal-area Fibonacci lattice,
    :func:`theta_grid`). ``revolute-3d``'s θ is four-dimensional (axis, r, α₀): its cells
    would be the lattice times the planar 96 × 192 — too many; the particle bank serves it
    (``docs/spatial.md``, "The quadrature filter in 3-D"). Not counted by
    :func:`has_quadrature` (whose consumers — the collapsed NUTS programs, ``identify``'s
    default types — are planar)."""
    kind = get_type(kind)
    if getattr(kind, "dim", 2) != 3 or kind.marginal is None:
        return False
    if not (kind.marginal.cell is not None or kind.n_config <= 1):
        return False
    return kind.n_params == 0 or (
        kind.n_params == 2 and tuple(getattr(kind, "axis_params", None) or ()) == (0, 1)
    )


#: default cells of a direction on S² (:func:`theta_grid`): 2¹⁶ lattice points, a
#: spacing of √(4π / 2¹⁶) = 0.8°
SPHERE_CELLS = 2**16


def sphere_cells(n: int) -> np.ndarray:
    """(tilt, azimuth) [rad] (n, 2) of the equal-area Fibonacci lattice on S² (each point
    the centre of a cell of area 4π/n), float64."""
    from mechppl.domain import fibonacci_directions
    from mechppl.models.sphere import angles_from_axis

    u = fibonacci_directions(int(n))
    t, a = angles_from_axis(u)
    return np.stack([np.asarray(t, float), np.asarray(a, float)], -1)


def quadrature_types() -> tuple[str, ...]:
    """The registered types the quadrature filter covers (:func:`has_quadrature`), in
    registration order."""
    return tuple(t for t in type_names() if has_quadrature(t))


def spatial_quadrature_types() -> tuple[str, ...]:
    """The 3-D types the quadrature filter covers (:func:`has_spatial_quadrature`):
    free-3d, fixed-3d, prismatic-3d (registered on first use, as every opt-in type)."""
    from mechppl.models.registry import opt_in_names

    names = dict.fromkeys((*type_names(), *opt_in_names()))  # an opt-in once registered: both
    return tuple(t for t in names if has_spatial_quadrature(t))


def theta_grid(kind, cells=None, *, bounds=None, log_density=None) -> ThetaGrid:
    """Midpoint grid over ``kind``'s prior box.

    Args:
        kind: a type or its name.
        cells: cells per parameter (default the type's ``marginal.cells``: revolute
            96 × 192, prismatic 720; else 64 each).
        bounds: ``(lower, upper)`` box, default the type's uniform default prior.
        log_density: optional vectorised callable θ (G, p) -> (G,), an unnormalised log
            prior density on the box (default uniform).
    """
    kind = get_type(kind)
    p = kind.n_params
    if p == 0:
        return ThetaGrid(jnp.zeros((1, 0)), jnp.zeros((1,)), np.zeros(0), np.zeros(0), ())
    if has_spatial_quadrature(kind):
        return _sphere_grid(kind, cells, log_density)
    if bounds is None:
        prior = kind.default_prior()
        base = getattr(prior, "base_dist", prior)
        if not hasattr(base, "low"):
            raise ValueError(f"{kind.name}: default prior is not a uniform box; give bounds")
        bounds = (np.asarray(base.low), np.asarray(base.high))
    lo = np.asarray(bounds[0], float).reshape(-1)
    hi = np.asarray(bounds[1], float).reshape(-1)
    if lo.shape != (p,) or hi.shape != (p,) or np.any(~np.isfinite(lo)) or np.any(hi <= lo):
        raise ValueError(
            f"{kind.name}: bounds must be two finite ({p},) arrays with a positive "
            f"volume (a prior with no mass); got {lo}..{hi}"
        )
    if cells is None:
        cells = kind.marginal.cells if kind.marginal is not None else None
    cells = tuple(cells or (64,) * p)
    if len(cells) != p or min(cells) < 1:
        raise ValueError(f"{kind.name}: cells must be {p} positive integers; got {cells}")
    axes = [lo[i] + (np.arange(n) + 0.5) * (hi[i] - lo[i]) / n for i, n in enumerate(cells)]
    th = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, p)
    lw = np.zeros(th.shape[0]) if log_density is None else np.asarray(log_density(th), float)
    if lw.shape != (th.shape[0],) or not np.any(np.isfinite(lw)):
        raise ValueError(f"{kind.name}: the prior has no mass on the grid")
    lw = lw - np.logaddexp.reduce(lw)
    return ThetaGrid(jnp.asarray(th), jnp.asarray(lw), lo, hi, cells)


def _sphere_grid(kind, cells, log_density) -> ThetaGrid:
    """A direction's cells: :func:`sphere_cells` (``cells = (n,)``, default
    :data:`SPHERE_CELLS`), each of equal area, so the uniform prior gives every cell mass
    1/n; ``log_density`` θ (G, 2) -> (G,) is then an unnormalised log density per unit
    area on S² (e.g. a von Mises–Fisher cone's κ μ·u)."""
    n = SPHERE_CELLS if cells is None else int(np.prod(tuple(cells)))
    if n < 1:
        raise ValueError(f"{kind.name}: cells must be a positive count; got {cells}")
    th = sphere_cells(n)
    lw = np.zeros(n) if log_density is None else np.asarray(log_density(th), float)
    if lw.shape != (n,) or not np.any(np.isfinite(lw)):
        raise ValueError(f"{kind.name}: the prior has no mass on the sphere's cells")
    lw = lw - np.logaddexp.reduce(lw)
    lo, hi = np.array([0.0, -np.pi]), np.array([np.pi, np.pi])
    return ThetaGrid(jnp.asarray(th), jnp.asarray(lw), lo, hi, (n,))


class StepTerms(NamedTuple):
    """Per-cell terms of one step, each with a leading (G,) axis.

    Attributes:
        log_lik: log p(o_t | θ, a_t).
        fit: E_{x | θ, o_t}[log p(o_t | θ, x)] (the fit term).
        kl: KL(p(x | θ, o_t) ‖ p(x | θ, a_t)) ≥ 0 (configuration Occam term);
            log_lik = fit − kl exactly.
        mean: (G, D) predictive mean of o_t (D = 2, or 3 for the spatial types).
        cov: (G, D, D) predictive covariance of o_t.
        cdf: (G, D) predictive marginal CDF of each coordinate at o_t (for PIT).
    """

    log_lik: jnp.ndarray
    fit: jnp.ndarray
    kl: jnp.ndarray
    mean: jnp.ndarray
    cov: jnp.ndarray
    cdf: jnp.ndarray


def _nodes(k: int):
    z = jnp.linspace(-7.0, 7.0, k)
    lw = -0.5 * z**2
    return z, lw - logsumexp(lw)


def _log_prob_sq(observation, d2, dim: int):
    """log N of a ``dim``-D residual with squared norm ``d2`` (…,) [m²] under the
    isotropic noise: the model's own ``log_prob_sq`` in the plane (the planar expression,
    unchanged), −d2/(2σ²) − (dim/2) log 2πσ² otherwise."""
    if dim == 2:
        return observation.log_prob_sq(d2)
    v = observation.variance
    return -0.5 * d2 / v - 0.5 * dim * jnp.log(2 * jnp.pi * v)


def _one_cell(kind, controller, k, theta, target, obs, s_trans, observation, bias):
    """One cell's :class:`StepTerms`; ``observation`` the filter's model (a pytree: σ may
    be traced), with the Gaussian convolution (``has_convolution``)."""
    x0 = kind.start(theta)
    nominal = kind.step(theta, x0, target, controller)
    if kind.n_config:
        nominal = kind.project(theta, x0 + bias * config_difference(kind, nominal, x0))
    if kind.marginal is not None and kind.marginal.cell is not None:
        return StepTerms(*kind.marginal.cell(kind, theta, nominal, obs, s_trans, observation))
    var_o = observation.variance
    eye = jnp.eye(obs.shape[-1])
    if kind.n_config == 0:
        h = kind.handle(theta, x0)
        d = obs - h
        ll = _log_prob_sq(observation, jnp.sum(d**2), obs.shape[-1])
        return StepTerms(ll, ll, jnp.zeros(()), h, var_o * eye, observation.axis_cdf(d))
    if kind.n_config != 1:
        raise ValueError(
            f"the quadrature filter's generic cell takes types with at most one "
            f"configuration variable; {kind.name} has {kind.n_config} and no marginal.cell"
        )
    z, lw = _nodes(k)
    sd = s_trans / kind.config_scale(theta, nominal)[0]
    xs = nominal[0] + sd * z
    hs = jax.vmap(lambda xi: kind.handle(theta, kind.project(theta, jnp.reshape(xi, (1,)))))(xs)
    d = obs - hs
    lk = _log_prob_sq(observation, jnp.sum(d**2, -1), obs.shape[-1])
    ll = logsumexp(lw + lk)
    wpost = jnp.exp(lw + lk - ll)
    fit = jnp.sum(wpost * lk)
    w = jnp.exp(lw)
    mean = w @ hs
    dh = hs - mean
    cov = (w[:, None] * dh).T @ dh + var_o * eye
    cdf = w @ observation.axis_cdf(d)
    return StepTerms(ll, fit, fit - ll, mean, cov, cdf)


@partial(jax.jit, static_argnums=(0, 1, 2))
def _step_cells(kind, controller, k, theta, target, obs, s_trans, observation, bias):
    return jax.vmap(_one_cell, in_axes=(None, None, None, 0, None, None, None, None, None))(
        kind, controller, k, theta, target, obs, s_trans, observation, bias
    )


@partial(jax.jit, static_argnums=(0, 1, 2))
def _seq_cells(kind, controller, k, theta, targets, obs, s_trans, observation, bias):
    f = jax.vmap(_one_cell, in_axes=(None, None, None, 0, None, None, None, None, None))
    return jax.vmap(f, in_axes=(None, None, None, None, 0, 0, None, None, None))(
        kind, controller, k, theta, targets, obs, s_trans, observation, bias
    )


def step_terms(
    kind,
    grid: ThetaGrid,
    target,
    obs,
    noise: Noise,
    *,
    model_bias: float = 1.0,
    nodes: int = 256,
    controller=DEFAULT_CONTROLLER,
) -> StepTerms:
    """One step's :class:`StepTerms` for every cell of ``grid`` (from x₀)."""
    kind = get_type(kind)
    noise = check_noise(Noise(*noise), positive=True)
    return _step_cells(
        kind,
        controller,
        int(nodes),
        grid.theta,
        jnp.asarray(target, float),
        jnp.asarray(obs, float),
        noise.sigma_trans,
        Gaussian(noise.sigma_obs),
        float(model_bias),
    )


def sequence_terms(
    kind,
    grid: ThetaGrid,
    targets,
    observations,
    noise: Noise,
    *,
    nodes: int = 256,
    controller=DEFAULT_CONTROLLER,
) -> StepTerms:
    """:class:`StepTerms` with leading (T, G) axes for a recorded sequence."""
    kind = get_type(kind)
    noise = check_noise(Noise(*noise), positive=True)
    tg = check_targets(targets, workspace=False, dim=int(getattr(kind, "dim", 2)))
    ob = np.asarray(observations, float)
    if ob.shape != tg.shape or not np.all(np.isfinite(ob)):
        raise ValueError(
            f"observations must be finite with the targets' shape {tg.shape}; got {ob.shape}"
        )
    return _seq_cells(
        kind,
        controller,
        int(nodes),
        grid.theta,
        jnp.asarray(tg),
        jnp.asarray(ob),
        noise.sigma_trans,
        Gaussian(noise.sigma_obs),
        1.0,
    )


def _digest(a):
    a = np.ascontiguousarray(np.asarray(a))
    return (a.dtype.str, a.shape, hashlib.sha1(a.tobytes()).hexdigest())


# ------------------------------------------------------------------- as a BeliefFilter
class QuadratureState(NamedTuple):
    """Per-type unnormalised log posterior over grid cells (tuple of (G_h,) arrays)."""

    log_w: tuple


class QuadratureFilter:
    """The exact quadrature filter as a :class:`~mechppl.inference.base.BeliefFilter` over
    types (one hypothesis per type; the posterior is over types).

    Hashable and compared by content (types, grids, noise, nodes, controller), so it is a
    static ``jit`` argument and two equal filters share compiled code (no recompilation).
    The state has no ``n_unexplained`` count (:class:`FilterTrace`'s is ``None``).

    Args:
        types: types or their names, each covered (:func:`has_quadrature`; default free,
            fixed, revolute, prismatic).
        noise: the filter's noise.
        grids: optional dict name -> :class:`ThetaGrid` (default :func:`theta_grid`).
        nodes: configuration quadrature nodes.
        controller: the compliant controller.
        observation: ``None`` (default: ``Gaussian(noise.sigma_obs)``) or an isotropic
            :class:`~mechppl.models.observation.Gaussian` with σ equal to
            ``noise.sigma_obs`` — the one σ_obs every cell's density uses (``noise``'s is
            the constructor's input). The x-integral is the observation model's Gaussian
            convolution, so a model without it (a ``Disc``) is refused (``ValueError``; the
            grid filter and the particle bank take it).
    """

    def __init__(
        self,
        types=("free", "fixed", "revolute", "prismatic"),
        noise=Noise(0.01, 0.01),
        grids=None,
        nodes: int = 128,
        controller=DEFAULT_CONTROLLER,
        observation: Gaussian | None = None,
    ):
        self.kinds = tuple(get_type(t) for t in types)
        dims = {int(getattr(k, "dim", 2)) for k in self.kinds}
        if len(dims) > 1:
            raise ValueError(
                "the quadrature filter's types must share one dimension; got "
                + ", ".join(f"{k.name} ({getattr(k, 'dim', 2)}-D)" for k in self.kinds)
            )
        self.dim = dims.pop() if dims else 2
        if self.dim != 2:
            bad = [k.name for k in self.kinds if not has_spatial_quadrature(k)]
            if bad:
                raise ValueError(
                    f"the quadrature filter covers the 3-D types whose θ is at most a "
                    f"direction on S² (free-3d, fixed-3d, prismatic-3d); not {', '.join(bad)} "
                    "(revolute-3d's θ is four-dimensional; the latches have no closed form): "
                    "use the particle bank"
                )
        for k in self.kinds if self.dim == 2 else ():
            check_planar(k, "the quadrature filter")
        bad = [k.name for k in self.kinds if self.dim == 2 and not has_quadrature(k)]
        if bad:
            raise ValueError(
                f"the quadrature filter covers types whose steps are independent given θ "
                f"(a Marginal with at most one configuration variable, or its own cell); not "
                f"{', '.join(bad)}: use the grid filter or the particle bank"
            )
        self.hypothesis_names = tuple(k.name for k in self.kinds)
        self.hypothesis_types = self.hypothesis_names
        self.noise = check_noise(Noise(*noise), positive=True)
        observation = resolve_observation(
            observation, self.noise.sigma_obs, "the quadrature filter"
        )
        if not has_convolution(observation):
            raise ValueError(
                "the quadrature filter integrates the transition noise in closed form, which "
                "needs a Gaussian observation model; use the grid filter or the particle "
                "bank for the disc model"
            )
        self.observation = observation
        grids = grids or {}
        self.grids = tuple(grids.get(k.name) or theta_grid(k) for k in self.kinds)
        self.nodes = int(nodes)
        self.controller = controller
        self._key = (
            self.kinds,
            tuple((_digest(g.theta), _digest(g.log_prior)) for g in self.grids),
            tuple(float(v) for v in self.noise),
            self.observation,
            self.nodes,
            self.controller,
        )
        self._hash = hash(self._key)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return isinstance(other, QuadratureFilter) and (
            other is self or (self._hash == other._hash and self._key == other._key)
        )

    def __repr__(self):
        return (
            f"QuadratureFilter({self.hypothesis_names}, cells={[g.shape for g in self.grids]}, "
            f"nodes={self.nodes}, noise={self.noise})"
        )

    def init(self, key=None) -> QuadratureState:
        return QuadratureState(tuple(g.log_prior for g in self.grids))

    def _terms(self, i, target, obs):
        return _step_cells(
            self.kinds[i],
            self.controller,
            self.nodes,
            self.grids[i].theta,
            jnp.asarray(target, float),
            jnp.asarray(obs, float),
            self.noise.sigma_trans,
            jit_argument(self.observation),
            1.0,
        )

    def update(self, key, state, target, obs) -> QuadratureState:
        """Add each cell's exact log p(o | θ, a) (pure; jitted with the filter static)."""
        return _JITTED["update"](self, key, state, target, obs)

    def _update(self, key, state, target, obs) -> QuadratureState:
        return QuadratureState(
            tuple(lw + self._terms(i, target, obs).log_lik for i, lw in enumerate(state.log_w))
        )

    def log_evidence(self, state) -> jnp.ndarray:
        return jnp.stack([logsumexp(lw) for lw in state.log_w])

    def posterior(self, state) -> jnp.ndarray:
        # softmax subtracts the maximum first: no float32 ties at |le| ~ 1e9, the sum stays 1
        return jax.nn.softmax(self.log_evidence(state))

    def sample_observation(self, key, state, target) -> jnp.ndarray:
        """One predictive draw (D,); pure JAX (vmappable over keys)."""
        return _JITTED["sample_observation"](self, key, state, target)

    def _sample_observation(self, key, state, target) -> jnp.ndarray:
        from mechppl.models.noise import perturb

        keys = jax.random.split(key, 2 + 2 * len(self.kinds))
        target = jnp.asarray(target, float)
        h = jax.random.categorical(keys[0], self.log_evidence(state))
        outs = []
        for i, (kind, g, lw) in enumerate(zip(self.kinds, self.grids, state.log_w, strict=True)):
            theta = g.theta[jax.random.categorical(keys[2 + 2 * i], lw)]
            x = kind.step(theta, kind.start(theta), target, self.controller)
            if kind.n_config:
                x = perturb(kind, keys[3 + 2 * i], theta, x, self.noise.sigma_trans)
            outs.append(kind.handle(theta, x))
        return self.observation.sample(keys[1], jnp.stack(outs)[h])

    def nominal_observations(self, state, target) -> jnp.ndarray:
        """Noise-free handle (H, D) of each type's most probable cell moved to ``target``."""
        return _JITTED["nominal_observations"](self, state, target)

    def _nominal_observations(self, state, target) -> jnp.ndarray:
        out = []
        for kind, g, lw in zip(self.kinds, self.grids, state.log_w, strict=True):
            theta = g.theta[jnp.argmax(lw)]
            x0 = kind.start(theta)
            out.append(
                kind.handle(
                    theta, kind.step(theta, x0, jnp.asarray(target, float), self.controller)
                )
            )
        return jnp.stack(out)


#: one jitted function per method, the filter a static (hashable by content) argument
_JITTED = jitted_methods("quadrature", ("update", "sample_observation", "nominal_observations"))


@partial(jax.jit, static_argnums=(0, 1, 2))
def _obs_batch(kind, controller, k, theta, target, obs, s_trans, observation, bias):
    return jax.vmap(_one_cell, in_axes=(None, None, None, None, None, 0, None, None, None))(
        kind, controller, k, theta, target, obs, s_trans, observation, bias
    ).log_lik


def log_lik_observations(
    kind,
    theta,
    target,
    observations,
    noise: Noise,
    *,
    model_bias: float = 1.0,
    nodes: int = 256,
    controller=DEFAULT_CONTROLLER,
) -> jnp.ndarray:
    """log p(o | θ, a) of one hypothesis θ (n_params,) for many observations (N, 2) -> (N,)."""
    kind = get_type(kind)
    noise = check_noise(Noise(*noise), positive=True)
    th = jnp.asarray(kind.validate(theta))
    return _obs_batch(
        kind,
        controller,
        int(nodes),
        th,
        jnp.asarray(target, float),
        jnp.asarray(observations, float),
        noise.sigma_trans,
        Gaussian(noise.sigma_obs),
        float(model_bias),
    )
