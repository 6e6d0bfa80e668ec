"""Independent float64 NumPy references for the 3-D closed forms (issue #23, slice 3).

Nothing here reads mechppl's frames or planar closed forms:

* the prismatic-3d step as one 3-D Gaussian: o ~ N(β u, σ_o² I + σ_t² u uᵀ), β the
  compliant step from the start (β = clip(u·a, ±reach)), its inverse and determinant by
  Sherman–Morrison and the determinant lemma (checked against ``numpy.linalg`` in the
  tests);
* the revolute-3d step as a periodic trapezoid over the angle β along the circle measured
  from the nominal handle point, in a basis (b₁, b₂) ⟂ n of the oracle's own making:
  ∫ WN(β; 0, σ_t/r) N(o; p + r(cos β b₁ + sin β b₂), σ_o² I) dβ;
* evidence over the direction on S² by an equal-area Fibonacci lattice (uniform prior);
* von Mises–Fisher draws on S² (Wood's algorithm).
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp


def fibonacci_sphere(m: int) -> np.ndarray:
    """m points (m, 3) of the equal-area Fibonacci lattice on S²."""
    i = np.arange(m) + 0.5
    z = 1.0 - 2.0 * i / m
    phi = np.pi * (1.0 + 5**0.5) * i
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], -1)


def prismatic_step_log_lik(u, target, obs, s_t, s_o, reach=0.5) -> np.ndarray:
    """log N(o; β u, σ_o² I + σ_t² u uᵀ) for directions u (..., 3) [nats], (...,)."""
    u = np.asarray(u, float)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    beta = np.clip(u @ np.asarray(target, float), -reach, reach)
    d = np.asarray(obs, float) - beta[..., None] * u
    # Σ = σ_o² I + σ_t² u uᵀ: Sherman–Morrison and the determinant lemma
    c = s_t**2 / (s_o**2 + s_t**2)
    du = np.sum(d * u, -1)
    quad = (np.sum(d * d, -1) - c * du * du) / s_o**2
    logdet = 3 * np.log(2 * np.pi * s_o**2) + np.log1p(s_t**2 / s_o**2)
    return -0.5 * quad - 0.5 * logdet


def prismatic_log_evidence(targets, obs, s_t, s_o, m: int = 2**20) -> float:
    """log ∫ (1/4π) Π_t p(o_t | u, a_t) dA(u), uniform u on S², on m lattice points."""
    u = fibonacci_sphere(m)
    total = np.zeros(m)
    for a, o in zip(np.asarray(targets, float), np.asarray(obs, float), strict=True):
        total += prismatic_step_log_lik(u, a, o, s_t, s_o)
    return float(logsumexp(total) - np.log(m))


def revolute_step_log_lik(pivot, axis, radius, h_nominal, obs, s_t, s_o, n=4096) -> float:
    """ℓ = log ∫ WN(β; 0, σ_t/r) N(o; h(β), σ_o² I₃) dβ [nats], β the angle along the
    circle (centre ``pivot``, normal ``axis``, ``radius``) from the nominal handle point
    ``h_nominal`` (on the circle); periodic trapezoid on n nodes, wrapped normal by its
    images k = −3..3."""
    p, nrm = np.asarray(pivot, float), np.asarray(axis, float)
    nrm = nrm / np.linalg.norm(nrm)
    b1 = np.asarray(h_nominal, float) - p
    b1 = b1 - (b1 @ nrm) * nrm
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(nrm, b1)
    beta = -np.pi + 2 * np.pi * np.arange(n) / n
    h = p + radius * (np.cos(beta)[:, None] * b1 + np.sin(beta)[:, None] * b2)
    s_a = s_t / radius
    k = 2 * np.pi * np.arange(-3, 4)
    lwn = logsumexp(-0.5 * ((beta[:, None] + k) / s_a) ** 2, axis=1) - 0.5 * np.log(
        2 * np.pi * s_a**2
    )
    d2 = np.sum((np.asarray(obs, float) - h) ** 2, -1)
    lobs = -0.5 * d2 / s_o**2 - 1.5 * np.log(2 * np.pi * s_o**2)
    return float(logsumexp(lwn + lobs) + np.log(2 * np.pi / n))


def vmf_draws(rng, mu, kappa: float, m: int) -> np.ndarray:
    """m von Mises–Fisher draws (m, 3) about the unit ``mu`` with concentration κ > 0
    (Wood 1994: w = 1 + log(v + (1 − v) e^{−2κ}) / κ, a uniform angle about μ)."""
    mu = np.asarray(mu, float) / np.linalg.norm(mu)
    v = rng.uniform(size=m)
    w = 1.0 + np.log(v + (1.0 - v) * np.exp(-2.0 * kappa)) / kappa
    phi = rng.uniform(0, 2 * np.pi, m)
    # an orthonormal basis (e1, e2, mu)
    helper = np.array([1.0, 0.0, 0.0]) if abs(mu[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(mu, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(mu, e1)
    s = np.sqrt(np.clip(1.0 - w * w, 0.0, None))
    return (s * np.cos(phi))[:, None] * e1 + (s * np.sin(phi))[:, None] * e2 + w[:, None] * mu
