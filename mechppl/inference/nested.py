"""Evidence by nested sampling: a third route to p(o | m) beside the filters.

**Why our own sampler.** ``numpyro.contrib.nested_sampling`` (NumPyro 0.22) needs
``jaxns`` 2.x: with jaxns 3.0.0 (the current release) its import fails (``cannot import
name 'Model' from 'jaxns'``); jaxns 2.6.9 works but switches JAX to 64-bit for the whole
process on import (``jax_enable_x64``), which would change every other filter's dtype in
the same process, and its default run gave log Z = −2.42 ± 0.33 on a 1-D test with exact
−2.303 (measured 2026-12, ``docs/analysis.md``). So :func:`nested_sampling` is a small,
tested nested sampler in pure JAX (Skilling 2006) for the low-dimensional θ of these
programs (1–3 parameters on a prior box):

* the prior is uniform on the box (the types' default priors), sampled in the unit cube;
  angles over a full period wrap around (no edge);
* ``n_live`` live points; each iteration removes the ``n_batch`` worst at once and
  replaces them by constrained draws (L > L*, L* the highest removed) — the removed
  points see n, n−1, …, n−k+1 live points, so the expected log-volume shrinkage of the
  i-th is 1/(n − i) exactly as in one-at-a-time nested sampling. The batch is small
  (default n/25): the replacements start from survivors and stay correlated with them,
  and a large batch biases log Z upward — on the revolute data of the MCMC tests (8 pushes
  of ``table-3.3/revolute-1``, ``tests/inference/test_mcmc.py``; exact 42.770),
  four runs at n_live 200 gave a mean of 42.819 (spread 0.10) with a quarter of the live
  points per batch, 42.745 (spread 0.06) with 8 of 200;
* a constrained draw is ``n_slice`` steps of hit-and-run slice sampling (step-out and
  shrink), started from a random surviving live point, with directions drawn from the
  live points' covariance; all ``n_batch`` run in parallel (``vmap``);
* it stops when the live points' largest possible remaining contribution
  max L · X is below ``dlogz`` of the accumulated Z; the live points are added at the end;
* the **error bar** is the prior-volume uncertainty, by simulation: the log-shrinkages
  t_i ~ Beta(n_i, 1) redrawn ``n_sim`` times over the recorded live-point counts, the SD of
  the resulting log Z (the classic √(H/n) when n is constant). It does not include the
  constrained sampler's correlation; the tests check it against repeated runs.

:func:`log_evidence` applies it to a mechanism type: the collapsed likelihood
(:mod:`mechppl.inference.collapsed`) for revolute and prismatic; free and fixed have no θ, so
their log Z is the closed form Σ_t log p(o_t) (``method="exact"``, se 0); latches use the
fixed-θ particle filter's estimate with one key for every θ (common random numbers: a
deterministic, rough likelihood whose prior integral is unbiased for Z over keys), pooled
over ``n_keys`` keys (default 4, at least 2), and their error bar adds the key-to-key
spread (one key's integral can be 2–3 nats from the answer; :func:`log_evidence`).
"""

from __future__ import annotations

import math
import warnings
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.inference.collapsed import (
    DEFAULT_NODES,
    _log_lik_steps,
    _pf_log_lik,
    exact_log_lik,
    param_specs,
    prior_box,
)
from mechppl.inference.quadrature import has_quadrature
from mechppl.models.base import DEFAULT_CONTROLLER, Controller
from mechppl.models.observation import Gaussian


class NestedResult(NamedTuple):
    """A nested-sampling run.

    Attributes:
        log_z: log evidence [nats] (expected log-volumes).
        se: its standard error [nats] (simulated prior-volume uncertainty).
        information: H = KL(posterior ‖ prior) [nats].
        n_iter: dead points; n_like: likelihood evaluations.
        theta: (N, d) dead and final live points in parameter units; log_w: (N,) their
            normalised log posterior weights.
        method: ``"nested"``, ``"nested-pf"`` (latches: keys pooled) or ``"exact"``.
        key_log_z: latches — each common-random-number key's log Z (empty otherwise).
    """

    log_z: float
    se: float
    information: float
    n_iter: int
    n_like: int
    theta: np.ndarray
    log_w: np.ndarray
    method: str = "nested"
    key_log_z: tuple = ()


def _to_theta(u, lo, hi):
    return lo + u * (hi - lo)


def _slice_one(key, u0, l_star, chol, log_l, periodic, n_slice, max_steps):
    """``n_slice`` hit-and-run slice steps in the unit cube within {log L > l_star}."""
    d = u0.shape[0]

    def valid_ll(u):
        u = jnp.where(periodic, jnp.mod(u, 1.0), u)
        inside = jnp.all((u >= 0.0) & (u <= 1.0))
        ll = log_l(jnp.clip(u, 0.0, 1.0))
        return u, jnp.where(inside, ll, -jnp.inf)

    def one_step(carry, k):
        u, ll, n_ev = carry
        kd, kr, ks = jax.random.split(k, 3)
        z = jax.random.normal(kd, (d,))
        z = z / jnp.linalg.norm(z)
        direc = chol @ z
        r = jax.random.uniform(kr)
        left, right = -r, 1.0 - r

        def out_cond(c):
            edge, steps = c
            _, l_e = valid_ll(u + edge * direc)
            return (l_e > l_star) & (steps < max_steps)

        def out_body_l(c):
            return c[0] - 1.0, c[1] + 1

        def out_body_r(c):
            return c[0] + 1.0, c[1] + 1

        left, nl = jax.lax.while_loop(out_cond, out_body_l, (left, 0))
        right, nr = jax.lax.while_loop(out_cond, out_body_r, (right, 0))

        def sh_body(c):
            lft, rgt, kk, _, _, _, n = c
            kk, k1 = jax.random.split(kk)
            s = jax.random.uniform(k1, minval=lft, maxval=rgt)
            cand, l_c = valid_ll(u + s * direc)
            ok = l_c > l_star
            lft = jnp.where((~ok) & (s < 0), s, lft)
            rgt = jnp.where((~ok) & (s >= 0), s, rgt)
            return (lft, rgt, kk, ok, cand, l_c, n + 1)

        def sh_cond(c):  # the current point is inside, so shrinking always ends; cap anyway
            return (~c[3]) & (c[6] < 100)

        # (left, right, key, accepted, u, log L, evaluations)
        init = (left, right, ks, False, u, ll, 0)
        _, _, _, acc, u_new, l_new, n = jax.lax.while_loop(sh_cond, sh_body, init)
        u = jnp.where(acc, u_new, u)
        ll = jnp.where(acc, l_new, ll)
        return (u, ll, n_ev + nl + nr + 2 + n), None

    _, ll0 = valid_ll(u0)
    (u, ll, n_ev), _ = jax.lax.scan(one_step, (u0, ll0, 0), jax.random.split(key, n_slice))
    return u, ll, n_ev


@partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _replace(log_l, n_batch, n_slice, max_steps, key, live_u, live_ll, periodic):
    """Remove the ``n_batch`` worst live points and draw replacements above the threshold."""
    n = live_ll.shape[0]
    order = jnp.argsort(live_ll)
    live_u, live_ll = live_u[order], live_ll[order]
    dead_u, dead_ll = live_u[:n_batch], live_ll[:n_batch]
    l_star = dead_ll[-1]
    surv_u = live_u[n_batch:]
    cov = jnp.cov(surv_u.T).reshape(live_u.shape[1], live_u.shape[1])
    cov = cov + 1e-12 * jnp.eye(live_u.shape[1])
    chol = jnp.linalg.cholesky(2.0 * cov)
    k1, k2 = jax.random.split(key)
    starts = surv_u[jax.random.randint(k1, (n_batch,), 0, n - n_batch)]
    new_u, new_ll, n_ev = jax.vmap(
        lambda k, u0: _slice_one(k, u0, l_star, chol, log_l, periodic, n_slice, max_steps)
    )(jax.random.split(k2, n_batch), starts)
    return (
        dead_u,
        dead_ll,
        jnp.concatenate([new_u, surv_u]),
        jnp.concatenate([new_ll, live_ll[n_batch:]]),
        jnp.sum(n_ev),
    )


def _log_z_from(dead_ll, log_t, live_ll, n_live):
    """log Z (float64 NumPy) from dead points' log L (N,) and log-shrinkages (N,), with the
    final live points each holding X_N / n_live; returns (log Z, log weights (N + n_live,))."""
    log_x = np.cumsum(log_t)
    log_x_prev = np.concatenate([[0.0], log_x[:-1]])
    log_dx = log_x_prev + np.log(-np.expm1(log_t))
    log_w = np.concatenate([dead_ll + log_dx, live_ll + log_x[-1] - math.log(n_live)])
    return float(np.logaddexp.reduce(log_w)), log_w


def nested_sampling(
    log_lik,
    lower,
    upper,
    key,
    *,
    periodic=None,
    n_live: int = 400,
    n_batch: int | None = None,
    n_slice: int = 8,
    dlogz: float = 0.01,
    max_iter: int = 200_000,
    n_sim: int = 200,
    max_steps: int = 20,
) -> NestedResult:
    """Nested sampling of a uniform prior on the box [lower, upper] (d,) (module docstring).

    Args:
        log_lik: pure JAX callable θ (d,) -> log L [nats] (hashable: a static ``jit``
            argument; module-level functions or ``functools.partial`` of them).
        lower, upper: the prior box (d,).
        key: PRNG key.
        periodic: (d,) bool, the dimensions that wrap around (default none).
        n_live: live points; n_batch: replaced per iteration (default n_live // 25,
            at least 1; see the module docstring).
        n_slice: slice steps per constrained draw.
        dlogz: stop when the live points can add at most this to log Z [nats].
        n_sim: simulated volume sequences behind the error bar.
    """
    lo = np.asarray(lower, float).reshape(-1)
    hi = np.asarray(upper, float).reshape(-1)
    d = lo.shape[0]
    if d == 0 or hi.shape != lo.shape or np.any(~(hi > lo)) or not np.all(np.isfinite(lo + hi)):
        raise ValueError(f"the prior box must be finite with upper > lower; got {lo}..{hi}")
    n_live = int(n_live)
    n_batch = max(1, n_live // 25) if n_batch is None else int(n_batch)
    if n_live < 2 or not 1 <= n_batch < n_live:
        raise ValueError(f"need n_live >= 2 and 1 <= n_batch < n_live; got {n_live}, {n_batch}")
    per = np.zeros(d, bool) if periodic is None else np.asarray(periodic, bool).reshape(d)
    lo_j, hi_j = jnp.asarray(lo), jnp.asarray(hi)
    log_l_u = _UnitCube(log_lik, tuple(lo), tuple(hi))
    k0, key = jax.random.split(key)
    live_u = jax.random.uniform(k0, (n_live, d))
    live_ll = jax.vmap(log_l_u)(live_u)
    n_like = n_live
    dead_u, dead_ll, shrink = [], [], []
    log_x = 0.0
    log_z = -np.inf
    # expected log shrinkage E log t_i with n_i live points is −1/n_i
    steps = -1.0 / (n_live - np.arange(n_batch))
    it = 0
    while it < max_iter:
        key, k = jax.random.split(key)
        du, dl, live_u, live_ll, n_ev = _replace(
            log_l_u, n_batch, int(n_slice), int(max_steps), k, live_u, live_ll, jnp.asarray(per)
        )
        dl = np.asarray(dl, float)
        lx = log_x + np.cumsum(steps)
        lx_prev = np.concatenate([[log_x], lx[:-1]])
        log_dx = lx_prev + np.log1p(-np.exp(lx - lx_prev))
        log_z = np.logaddexp(log_z, logsumexp(dl + log_dx))
        log_x = float(lx[-1])
        dead_u.append(np.asarray(du))
        dead_ll.append(dl)
        shrink.append(steps)
        n_like += int(n_ev)
        it += n_batch
        remaining = float(np.max(np.asarray(live_ll))) + log_x
        if np.logaddexp(log_z, remaining) - log_z < dlogz:
            break
    else:
        warnings.warn(
            f"nested sampling stopped at max_iter={max_iter} before dlogz",
            RuntimeWarning,
            stacklevel=2,
        )
    dll = np.concatenate(dead_ll)
    lsteps = np.concatenate(shrink)
    end_ll = np.asarray(live_ll, float)
    lz, log_w = _log_z_from(dll, lsteps, end_ll, n_live)
    # error bar: redraw the shrinkages t_i ~ Beta(n_i, 1), i.e. log t_i = log(U) / n_i
    n_i = -1.0 / lsteps
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    sims = [
        _log_z_from(dll, np.log(rng.uniform(size=n_i.shape)) / n_i, end_ll, n_live)[0]
        for _ in range(int(n_sim))
    ]
    log_w = log_w - lz
    all_ll = np.concatenate([dll, end_ll])
    info = float(np.sum(np.exp(log_w) * (all_ll - lz)))
    theta = np.asarray(
        _to_theta(jnp.asarray(np.concatenate([np.concatenate(dead_u), live_u])), lo_j, hi_j)
    )
    return NestedResult(lz, float(np.std(sims)), info, int(dll.shape[0]), n_like, theta, log_w)


class _UnitCube:
    """log L on the unit cube: θ = lower + u (upper − lower); hashable by its parts."""

    def __init__(self, log_lik, lower: tuple, upper: tuple):
        self.log_lik, self.lower, self.upper = log_lik, lower, upper

    def __call__(self, u):
        lo, hi = jnp.asarray(self.lower), jnp.asarray(self.upper)
        return self.log_lik(_to_theta(u, lo, hi))

    def _key(self):
        return (self.log_lik, self.lower, self.upper)

    def __hash__(self):
        return hash(self._key())

    def __eq__(self, other):
        return isinstance(other, _UnitCube) and self._key() == other._key()


class _CollapsedLogLik:
    """Σ_t log p(o_t | θ) of the collapsed program; hashable by content (a static argument)."""

    def __init__(self, kind, targets, observations, noise, nodes, controller):
        self.kind, self.nodes, self.controller = kind, int(nodes), controller
        self.targets = tuple(map(tuple, np.asarray(targets, float)))
        self.obs = tuple(map(tuple, np.asarray(observations, float)))
        self.noise = (float(noise[0]), float(noise[1]))

    def __call__(self, theta):
        return _log_lik_steps(
            self.kind,
            self.controller,
            self.nodes,
            theta,
            jnp.asarray(self.targets),
            jnp.asarray(self.obs),
            self.noise[0],
            Gaussian(self.noise[1]),
        ).sum()

    def _key(self):
        return (self.kind, self.nodes, self.controller, self.targets, self.obs, self.noise)

    def __hash__(self):
        return hash(self._key())

    def __eq__(self, other):
        return type(other) is type(self) and self._key() == other._key()


class _ParticleLogLik(_CollapsedLogLik):
    """Σ_t log p̂(o_t | o_<t, θ) of the fixed-θ particle filter with one key (CRN)."""

    def __init__(self, kind, targets, observations, noise, n_particles, controller, seed):
        super().__init__(kind, targets, observations, noise, n_particles, controller)
        self.seed = int(seed)

    def __call__(self, theta):
        return _pf_log_lik(
            self.kind,
            self.controller,
            self.nodes,
            Gaussian(self.noise[1]),
            jax.random.PRNGKey(self.seed),
            theta,
            jnp.asarray(self.targets),
            jnp.asarray(self.obs),
            self.noise[0],
        ).sum()

    def _key(self):
        return super()._key() + (self.seed,)


def log_evidence(
    kind,
    targets,
    observations,
    noise,
    *,
    key,
    n_live: int = 400,
    n_batch: int | None = None,
    n_slice: int = 8,
    dlogz: float = 0.01,
    nodes: int = DEFAULT_NODES,
    n_particles: int = 1024,
    n_keys: int = 4,
    controller: Controller = DEFAULT_CONTROLLER,
) -> NestedResult:
    """log p(o_1:T | m) of one mechanism type by nested sampling, with its error bar.

    Args:
        kind: the type (or its name); targets, observations (T, 2) [m]; noise: the
            filter's :class:`~mechppl.models.noise.Noise`.
        key: PRNG key.
        n_live, n_batch, n_slice, dlogz: :func:`nested_sampling`'s settings.
        nodes: quadrature nodes of the collapsed likelihood (revolute, prismatic).
        n_particles, n_keys: latches — particles of the fixed-θ filter and independent
            runs (one common-random-number key each, at least 2, default 4); the result
            pools them (log-mean-exp: each key's integral is unbiased for Z over keys) and
            its se combines the keys' spread (the delta method's SD of exp(log Z_k − log Ẑ)
            / √K, as for replicate banks) with their volume error. One key integrates one
            fixed likelihood field: the fixed-θ filter's log-likelihood spreads ~2 nats at
            the posterior, and six keys' integrals on the revolute-1/latch-2 data were
            21.36, 16.65, 15.16, 17.72, 15.11, 20.11 (± 0.2 each) — so one key's volume
            error says nothing about the answer, and ``n_keys=1`` is refused. The filter's
            estimate must also spread ≲ 1–2 nats at the posterior, or the fields'
            integrals are biased low: on 5 latch pushes (n_live 50) 256 particles gave
            log Z 13.7 and 1024 gave 17.1 against the IS² reference 17.58 ± 0.02
            (docs/analysis.md).

    Returns:
        :class:`NestedResult` (free, fixed: the closed form, ``method="exact"``).
    """
    from mechppl.inference.mcmc import check_data

    kind, tg, ob, noise = check_data(kind, targets, observations, noise)
    if has_quadrature(kind) and kind.n_params == 0:
        ll = exact_log_lik(kind, controller, nodes, tg, ob, noise)
        return NestedResult(float(ll.sum()), 0.0, 0.0, 0, 1, np.zeros((1, 0)), np.zeros(1), "exact")
    lo, hi = prior_box(kind)
    periodic = [s.period is not None for s in param_specs(kind)]
    opts = {"n_live": n_live, "n_batch": n_batch, "n_slice": n_slice, "dlogz": dlogz}
    if has_quadrature(kind):
        f = _CollapsedLogLik(kind, tg, ob, noise, nodes, controller)
        return nested_sampling(f, lo, hi, key, periodic=periodic, **opts)
    for name, v, least in (("n_keys", n_keys, 2), ("n_particles", n_particles, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            hint = (
                " (one key integrates one fixed likelihood field; the key-to-key spread, "
                "~2 nats on latch data, needs two or more)"
                if name == "n_keys"
                else ""
            )
            raise ValueError(f"{name} must be an integer >= {least}; got {v!r}{hint}")
    runs = []
    for i, k in enumerate(jax.random.split(key, int(n_keys))):
        seed = int(jax.random.randint(jax.random.fold_in(k, i), (), 0, 2**31 - 1))
        f = _ParticleLogLik(kind, tg, ob, noise, n_particles, controller, seed)
        runs.append(nested_sampling(f, lo, hi, k, periodic=periodic, **opts))
    return pool_keys(runs)


def pool_keys(runs) -> NestedResult:
    """Pool nested-sampling runs over common-random-number keys (≥ 2): log-mean-exp of
    their log Z, se = √(spread² + volume²) with spread the delta method's
    SD(exp(log Z_k − log Ẑ)) / √K (the replicate banks' formula,
    :func:`~mechppl.inference.evidence.pooled_log_evidence`) and volume the runs' mean
    volume variance / K."""
    lzs = np.array([r.log_z for r in runs], float)
    k = len(runs)
    if k < 2:
        raise ValueError("pooling needs at least two keys")
    pooled = float(np.log(np.mean(np.exp(lzs - lzs.max()))) + lzs.max())
    rel = np.exp(lzs - pooled)
    spread = float(np.std(rel, ddof=1) / math.sqrt(k))
    vol = float(np.sqrt(np.mean([r.se**2 for r in runs]) / k))
    best = max(runs, key=lambda r: r.log_z)
    return NestedResult(
        pooled,
        float(math.hypot(spread, vol)),
        float(np.mean([r.information for r in runs])),
        sum(r.n_iter for r in runs),
        sum(r.n_like for r in runs),
        best.theta,
        best.log_w,
        "nested-pf",
        tuple(float(v) for v in lzs),
    )
