"""The observation model: one object for the world, the programs, the filters and ch. 4.

An observation o (2,) [m] is a noisy reading of the handle position h (2,) [m] (the
isotropic Gaussian also reads a 3-D handle, (3,); the gripper's orientation is composed
with it in :class:`mechppl.models.pose.Pose`). Two models (SPEC §4 "Noise"; thesis
§3.2.4, §4.2.2, Eq. 4.7):

* :class:`Gaussian` — o ~ N(h, σ² I) (isotropic, what the world, the NumPyro programs and
  every filter use by default), or o ~ N(h, Σ) with a full (2, 2) covariance for the
  chapter-4 static analysis (:mod:`mechppl.analysis.static`);
* :class:`Disc` — o uniform within ``radius`` of h, density 1/(π r²) (thesis Eq. 4.7). The
  disc is **closed**: ‖o − h‖² ≤ r² is inside, everywhere (JAX, NumPy, sampling).

Both are frozen, hashable dataclasses, so they are static ``jit`` arguments (a filter or
world holding one stays hashable by content). Each has

* ``log_prob(obs, handle)`` — pure JAX, broadcasting over leading axes of (…, 2) inputs,
  (…,) [nats] in the inputs' dtype (−inf outside the disc);
* ``sample(key, handle)`` — a pure JAX draw of the handle's shape (…, 2);
* ``logpdf(obs, handle)`` — the same density in float64 NumPy (for SciPy quadrature);
* ``distribution(handle)`` — a NumPyro distribution with event shape (2,);
* ``unexplained_floor()`` — the per-step log-likelihood below which no hypothesis explains
  an observation (see :func:`unexplained_log_lik`);
* ``describe()`` / ``str()`` — e.g. ``"gaussian (sigma_obs = 0.01 m)"``.

The Gaussian's ``sample`` is exactly ``handle + σ · normal(key, handle.shape, handle.dtype)``
and the disc's is the particle bank's original draw (uniform angle, radius r·√u), so
seeded results did not change when the models moved here (docs/decisions.md, "One
observation model").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
from jax.scipy.special import ndtr
from numpyro.distributions import constraints

#: Tail probability below which a step's observation counts as unexplained.
UNEXPLAINED_TAIL = 1e-6
_LOG2PI = math.log(2 * math.pi)


def unexplained_log_lik(sigma_obs, tail: float = UNEXPLAINED_TAIL):
    """Log-likelihood floor [nats] for one 2-D observation under N(h, σ_obs² I).

    For o ~ N(h, σ² I), d²/σ² is χ²(2), so P(d²/σ² > q) = exp(−q/2). The log density at the
    distance whose tail probability is ``tail`` is ``−log(2π σ²) + log(tail)``. A step whose
    *best* log-likelihood over every hypothesis and every cell or particle falls below this
    floor is one that no hypothesis explains: the filters count such steps
    in their state and report them (``n_unexplained``), and the user layers warn.
    """
    s2 = jnp.asarray(sigma_obs) ** 2
    return -jnp.log(2.0 * jnp.pi * s2) + jnp.log(tail)


def unexplained_log_lik_3d(sigma: float, tail: float = UNEXPLAINED_TAIL) -> float:
    """The same floor [nats] for one 3-vector under N(m, σ² I₃): −q/2 − (3/2) log 2πσ² with
    P(χ²₃ > q) = ``tail`` (q = 30.66 at 1e-6; −4.27 nats at σ = 0.01). A Python float: a
    3-D position, and the tangent vector of an orientation (:mod:`mechppl.models.pose`)."""
    from scipy.stats import chi2

    return -0.5 * float(chi2.isf(tail, 3)) - 1.5 * math.log(2 * math.pi * float(sigma) ** 2)


def _number(v, what: str) -> float:
    """``v`` as a Python float, or ``ValueError`` naming ``what`` (arrays, tracers, bools)."""
    if isinstance(v, jax.core.Tracer):
        raise ValueError(
            f"{what} must be a concrete number: an observation model is a static description "
            "(a hashable jit argument), so it cannot hold a traced value"
        )
    if isinstance(v, bool) or np.ndim(v) != 0:
        raise ValueError(f"{what} must be a single number of metres; got {v!r}")
    if isinstance(v, str | bytes):
        raise ValueError(f"{what} must be a number of metres, not a string; got {v!r}")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number of metres; got {v!r}") from None


def _points(dims) -> str:
    return " or ".join(f"(…, {d})" for d in dims)


def _diff(obs, handle, dims=(2,)):
    """``obs − handle`` as JAX arrays, broadcast over leading axes; checks the last axis
    (one of ``dims``, the same for both: 2 in the plane, 3 for the isotropic Gaussian)."""
    o, h = jnp.asarray(obs), jnp.asarray(handle)
    if o.shape[-1:] != h.shape[-1:] or o.shape[-1:] not in [(d,) for d in dims]:
        raise ValueError(
            f"obs and handle must be points {_points(dims)} [m] of one dimension; got shapes "
            f"{o.shape} and {h.shape}"
        )
    return o - h


def _np_diff(obs, handle, dims=(2,)) -> np.ndarray:
    o, h = np.asarray(obs, float), np.asarray(handle, float)
    if o.shape[-1:] != h.shape[-1:] or o.shape[-1:] not in [(d,) for d in dims]:
        raise ValueError(
            f"obs and handle must be points {_points(dims)} [m] of one dimension; got shapes "
            f"{o.shape} and {h.shape}"
        )
    return o - h


# ------------------------------------------------------------------------------ Gaussian
@dataclass(frozen=True, init=False, repr=False)
class Gaussian:
    """Gaussian observation model: o ~ N(h, σ² I), or N(h, Σ) with a full covariance.

    ``Gaussian(sigma)``: isotropic, σ [m] finite and ≥ 0 (σ = 0 is a noiseless *world*;
    it has no density, so ``log_prob``/``distribution``/``unexplained_floor`` refuse it, and
    every filter demands its own positive minimum). ``Gaussian(cov=Σ)``: Σ a symmetric
    positive-definite (2, 2) covariance [m²], or a scalar c meaning c·I (chapter-4 static
    analysis, :mod:`mechppl.analysis.static`). A covariance that is a multiple of the
    identity is stored as its σ = √c, so ``Gaussian(cov=np.eye(2)) == Gaussian(1.0)``.

    Attributes:
        isotropic: whether Σ = σ² I.
        sigma: σ [m] (``ValueError`` for a non-isotropic model).
        matrix: Σ as a (2, 2) float64 array [m²].

    Raises:
        ValueError: neither or both of ``sigma`` and ``cov``; a σ that is negative, NaN,
        infinite or not a single number; a ``cov`` that is not finite, (2, 2) or scalar,
        symmetric and positive definite.
    """

    _sigma: float | None
    _cov: tuple | None
    #: the density is zero outside a bounded set (never, for a Gaussian)
    bounded: ClassVar[bool] = False

    def __init__(self, sigma=None, *, cov=None):
        if (sigma is None) == (cov is None):
            raise ValueError(
                "give the Gaussian observation noise as exactly one of sigma [m] "
                "(isotropic, Gaussian(0.01)) or cov [m²] (Gaussian(cov=...))"
            )
        if sigma is not None:
            s = _number(sigma, "sigma")
            if not math.isfinite(s) or s < 0:
                raise ValueError(
                    f"sigma must be a finite, non-negative number of metres; got {s!r}"
                )
            object.__setattr__(self, "_sigma", s)
            object.__setattr__(self, "_cov", None)
            return
        if isinstance(cov, jax.core.Tracer):
            raise ValueError("cov must be concrete: an observation model is a static description")
        c = np.asarray(cov, dtype=float)
        if c.ndim == 0:
            c = float(c) * np.eye(2)
        if c.shape != (2, 2) or not np.all(np.isfinite(c)):
            raise ValueError(f"cov must be a finite (2, 2) matrix or a scalar; got shape {c.shape}")
        if not np.allclose(c, c.T, rtol=0, atol=1e-12 * max(1.0, np.abs(c).max())):
            raise ValueError("cov must be symmetric")
        ev = np.linalg.eigvalsh(c)
        if ev.min() <= 0:
            raise ValueError(f"cov must be positive definite; eigenvalues {ev}")
        if c[0, 1] == 0 and c[1, 0] == 0 and c[0, 0] == c[1, 1]:
            object.__setattr__(self, "_sigma", math.sqrt(float(c[0, 0])))
            object.__setattr__(self, "_cov", None)
        else:
            object.__setattr__(self, "_sigma", None)
            object.__setattr__(self, "_cov", tuple(tuple(float(v) for v in row) for row in c))

    # ---------------------------------------------------------------- description
    @property
    def isotropic(self) -> bool:
        return self._sigma is not None

    @property
    def sigma(self) -> float:
        """σ [m] of an isotropic model."""
        if self._sigma is None:
            raise ValueError(
                f"this Gaussian observation model has a full covariance {self._cov} [m²], no "
                "single sigma; use .matrix (or an isotropic Gaussian(sigma))"
            )
        return self._sigma

    @property
    def matrix(self) -> np.ndarray:
        """Σ (2, 2) [m²], float64."""
        if self._sigma is not None:
            return self._sigma**2 * np.eye(2)
        return np.asarray(self._cov)

    @property
    def name(self) -> str:
        return "gaussian"

    def describe(self) -> str:
        """``"gaussian (sigma_obs = 0.01 m)"`` or ``"gaussian (cov = ... m²)"``."""
        return f"gaussian ({self.floor_note(tail=False)})"

    def floor_note(self, tail: bool = True) -> str:
        """The model's words in the unexplained-data diagnosis:
        ``"sigma_obs = 0.01 m, tail 1e-06"``."""
        if self._sigma is not None:
            s = f"sigma_obs = {self._sigma:g} m"
        else:
            s = "cov = [[{:g}, {:g}], [{:g}, {:g}]] m²".format(*np.ravel(self._cov))
        return s + (f", tail {UNEXPLAINED_TAIL:g}" if tail else "")

    def __str__(self) -> str:
        return self.describe()

    def __repr__(self) -> str:
        if self._sigma is not None:
            return f"Gaussian({self._sigma!r})"
        return f"Gaussian(cov={self._cov!r})"

    def _need_density(self) -> float:
        if self._sigma == 0:
            raise ValueError(
                "a noiseless Gaussian observation model (sigma = 0) has no density; "
                "give sigma > 0 to evaluate or condition on observations"
            )
        return self._sigma

    # ---------------------------------------------------------------- JAX
    def log_prob(self, obs, handle):
        """log N(obs; handle, Σ) [nats], (…,) from (…, D) inputs (broadcast), inputs' dtype;
        D = 2, or 3 for an isotropic model (normaliser (D/2) log 2πσ²)."""
        d = _diff(obs, handle, (2, 3) if self._sigma is not None else (2,))
        if self._sigma is not None:
            s2 = self._need_density() ** 2
            with jax.ensure_compile_time_eval():
                log_norm = float(jnp.log(2 * jnp.pi * s2))
            if d.shape[-1] == 3:
                log_norm = 1.5 * log_norm
            d2 = jnp.sum(d**2, axis=-1)
            return -0.5 * d2 / s2 - log_norm
        c = self.matrix
        prec = jnp.asarray(np.linalg.inv(c), d.dtype)
        m2 = jnp.einsum("...i,ij,...j->...", d, prec, d)
        return -0.5 * m2 - 0.5 * math.log(np.linalg.det(2 * np.pi * c))

    # ---------------------------------------------------------------- closed forms
    # The Gaussian convolution the per-type closed forms integrate the configuration
    # with (mechppl.models.closed_form): an isotropic model only (its density depends on
    # |o − h| alone, so any orthonormal frame serves). Tracer-safe in σ: the quadrature
    # filter passes the model through jit as a pytree, σ a traced scalar.
    @property
    def variance(self):
        """σ² [m²], the per-axis variance of an isotropic model (a Python float, or a
        traced scalar when the model crossed a ``jit`` boundary as a pytree)."""
        if self._sigma is None:
            self.sigma  # noqa: B018  (raises: no single variance)
        return self._sigma**2

    def log_prob_sq(self, d2, var=None):
        """log N of a 2-D residual with squared norm ``d2`` (…,) [m²] under the noise
        convolved with an isotropic Gaussian spread of per-axis variance ``var`` [m²]
        (``None``: no spread):

            −d2 / (2v) − log 2π − log v,   v = var + σ²  (v = σ² without a spread),

        for callers that have |o − mean|² in closed form (the revolute's law of cosines)."""
        v = self.variance if var is None else var + self.variance
        return -0.5 * d2 / v - _LOG2PI - jnp.log(v)

    def log_prob_convolved(self, obs, mean, var=None):
        """log ∫ N(h; mean, V) p(obs | h) dh = log N(obs; mean, V + σ² I) [nats]: the
        density of an observation of a handle spread about ``mean`` (…, 2) [m].

        ``var`` gives V: ``None`` (no spread, the plain density), a scalar c [m²] (V =
        c·I; :meth:`log_prob_sq` of |obs − mean|²) or a pair ``(c0, c1)`` of per-axis
        variances, each a scalar or ``None`` (V = diag(c0, c1) in the frame of ``obs``
        and ``mean``; the model is isotropic, so a caller may rotate both into the
        frame where its spread is diagonal — the prismatic's axis and normal):

            Σ_i −d_i² / (2 v_i) − ½ log(2π v_i),   v_i = c_i + σ².
        """
        d = jnp.asarray(obs) - jnp.asarray(mean)
        if not isinstance(var, tuple | list):
            return self.log_prob_sq(jnp.sum(d * d, axis=-1), var)
        out = None
        for i, c in enumerate(var):
            v = self.variance if c is None else c + self.variance
            di = d[..., i]
            out = -0.5 * di**2 / v if out is None else out - 0.5 * di**2 / v
            out = out - 0.5 * jnp.log(2 * math.pi * v)
        return out

    def axis_cdf(self, d, var=None):
        """Per-axis CDF Φ(d / √(var + σ²)) of a residual ``d`` (…, 2) [m] under the noise
        convolved with an isotropic spread of per-axis variance ``var`` (``None``: Φ(d/σ)),
        for probability-integral transforms."""
        if var is None:
            return ndtr(d / self.sigma)
        return ndtr(d / jnp.sqrt(var + self.variance))

    def sample(self, key, handle):
        """One draw of the handle's shape (…, 2): ``handle + σ · normal(key, shape, dtype)``
        (isotropic; exactly that expression), ``handle + ε Lᵀ`` with Σ = L Lᵀ otherwise."""
        handle = jnp.asarray(handle)
        if self._sigma is not None:
            return handle + self._sigma * jax.random.normal(key, handle.shape, handle.dtype)
        chol = jnp.asarray(np.linalg.cholesky(self.matrix), handle.dtype)
        return handle + jax.random.normal(key, handle.shape, handle.dtype) @ chol.T

    def distribution(self, handle):
        """NumPyro distribution of o given ``handle`` (…, 2): ``Normal(handle, σ).to_event(1)``
        (isotropic) or ``MultivariateNormal(handle, Σ)``; event shape (2,)."""
        if self._sigma is not None:
            return dist.Normal(handle, self._need_density()).to_event(1)
        return dist.MultivariateNormal(handle, covariance_matrix=jnp.asarray(self.matrix))

    def unexplained_floor(self, dim: int = 2) -> float:
        """The unexplained-data floor [nats]: :func:`unexplained_log_lik` at σ (the log
        density at the distance whose χ²(2) tail is :data:`UNEXPLAINED_TAIL`; −6.44 nats at
        σ = 0.01 m). For a full covariance the Mahalanobis distance is χ²(2) too:
        ``−log(2π √det Σ) + log(tail)``. ``dim=3`` (an isotropic model of 3-D points):
        :func:`unexplained_log_lik_3d`. A Python float (safe inside traces)."""
        if dim == 3 and self._sigma is not None:
            return unexplained_log_lik_3d(self._need_density())
        if dim != 2:
            raise ValueError(f"{self!r} has a floor for (…, 2) points, or (…, 3) if isotropic")
        if self._sigma is not None:
            s = self._need_density()
            with jax.ensure_compile_time_eval():
                return float(unexplained_log_lik(s))
        c = self.matrix
        return -0.5 * math.log(np.linalg.det(2 * np.pi * c)) + math.log(UNEXPLAINED_TAIL)

    # ---------------------------------------------------------------- NumPy
    def logpdf(self, obs, handle) -> np.ndarray:
        """log N(obs; handle, Σ) in float64 NumPy, broadcasting over leading axes (…, D)
        (D = 2, or 3 for an isotropic model)."""
        d = _np_diff(obs, handle, (2, 3) if self._sigma is not None else (2,))
        c = self.matrix
        if self._sigma == 0:
            self._need_density()
        if d.shape[-1] == 3:
            s2 = self._sigma**2
            return -0.5 * np.sum(d * d, -1) / s2 - 1.5 * math.log(2 * np.pi * s2)
        sol = np.linalg.solve(c, d[..., None])[..., 0]
        return -0.5 * np.sum(d * sol, -1) - 0.5 * math.log(np.linalg.det(2 * np.pi * c))


def _gaussian_flatten(g: Gaussian):
    return ((g._sigma,), None) if g._sigma is not None else ((), g._cov)


def _gaussian_unflatten(cov, children) -> Gaussian:
    g = object.__new__(Gaussian)
    object.__setattr__(g, "_sigma", children[0] if children else None)
    object.__setattr__(g, "_cov", cov)
    return g


# A pytree with σ its one leaf, so that a function jitted over σ (the quadrature filter's
# cells, the collapsed likelihood) takes the model itself and σ stays a traced argument;
# a filter holding one is still a static argument, hashed by content.
jax.tree_util.register_pytree_node(Gaussian, _gaussian_flatten, _gaussian_unflatten)


class _Held:
    """An observation model that is no pytree, carried through ``jit`` as one without
    leaves (the model is its static part: hashed, the compiled function's cache key);
    attributes are the model's."""

    def __init__(self, model):
        self.model = model

    def __getattr__(self, name):
        return getattr(self.model, name)


jax.tree_util.register_pytree_node(_Held, lambda h: ((), h.model), lambda m, _: _Held(m))


def jit_argument(observation):
    """``observation`` as an argument of a jitted function: itself when it is a pytree (a
    :class:`Gaussian`: σ traced), else wrapped so that it travels as a static part."""
    leaves = jax.tree_util.tree_leaves(observation)
    return _Held(observation) if len(leaves) == 1 and leaves[0] is observation else observation


def has_convolution(observation) -> bool:
    """Whether ``observation`` gives the Gaussian convolution the closed forms integrate
    the configuration with (``log_prob_convolved``, ``log_prob_sq``, ``variance``,
    ``axis_cdf``) for an isotropic noise — the one rule for a closed form, the exact MH
    move, the adapted proposal and the quadrature filter: an isotropic :class:`Gaussian`
    has it, a :class:`Disc` or an anisotropic Gaussian has not."""
    return callable(getattr(observation, "log_prob_convolved", None)) and bool(
        getattr(observation, "isotropic", False)
    )


# ---------------------------------------------------------------------------------- Disc
@dataclass(frozen=True, repr=False)
class Disc:
    """Disc observation model of thesis Eq. 4.7: o uniform within ``radius`` of the handle,

        p(o | h) = 1/(π r²)  if ‖o − h‖² ≤ r²,  else 0,

    the **closed** disc (a point exactly on the circle is inside), the same test in
    ``log_prob``, ``logpdf``, the filters and the NumPyro distribution.

    Args:
        radius: r [m], finite and > 0 (every filter demands its own minimum).

    Raises:
        ValueError: a radius that is not a positive finite number.
    """

    radius: float
    #: the density is zero outside a bounded set (the disc)
    bounded: ClassVar[bool] = True

    def __post_init__(self):
        r = _number(self.radius, "radius")
        if not math.isfinite(r) or r <= 0:
            raise ValueError(f"radius must be a positive finite number of metres; got {r!r}")
        object.__setattr__(self, "radius", r)

    @property
    def name(self) -> str:
        return "disc"

    @property
    def log_density(self) -> float:
        """log 1/(π r²) [nats], the density inside the disc."""
        return -math.log(math.pi * self.radius * self.radius)

    def describe(self) -> str:
        """``"disc (radius 0.03 m)"``."""
        return f"disc (radius {self.radius:g} m)"

    def floor_note(self, tail: bool = True) -> str:
        """The model's words in the unexplained-data diagnosis: ``"disc radius 0.03 m"``."""
        return f"disc radius {self.radius:g} m"

    def __str__(self) -> str:
        return self.describe()

    def __repr__(self) -> str:
        return f"Disc({self.radius!r})"

    # ---------------------------------------------------------------- JAX
    def log_prob(self, obs, handle):
        """log p(obs | handle) [nats]: log 1/(π r²) inside the closed disc, −inf outside;
        (…,) from (…, 2) inputs (broadcast), in the inputs' dtype."""
        d = _diff(obs, handle)
        d2 = jnp.sum(d**2, axis=-1)
        r = self.radius
        return jnp.where(d2 <= r * r, self.log_density, -jnp.inf).astype(d2.dtype)

    def sample(self, key, handle):
        """One draw of the handle's shape (…, 2): angle ~ U(0, 2π), distance r·√u with
        u ~ U(0, 1) (uniform over the disc's area; the particle bank's original draw)."""
        handle = jnp.asarray(handle)
        shape, dt = handle.shape[:-1], handle.dtype
        ku, kr = jax.random.split(key)
        ang = jax.random.uniform(ku, shape, dt, 0.0, 2 * jnp.pi)
        rad = self.radius * jnp.sqrt(jax.random.uniform(kr, shape, dt))
        return handle + rad[..., None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)

    def distribution(self, handle):
        """NumPyro distribution of o given ``handle`` (…, 2) (:class:`DiscDistribution`)."""
        return DiscDistribution(handle, self)

    def unexplained_floor(self) -> float:
        """One nat below the in-disc density, ``−log(π r²) − 1`` [nats]: a step is
        unexplained exactly when no hypothesis's disc holds the observation."""
        return -math.log(math.pi * self.radius**2) - 1.0

    # ---------------------------------------------------------------- NumPy
    def logpdf(self, obs, handle) -> np.ndarray:
        """log p(obs | handle) in float64 NumPy (closed disc), broadcasting (…, 2)."""
        d = _np_diff(obs, handle)
        d2 = np.sum(d * d, -1)
        r = self.radius
        return np.where(d2 <= r * r, -math.log(math.pi * r**2), -np.inf)


class DiscDistribution(dist.Distribution):
    """NumPyro form of :class:`Disc`: o uniform on the closed disc of radius r about ``loc``.

    Args:
        loc: the handle (…, 2) [m]; batch shape ``loc.shape[:-1]``, event shape (2,).
        model: the :class:`Disc` (its radius).
    """

    arg_constraints = {"loc": constraints.real_vector}
    support = constraints.real_vector
    pytree_data_fields = ("loc",)
    pytree_aux_fields = ("model",)

    def __init__(self, loc, model: Disc, *, validate_args=None):
        self.loc = jnp.asarray(loc)
        self.model = model
        super().__init__(
            batch_shape=jnp.shape(self.loc)[:-1], event_shape=(2,), validate_args=validate_args
        )

    def sample(self, key, sample_shape=()):
        loc = jnp.broadcast_to(self.loc, tuple(sample_shape) + self.batch_shape + (2,))
        return self.model.sample(key, loc)

    def log_prob(self, value):
        return self.model.log_prob(value, self.loc)

    @property
    def mean(self):
        return jnp.broadcast_to(self.loc, self.batch_shape + (2,))

    @property
    def variance(self):
        # uniform on a disc: E[x²] = r²/4 per axis
        return jnp.full(self.batch_shape + (2,), self.model.radius**2 / 4, jnp.result_type(float))


ObservationModel = Gaussian | Disc


#: what any observation model gives (the module docstring), checked by name
_MODEL_MEMBERS = ("log_prob", "sample", "unexplained_floor", "describe", "floor_note")


def _is_model(observation) -> bool:
    return not isinstance(observation, str | bytes) and all(
        callable(getattr(observation, m, None)) for m in _MODEL_MEMBERS
    )


def resolve_observation(observation, sigma_obs: float, who: str) -> ObservationModel:
    """The observation model a filter, world or program uses (the precedence rule).

    ``None`` → ``Gaussian(sigma_obs)`` (the ``noise``'s σ_obs); an isotropic
    :class:`Gaussian` must have σ equal to ``sigma_obs`` (two different σ are ambiguous);
    a :class:`Disc` — or any other object with the members of an observation model
    (``log_prob``, ``sample``, ``unexplained_floor``, ``describe``, ``floor_note``) — is
    used as is and ``sigma_obs`` is not used.

    Args:
        observation: ``None``, a :class:`Gaussian` or a :class:`Disc`.
        sigma_obs: ``noise.sigma_obs`` [m] of the caller.
        who: the caller's name for messages (e.g. ``"the grid filter"``).

    Raises:
        ValueError: a string or any other object (naming the two classes), a non-isotropic
        Gaussian, or a Gaussian whose σ differs from ``sigma_obs``.
    """
    if observation is None:
        return Gaussian(sigma_obs)
    if type(observation).__name__ == "Pose":  # models.pose: refused with an orientation
        observation = observation.position_only(who)
    if isinstance(observation, Disc):
        return observation
    if not isinstance(observation, Gaussian) and _is_model(observation):
        return observation  # another model (duck-typed): used as is, like the disc
    if not isinstance(observation, Gaussian):
        raise ValueError(
            f"observation must be an observation model: pass Gaussian(sigma) or Disc(radius) "
            f"from mechppl.models.observation (or None for Gaussian(noise.sigma_obs)); "
            f"got {observation!r}"
        )
    if not observation.isotropic:
        raise ValueError(
            f"{who} needs an isotropic Gaussian observation model (Gaussian(sigma)); got "
            f"{observation!r}"
        )
    if observation.sigma != float(sigma_obs):
        raise ValueError(
            f"noise.sigma_obs = {float(sigma_obs):g} m and observation = {observation!r} "
            f"disagree: {who} cannot tell which observation noise is meant; give one "
            f"(noise=Noise(sigma_trans, {observation.sigma:g}), or leave observation=None)"
        )
    return observation


__all__ = [
    "UNEXPLAINED_TAIL",
    "Disc",
    "DiscDistribution",
    "Gaussian",
    "ObservationModel",
    "has_convolution",
    "jit_argument",
    "resolve_observation",
    "unexplained_log_lik",
]
