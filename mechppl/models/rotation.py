"""Rotations in JAX: unit quaternions, rotation matrices and the exponential map of SO(3).

Conventions (``docs/spatial.md``, "The pose observation model"):

* a quaternion is (w, x, y, z), scalar first, Hamilton product, **active**: the rotation
  matrix R(q) turns vectors, R(q) v = q v q*; q and −q are the same rotation, and the
  functions that return a quaternion give the one with w ≥ 0;
* a rotation vector v (3,) [rad] is the axis times the angle θ = ‖v‖; ``exp_map`` gives
  R = Exp(v) = I + (sin θ/θ) [v]ₓ + ((1 − cos θ)/θ²) [v]ₓ² (Rodrigues), ``log_map`` the
  inverse on the closed ball ‖v‖ ≤ π (at θ = π, v and −v are one rotation; either comes
  back).

Every function broadcasts over leading axes — quaternions (…, 4), vectors (…, 3),
matrices (…, 3, 3) — and keeps the input's float dtype. They are small-angle safe: exact
at θ = 0 (Exp(0) = I, Log(I) = 0, bit for bit), with finite gradients there and near π.
The coefficients switch to their Taylor series below θ² = √eps of the dtype (θ ≈ 0.019 rad
in float32, 1.2e-4 rad in float64), where the series' truncation error is below eps.
"""

from __future__ import annotations

import jax.numpy as jnp


def _small(x):
    """θ² below which the coefficients use their Taylor series, in ``x``'s dtype."""
    return jnp.sqrt(jnp.finfo(jnp.result_type(x)).eps)


def _float(x):
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def hat(v):
    """The skew matrix [v]ₓ (…, 3, 3) of ``v`` (…, 3): [v]ₓ u = v × u."""
    v = _float(v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def _sinc_coeffs(t2):
    """(sin θ/θ, (1 − cos θ)/θ², log((1 − cos θ)/(θ²/2))) from θ² (…,), safe at θ = 0.

    The second is ½ sinc²(θ/2) (no cancellation); the third is 2 log sinc(θ/2), the log of
    the Jacobian determinant of the exponential map (:func:`log_det_jacobian`)."""
    small = t2 < _small(t2)
    t2s = jnp.where(small, jnp.ones_like(t2), t2)
    t = jnp.sqrt(t2s)
    half = 0.5 * t
    sinc_half = jnp.sin(half) / half
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, 0.5 * sinc_half * sinc_half)
    # log sinc(x) = −x²/6 − x⁴/180 − …, x = θ/2
    c = jnp.where(small, -t2 / 12.0 - t2 * t2 / 1440.0, 2.0 * jnp.log(sinc_half))
    return a, b, c


def exp_map(v):
    """Exp(v): the rotation matrix (…, 3, 3) of the rotation vector ``v`` (…, 3) [rad]."""
    v = _float(v)
    a, b, _ = _sinc_coeffs(jnp.sum(v * v, axis=-1))
    K = hat(v)
    eye = jnp.eye(3, dtype=v.dtype)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def axis_angle(axis, angle):
    """The rotation by ``angle`` (…,) [rad] about the unit ``axis`` (…, 3): (…, 3, 3)."""
    axis, angle = _float(axis), _float(angle)
    K = hat(axis)
    c, s = jnp.cos(angle)[..., None, None], jnp.sin(angle)[..., None, None]
    return jnp.eye(3, dtype=K.dtype) + s * K + (1 - c) * (K @ K)


def rot_z(angle):
    """The rotation by ``angle`` (…,) [rad] about +z, (…, 3, 3): the planar rotation
    [[c, −s, 0], [s, c, 0], [0, 0, 1]] (exact zeros and ones off the plane)."""
    angle = _float(angle)
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, one = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack(
        [jnp.stack([c, -s, o], -1), jnp.stack([s, c, o], -1), jnp.stack([o, o, one], -1)], -2
    )


def quat_exp(v):
    """The unit quaternion (…, 4) (w, x, y, z) of the rotation vector ``v`` (…, 3) [rad]:
    (cos(θ/2), sin(θ/2) v/θ), w ≥ 0 for θ ≤ π."""
    v = _float(v)
    t2 = jnp.sum(v * v, axis=-1)
    small = t2 < _small(t2)
    t2s = jnp.where(small, jnp.ones_like(t2), t2)
    t = jnp.sqrt(t2s)
    # sin(θ/2)/θ and cos(θ/2) by their series below the switch
    f = jnp.where(small, 0.5 - t2 / 48.0 + t2 * t2 / 3840.0, jnp.sin(0.5 * t) / t)
    w = jnp.where(small, 1.0 - t2 / 8.0 + t2 * t2 / 384.0, jnp.cos(0.5 * t))
    return jnp.concatenate([w[..., None], f[..., None] * v], axis=-1)


def quat_canonical(q):
    """``q`` (…, 4) or −q, whichever has w ≥ 0 (the same rotation)."""
    q = _float(q)
    return jnp.where(q[..., :1] < 0, -q, q)


def quat_log(q):
    """The rotation vector (…, 3) [rad], ‖v‖ ≤ π, of the unit quaternion ``q`` (…, 4)
    (either sign): v = 2 atan2(‖u‖, w) u/‖u‖ with q = ±(w, u), w ≥ 0."""
    q = quat_canonical(q)
    w, u = q[..., 0], q[..., 1:]
    n2 = jnp.sum(u * u, axis=-1)
    small = n2 < _small(n2)
    n = jnp.sqrt(jnp.where(small, jnp.ones_like(n2), n2))
    # atan2(n, w)/n; for n → 0 (so w → 1): (1/w)(1 − t²/3 + t⁴/5), t = n/w
    ws = jnp.where(small, jnp.where(w > 0, w, jnp.ones_like(w)), w)
    t2 = n2 / (ws * ws)
    f = jnp.where(small, (1.0 - t2 / 3.0 + t2 * t2 / 5.0) / ws, jnp.arctan2(n, w) / n)
    return 2.0 * f[..., None] * u


def quat_multiply(p, q):
    """The Hamilton product p ⊗ q (…, 4): the rotation q followed by p."""
    p, q = _float(p), _float(q)
    pw, px, py, pz = (p[..., i] for i in range(4))
    qw, qx, qy, qz = (q[..., i] for i in range(4))
    return jnp.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q):
    """q* = (w, −x, −y, −z) (…, 4): the inverse of a unit quaternion."""
    q = _float(q)
    return q * jnp.asarray([1.0, -1.0, -1.0, -1.0], q.dtype)


def quat_to_matrix(q):
    """R(q) (…, 3, 3) of the unit quaternion ``q`` (…, 4) (w, x, y, z); R(q) = R(−q)."""
    q = _float(q)
    w, x, y, z = (q[..., i] for i in range(4))
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(R):
    """The unit quaternion (…, 4), w ≥ 0, of the rotation matrix ``R`` (…, 3, 3).

    Shepperd's method: of the four expressions for 4w², 4x², 4y², 4z² from the trace and
    the diagonal, the largest gives that component by a square root and the other three by
    division, so no branch divides by a small number (robust at θ = π, where w = 0)."""
    R = _float(R)
    r = lambda i, j: R[..., i, j]  # noqa: E731
    t = jnp.stack(
        [
            1 + r(0, 0) + r(1, 1) + r(2, 2),
            1 + r(0, 0) - r(1, 1) - r(2, 2),
            1 - r(0, 0) + r(1, 1) - r(2, 2),
            1 - r(0, 0) - r(1, 1) + r(2, 2),
        ],
        axis=-1,
    )
    k = jnp.argmax(t, axis=-1)
    s = 2.0 * jnp.sqrt(jnp.maximum(jnp.max(t, axis=-1), 1e-30))  # 4·(the largest), > 0
    a = r(2, 1) - r(1, 2)  # 4wx
    b = r(0, 2) - r(2, 0)  # 4wy
    c = r(1, 0) - r(0, 1)  # 4wz
    d = r(0, 1) + r(1, 0)  # 4xy
    e = r(0, 2) + r(2, 0)  # 4xz
    f = r(1, 2) + r(2, 1)  # 4yz
    half = 0.25 * s
    cands = jnp.stack(
        [
            jnp.stack([half, a / s, b / s, c / s], -1),
            jnp.stack([a / s, half, d / s, e / s], -1),
            jnp.stack([b / s, d / s, half, f / s], -1),
            jnp.stack([c / s, e / s, f / s, half], -1),
        ],
        axis=-2,
    )
    q = jnp.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q / jnp.sqrt(jnp.sum(q * q, axis=-1, keepdims=True))
    return quat_canonical(q)


def log_map(R):
    """Log(R): the rotation vector (…, 3) [rad], ‖v‖ ≤ π, of the rotation matrix ``R``
    (…, 3, 3) (through :func:`matrix_to_quat` and :func:`quat_log`)."""
    return quat_log(matrix_to_quat(R))


def log_det_jacobian(v):
    """log |det J_r(v)| (…,) of the exponential map at ``v`` (…, 3) [rad]:

        det J_r(v) = det J_l(v) = 2(1 − cos θ)/θ² = sinc²(θ/2),   θ = ‖v‖,

    J_r the right Jacobian, Exp(v + δ) ≈ Exp(v) Exp(J_r(v) δ). It is the density of the
    Riemannian volume of SO(3) (the Haar measure of total mass 8π²) in exponential
    coordinates: 0 at θ = 0, log(4/π²) = −0.903 at θ = π."""
    v = _float(v)
    return _sinc_coeffs(jnp.sum(v * v, axis=-1))[2]


def rotation_angle(q):
    """The rotation angle θ ∈ [0, π] (…,) [rad] of the unit quaternion ``q`` (…, 4)."""
    q = quat_canonical(q)
    return 2.0 * jnp.arctan2(jnp.sqrt(jnp.sum(q[..., 1:] ** 2, axis=-1)), q[..., 0])


__all__ = [
    "axis_angle",
    "exp_map",
    "hat",
    "log_det_jacobian",
    "log_map",
    "matrix_to_quat",
    "quat_canonical",
    "quat_conjugate",
    "quat_exp",
    "quat_log",
    "quat_multiply",
    "quat_to_matrix",
    "rot_z",
    "rotation_angle",
]
