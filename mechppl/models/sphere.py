"""Directions on the sphere S²: the chart the spatial types use, and priors on it.

**The chart.** A direction n ∈ S² is two angles, the *tilt* t ∈ [0, π] from +z and the
*azimuth* a ∈ [−π, π) about z:

    n(t, a) = (sin t cos a, sin t sin a, cos t).

Its frame (:func:`frame`) is the rotation R(t, a) that takes +z to n by the shortest way,
a rotation by t about k = (−sin a, cos a, 0), by Rodrigues' formula

    R = cos t · I + sin t · [k]ₓ + (1 − cos t) · k kᵀ,

with columns (e₁, e₂, n): e₁, e₂ span the plane ⟂ n. R is smooth in (t, a) on all of R²,
R(0, a) = I for every a (so a vertical axis is the plane's frame, whatever the azimuth)
and R(−t, a) = R(t, a + π) (the chart's two ends agree), so any real (t, a) names a
frame; only at t = π (n = −z) does the frame depend on a. ``docs/spatial.md`` says why
this chart and not a unit 3-vector.

**Priors** (:class:`AxisPrior`): the von Mises–Fisher distribution on S² with mean μ and
concentration κ ≥ 0, density κ / (4π sinh κ) · exp(κ μ·n) w.r.t. area (κ = 0: uniform,
1 / 4π), read in the chart with its area element sin t dt da. The angle ψ between a draw
and μ has P(ψ ≤ ψ₀) = (1 − e^{−κ(1 − cos ψ₀)}) / (1 − e^{−2κ}) (:func:`cone_mass`);
:func:`axis_prior` ("within ``within_deg`` of ``mean``") takes the κ that puts ``mass``
(95 %) in that cone (:func:`cone_concentration`). Independent uniform parameters may
follow the two angles (a type's radius, start angle): the prior's event shape is then
(2 + k,), θ = (t, a, u₁, …, u_k).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
from numpyro.distributions import constraints
from scipy.optimize import brentq

#: κ below which the von Mises–Fisher is the uniform distribution on the sphere
_KAPPA_UNIFORM = 1e-8


def axis_from_angles(tilt, azimuth):
    """The unit vector n(t, a) (..., 3) of tilt ``t`` and azimuth ``a`` [rad] (JAX)."""
    st = jnp.sin(tilt)
    return jnp.stack([st * jnp.cos(azimuth), st * jnp.sin(azimuth), jnp.cos(tilt)], axis=-1)


def angles_from_axis(n):
    """(tilt ∈ [0, π], azimuth ∈ [−π, π]) [rad] of a direction ``n`` (..., 3), any length > 0.

    tilt = atan2(‖(n_x, n_y)‖, n_z), accurate near the poles (unlike arccos n_z).
    Works on JAX and NumPy arrays; returns two arrays of shape (...,).
    """
    xp = jnp if isinstance(n, jax.Array) else np
    n = xp.asarray(n)
    rho = xp.sqrt(n[..., 0] ** 2 + n[..., 1] ** 2)
    return xp.arctan2(rho, n[..., 2]), xp.arctan2(n[..., 1], n[..., 0])


def frame(tilt, azimuth):
    """The frame R(t, a) (3, 3) of the chart (module docstring): columns e₁, e₂, n (JAX).

    R is the rotation by ``tilt`` about k = (−sin a, cos a, 0): R e_z = n(t, a),
    R e_x = e₁, R e_y = e₂; R(0, a) = I exactly.
    """
    c, s = jnp.cos(tilt), jnp.sin(tilt)
    kx, ky = -jnp.sin(azimuth), jnp.cos(azimuth)
    one_c = 1 - c
    return jnp.stack(
        [
            jnp.stack([c + one_c * kx * kx, one_c * kx * ky, s * ky]),
            jnp.stack([one_c * kx * ky, c + one_c * ky * ky, -s * kx]),
            jnp.stack([-s * ky, s * kx, c]),
        ]
    )


def cone_mass(kappa: float, within_deg: float) -> float:
    """P(ψ ≤ ψ₀) under a von Mises–Fisher of concentration ``kappa`` on S², ψ the angle to
    the mean and ψ₀ = ``within_deg`` degrees: (1 − e^{−κ(1 − cos ψ₀)}) / (1 − e^{−2κ}) —
    the cosine w = cos ψ has density κ e^{κw} / (2 sinh κ) on [−1, 1]; κ = 0: (1 − cos ψ₀)/2.
    """
    c = 1.0 - math.cos(math.radians(float(within_deg)))
    k = float(kappa)
    if k < _KAPPA_UNIFORM:
        return c / 2.0
    return math.expm1(-k * c) / math.expm1(-2.0 * k)


def cone_concentration(within_deg: float, mass: float = 0.95) -> float:
    """The κ of the von Mises–Fisher on S² whose cone of half-angle ``within_deg`` degrees
    about its mean holds probability ``mass``: the root of :func:`cone_mass` (κ, ψ₀) = mass.

    The mass rises from (1 − cos ψ₀)/2 at κ = 0 (uniform) to 1 as κ → ∞, so a root exists
    iff mass > (1 − cos ψ₀)/2: ψ₀ < arccos(1 − 2·mass), 154.16° for 95 %. When e^{−2κ} is
    negligible the root is κ = −ln(1 − mass) / (1 − cos ψ₀) (10°: κ = 197.2).

    Raises:
        ValueError: ``mass`` not in (0, 1), ``within_deg`` not in (0, 180), or a cone wider
        than the uniform distribution's (use :func:`uniform_axis`).
    """
    m, psi = float(mass), float(within_deg)
    if not 0.0 < m < 1.0:
        raise ValueError(f"mass must be in (0, 1); got {mass!r}")
    if not 0.0 < psi < 180.0:
        raise ValueError(f"within_deg must be in (0, 180) degrees; got {within_deg!r}")
    c = 1.0 - math.cos(math.radians(psi))
    if m <= c / 2.0 + 1e-12:  # at equality the root is κ = 0, the uniform distribution
        widest = math.degrees(math.acos(1.0 - 2.0 * m))
        raise ValueError(
            f"a cone of {psi:g}° holds {c / 2:.3g} of a uniform direction already; a "
            f"von Mises–Fisher holds {m:g} only within less than {widest:.4g}° — use the "
            "uniform prior (uniform_axis())"
        )
    k0 = -math.log1p(-m) / c  # the root when e^{-2κ} is negligible
    if math.exp(-2.0 * k0) < 1e-17:
        return k0
    return brentq(lambda k: cone_mass(k, psi) - m, _KAPPA_UNIFORM, k0, xtol=1e-14, rtol=1e-14)


class AxisPrior(dist.Distribution):
    """A direction on S² in the chart (tilt, azimuth), von Mises–Fisher or uniform, then
    ``len(low)`` independent uniform parameters on [low, high].

    θ = (t, a, u₁, …, u_k), event shape (2 + k,), support the box
    [0, π] × [−π, π] × Π [low_i, high_i]. Density w.r.t. dt da du:

        p(θ) = κ / (4π sinh κ) · exp(κ μ·n(t, a)) · sin t · Π 1/(high_i − low_i),

    computed as log κ − log 2π − log(1 − e^{−2κ}) − κ ‖n − μ‖²/2 + log sin t (μ·n =
    1 − ‖n − μ‖²/2, accurate near the mean); −inf outside the box. Draws: the cosine to the
    mean by inversion, w = 1 − s with s = −log1p(−v (1 − e^{−2κ})) / κ, v ~ U(0, 1], and a
    uniform angle about the mean, rotated to μ by :func:`frame`.

    Args:
        mean: the mean direction (3,), any nonzero length (normalised).
        concentration: κ ≥ 0 (0: uniform on S²).
        low, high: bounds of the uniform parameters after the angles, (k,) each (kept as
            ``box_low`` / ``box_high``: not ``low`` / ``high``, so that no code reading a
            uniform box through those names takes this for one).
    """

    arg_constraints = {
        "mean_direction": constraints.real_vector,
        "concentration": constraints.nonnegative,
        "box_low": constraints.real_vector,
        "box_high": constraints.real_vector,
    }
    pytree_data_fields = ("mean_direction", "concentration", "box_low", "box_high")

    def __init__(
        self, mean=(0.0, 0.0, 1.0), concentration=0.0, low=(), high=(), *, validate_args=None
    ):
        mu = np.asarray(mean, dtype=float)
        if isinstance(mean, jax.core.Tracer) or isinstance(concentration, jax.core.Tracer):
            raise ValueError("AxisPrior takes concrete numbers (a prior is a static description)")
        norm = float(np.linalg.norm(mu)) if mu.shape == (3,) else 0.0
        if mu.shape != (3,) or not np.isfinite(norm) or norm == 0.0:
            raise ValueError(f"mean must be a nonzero direction (x, y, z); got {mean!r}")
        kappa = float(concentration)
        if not (np.isfinite(kappa) and kappa >= 0.0):
            raise ValueError(f"concentration must be a finite number ≥ 0; got {concentration!r}")
        lo, hi = np.asarray(low, dtype=float).reshape(-1), np.asarray(high, dtype=float).reshape(-1)
        if lo.shape != hi.shape or not (np.all(np.isfinite(lo)) and np.all(hi > lo)):
            raise ValueError(f"low and high must be finite with high > low; got {low!r}, {high!r}")
        ft = jnp.result_type(float)
        # concrete leaves even when built inside a trace (a filter's jitted init asks a
        # type for its default prior there), so that with_box can read them back
        with jax.ensure_compile_time_eval():
            self.mean_direction = jnp.asarray(mu / norm, ft)
            self.concentration = jnp.asarray(kappa, ft)
            self.box_low, self.box_high = jnp.asarray(lo, ft), jnp.asarray(hi, ft)
        super().__init__(batch_shape=(), event_shape=(2 + lo.size,), validate_args=validate_args)

    @constraints.dependent_property(is_discrete=False, event_dim=1)
    def support(self):
        # concrete bounds even inside a trace: the bank's moves read them back with NumPy
        # to find the circular parameters (rejuvenation._circular_periods); staged out,
        # they read as None, the azimuth was not wrapped and a move past ±π was rejected
        with jax.ensure_compile_time_eval():
            lo = jnp.concatenate([jnp.array([0.0, -jnp.pi], self.box_low.dtype), self.box_low])
            hi = jnp.concatenate([jnp.array([jnp.pi, jnp.pi], self.box_high.dtype), self.box_high])
        return constraints.independent(constraints.interval(lo, hi), 1)

    def with_box(self, low, high) -> AxisPrior:
        """This direction prior followed by uniform parameters on [low, high]."""
        return AxisPrior(np.asarray(self.mean_direction), float(self.concentration), low, high)

    def sample(self, key, sample_shape=()):
        shape = tuple(sample_shape) + self.batch_shape
        return _draw(
            key, shape, self.mean_direction, self.concentration, self.box_low, self.box_high
        )

    def log_prob(self, value):
        return _log_density(
            jnp.asarray(value), self.mean_direction, self.concentration, self.box_low, self.box_high
        )

    def describe(self) -> str:
        """One line, e.g. ``"vMF about (0, 0, 1), κ = 197.2 (95 % within 10°)"``."""
        k = float(self.concentration)
        if k < _KAPPA_UNIFORM:
            return "uniform on the sphere"
        mu = ", ".join(f"{v:.4g}" for v in np.asarray(self.mean_direction))
        psi = brentq(lambda d: cone_mass(k, d) - 0.95, 1e-9, 180 - 1e-9)
        return f"vMF about ({mu}), κ = {k:.4g} (95 % within {psi:.3g}°)"


@functools.partial(jax.jit, static_argnums=1)
def _draw(key, shape, mu, kap, low, high):
    """:meth:`AxisPrior.sample` (jitted: one compilation per shape, not one per operation)."""
    ft = mu.dtype
    k1, k2, k3 = jax.random.split(key, 3)
    v = 1.0 - jax.random.uniform(k1, shape, ft)  # (0, 1]
    ks = jnp.maximum(kap, _KAPPA_UNIFORM)
    s = jnp.where(kap > _KAPPA_UNIFORM, -jnp.log1p(-v * -jnp.expm1(-2 * ks)) / ks, 2 * v)
    s = jnp.clip(s, 0.0, 2.0)  # 1 − cos ψ, accurate for small ψ
    sin_psi = jnp.sqrt(s * (2.0 - s))
    phi = jax.random.uniform(k2, shape, ft, -jnp.pi, jnp.pi)
    local = jnp.stack([sin_psi * jnp.cos(phi), sin_psi * jnp.sin(phi), 1.0 - s], axis=-1)
    t_mu, a_mu = angles_from_axis(mu)
    tilt, az = angles_from_axis(local @ frame(t_mu, a_mu).T)
    u = jax.random.uniform(k3, shape + low.shape, ft)
    rest = low + (high - low) * u
    return jnp.concatenate([tilt[..., None], az[..., None], rest], axis=-1)


@jax.jit
def _log_density(value, mu, kap, low, high):
    """:meth:`AxisPrior.log_prob` (jitted)."""
    tilt, az, rest = value[..., 0], value[..., 1], value[..., 2:]
    n = axis_from_angles(tilt, az)
    ks = jnp.maximum(kap, _KAPPA_UNIFORM)
    half_sq = 0.5 * jnp.sum((n - mu) ** 2, axis=-1)  # 1 − μ·n
    vmf = jnp.log(ks) - jnp.log(2 * jnp.pi) - jnp.log(-jnp.expm1(-2 * ks)) - ks * half_sq
    log_area = jnp.where(kap > _KAPPA_UNIFORM, vmf, -jnp.log(4 * jnp.pi))
    lp = log_area + jnp.log(jnp.sin(tilt)) - jnp.sum(jnp.log(high - low))
    inside = (
        (tilt >= 0)
        & (tilt <= jnp.pi)
        & (az >= -jnp.pi)
        & (az <= jnp.pi)
        & jnp.all((rest >= low) & (rest <= high), axis=-1)
    )
    return jnp.where(inside, lp, -jnp.inf)


def axis_prior(mean=(0.0, 0.0, 1.0), within_deg: float = 10.0, mass: float = 0.95) -> AxisPrior:
    """A direction "``mean`` ± ``within_deg``°": the von Mises–Fisher about ``mean`` whose
    cone of half-angle ``within_deg`` degrees holds ``mass`` (:func:`cone_concentration`).

    ``axis_prior()`` is a vertical axis ± 10° (κ = 197.2); ``axis_prior((1, 0, 0), 5)`` a
    hinge along x ± 5°. Event shape (2,): (tilt, azimuth) [rad].
    """
    return AxisPrior(mean, cone_concentration(within_deg, mass))


def uniform_axis() -> AxisPrior:
    """The uniform direction on S² (κ = 0), in (tilt, azimuth): density sin t / 4π."""
    return AxisPrior((0.0, 0.0, 1.0), 0.0)


def as_axis_prior(spec) -> AxisPrior:
    """An :class:`AxisPrior` from ``"uniform"``, an :class:`AxisPrior`, or ``(mean,
    within_deg)``; ``ValueError`` otherwise."""
    if isinstance(spec, AxisPrior):
        if spec.event_shape != (2,):
            raise ValueError("an axis prior has event shape (2,): (tilt, azimuth)")
        return spec
    if isinstance(spec, str) and spec.strip().lower() == "uniform":
        return uniform_axis()
    if isinstance(spec, tuple | list) and len(spec) == 2:
        return axis_prior(spec[0], spec[1])
    raise ValueError(
        f"an axis prior is 'uniform', axis_prior(mean, within_deg) or (mean, within_deg); "
        f"got {spec!r}"
    )
