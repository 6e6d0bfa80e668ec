"""An independent float64 NumPy Kalman filter: the exact log evidence of a linear-Gaussian
state-space model (not the package's code).

    x_t = F x_{t-1} + u_t + w_t,   w_t ~ N(0, Q)
    o_t = H x_t + v_t,             v_t ~ N(0, R)

from x_0 ~ N(m_0, P_0); log p(o_1:T) = Σ_t log N(o_t; H m_t⁻, H P_t⁻ Hᵀ + R) by the
prediction-error decomposition. Shapes: state (d,), observation (k,); units are the
caller's (metres in the tests).
"""

from __future__ import annotations

import numpy as np


def log_normal(o, mean, cov) -> float:
    """log N(o; mean, cov) in float64, via a Cholesky factor."""
    d = np.asarray(o, float) - np.asarray(mean, float)
    chol = np.linalg.cholesky(np.asarray(cov, float))
    z = np.linalg.solve(chol, d)
    return float(-0.5 * z @ z - np.sum(np.log(np.diag(chol))) - 0.5 * d.size * np.log(2 * np.pi))


def kalman_log_evidence(observations, F, u, Q, H, R, m0, P0) -> float:
    """log p(o_1:T) of the model above: ``observations`` (T, k), ``u`` (T, d) the inputs,
    F (d, d), Q (d, d), H (k, d), R (k, k), m0 (d,), P0 (d, d)."""
    obs = np.asarray(observations, float)
    F, Q, H, R = (np.asarray(a, float) for a in (F, Q, H, R))
    m, P = np.asarray(m0, float), np.asarray(P0, float)
    total = 0.0
    for t in range(obs.shape[0]):
        m = F @ m + np.asarray(u[t], float)
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + R
        total += log_normal(obs[t], H @ m, S)
        K = np.linalg.solve(S, H @ P).T  # P Hᵀ S⁻¹ (S symmetric)
        m = m + K @ (obs[t] - H @ m)
        P = (np.eye(P.shape[0]) - K @ H) @ P
    return total
