"""Static model evidence: prior × mapping to observation space × observation model (SPEC §8).

A *static model* (thesis §4.2.2–4.2.3) has a configuration θ (d,) with a prior on a box,
a mapping to a nominal observation o* = f(θ) (2,) in the plane, and an observation model
p(o | o*). Its marginal likelihood is

    p(o | M) = ∫ p(o | f(θ)) p(θ | M) dθ,

and with model priors P(M) the posterior is P(M | o) ∝ P(M) p(o | M). The thesis prints
the *evidence terms* P(M) p(o | M) (e.g. ½·¼·∫∫N = 0.058 for the free model at
o = (0.1, 0.1)); :class:`Comparison` reports both, under distinct names.

Observation models: :class:`Gaussian` (``Gaussian(cov=Σ)``, any positive-definite
covariance, or ``Gaussian(sigma)``) and :class:`Disc` (Eq. 4.7: uniform within radius ρ of
o*, density 1/(πρ²), the closed disc ‖o − o*‖ ≤ ρ). They are the package's one observation
model, :mod:`mechppl.models.observation` (the world, the programs and the filters use the
same classes), re-exported here; their float64 ``logpdf`` is what the quadrature below
integrates. :func:`observation_model` builds one from a name and ``rho``/``cov``.

Three ways to compute p(o | M), each independent of the others:

* ``method="closed"``: closed forms for affine mappings under a uniform box prior
  (Gaussian via normal CDFs in log space; disc via the exact interval / circle–rectangle
  area), vectorised over many observations (the maps of :mod:`mechppl.analysis.figures`);
* ``method="quad"``: adaptive SciPy quadrature (any mapping, any prior weight), done in
  log space by factoring out the integrand's maximum;
* :func:`monte_carlo_evidence`: simple Monte Carlo through a NumPyro program of the model
  (prior samples via ``Predictive``, likelihoods via ``numpyro.infer.util.log_likelihood``),
  with a standard error.

Everything is in log space; evidences that underflow float64 are flagged in
:attr:`Comparison.underflow` rather than silently becoming 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import integrate, special

from mechppl.analysis.closed_forms import (
    _log_diff_ndtr,
    chord_length,
    circle_rectangle_area,
)
from mechppl.models.observation import Disc, Gaussian, ObservationModel

_TINY_LOG = math.log(np.finfo(float).tiny)


# --------------------------------------------------------------------------- observation


def observation_model(observation: str | ObservationModel = "gaussian", *, rho=None, cov=None):
    """Build an observation model from a name (``"gaussian"``/``"disc"``) and ``rho``/``cov``.

    ``"gaussian"``: ``Gaussian(cov=cov)``, default ``cov = I`` [m²]; ``"disc"``:
    ``Disc(rho)``, radius ρ [m] (the thesis's symbol), default 0.5 m (Figs. 4-3/4-4). A model
    object is returned as is.

    Raises:
        ValueError: an unknown name, ``rho`` for the Gaussian or ``cov`` for the disc, or a
        ``rho`` that is not a positive finite radius.
    """
    if isinstance(observation, Gaussian | Disc):
        return observation
    if observation == "gaussian":
        if rho is not None:
            raise ValueError("rho applies to the disc observation model, not the gaussian one")
        return Gaussian(cov=np.eye(2) if cov is None else cov)
    if observation == "disc":
        if cov is not None:
            raise ValueError("cov applies to the gaussian observation model, not the disc one")
        rho = 0.5 if rho is None else rho
        try:
            return Disc(rho)
        except ValueError:
            raise ValueError(f"rho must be a positive finite radius [m]; got {rho!r}") from None
    raise ValueError(f"unknown observation model {observation!r} (known: gaussian, disc)")


# --------------------------------------------------------------------------------- model
@dataclass(frozen=True)
class StaticModel:
    """A static model: θ on a box with prior ∝ ``weight`` (uniform by default), and o* = f(θ).

    Args:
        name: label, e.g. ``"free"``.
        lower, upper: (d,) box bounds of θ, d ∈ {1, 2}.
        matrix, offset: the affine mapping o* = matrix @ θ + offset, matrix (2, d), offset (2,).
        mapping: alternatively any vectorised callable (N, d) -> (N, 2) (no closed forms).
        weight: optional vectorised callable (N, d) -> (N,) ≥ 0, an unnormalised prior
            density on the box (normalised numerically; must have mass).
        prior_probability: P(M), the model prior.
    """

    name: str
    lower: tuple
    upper: tuple
    matrix: tuple | None = None
    offset: tuple = (0.0, 0.0)
    mapping: Callable | None = field(default=None, compare=False)
    weight: Callable | None = field(default=None, compare=False)
    prior_probability: float = 0.5

    def __post_init__(self):
        lo = np.atleast_1d(np.asarray(self.lower, float))
        hi = np.atleast_1d(np.asarray(self.upper, float))
        if lo.shape != hi.shape or lo.ndim != 1 or lo.size not in (1, 2):
            raise ValueError(f"{self.name}: lower/upper must both be (d,) with d in (1, 2)")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"{self.name}: prior box bounds must be finite")
        if np.any(hi <= lo):
            raise ValueError(f"{self.name}: the prior has no mass (box {lo}..{hi} has zero volume)")
        object.__setattr__(self, "lower", tuple(lo))
        object.__setattr__(self, "upper", tuple(hi))
        if (self.matrix is None) == (self.mapping is None):
            raise ValueError(f"{self.name}: give exactly one of matrix (affine) or mapping")
        if self.matrix is not None:
            a = np.asarray(self.matrix, float).reshape(2, -1)
            if a.shape != (2, lo.size) or not np.all(np.isfinite(a)):
                raise ValueError(f"{self.name}: matrix must be (2, {lo.size})")
            object.__setattr__(self, "matrix", tuple(map(tuple, a)))
        b = np.asarray(self.offset, float)
        if b.shape != (2,):
            raise ValueError(f"{self.name}: offset must be (2,)")
        object.__setattr__(self, "offset", tuple(b))
        p = float(self.prior_probability)
        if not 0 < p <= 1:
            raise ValueError(f"{self.name}: prior_probability must be in (0, 1]; got {p}")
        if self.weight is not None and self.log_prior_mass() == -np.inf:
            raise ValueError(f"{self.name}: the prior has no mass (weight integrates to 0)")

    @property
    def dim(self) -> int:
        return len(self.lower)

    @property
    def volume(self) -> float:
        return float(np.prod(np.subtract(self.upper, self.lower)))

    @property
    def affine(self) -> bool:
        return self.matrix is not None

    def nominal(self, theta) -> np.ndarray:
        """o* = f(θ) for θ (N, d) -> (N, 2)."""
        th = np.asarray(theta, float).reshape(-1, self.dim)
        if self.affine:
            return th @ np.asarray(self.matrix).T + np.asarray(self.offset)
        return np.asarray(self.mapping(th), float).reshape(-1, 2)

    def log_weight(self, theta) -> np.ndarray:
        th = np.asarray(theta, float).reshape(-1, self.dim)
        if self.weight is None:
            return np.zeros(th.shape[0])
        w = np.asarray(self.weight(th), float).reshape(-1)
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError(f"{self.name}: prior weight must be finite and non-negative")
        with np.errstate(divide="ignore"):
            return np.log(w)

    def log_prior_mass(self) -> float:
        """log ∫_box weight(θ) dθ (log volume for the uniform prior)."""
        if self.weight is None:
            return math.log(self.volume)
        val = _nquad(lambda *t: float(np.exp(self.log_weight(np.array(t))[0])), self, [])
        return math.log(val) if val > 0 else -np.inf


def check_observation(obs) -> np.ndarray:
    """An observation as a finite (2,) array, or ``ValueError``."""
    o = np.asarray(obs, dtype=float)
    if o.shape != (2,):
        raise ValueError(f"an observation is a point (x, y) of shape (2,); got shape {o.shape}")
    if not np.all(np.isfinite(o)):
        raise ValueError(f"observation contains NaN or infinite values: {o}")
    return o


def _nquad(fun, model: StaticModel, points) -> float:
    ranges = list(zip(model.lower, model.upper, strict=True))
    opts = [{"limit": 200, "epsabs": 0.0, "epsrel": 1e-10}] * model.dim
    if points:
        opts = [
            dict(o, points=p) if p is not None else o for o, p in zip(opts, points, strict=True)
        ]
    return float(integrate.nquad(fun, ranges, opts=opts)[0])


# ----------------------------------------------------------------------------- log p(o|M)
def log_marginal_likelihood(
    model: StaticModel, observation: ObservationModel, obs, *, method: str = "auto"
) -> float:
    """log p(o | M) for one observation (2,) [log of a density in m⁻²].

    ``method``: ``"closed"`` (affine mapping, uniform prior), ``"quad"`` (SciPy), or
    ``"auto"`` (closed where it applies, else quad). Returns ``-inf`` when o has zero
    likelihood under every θ (disc model).
    """
    o = check_observation(obs)
    if method == "auto":
        method = "closed" if _closed_applies(model, observation) else "quad"
    if method == "closed":
        return float(log_marginal_likelihood_batch(model, observation, o[None])[0])
    if method == "quad":
        return _quad_log_ml(model, observation, o)
    raise ValueError(f"unknown method {method!r} (known: auto, closed, quad)")


def _closed_applies(model: StaticModel, observation) -> bool:
    if not model.affine or model.weight is not None:
        return False
    a = np.asarray(model.matrix)
    if model.dim == 1:
        return bool(np.any(a != 0))
    if isinstance(observation, Gaussian):
        return bool(np.linalg.matrix_rank(a) == 2)
    return bool(np.allclose(a, a[0, 0] * np.eye(2)) and a[0, 0] != 0)  # disc: scaled identity


def log_marginal_likelihood_batch(
    model: StaticModel, observation: ObservationModel, obs
) -> np.ndarray:
    """Closed-form log p(o | M) for observations (N, 2) -> (N,) (uniform box, affine map).

    Gaussian, d = 1: the integrand is Gaussian in θ — completing the square gives normal CDF
    differences (``log_ndtr``). Gaussian, d = 2: θ ↦ u = Aθ + b maps the box to a
    parallelogram; we use the exact identity
    ∫_box N(o; Aθ + b, Σ) dθ = |A|⁻¹ P(A⁻¹(o − b − ε) ∈ box), ε ~ N(0, Σ), i.e. a bivariate
    normal rectangle probability with covariance A⁻¹ΣA⁻ᵀ (factorised in log space when that
    covariance is diagonal, else SciPy's ``multivariate_normal.cdf``). Disc, d = 1: exact
    chord length; d = 2 with A = sI: exact circle–rectangle area.
    """
    o = np.asarray(obs, float)
    if o.ndim != 2 or o.shape[1] != 2:
        raise ValueError(f"observations must have shape (N, 2); got {o.shape}")
    if not _closed_applies(model, observation):
        raise ValueError(f"{model.name}: no closed form for this model/observation; use quad")
    a = np.asarray(model.matrix)
    b = np.asarray(model.offset)
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    log_v = math.log(model.volume)
    y = o - b
    if isinstance(observation, Gaussian):
        c = observation.matrix
        if model.dim == 1:
            v = a[:, 0]
            ci = np.linalg.inv(c)
            k = float(v @ ci @ v)  # precision of θ
            m = (y @ ci @ v) / k  # (N,) mode in θ
            quad_min = np.einsum("ni,ij,nj->n", y, ci, y) - k * m**2
            s = 1 / math.sqrt(k)
            lcdf = _log_diff_ndtr((lo[0] - m) / s, (hi[0] - m) / s)
            return (
                -0.5 * quad_min
                - 0.5 * math.log(np.linalg.det(2 * np.pi * c))
                + 0.5 * math.log(2 * np.pi / k)
                + lcdf
                - log_v
            )
        ai = np.linalg.inv(a)
        m = y @ ai.T  # (N, 2)
        s = ai @ c @ ai.T
        log_det = -math.log(abs(np.linalg.det(a)))
        if abs(s[0, 1]) <= 1e-14 * math.sqrt(s[0, 0] * s[1, 1]):
            sd = np.sqrt(np.diag(s))
            lp = sum(
                _log_diff_ndtr((lo[i] - m[:, i]) / sd[i], (hi[i] - m[:, i]) / sd[i])
                for i in range(2)
            )
        else:
            from scipy.stats import multivariate_normal

            p = np.array([multivariate_normal(mean=mi, cov=s).cdf(hi, lower_limit=lo) for mi in m])
            with np.errstate(divide="ignore"):
                lp = np.log(np.clip(p, 0, None))
        return lp + log_det - log_v
    rho = observation.radius
    log_norm = -math.log(math.pi * rho**2)
    if model.dim == 1:
        length = chord_length(o, rho, a[:, 0], b, lo[0], hi[0])
    else:
        sc = a[0, 0]
        centre = y / sc
        length = np.array([circle_rectangle_area(ci, rho / abs(sc), lo, hi) for ci in centre])
    with np.errstate(divide="ignore"):
        return np.log(length) + log_norm - log_v


def _quad_log_ml(model: StaticModel, observation, o) -> float:
    """log p(o|M) by adaptive quadrature, in log space (integrand scaled by its max)."""
    log_mass = model.log_prior_mass()
    if isinstance(observation, Disc) and model.affine and model.dim == 2:
        return _quad_disc_affine2(model, observation, o) - log_mass
    # the maximum of the log integrand over a coarse grid + the box
    n = 201 if model.dim == 1 else 101
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(model.lower, model.upper, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, model.dim)
    lf = observation.logpdf(o, model.nominal(grid)) + model.log_weight(grid)
    shift = float(np.max(lf))
    if shift == -np.inf:
        shift = 0.0

    def f(*t):
        th = np.array(t)[None]
        return float(
            np.exp(observation.logpdf(o, model.nominal(th))[0] + model.log_weight(th)[0] - shift)
        )

    points = None
    if isinstance(observation, Disc) and model.affine and model.dim == 1:
        a = np.asarray(model.matrix)[:, 0]
        y = o - np.asarray(model.offset)
        t0 = float(y @ a / (a @ a))
        d2 = float(y @ y - (a @ a) * t0**2)
        h = math.sqrt(max(observation.radius**2 - d2, 0) / (a @ a))
        points = [[t0 - h, t0 + h]]
    val = _nquad(f, model, points)
    with np.errstate(divide="ignore"):
        return (math.log(val) if val > 0 else -np.inf) + shift - log_mass


def _quad_disc_affine2(model, observation, o) -> float:
    """log ∫ weight(θ) 1[‖Aθ + b − o‖ < ρ] dθ / (πρ²) by 1-D quadrature over θ₁ of the
    exact θ₂-interval (a quadratic), for a full-rank affine map (returns log of unnormalised
    mass integral; the caller subtracts the prior mass)."""
    a = np.asarray(model.matrix)
    y = o - np.asarray(model.offset)
    rho = observation.radius
    lo, hi = model.lower, model.upper
    c1, c2 = a[:, 0], a[:, 1]
    # ‖θ₁c1 + θ₂c2 − y‖² < ρ²  ⇔  q2 θ₂² + 2 q1(θ₁) θ₂ + q0(θ₁) < 0
    q2 = float(c2 @ c2)

    def interval(t1):
        w = t1 * c1 - y
        q1 = float(w @ c2)
        q0 = float(w @ w) - rho**2
        disc = q1 * q1 - q2 * q0
        if disc <= 0:
            return None
        s = math.sqrt(disc)
        return max(lo[1], (-q1 - s) / q2), min(hi[1], (-q1 + s) / q2)

    def inner(t1):
        iv = interval(t1)
        if iv is None or iv[1] <= iv[0]:
            return 0.0
        if model.weight is None:
            return iv[1] - iv[0]
        return integrate.quad(
            lambda t2: float(np.exp(model.log_weight(np.array([t1, t2]))[0])),
            iv[0],
            iv[1],
            limit=200,
            epsrel=1e-10,
        )[0]

    # breakpoints: where the disc's θ₁-extent begins/ends, and where it meets θ₂ = lo/hi
    pts = []
    for t2 in (lo[1], hi[1]):
        # ‖θ₁c1 + t2 c2 − y‖ = ρ: quadratic in θ₁
        w = t2 * c2 - y
        aa, bb, cc = float(c1 @ c1), float(w @ c1), float(w @ w) - rho**2
        dd = bb * bb - aa * cc
        if dd >= 0:
            pts += [(-bb - math.sqrt(dd)) / aa, (-bb + math.sqrt(dd)) / aa]
    # extreme θ₁ of the ellipse: where the θ₂-discriminant vanishes
    m = np.linalg.inv(a)
    centre = m @ y
    cov = m @ m.T * rho**2
    half = math.sqrt(cov[0, 0])
    pts += [centre[0] - half, centre[0] + half]
    pts = sorted(p for p in pts if lo[0] < p < hi[0])
    val = integrate.quad(
        inner, lo[0], hi[0], points=pts or None, limit=400, epsabs=0.0, epsrel=1e-11
    )[0]
    with np.errstate(divide="ignore"):
        return (math.log(val) if val > 0 else -np.inf) - math.log(math.pi * rho**2)


# ----------------------------------------------------------------------------- comparison
@dataclass(frozen=True)
class Comparison:
    """Static comparison of models given one observation.

    Attributes (each a dict model name -> float):
        log_marginal_likelihood: log p(o | M).
        marginal_likelihood: p(o | M) [density in m⁻², 0.0 if it underflows].
        log_evidence: log P(M) p(o | M) (the thesis's "evidence term", in logs).
        evidence: P(M) p(o | M) — the number the thesis prints (0.058 for the free model at
            o = (0.1, 0.1)); its normaliser is P(o).
        posterior: P(M | o), computed in log space (well defined even if evidences underflow).
        underflow: names whose evidence underflows float64 (only their logs are meaningful).
    """

    obs: tuple
    observation: ObservationModel
    log_marginal_likelihood: dict
    log_evidence: dict
    posterior: dict
    method: str = "auto"

    @property
    def marginal_likelihood(self) -> dict:
        return {k: math.exp(v) for k, v in self.log_marginal_likelihood.items()}

    @property
    def evidence(self) -> dict:
        return {k: math.exp(v) for k, v in self.log_evidence.items()}

    @property
    def underflow(self) -> tuple:
        return tuple(k for k, v in self.log_evidence.items() if -np.inf < v < _TINY_LOG)

    def bayes_factor(self, a: str, b: str) -> float:
        """log Bayes factor log p(o | a) − log p(o | b) [nats]."""
        lm = self.log_marginal_likelihood
        return lm[a] - lm[b]

    def __str__(self) -> str:
        rows = [f"observation {self.observation.name} at o = {self.obs}"]
        for k in self.log_evidence:
            flag = "  (underflows: log only)" if k in self.underflow else ""
            rows.append(
                f"  {k:12s} P(M)p(o|M) = {self.evidence[k]:.4g}  "
                f"log = {self.log_evidence[k]:.4f}  P(M|o) = {self.posterior[k]:.4f}"
                f"{flag}"
            )
        return "\n".join(rows)


def compare(
    models: Sequence[StaticModel], obs, observation: ObservationModel, *, method: str = "auto"
) -> Comparison:
    """Evidence and posterior of each model given one observation (2,)."""
    o = check_observation(obs)
    if not models:
        raise ValueError("compare needs at least one model")
    names = [m.name for m in models]
    if len(set(names)) != len(names):
        raise ValueError(f"model names must be unique; got {names}")
    lml = {m.name: log_marginal_likelihood(m, observation, o, method=method) for m in models}
    lev = {m.name: lml[m.name] + math.log(m.prior_probability) for m in models}
    posterior = normalise_log(lev)
    return Comparison(tuple(float(v) for v in o), observation, lml, lev, posterior, method)


def normalise_log(log_weights: Mapping[str, float]) -> dict:
    """Posterior from log weights via log-sum-exp; ``ValueError`` if all are −inf."""
    v = np.array(list(log_weights.values()), float)
    if not np.any(np.isfinite(v)):
        raise ValueError(
            "the observation has zero likelihood under every model "
            "(all log evidences are -inf); no posterior exists"
        )
    p = np.exp(v - special.logsumexp(v))
    return {k: float(pi) for k, pi in zip(log_weights, p, strict=True)}


# ----------------------------------------------------------------------------- Monte Carlo
class MCEstimate(NamedTuple):
    """Monte Carlo estimate of p(o | M): ``mean`` ± ``se`` and ``log_mean``; ``n`` samples."""

    log_mean: float
    mean: float
    se: float
    n: int


def static_program(model: StaticModel, observation: ObservationModel, obs=None):
    """NumPyro program of a static model: θ ~ U(box), o* = f(θ), o ~ p(· | o*) (site "obs").

    The observation site is the model's own NumPyro distribution
    (``observation.distribution(o*)``: ``Normal(o*, σ).to_event(1)`` for an isotropic
    Gaussian, ``MultivariateNormal(o*, Σ)`` otherwise, the uniform disc for :class:`Disc`),
    observed when ``obs`` is given, sampled otherwise.
    """
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist

    if not model.affine:
        raise ValueError(f"{model.name}: the NumPyro program needs an affine mapping")
    theta = numpyro.sample(
        "theta", dist.Uniform(jnp.asarray(model.lower), jnp.asarray(model.upper)).to_event(1)
    )
    ostar = jnp.asarray(model.matrix) @ theta + jnp.asarray(model.offset)
    numpyro.deterministic("ostar", ostar)
    numpyro.sample(
        "obs", observation.distribution(ostar), obs=None if obs is None else jnp.asarray(obs)
    )


def monte_carlo_evidence(
    model: StaticModel, observation: ObservationModel, obs, key, *, num_samples: int = 200_000
) -> MCEstimate:
    """p(o | M) by simple Monte Carlo through :func:`static_program`.

    θ_i are drawn from the program's prior with ``numpyro.infer.Predictive``; each sample's
    log-likelihood is the program's log density of the observation sites given θ_i
    (``numpyro.infer.util.log_density`` minus the prior term, vmapped); the estimate is
    their log-mean-exp with the standard error of the mean. Independent of the quadrature.
    """
    import jax
    import jax.numpy as jnp
    from numpyro.infer import Predictive
    from numpyro.infer.util import log_density

    if model.weight is not None:
        raise ValueError(f"{model.name}: Monte Carlo supports the uniform box prior only")
    o = jnp.asarray(check_observation(obs))
    n = int(num_samples)
    if n < 2:
        raise ValueError("num_samples must be at least 2")
    prior = Predictive(static_program, num_samples=n)(key, model, observation)["theta"]
    log_prior = -math.log(model.volume)

    def loglik(th):
        lp, _ = log_density(static_program, (model, observation, o), {}, {"theta": th})
        return lp - log_prior

    ll = np.asarray(jax.vmap(loglik)(prior), dtype=float)
    finite = ll[np.isfinite(ll)]
    if finite.size == 0:
        return MCEstimate(-np.inf, 0.0, 0.0, n)
    m = float(finite.max())
    w = np.where(np.isfinite(ll), np.exp(ll - m), 0.0)
    mean_s = float(w.mean())
    se_s = float(w.std(ddof=1) / math.sqrt(n))
    return MCEstimate(m + math.log(mean_s), math.exp(m) * mean_s, math.exp(m) * se_s, n)
