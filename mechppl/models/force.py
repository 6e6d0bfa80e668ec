"""The force observation: what the compliant gripper's spring exerts at rest (#24 item 2).

At rest the gripper's force on the handle is its spring's (``docs/physics_types.md``,
"Force observations"): with q the commanded point (the push's target; the controller's
reach covers every workspace move) and h the handle,

    F(q, h) = min(k_g L, F_cap) (q − h) / L,   L = ‖q − h‖   (F = 0 at L = 0),

for every type — springs, stops and friction act through where h rests. An observation of
it is o_F = F(q, h) + ε_F, ε_F ~ N(0, σ_F² I_D) [N], independent of the position noise.

:class:`GripperForce` is that part of the observation model: a frozen, hashable dataclass
(a static ``jit`` argument, like :class:`~mechppl.models.observation.Gaussian`), composed
with the position (and orientation) in :class:`~mechppl.models.pose.Pose`
(``Pose(position, force=GripperForce(...))``: observations (…, D [+ 4] + D), the force
columns last). Its own methods concern the force columns alone:

* ``force(handle, target)`` — F (…, D) [N], pure JAX;
* ``log_prob(obs_force, handle, target)`` — log N(o_F; F(q, h), σ_F² I) (…,) [nats];
* ``sample(key, handle, target)`` — F + σ_F · normal(key) (…, D) [N];
* ``logpdf`` — the same density in float64 NumPy.

**Below the cap** (k_g L < F_cap) F = k_g (q − h) is affine in h and the pair's density is
a fused position observation (:meth:`fused_sigma`, :meth:`fused_position`):

    N(o; h, σ_o²) N(o_F; k_g (q − h), σ_F²) = c · N(ĥ; h, σ²),
    σ⁻² = σ_o⁻² + k_g² σ_F⁻²,  ĥ = σ² (o / σ_o² + k_g² (q − o_F / k_g) / σ_F²),

c independent of h, so Bayes factors between handles equal the fused model's (tested).
At the cap the force's magnitude says nothing of L: only its bearing constrains h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.models.observation import UNEXPLAINED_TAIL

#: the physics world's defaults (:class:`mechppl.physics.mjcf.PhysicsParams`, ``"ideal"``)
DEFAULT_STIFFNESS = 2000.0
DEFAULT_FORCE_LIMIT = 20.0


def positive_number(v, what: str, unit: str, allow_inf: bool = False) -> float:
    """``v`` as a positive Python float (``inf`` too with ``allow_inf``), or ``ValueError``
    naming ``what`` and its ``unit`` (tracers, arrays, bools, strings, NaN, ≤ 0): the
    scales of the force model, and the pose model's σ_rot."""
    if isinstance(v, jax.core.Tracer):
        raise ValueError(
            f"{what} must be a concrete number: an observation model is a static description "
            "(a hashable jit argument)"
        )
    if isinstance(v, bool | str | bytes) or np.ndim(v) != 0:
        raise ValueError(f"{what} must be a single number of {unit}; got {v!r}")
    try:
        s = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number of {unit}; got {v!r}") from None
    if math.isnan(s) or s <= 0 or (math.isinf(s) and not allow_inf):
        more = " (or inf: no cap)" if allow_inf else ""
        raise ValueError(f"{what} must be a positive, finite number of {unit}{more}; got {s!r}")
    return s


@dataclass(frozen=True)
class GripperForce:
    """The force part of the observation model (module docstring).

    Args:
        stiffness: the gripper spring's k_g [N/m], > 0 (the physics world's
            ``gripper_stiffness``; :data:`DEFAULT_STIFFNESS`).
        force_limit: the cap F_cap [N], > 0 or ``inf`` (``gripper_force_limit``;
            :data:`DEFAULT_FORCE_LIMIT`).
        sigma_force: σ_F [N], > 0, of each force component's noise.

    Raises:
        ValueError: a parameter that is not a single positive finite number (a traced
        value, a string, NaN, ≤ 0; ``force_limit`` may be ``inf``).
    """

    stiffness: float = DEFAULT_STIFFNESS
    force_limit: float = DEFAULT_FORCE_LIMIT
    sigma_force: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "stiffness", positive_number(self.stiffness, "stiffness", "N/m"))
        object.__setattr__(
            self, "force_limit", positive_number(self.force_limit, "force_limit", "N", True)
        )
        object.__setattr__(
            self, "sigma_force", positive_number(self.sigma_force, "sigma_force", "N")
        )

    # ---------------------------------------------------------------- description
    def describe(self) -> str:
        """``"force sigma_F = 0.5 N (gripper 2000 N/m, cap 20 N)"``."""
        return (
            f"force sigma_F = {self.sigma_force:g} N (gripper {self.stiffness:g} N/m, "
            f"cap {self.force_limit:g} N)"
        )

    def __str__(self) -> str:
        return self.describe()

    @property
    def free_travel(self) -> float:
        """F_cap / k_g [m]: the largest gripper–handle distance below the cap."""
        return self.force_limit / self.stiffness

    # ---------------------------------------------------------------- JAX
    def force(self, handle, target):
        """F(q, h) (…, D) [N] of handles (…, D) and targets (…, D) [m] (broadcast)."""
        h, q = jnp.asarray(handle), jnp.asarray(target)
        _check_shapes(h.shape, q.shape, "handle", "target")
        d = q - h
        L = jnp.sqrt(jnp.sum(d * d, axis=-1, keepdims=True))
        if math.isinf(self.force_limit):
            return self.stiffness * d
        # k_g d below the cap, F_cap d / L above it (d / L finite: L ≥ F_cap / k_g > 0 there)
        over = self.stiffness * L > self.force_limit
        scale = jnp.where(over, self.force_limit / jnp.where(over, L, 1.0), self.stiffness)
        return scale * d

    def log_prob(self, obs_force, handle, target):
        """log N(o_F; F(q, h), σ_F² I_D) [nats] (…,), broadcasting (…, D) inputs."""
        f = jnp.asarray(obs_force)
        mean = self.force(handle, target)
        _check_shapes(f.shape, mean.shape, "force observation", "handle")
        r = f - mean.astype(f.dtype)
        s2 = self.sigma_force**2
        dim = r.shape[-1]
        return -0.5 * jnp.sum(r * r, axis=-1) / s2 - 0.5 * dim * math.log(2 * math.pi * s2)

    def sample(self, key, handle, target):
        """One force observation (…, D) [N]: F(q, h) + σ_F · normal(key, shape, dtype)."""
        mean = self.force(handle, target)
        return mean + self.sigma_force * jax.random.normal(key, mean.shape, mean.dtype)

    def unexplained_floor(self, dim: int = 2) -> float:
        """The force's unexplained-data floor [nats]: the log density at the residual
        whose χ²(D) tail is :data:`~mechppl.models.observation.UNEXPLAINED_TAIL`
        (−(D/2) log 2πσ_F² − q/2, q the χ²(D) quantile). A Python float."""
        from scipy.stats import chi2

        q = float(chi2.isf(UNEXPLAINED_TAIL, dim))
        return -0.5 * q - 0.5 * dim * math.log(2 * math.pi * self.sigma_force**2)

    # ---------------------------------------------------------------- NumPy
    def logpdf(self, obs_force, handle, target) -> np.ndarray:
        """:meth:`log_prob` in float64 NumPy."""
        f, h, q = (np.asarray(a, float) for a in (obs_force, handle, target))
        d = q - h
        L = np.sqrt(np.sum(d * d, -1, keepdims=True))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(
                self.stiffness * L > self.force_limit, self.force_limit / L, self.stiffness
            )
        r = f - scale * d
        s2 = self.sigma_force**2
        return -0.5 * np.sum(r * r, -1) / s2 - 0.5 * r.shape[-1] * math.log(2 * math.pi * s2)

    # ---------------------------------------------------------------- the fused form
    def fused_sigma(self, sigma_obs: float) -> float:
        """σ = (σ_o⁻² + (k_g / σ_F)²)^(−1/2) [m]: the position noise the pair (position,
        force) amounts to below the cap (0.25 mm at σ_o 1 cm, σ_F 0.5 N, 2000 N/m)."""
        return (float(sigma_obs) ** -2 + (self.stiffness / self.sigma_force) ** 2) ** -0.5

    def fused_position(self, obs, obs_force, target, sigma_obs: float):
        """ĥ (…, D) [m]: the precision-weighted mean of the position reading ``obs`` and
        the handle ``target − o_F / k_g`` the force implies below the cap (NumPy or JAX
        arrays, computed in their own precision)."""
        s2 = self.fused_sigma(sigma_obs) ** 2
        wo = s2 / float(sigma_obs) ** 2
        implied = target - obs_force / self.stiffness
        return wo * obs + (1.0 - wo) * implied


def _check_shapes(a, b, na: str, nb: str) -> None:
    if len(a) == 0 or len(b) == 0 or a[-1] != b[-1] or a[-1] not in (2, 3):
        raise ValueError(
            f"{na} and {nb} must be vectors (…, 2) or (…, 3) of one dimension; got shapes "
            f"{tuple(a)} and {tuple(b)}"
        )


__all__ = ["DEFAULT_FORCE_LIMIT", "DEFAULT_STIFFNESS", "GripperForce"]
