"""Posterior sampling of one mechanism type with NumPyro: converged chains or a warning.

``MCMC(NUTS(mechanism_program))`` — a NumPyro user's first move — fails on these programs:
the latent path x (T × n_config) with angle wrapping and a prior with hard edges makes a
multimodal, badly scaled posterior, and from NumPyro's default start the chains sit in a
mode 170 nats below the truth without complaint (docs/analysis.md, "NumPyro's own inference
on the programs"; reproduced in ``tests/inference/test_mcmc.py``). :func:`sample_posterior`
avoids it by

1. sampling the **collapsed** program (:mod:`mechppl.inference.collapsed`: θ only, the
   configuration integrated out) for revolute and prismatic, with angles as unwrapped
   variables over three periods and bounded parameters through the logit transform; the full
   program for free (its path is Gaussian given the data: nothing to collapse onto);
   nothing for fixed (no parameters, no configuration: the draws are exact);
2. starting every chain from a **robust initialisation**: ``n_init`` prior draws weighted
   by their collapsed likelihood and resampled (sampling-importance-resampling), so the
   chains start in the posterior's modes in proportion to their mass — never in a far
   mode the sampler cannot leave;
3. **checking convergence**: split-``r_hat`` (rank-normalised, ArviZ) ≤ ``r_hat_max``
   (1.01) and bulk ESS ≥ ``min_ess`` (400) on every parameter (angles centred on their
   circular mean first); otherwise :class:`UnconvergedWarning` (or ``ValueError`` with
   ``on_unconverged="raise"``) with the numbers, and the diagnostics are in the result.

**Latches** (contact flow: not differentiable, history-dependent): particle-marginal
Metropolis–Hastings (PMMH, Andrieu, Doucet & Holenstein 2010). The likelihood p(o | θ)
is the unbiased estimate of a fixed-θ bootstrap particle filter on the bank's own model
(:func:`mechppl.inference.collapsed.fixed_theta_log_lik`, 1024 particles by default: the
estimate must spread ≲ 2 nats or the chains stick). A pilot weights ``n_init`` prior draws
by that estimate; the chains start at draws resampled from it, and each iteration is, at
random, a Gaussian random walk in the prior box (angles wrapped, other parameters
reflected at the box: symmetric; scaled by the pilot's covariance) or an independence move
from a kernel density of the pilot's draws mixed with 10 % of the prior (it carries the
chains across the posterior's ridges and modes, where the random walk alone did not:
docs/analysis.md). Each kernel leaves p(θ) p̂(o | θ) invariant, so the mixture is exact
PMMH. A gradient-free NumPyro kernel (``SA``, ``AIES``) on
the *full* latch program would have to move T × 2 latent configurations through contact
discontinuities; PMMH moves the 3 parameters alone.

The result is ArviZ ``InferenceData``: ``posterior`` (one variable per parameter; free:
``x`` (T, 2)), ``log_likelihood`` ``obs`` (chain, draw, T) = log p(o_t | θ, a_t) with the
configuration integrated out (PMMH: the filter's estimate of log p(o_t | o_<t, θ)), the
``observed_data``, ``sample_stats`` and, in ``posterior.attrs``, the method, the
diagnostics (``r_hat_max``, ``ess_bulk_min``, per-parameter values) and ``converged``.
"""

from __future__ import annotations

import warnings

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import check_targets
from mechppl.inference.circular import centred as _centred
from mechppl.inference.collapsed import (
    DEFAULT_NODES,
    _log_lik_steps,
    collapsed_program,
    exact_log_lik,
    param_specs,
    prior_box,
    unconstrained_init,
)
from mechppl.inference.pmmh import _pmmh_chains, _pmmh_pilot
from mechppl.inference.quadrature import has_quadrature
from mechppl.models.base import DEFAULT_CONTROLLER, Controller
from mechppl.models.noise import Noise, check_noise
from mechppl.models.observation import Gaussian
from mechppl.models.program import mechanism_program
from mechppl.models.registry import get_type

METHODS = ("auto", "nuts", "pmmh", "exact")


class UnconvergedWarning(UserWarning):
    """The chains did not meet the convergence criteria (r_hat, bulk ESS)."""


# ---------------------------------------------------------------- input checks
def check_data(kind, targets, observations, noise):
    """Validated (type, targets (T, 2), observations (T, 2), noise); one-line ValueError."""
    kind = get_type(kind)
    tg = check_targets(targets, workspace=False)
    ob = np.asarray(observations, dtype=float)
    if ob.shape != tg.shape or not np.all(np.isfinite(ob)):
        raise ValueError(
            f"observations must be finite with the targets' shape {tg.shape}; got {ob.shape}"
        )
    return kind, tg, ob, check_noise(Noise(*noise), positive=True)


def _count(v, name, lo=1):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ValueError(f"{name} must be an integer >= {lo}; got {v!r}")
    return int(v)


# ---------------------------------------------------------------- diagnostics
def convergence(
    draws: dict, periods: dict | None = None, *, r_hat_max: float = 1.01, min_ess: float = 400
):
    """Convergence diagnostics of chains ``draws`` (name -> (chain, draw, ...) arrays).

    Returns a dict: ``r_hat`` and ``ess_bulk`` (name -> worst element), ``r_hat_max``,
    ``ess_bulk_min``, ``converged`` (r_hat ≤ r_hat_max and ESS ≥ min_ess everywhere), and
    the thresholds. ``periods`` names the circular variables (name -> period).
    """
    periods = periods or {}
    rh, es = {}, {}
    for name, v in draws.items():
        v = np.asarray(v, dtype=float)
        v = _centred(v, periods.get(name))
        if v.shape[0] == 1:  # one chain: its two halves as chains (ArviZ needs two)
            h = v.shape[1] // 2
            v = np.stack([v[0, :h], v[0, h : 2 * h]])
        flat = v.reshape(v.shape[0], v.shape[1], -1)
        if flat.shape[-1] == 0:
            continue
        r = [float(az.rhat(flat[..., i])) for i in range(flat.shape[-1])]
        e = [float(az.ess(flat[..., i], method="bulk")) for i in range(flat.shape[-1])]
        rh[name] = float(np.nanmax(r)) if not np.all(np.isnan(r)) else float("nan")
        es[name] = float(np.nanmin(e)) if not np.all(np.isnan(e)) else float("nan")
    r_max = max(rh.values(), default=1.0)
    e_min = min(es.values(), default=float("inf"))
    ok = bool(np.isfinite(r_max) and r_max <= r_hat_max and e_min >= min_ess)
    return {
        "r_hat": rh,
        "ess_bulk": es,
        "r_hat_max": float(r_max),
        "ess_bulk_min": float(e_min),
        "converged": ok,
        "r_hat_threshold": float(r_hat_max),
        "ess_threshold": float(min_ess),
    }


def _report(kind_name, method, diag, on_unconverged):
    if diag["converged"]:
        return
    msg = (
        f"{kind_name} ({method}): chains not converged — max r_hat "
        f"{diag['r_hat_max']:.3f} (need <= {diag['r_hat_threshold']:g}), min bulk ESS "
        f"{diag['ess_bulk_min']:.0f} (need >= {diag['ess_threshold']:g}); per parameter "
        + ", ".join(
            f"{k}: r_hat {diag['r_hat'][k]:.3f} ESS {diag['ess_bulk'][k]:.0f}"
            for k in diag["r_hat"]
        )
        + " — run longer chains (num_samples) or more warm-up"
    )
    if on_unconverged == "raise":
        raise ValueError(msg)
    warnings.warn(msg, UnconvergedWarning, stacklevel=3)


# ---------------------------------------------------------------- initialisation
def sir_init(kind, key, targets, observations, noise, n_chains, *, n_init=4096, nodes=128):
    """Chain starts θ (n_chains, n_params) by sampling-importance-resampling.

    ``n_init`` draws from the type's prior, weighted by the collapsed likelihood
    exp Σ_t log p(o_t | θ, a_t), resampled ``n_chains`` times (multinomial): approximate
    posterior draws, in every mode in proportion to its mass.
    """
    kind = get_type(kind)
    k1, k2 = jax.random.split(key)
    th = kind.default_prior().sample(k1, (int(n_init),))
    ll = jax.vmap(
        lambda t: _log_lik_steps(
            kind,
            DEFAULT_CONTROLLER,
            int(nodes),
            t,
            jnp.asarray(targets),
            jnp.asarray(observations),
            noise.sigma_trans,
            Gaussian(noise.sigma_obs),
        ).sum()
    )(th)
    idx = jax.random.categorical(k2, jnp.where(jnp.isfinite(ll), ll, -jnp.inf), shape=(n_chains,))
    return th[idx]


# ---------------------------------------------------------------- NUTS
def _nuts(kind, key, tg, ob, noise, model, model_kwargs, init, cfg):
    from numpyro.infer import MCMC, NUTS

    kernel = NUTS(model, target_accept_prob=cfg["target_accept"], dense_mass=cfg["dense_mass"])
    mcmc = MCMC(
        kernel,
        num_warmup=cfg["num_warmup"],
        num_samples=cfg["num_samples"],
        num_chains=cfg["num_chains"],
        chain_method="vectorized",
        progress_bar=cfg["progress_bar"],
    )
    if cfg["num_chains"] == 1:  # NumPyro takes one chain's start without a chain axis
        init = jax.tree.map(lambda v: v[0], init)
    mcmc.run(
        key,
        kind,
        jnp.asarray(tg),
        noise,
        obs=jnp.asarray(ob),
        init_params=init,
        extra_fields=("potential_energy", "diverging", "num_steps"),
        **model_kwargs,
    )
    return mcmc.get_samples(group_by_chain=True), mcmc.get_extra_fields(group_by_chain=True)


def _ll_draws(kind, theta, tg, ob, noise, nodes, controller):
    """(chain, draw, T) collapsed per-step log likelihood at θ draws (chain, draw, p)."""
    c, d = theta.shape[:2]
    flat = jnp.reshape(theta, (c * d, kind.n_params))
    f = jax.vmap(
        lambda t: _log_lik_steps(
            kind,
            controller,
            int(nodes),
            t,
            jnp.asarray(tg),
            jnp.asarray(ob),
            noise.sigma_trans,
            Gaussian(noise.sigma_obs),
        )
    )
    return np.asarray(f(flat)).reshape(c, d, -1)


# ---------------------------------------------------------------- the entry point
def sample_posterior(
    kind,
    targets,
    observations,
    noise: Noise,
    *,
    key,
    num_chains: int = 4,
    num_warmup: int = 500,
    num_samples: int = 1000,
    method: str = "auto",
    n_init: int = 4096,
    nodes: int = DEFAULT_NODES,
    r_hat_max: float = 1.01,
    min_ess: float = 400,
    on_unconverged: str = "warn",
    target_accept: float = 0.9,
    dense_mass: bool = True,
    pmmh_particles: int = 1024,
    pmmh_thin: int = 1,
    pmmh_independence: float = 0.5,
    controller: Controller = DEFAULT_CONTROLLER,
    progress_bar: bool = False,
) -> az.InferenceData:
    """Posterior draws of θ for one mechanism type from several converged chains.

    Args:
        kind: the mechanism type (or its name).
        targets: (T, 2) absolute targets [m]; observations: (T, 2) [m].
        noise: the filter's :class:`Noise` (both σ > 0).
        key: PRNG key (initialisation and every chain derive from it).
        num_chains: chains (≥ 2 for r_hat; 4 recommended).
        num_warmup, num_samples: per chain (PMMH: burn-in and kept iterations).
        method: ``"auto"`` (a collapsible type, :func:`~mechppl.inference.quadrature.
            has_quadrature`, with parameters — revolute, prismatic — NUTS on the collapsed
            program; without — free — NUTS on the full program's path; with nothing to
            draw — fixed — ``"exact"``; the others, latches: ``"pmmh"``), or one of
            ``"nuts"``, ``"pmmh"``, ``"exact"`` (nothing to draw only).
        n_init: prior draws behind the sampling-importance-resampling start (NUTS) and
            the pilot (PMMH: each weighted by one ``pmmh_particles`` filter run).
        nodes: configuration quadrature nodes of the collapsed likelihood.
        r_hat_max, min_ess: the convergence criteria (split r_hat, bulk ESS).
        on_unconverged: ``"warn"`` (:class:`UnconvergedWarning`) or ``"raise"``.
        target_accept, dense_mass: NUTS settings.
        pmmh_particles: particles of PMMH's fixed-θ filter (its log-likelihood estimate
            should spread ≲ 2 nats at the posterior: ``attrs["pmmh_loglik_sd"]``; on 5
            latch pushes 128 particles spread 10 nats, 1024 about 1.5); pmmh_thin: keep
            every k-th; pmmh_independence: the probability of an independence move (the
            pilot's kernel-density proposal) instead of a random-walk move.

    Returns:
        ``arviz.InferenceData`` (module docstring); ``idata.posterior.attrs`` holds
        ``method``, ``converged``, ``r_hat_max``, ``ess_bulk_min``, and (NUTS) the number
        of divergences.
    """
    kind, tg, ob, noise = check_data(kind, targets, observations, noise)
    num_chains = _count(num_chains, "num_chains")
    num_warmup = _count(num_warmup, "num_warmup", 0)
    num_samples = _count(num_samples, "num_samples")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    if on_unconverged not in ("warn", "raise"):
        raise ValueError(f"on_unconverged must be 'warn' or 'raise'; got {on_unconverged!r}")
    collapsible = has_quadrature(kind)
    nothing_to_draw = collapsible and kind.n_params == 0 and kind.n_config == 0  # fixed
    if method == "auto":
        method = "exact" if nothing_to_draw else "nuts" if collapsible else "pmmh"
    if method == "exact" and not nothing_to_draw:
        raise ValueError(
            f"method='exact' is for a type with nothing to draw (no parameters, no "
            f"configuration: the fixed body); {kind.name} has draws"
        )
    if method == "nuts" and not collapsible:
        raise ValueError(
            f"{kind.name}: NUTS needs the collapsed likelihood of a type whose steps are "
            "independent given θ (a Marginal); a latch's contact flow is not; use "
            "method='pmmh'"
        )
    if method == "nuts" and nothing_to_draw:
        method = "exact"
    coords = {"step": np.arange(tg.shape[0]), "axis": ["x", "y"]}
    observed = {"obs": ob}
    ll_const = None
    if collapsible and kind.n_params == 0:
        ll_const = np.asarray(exact_log_lik(kind, controller, nodes, tg, ob, noise))

    if method == "exact":
        ll = np.broadcast_to(ll_const, (num_chains, num_samples, tg.shape[0])).copy()
        idata = az.from_dict(
            posterior={},
            log_likelihood={"obs": ll},
            observed_data=observed,
            coords=coords,
            dims={"obs": ["step"]},
        )
        _attrs(idata, kind, "exact", convergence({}), {"num_divergent": 0})
        return idata

    specs = param_specs(kind)
    periods = {s.name: s.period for s in specs if s.period is not None}
    cfg = {
        "num_warmup": num_warmup,
        "num_samples": num_samples,
        "num_chains": num_chains,
        "target_accept": float(target_accept),
        "dense_mass": bool(dense_mass),
        "progress_bar": bool(progress_bar),
    }
    k_init, k_run = jax.random.split(key)

    if method == "nuts" and kind.n_params == 0:
        # no θ (free): NUTS on the full program's path; x_t | o_t is Gaussian for free, so
        # it converges from the observations
        init = {"x": jnp.broadcast_to(jnp.asarray(ob), (num_chains,) + ob.shape)}
        samples, extra = _nuts(kind, k_run, tg, ob, noise, mechanism_program, {}, init, cfg)
        x = np.asarray(samples["x"])
        diag = convergence({"x": x}, r_hat_max=r_hat_max, min_ess=min_ess)
        ll = np.broadcast_to(ll_const, x.shape[:2] + (tg.shape[0],)).copy()
        idata = az.from_dict(
            posterior={"x": x},
            log_likelihood={"obs": ll},
            observed_data=observed,
            sample_stats=_stats(extra),
            coords=coords,
            dims={"x": ["step", "axis"], "obs": ["step"]},
        )
        _attrs(idata, kind, "nuts-full", diag, {"num_divergent": int(np.sum(extra["diverging"]))})
        _report(kind.name, "NUTS on the full program", diag, on_unconverged)
        return idata

    if method == "nuts":
        th0 = sir_init(kind, k_init, tg, ob, noise, num_chains, n_init=n_init, nodes=nodes)
        init = unconstrained_init(kind, th0)
        samples, extra = _nuts(
            kind,
            k_run,
            tg,
            ob,
            noise,
            collapsed_program,
            {"nodes": int(nodes), "controller": controller},
            init,
            cfg,
        )
        theta = np.asarray(samples["theta"], float)
        stats = _stats(extra)
        extra_attrs = {"num_divergent": int(np.sum(extra["diverging"]))}
        label = "nuts-collapsed"
    else:  # pmmh
        n_pf = _count(pmmh_particles, "pmmh_particles")
        if not 0.0 <= float(pmmh_independence) <= 1.0:
            raise ValueError(f"pmmh_independence must be in [0, 1]; got {pmmh_independence!r}")
        th0, chol, q, info = _pmmh_pilot(
            kind, k_init, tg, ob, noise, num_chains, _count(n_init, "n_init", 2), n_pf, controller
        )
        lo, hi = prior_box(kind)
        periodic = np.array([s.period is not None for s in specs])
        fdt = jnp.result_type(float)
        args = (
            jnp.asarray(tg, fdt),
            jnp.asarray(ob, fdt),
            noise.sigma_trans,
            jnp.asarray(chol, fdt),
            jnp.asarray(lo, fdt),
            jnp.asarray(hi, fdt),
            jnp.asarray(periodic),
            q,
            float(pmmh_independence),
        )
        thin = _count(pmmh_thin, "pmmh_thin")
        n_iter = num_warmup + num_samples * thin
        ths, incs, accs, inds = _pmmh_chains(
            kind,
            controller,
            n_pf,
            Gaussian(noise.sigma_obs),
            n_iter,
            thin,
            jax.random.split(k_run, num_chains),
            jnp.asarray(th0, fdt),
            args,
        )
        keep = slice(num_warmup // thin, None)
        theta = np.asarray(ths, float)[:, keep][:, :num_samples]
        ll = np.asarray(incs, float)[:, keep][:, :num_samples]
        acc = np.asarray(accs)[:, num_warmup:]
        ind = np.asarray(inds)[:, num_warmup:]
        stats = {"accepted": acc[:, ::thin][:, :num_samples]}
        extra_attrs = {
            "acceptance_rate": float(acc.mean()),
            "acceptance_rate_random_walk": float(acc[~ind].mean()) if (~ind).any() else np.nan,
            "acceptance_rate_independence": float(acc[ind].mean()) if ind.any() else np.nan,
            "pmmh_particles": n_pf,
            "pmmh_pilot_ess": info["pilot_ess"],
            "pmmh_loglik_sd": info["loglik_sd"],
        }
        label = "pmmh"

    post = {s.name: theta[..., j] for j, s in enumerate(specs)}
    diag = convergence(post, periods, r_hat_max=r_hat_max, min_ess=min_ess)
    if label != "pmmh":
        ll = _ll_draws(kind, jnp.asarray(theta), tg, ob, noise, nodes, controller)
    idata = az.from_dict(
        posterior=post,
        log_likelihood={"obs": ll},
        observed_data=observed,
        sample_stats=stats,
        coords=coords,
        dims={"obs": ["step"]},
    )
    _attrs(idata, kind, label, diag, extra_attrs)
    _report(kind.name, label, diag, on_unconverged)
    return idata


def _stats(extra) -> dict:
    return {
        "lp": -np.asarray(extra["potential_energy"]),
        "diverging": np.asarray(extra["diverging"]),
        "n_steps": np.asarray(extra["num_steps"]),
    }


def _attrs(idata, kind, method, diag, extra):
    attrs = {
        "mechanism_type": kind.name,
        "method": method,
        "converged": int(diag["converged"]),
        "r_hat_max": diag["r_hat_max"],
        "ess_bulk_min": diag["ess_bulk_min"],
        **{f"r_hat_{k}": v for k, v in diag["r_hat"].items()},
        **{f"ess_bulk_{k}": v for k, v in diag["ess_bulk"].items()},
        **extra,
    }
    if "posterior" in idata.groups():
        idata.posterior.attrs.update(attrs)
    idata.log_likelihood.attrs.update(attrs)


def posterior_theta(idata, kind) -> np.ndarray:
    """θ draws (chain·draw, n_params) of a :func:`sample_posterior` result."""
    kind = get_type(kind)
    cols = [np.asarray(idata.posterior[n]).reshape(-1) for n in kind.param_names]
    return np.stack(cols, 1) if cols else np.zeros((0, 0))


def circular_mean_sd(values, period: float | None) -> tuple[float, float]:
    """Mean and SD of draws; for an angle with ``period``, centred on its circular mean."""
    v = _centred(np.asarray(values, float).ravel(), period)
    return float(v.mean()), float(v.std())


__all__ = [
    "UnconvergedWarning",
    "check_data",
    "circular_mean_sd",
    "convergence",
    "posterior_theta",
    "sample_posterior",
    "sir_init",
]
