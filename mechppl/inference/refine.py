"""revolute-3d's evidence and posterior by Laplace importance sampling (issue #23).

The particle bank draws revolute-3d's θ = (tilt, azimuth, r, α₀) from the prior and never
moves it without rejuvenation; on a 20-push log at σ_obs = 1 cm the posterior is a few
degrees wide on S² × a few mm in r, and 10⁴ prior draws do not resolve it: the evidence is
low and flagged unreliable, and the MAP's axis is the draws' spacing off (docs/spatial.md,
"Third-party object models"). The type's steps are independent given θ with a closed-form
ℓ_t(θ) (:func:`mechppl.inference.marginal.step_log_lik`), so the marginal likelihood
p(o | θ) = Π_t exp ℓ_t(θ) is a smooth function of four numbers, and

    Z = ∫ p(o | θ) p(θ) dθ

is estimated by importance sampling from a proposal built at its modes:

1. **Charts.** A hinge is a point (n, c) — the axis n ∈ S² and the pivot c ⟂ n, ‖c‖ = r.
   Around a base (Q, β̂), Q a rotation with Q e_z = n̂, the chart φ = (v₁, v₂, s, β) ∈ R⁴
   maps to n = Q Exp(w) e_z and the pivot c = −r(cos β f₁ + sin β f₂), (f₁, f₂) = Q Exp(w)
   (e_x, e_y), w = (−v₂, v₁, 0) (the exponential map of S² at e_z: geodesic radius ρ = ‖v‖,
   area element dA = (sin ρ / ρ) dv), r = r_lo + (r_hi − r_lo) sigmoid(s). It is smooth
   (no pole: the tilt/azimuth chart's is where the microwave's vertical axis sits) and one
   to one on ρ < π, |β − β̂| < π; draws outside that window get weight 0, which is exact
   (the window covers the whole space once). θ is read off (n, c) for ℓ_t and the prior.
2. **Modes.** Damped Newton (Levenberg–Marquardt, at most :data:`NEWTON_STEPS` steps, the
   gradient and Hessian by central differences, :data:`FD_STEP`) on
   log p(o | θ) + log p(θ) + log |∂θ/∂φ| from the bank's K heaviest distinct particles and
   from their axis-flipped twins (n and −n name one hinge: the likelihood is the same, the
   prior need not be), each in its own chart; the converged points re-centred (v = 0) and
   merged when they are one hinge with one axis sign (axis within 0.5°, pivot within 2 mm).
3. **Proposal.** A mixture of multivariate t (``df`` 4) at the modes, scale the inverse
   negative Hessian (eigenvalues floored), weights ∝ the Laplace masses; each component's
   density is taken w.r.t. one base measure dA(n) dr dβ through its inverse chart, so a
   draw is weighted by the whole mixture.
4. **Estimate.** log Ẑ = log mean w (unbiased Ẑ), its se by the delta method, the ESS, and
   the Pareto k̂ of the log weights (PSIS, ``arviz.psislw``; Vehtari et al. 2015): k̂ >
   :data:`KHAT_MAX` (0.7) means the variance of Ẑ is not to be trusted, and the result is
   flagged ``unreliable``. A mode that no start reached is missing from Ẑ and cannot be
   flagged: the starts are the bank's heaviest particles, so the bank must have put some
   weight near every mode of note.

The density, the charts and the mixture are pure JAX, each compiled once (every batch the
density sees has :data:`BATCH` rows); :func:`refine_revolute_3d` chains them with NumPy
bookkeeping (the Newton steps on the finite-difference stencil, the merging of modes) on
concrete arrays, in float64 by default (``jax.enable_x64`` inside).
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

#: Levenberg–Marquardt steps per start
NEWTON_STEPS = 60
#: the Pareto k̂ above which the estimate is flagged unreliable (Vehtari et al.)
KHAT_MAX = 0.7
#: draws of the importance sampler
N_DRAWS = 2**14


class Refined(NamedTuple):
    """The importance sampler's result (floats and NumPy arrays, float64).

    Attributes:
        log_z: log Ẑ [nats]; se: its standard error (delta method); ess: Kish's ESS of
            the weights; khat: the Pareto k̂; unreliable: k̂ > :data:`KHAT_MAX` or no
            finite weight.
        theta: (N, 4) the draws (tilt, azimuth, r, α₀); log_w: (N,) their normalised log
            weights (−inf outside the charts' windows).
        modes: (M, 4) θ at the proposal's modes; n_draws: N.
    """

    log_z: float
    se: float
    ess: float
    khat: float
    unreliable: bool
    theta: np.ndarray
    log_w: np.ndarray
    modes: np.ndarray
    n_draws: int


# ------------------------------------------------------------------ geometry
def _chart_frame(Q, v):
    """(f₁, f₂, n) = Q Exp(w) as columns, w = (−v₂, v₁, 0); and log(sin ρ / ρ)."""
    from mechppl.models.rotation import exp_map

    w = jnp.stack([-v[1], v[0], jnp.zeros_like(v[0])])
    R = Q @ exp_map(w)
    r2 = jnp.dot(v, v)
    small = r2 < 1e-8
    rho = jnp.sqrt(jnp.where(small, 1.0, r2))
    log_area = jnp.where(small, -r2 / 6, jnp.log(jnp.sin(rho) / rho))
    return R, log_area, jnp.where(small, 0.0, rho)


def _theta_of(n, c, r):
    """The type's θ (4,) from the axis n (3,), the pivot c (3,) and r."""
    from mechppl.models.sphere import angles_from_axis, frame

    tilt, az = angles_from_axis(n)
    R = frame(tilt, az)
    u = -c / r
    return jnp.stack([tilt, az, r, jnp.arctan2(jnp.dot(u, R[:, 1]), jnp.dot(u, R[:, 0]))])


def _geometry(theta):
    """(n, c, r) of θ (4,) (the type's frame: :class:`~mechppl.models.spatial.Revolute3D`)."""
    from mechppl.models.spatial import Revolute3D

    _, _, n = Revolute3D.axes(theta)
    return n, Revolute3D.pivot(theta), theta[2]


def _base_of(theta):
    """The chart centred on θ: Q (3, 3) with Q e_z = n, and φ̂ = (0, 0, ·, β̂) — with Q's
    (e_x, e_y) the type's own frame at θ, β̂ = α₀."""
    from mechppl.models.sphere import frame

    return frame(theta[0], theta[1]), theta[3]


class _Chart(NamedTuple):
    Q: jnp.ndarray  # (3, 3)
    beta0: jnp.ndarray  # ()


def _from_chart(chart: _Chart, phi, box):
    """φ (4,) -> (θ (4,), log |dμ/dφ|, inside): μ = dA dr dβ; ``inside`` the window."""
    lo, hi = box
    R, log_area, rho = _chart_frame(chart.Q, phi[:2])
    sig = jax.nn.sigmoid(phi[2])
    r = lo + (hi - lo) * sig
    log_dr = jnp.log(hi - lo) + jax.nn.log_sigmoid(phi[2]) + jax.nn.log_sigmoid(-phi[2])
    b = phi[3]
    c = -r * (jnp.cos(b) * R[:, 0] + jnp.sin(b) * R[:, 1])
    inside = (rho < math.pi - 1e-6) & (jnp.abs(b - chart.beta0) < math.pi)
    return _theta_of(R[:, 2], c, r), log_area + log_dr, inside


def _to_chart(chart: _Chart, theta, box):
    """θ (4,) -> (φ (4,), log |dμ/dφ| at φ): the inverse of :func:`_from_chart`."""
    lo, hi = box
    n, c, r = _geometry(theta)
    m = chart.Q.T @ n
    s_xy = jnp.sqrt(m[0] ** 2 + m[1] ** 2)
    rho = jnp.arctan2(s_xy, m[2])  # the geodesic distance from the chart's centre
    scale = jnp.where(s_xy > 1e-12, rho / jnp.where(s_xy > 1e-12, s_xy, 1.0), 1.0)
    v = jnp.stack([m[0], m[1]]) * scale
    R, log_area, _ = _chart_frame(chart.Q, v)
    u = -c / r
    b = jnp.arctan2(jnp.dot(u, R[:, 1]), jnp.dot(u, R[:, 0]))
    b = chart.beta0 + jnp.mod(b - chart.beta0 + math.pi, 2 * math.pi) - math.pi
    p = jnp.clip((r - lo) / (hi - lo), 1e-12, 1 - 1e-12)
    s = jnp.log(p) - jnp.log1p(-p)
    log_dr = jnp.log(hi - lo) + jax.nn.log_sigmoid(s) + jax.nn.log_sigmoid(-s)
    return jnp.stack([v[0], v[1], s, b]), log_area + log_dr


# ------------------------------------------------------------------ target
def _log_target_theta(kind, prior, tg, ob, sigma_trans, observation, controller, theta):
    """log p(o | θ) + log p(θ) − log sin(tilt): the density w.r.t. dA dr dα₀ (= dA dr dβ)."""
    from mechppl.inference.marginal import step_log_lik

    ll = jax.vmap(
        lambda a, o: step_log_lik(kind, theta, a, o, sigma_trans, observation, controller)
    )(tg, ob)
    return jnp.sum(ll) + prior.log_prob(theta) - jnp.log(jnp.sin(theta[0]))


def _log_target_phi(args, chart, phi):
    kind, prior, tg, ob, s_t, obs_m, ctrl, box = args
    theta, log_j, inside = _from_chart(chart, phi, box)
    lp = _log_target_theta(kind, prior, tg, ob, s_t, obs_m, ctrl, theta) + log_j
    return jnp.where(inside, lp, -jnp.inf)


#: finite-difference steps in the chart (v [rad], s, β [rad]): the Newton steps take the
#: gradient and Hessian by central differences of the compiled log density — no autodiff:
#: the Hessian of the trapezoid-integrated ℓ_t took 40–70 s to compile, the density ~2 s
FD_STEP = 1e-4
#: the most starts (the bank's particles and their axis-flipped twins); every batch the
#: compiled density sees has MAX_STARTS × len(stencil) rows, so it compiles once
MAX_STARTS = 32


def _stencil() -> np.ndarray:
    """(33, 4) offsets of the central-difference stencil: 0, ±h eᵢ, ±h eᵢ ± h eⱼ (i < j)."""
    h, pts = FD_STEP, [np.zeros(4)]
    for i in range(4):
        for sg in (1, -1):
            e = np.zeros(4)
            e[i] = sg * h
            pts.append(e)
    for i in range(4):
        for j in range(i + 1, 4):
            for si, sj in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                e = np.zeros(4)
                e[i], e[j] = si * h, sj * h
                pts.append(e)
    return np.array(pts)


STENCIL = _stencil()
BATCH = MAX_STARTS * len(STENCIL)


def _derivatives(vals):
    """(f, gradient (K, 4), Hessian (K, 4, 4)) from the stencil's values (K, 33) (NumPy)."""
    h = FD_STEP
    f0 = vals[:, 0]
    plus, minus = vals[:, 1:9:2], vals[:, 2:9:2]
    g = (plus - minus) / (2 * h)
    H = np.zeros(vals.shape[:1] + (4, 4))
    idx = np.arange(4)
    H[:, idx, idx] = (plus - 2 * f0[:, None] + minus) / h**2
    k = 9
    for i in range(4):
        for j in range(i + 1, 4):
            pp, pm, mp, mm = (vals[:, k + d] for d in range(4))
            H[:, i, j] = H[:, j, i] = (pp - pm - mp + mm) / (4 * h * h)
            k += 4
    return f0, g, H


@partial(jax.jit, static_argnums=(0,))
def _density_batch(static, arrays, Q, beta0, phi):
    """The log target (B,) w.r.t. dφ and θ (B, 4) at B (chart, φ) pairs (one compile)."""
    kind, observation, controller = static
    prior, tg, ob, s_t, box = arrays
    args = (kind, prior, tg, ob, s_t, observation, controller, box)

    def one(q, b, p):
        chart = _Chart(q, b)
        theta, log_j, _ = _from_chart(chart, p, box)
        return _log_target_phi(args, chart, p), theta, log_j

    return jax.vmap(one)(Q, beta0, phi)


class _Density:
    """The compiled density on concrete batches of :data:`BATCH` rows (padded)."""

    def __init__(self, static, arrays, dtype):
        self.static, self.arrays, self.dtype = static, arrays, dtype

    def __call__(self, Q, beta0, phi):
        n = phi.shape[0]
        lp, th, lj = [], [], []
        for i in range(0, n, BATCH):
            sl = slice(i, min(n, i + BATCH))
            m = sl.stop - sl.start
            pad = BATCH - m
            q = np.concatenate([Q[sl], np.broadcast_to(np.eye(3), (pad, 3, 3))])
            b = np.concatenate([beta0[sl], np.zeros(pad)])
            p = np.concatenate([phi[sl], np.zeros((pad, 4))])
            a, t, j = _density_batch(
                self.static, self.arrays, *(jnp.asarray(x, self.dtype) for x in (q, b, p))
            )
            lp.append(np.asarray(a, float)[:m])
            th.append(np.asarray(t, float)[:m])
            lj.append(np.asarray(j, float)[:m])
        return np.concatenate(lp), np.concatenate(th), np.concatenate(lj)


def _newton(density, Q, beta0, phi, steps=NEWTON_STEPS):
    """Levenberg–Marquardt ascent from K points (K, 4), each in its own chart (Q (K, 3, 3),
    β̂ (K,)); one density call per step (the stencil at the trial points): (φ, f, H)."""
    K, S = phi.shape[0], len(STENCIL)

    def at(points):
        lp, _, _ = density(
            np.repeat(Q, S, 0), np.repeat(beta0, S), (points[:, None] + STENCIL).reshape(-1, 4)
        )
        return _derivatives(lp.reshape(K, S))

    f, g, H = at(phi)
    lam = np.ones(K)
    for _ in range(steps):
        if np.all(lam > 1e8):  # no start can improve any more
            break
        A = -H + lam[:, None, None] * np.eye(4)
        try:
            step = np.linalg.solve(A, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            step = np.zeros_like(g)
        step = np.where(np.isfinite(step), step, 0.0)
        f2, g2, H2 = at(phi + step)
        ok = np.isfinite(f2) & (f2 > f + 1e-9)
        phi = np.where(ok[:, None], phi + step, phi)
        f, g, H = (
            np.where(ok, f2, f),
            np.where(ok[:, None], g2, g),
            np.where(ok[:, None, None], H2, H),
        )
        lam = np.where(ok, lam / 3, lam * 4)
    return phi, f, H


# ------------------------------------------------------------------ the sampler
@jax.jit
def _mixture_log_q(theta, Q, beta0, phis, chols, log_pi, df, box):
    """log q(θ) (B,) of the t mixture w.r.t. dA dr dβ: each component through its chart;
    padded components carry log π = −inf."""

    def at(th):
        def comp(q, b, p, c, lp):
            ph, log_j = _to_chart(_Chart(q, b), th, box)
            return lp + dist.MultivariateStudentT(df, p, c).log_prob(ph) - log_j

        v = jax.vmap(comp)(Q, beta0, phis, chols, log_pi)
        return jax.scipy.special.logsumexp(jnp.where(jnp.isfinite(log_pi), v, -jnp.inf))

    return jax.vmap(at)(theta)


def refine_revolute_3d(
    kind,
    starts,
    targets,
    observations,
    sigma_trans: float,
    observation,
    key,
    *,
    prior=None,
    controller=None,
    n_draws: int = N_DRAWS,
    df: float = 4.0,
    x64: bool = True,
) -> Refined:
    """revolute-3d's log evidence by importance sampling at the modes (module docstring).

    Args:
        kind: the revolute-3d type; starts: (K, 4) θ to start the mode search from (the
            bank's heaviest distinct particles; K ≤ :data:`MAX_STARTS` / 2).
        targets, observations: (T, 3) [m]; sigma_trans [m]; observation: the isotropic
            Gaussian position model (``step_log_lik``'s).
        key: PRNG key of the draws; prior: θ's prior (default the type's), an
            :class:`~mechppl.models.sphere.AxisPrior` with its (r, α₀) box, α₀ over the
            full circle.
        n_draws: draws; df: the t components' degrees of freedom; x64: run in float64.

    Returns:
        :class:`Refined`.
    """
    from mechppl.models import DEFAULT_CONTROLLER

    controller = DEFAULT_CONTROLLER if controller is None else controller
    prior = kind.default_prior() if prior is None else prior
    starts = np.asarray(starts, float).reshape(-1, 4)
    if not 1 <= starts.shape[0] <= MAX_STARTS // 2:
        raise ValueError(f"starts must be 1 to {MAX_STARTS // 2} θ (K, 4); got {starts.shape}")
    with jax.enable_x64(bool(x64)):
        ft = jnp.float64 if x64 else jnp.float32
        box = (jnp.asarray(float(prior.box_low[0]), ft), jnp.asarray(float(prior.box_high[0]), ft))
        arrays = (prior, jnp.asarray(targets, ft), jnp.asarray(observations, ft))
        arrays += (jnp.asarray(sigma_trans, ft), box)
        density = _Density((kind, observation, controller), arrays, ft)
        th0 = np.concatenate([starts, np.asarray(_flip_jit(kind, jnp.asarray(starts, ft)), float)])
        Q, b0, phi0 = _charts_at(th0, box)
        phi, _, _ = _newton(density, Q, b0, phi0)
        _, modes, _ = density(Q, b0, phi)
        Q, b0, phi, axes, pivots = _charts_at(modes, box, True)  # re-centred on each mode
        S = len(STENCIL)
        lp, _, _ = density(
            np.repeat(Q, S, 0), np.repeat(b0, S), (phi[:, None] + STENCIL).reshape(-1, 4)
        )
        vals, _, H = _derivatives(lp.reshape(-1, S))
        covs = _covariances(H)
        keep = _distinct(axes, pivots, vals, covs)
        Q, b0, phi, covs, vals, modes = (
            Q[keep],
            b0[keep],
            phi[keep],
            covs[keep],
            vals[keep],
            modes[keep],
        )
        chols = np.linalg.cholesky(covs)
        log_mass = vals + np.sum(np.log(np.diagonal(chols, axis1=1, axis2=2)), -1)
        log_pi = log_mass - np.logaddexp.reduce(log_mass)
        th, log_w = _draw_and_weigh(
            density, (Q, b0, phi, chols, log_pi), box, key, int(n_draws), float(df), ft
        )
    return _summarise(th, log_w, modes)


@jax.jit
def _charts_jit(th, box):
    Q, b0 = jax.vmap(_base_of)(th)
    phi = jax.vmap(lambda q, b, t: _to_chart(_Chart(q, b), t, box)[0])(Q, b0, th)
    n, c, _ = jax.vmap(_geometry)(th)
    return Q, b0, phi, n, c


def _charts_at(theta, box, geometry=False):
    """Each θ's own chart (Q (K, 3, 3), β̂ (K,)) and its φ there (K, 4); with
    ``geometry`` also the axes n (K, 3) and pivots c (K, 3)."""
    out = tuple(np.asarray(a, float) for a in _charts_jit(jnp.asarray(theta), box))
    return out if geometry else out[:3]


@partial(jax.jit, static_argnums=(0,))
def _flip_jit(kind, th):
    return kind.flip_axis(th)


def _covariances(H):
    """The negative inverse Hessians (K, 4, 4), eigenvalues floored (a saddle's too)."""
    w, V = np.linalg.eigh(-0.5 * (H + np.swapaxes(H, 1, 2)))
    w = np.maximum(w, 1e-6 * np.max(np.abs(w), axis=1, keepdims=True) + 1e-12)
    return np.einsum("kij,kj,klj->kil", V, 1.0 / w, V)


def _distinct(axes, pivots, vals, covs, *, axis_deg=0.5, pivot_m=2e-3, below=30.0):
    """Indices of one representative per distinct (n, c) among the modes (the best value),
    dropping those whose Laplace mass is ``below`` nats under the best's."""
    ok = np.isfinite(vals)
    order = [int(i) for i in np.argsort(-np.where(ok, vals, -np.inf)) if ok[i]]
    geo = [(axes[i], pivots[i]) for i in order]
    mass = {i: vals[i] + 0.5 * np.linalg.slogdet(covs[i])[1] for i in order}
    best = max(mass.values()) if mass else -np.inf
    kept, kept_geo = [], []
    for i, (n, c) in zip(order, geo, strict=True):
        if mass[i] < best - below:
            continue
        same = any(
            n @ n2 > math.cos(math.radians(axis_deg)) and np.linalg.norm(c - c2) < pivot_m
            for n2, c2 in kept_geo
        )
        if not same:
            kept.append(i)
            kept_geo.append((n, c))
    if not kept:
        raise ValueError("revolute-3d refinement: no start reached a finite log density")
    return np.asarray(kept)


def _draw_and_weigh(density, mix, box, key, n, df, ft):
    """n draws of the t mixture, each weighed by target / mixture: (θ (n, 4), log w (n,))."""
    Q, b0, phis, chols, log_pi = mix
    M = phis.shape[0]
    # a NumPy generator seeded by the key's bits: the same key, the same draws (JAX's own
    # samplers would compile three more programs in float64 for ~1 s)
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).astype(np.uint32).ravel())
    p = np.exp(log_pi - np.max(log_pi))
    comp = rng.choice(M, size=n, p=p / p.sum())
    z = rng.standard_normal((n, 4))
    g = rng.gamma(df / 2, 1.0, n) / (df / 2)
    x = phis[comp] + np.einsum("nij,nj->ni", chols[comp], z) / np.sqrt(g)[:, None]
    lt, theta, log_j = density(Q[comp], b0[comp], x)  # w.r.t. dφ of each draw's own chart
    lt = lt - log_j  # w.r.t. dA dr dβ (−inf outside the chart's window)
    pad = MAX_STARTS - M
    mix_arrays = (
        np.concatenate([Q, np.broadcast_to(np.eye(3), (pad, 3, 3))]),
        np.concatenate([b0, np.zeros(pad)]),
        np.concatenate([phis, np.zeros((pad, 4))]),
        np.concatenate([chols, np.broadcast_to(np.eye(4), (pad, 4, 4))]),
        np.concatenate([log_pi, np.full(pad, -np.inf)]),
    )
    padded = np.concatenate([theta, np.zeros((-n % BATCH, 4)) + theta[:1]])  # one shape
    lq = np.concatenate(
        [
            np.asarray(
                _mixture_log_q(
                    jnp.asarray(padded[i : i + BATCH], ft),
                    *(jnp.asarray(a, ft) for a in mix_arrays),
                    jnp.asarray(df, ft),
                    box,
                ),
                float,
            )
            for i in range(0, n, BATCH)
        ]
    )[:n]
    ok = np.isfinite(lt)
    return theta, np.where(ok, lt - lq, -np.inf)


def _summarise(theta, log_w, modes) -> Refined:
    import arviz as az

    n = log_w.size
    fin = np.isfinite(log_w)
    if not fin.any():
        return Refined(-np.inf, np.inf, 0.0, np.inf, True, theta, log_w, modes, n)
    m = np.max(log_w[fin])
    w = np.where(fin, np.exp(log_w - m), 0.0)
    mean = w.mean()
    log_z = float(m + np.log(mean))
    se = float(w.std(ddof=1) / (np.sqrt(n) * mean))
    ess = float(w.sum() ** 2 / np.sum(w**2))
    lw = np.where(fin, log_w, -1e300)
    _, khat = az.psislw(lw - m)
    khat = float(np.asarray(khat))
    norm = np.where(fin, log_w - (m + np.log(w.sum())), -np.inf)
    return Refined(log_z, se, ess, khat, khat > KHAT_MAX, theta, norm, modes, n)
