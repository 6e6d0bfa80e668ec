"""Independent float64 NumPy references for the bank's evidence with an observed orientation
(issue #23, slice 3 wiring).

Nothing here reads mechppl: the rotations are SciPy's (``scipy.spatial.transform``), the
hinge is built from its pivot, axis and radius, and the step is written out again.

* :func:`rotation_log_density` — log p(R_obs | R_true) of the isotropic tangent-space
  Gaussian per unit Riemannian volume of SO(3): log N(v; 0, σ² I₃) − log(2(1 − cos θ)/θ²),
  v = Log(R_trueᵀ R_obs), θ = ‖v‖ (the density ``docs/spatial.md`` derives);
* :func:`hinge_log_evidence` — the evidence of a hinge with a **known axis** n through the
  origin's plane, θ = (r, α₀) uniform on [r_lo, r_hi] × [−π, π): a 2-D trapezoid over
  (r, α₀) of Π_t ℓ_t, each ℓ_t a periodic trapezoid over the leaf angle α of
  WN(α; α_nom, σ_t/r) N(o_t; h(α), σ_o² I₃) p(q_t | Rot(n, α − α₀)). The nominal angle is
  the target's projection angle about the pivot, reached from any configuration (the
  caller keeps reach / r ≥ π, so steps are independent given θ). The (r, α₀) grid is a
  window about the posterior's mass found by a coarse pass (its edges more than 40 nats
  below the peak, the circle's seam put opposite the peak).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.special import logsumexp


def rotation_log_density(q_obs, R_true, sigma) -> np.ndarray:
    """log p(q_obs | R_true) [nats] (…,): q_obs (…, 4) quaternions (w, x, y, z), R_true
    (…, 3, 3), σ [rad]."""
    q, R_true = np.asarray(q_obs, float), np.asarray(R_true, float)
    batch = np.broadcast_shapes(q.shape[:-1], R_true.shape[:-2])
    q = np.broadcast_to(q, batch + (4,))
    R_obs = Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], -1).reshape(-1, 4))
    Rt = Rotation.from_matrix(np.broadcast_to(R_true, batch + (3, 3)).reshape(-1, 3, 3))
    v = (Rt.inv() * R_obs).as_rotvec()
    th = np.linalg.norm(v, axis=-1)
    half = np.where(th > 0, th / 2, 1.0)
    jac = np.where(th > 1e-8, np.log((np.sin(half) / half) ** 2), -(th**2) / 12)
    ll = -0.5 * np.sum(v * v, -1) / sigma**2 - 1.5 * np.log(2 * np.pi * sigma**2) - jac
    return ll.reshape(batch)


def _basis(n):
    n = np.asarray(n, float) / np.linalg.norm(n)
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    b1 = np.cross(n, a)
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(n, b1), n


def _log_wn(d, s):
    """log of the wrapped normal at d with scale s ≤ 0.4 rad (images k = −1..1: the next
    is ≥ 3π/s ≥ 23 s away)."""
    d = (d + np.pi) % (2 * np.pi) - np.pi
    k = np.arange(-1, 2) * 2 * np.pi
    return (
        logsumexp(-0.5 * ((d[..., None] + k) / s[..., None]) ** 2, -1)
        - 0.5 * np.log(2 * np.pi)
        - np.log(s)
    )


def _rotation_angle_log_density(th, sigma):
    """log p of a relative rotation by the angle θ (…,) [rad]: the tangent Gaussian's
    −θ²/2σ² − (3/2) log 2πσ² less log sinc²(θ/2) (the Riemannian volume)."""
    half = np.where(th > 1e-8, th / 2, 1.0)
    jac = np.where(th > 1e-8, 2 * np.log(np.sin(half) / half), -(th**2) / 12)
    return -0.5 * th**2 / sigma**2 - 1.5 * np.log(2 * np.pi * sigma**2) - jac


def _hinge_rotation_log_lik(axis, a0, alpha, q, sigma):
    """log p(q | Rot(n, α − α₀)) (len(a0), len(alpha)) of one observed quaternion q (4,)
    (w, x, y, z): the relative rotation conj(q_true) ⊗ q by a hand-written Hamilton
    product, q_true = (cos β/2, sin β/2 n), β = α − α₀."""
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    beta = alpha[None, :] - a0[:, None]
    cw, sv = np.cos(beta / 2), np.sin(beta / 2)
    w0, u0 = q[0], q[1:]
    # conj(q_true) ⊗ q = (c w0 + s n·u0, c u0 − s w0 n − s n × u0)
    w = cw * w0 + sv * np.dot(n, u0)
    vec = cw[..., None] * u0 - (sv * w0)[..., None] * n - sv[..., None] * np.cross(n, u0)
    th = 2 * np.arctan2(np.linalg.norm(vec, axis=-1), np.abs(w))
    return _rotation_angle_log_density(th, sigma)


def _log_lik_grid(axis, r, a0, targets, obs, s_t, s_o, s_rot, n_alpha, chunk=8):
    """Σ_t ℓ_t (len(r), len(a0)) on the grid, ``chunk`` radii at a time; α measured in
    the basis (b₁, b₂) ⟂ n."""
    targets, obs = np.asarray(targets, float), np.asarray(obs, float)
    alpha = np.linspace(-np.pi, np.pi, n_alpha, endpoint=False)
    # the grasp's orientation does not depend on r: once per step
    rot = [_hinge_rotation_log_lik(axis, a0, alpha, o[3:], s_rot) for o in obs]
    return np.concatenate(
        [
            _log_lik_rows(axis, r[i : i + chunk], a0, alpha, targets, obs, rot, s_t, s_o)
            for i in range(0, len(r), chunk)
        ]
    )


def _log_lik_rows(axis, r, a0, alpha, targets, obs, rot, s_t, s_o):
    b1, b2, n = _basis(axis)
    R, A0 = np.meshgrid(r, a0, indexing="ij")
    pivot = -R[..., None] * (np.cos(A0)[..., None] * b1 + np.sin(A0)[..., None] * b2)
    u = np.cos(alpha)[:, None] * b1 + np.sin(alpha)[:, None] * b2  # (K, 3)
    h = pivot[..., None, :] + R[..., None, None] * u  # (r, a0, K, 3)
    s_a = s_t / R
    total = np.zeros(R.shape)
    for t in range(targets.shape[0]):
        a, o = targets[t], obs[t, :3]
        d = a - pivot
        phi = np.arctan2(d @ b2, d @ b1)  # the projection angle: the nominal
        lp = _log_wn(alpha[None, None, :] - phi[..., None], s_a[..., None])
        d2 = np.sum((o - h) ** 2, -1)
        ll_pos = -0.5 * d2 / s_o**2 - 1.5 * np.log(2 * np.pi * s_o**2)
        f = lp + ll_pos + rot[t][None]
        total += logsumexp(f, -1) + np.log(2 * np.pi / len(alpha))
    return total


def _trapz_log(lf, x, axis):
    w = np.full(x.shape, x[1] - x[0])
    w[0] = w[-1] = 0.5 * (x[1] - x[0])
    shape = [1] * lf.ndim
    shape[axis] = -1
    return logsumexp(lf + np.log(w).reshape(shape), axis=axis)


def hinge_log_evidence(
    axis, targets, obs, s_t, s_o, s_rot, r_range, n_alpha=256, coarse=(24, 64), fine=(64, 64)
) -> float:
    """log Z [nats] of the known-axis hinge with θ = (r, α₀) ~ U(r_range) × U(−π, π)
    (module docstring); ``obs`` (T, 7): positions [m] then quaternions (w, x, y, z)."""
    targets, obs = np.asarray(targets, float), np.asarray(obs, float)
    lo, hi = r_range
    r = np.linspace(lo, hi, coarse[0])
    a0 = np.linspace(-np.pi, np.pi, coarse[1], endpoint=False)
    c = _log_lik_grid(axis, r, a0, targets, obs, s_t, s_o, s_rot, n_alpha)
    # the seam of the α₀ circle opposite the peak, so the window does not wrap
    a0 = a0[np.unravel_index(np.argmax(c), c.shape)[1]] + a0
    c = _log_lik_grid(axis, r, a0, targets, obs, s_t, s_o, s_rot, n_alpha)
    keep = c > c.max() - 40.0
    i, j = np.nonzero(keep)
    dr, da = r[1] - r[0], a0[1] - a0[0]
    r_w = np.linspace(max(lo, r[i.min()] - 2 * dr), min(hi, r[i.max()] + 2 * dr), fine[0])
    if j.min() == 0 or j.max() == len(a0) - 1:
        raise ValueError("the posterior in α₀ covers the whole circle: no window")
    a_w = np.linspace(a0[j.min()] - 2 * da, a0[j.max()] + 2 * da, fine[1])
    f = _log_lik_grid(axis, r_w, a_w, targets, obs, s_t, s_o, s_rot, n_alpha)
    edge = max(f[0].max(), f[-1].max(), f[:, 0].max(), f[:, -1].max())
    if r_w[0] > lo and r_w[-1] < hi and edge > f.max() - 30:
        raise ValueError("the fine window cuts the posterior's mass")
    log_int = _trapz_log(_trapz_log(f, a_w, 1), r_w, 0)
    return float(log_int - np.log(hi - lo) - np.log(2 * np.pi))


__all__ = ["hinge_log_evidence", "rotation_log_density"]
