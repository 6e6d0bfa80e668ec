"""NumPy/SciPy reference of the pose-aware predictive check's per-step numbers
(:func:`mechppl.analysis.model_quality.tangent_coordinates` and the residual of
``_check_chunk``), written apart from the package: quaternions through
``scipy.spatial.transform.Rotation`` (scalar-last), the residual through a float64
Cholesky solve."""

import numpy as np
from scipy.spatial.transform import Rotation


def _rot(q_wxyz):
    q = np.asarray(q_wxyz, float)
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], -1))


def tangent_coordinates(draws, ob, dim):
    """(N, D + 3), (D + 3,): position, then the rotation vector of each quaternion relative
    to the chordal mean of the draws' quaternions (each given the observed one's sign)."""
    draws = np.asarray(draws, float)
    ob = np.asarray(ob, float)
    qd, qo = draws[:, dim:], ob[dim:] / np.linalg.norm(ob[dim:])
    qd = qd * np.where(qd @ qo < 0, -1.0, 1.0)[:, None]
    ref = qd.mean(0)
    ref = _rot(ref / np.linalg.norm(ref))
    vd = (ref.inv() * _rot(qd)).as_rotvec()
    vo = (ref.inv() * _rot(qo)).as_rotvec()
    return np.concatenate([draws[:, :dim], vd], 1), np.concatenate([ob[:dim], vo])


def step_residual(draws, ob, dim):
    """(standardised residual (D + 3,), PIT (D + 3,)) of one step from its draws."""
    zd, zo = tangent_coordinates(draws, ob, dim)
    mu = zd.mean(0)
    d = zd - mu
    cov = d.T @ d / (zd.shape[0] - 1)
    res = np.linalg.solve(np.linalg.cholesky(cov), zo - mu)
    return res, (zd < zo).mean(0)
