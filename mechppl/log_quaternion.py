"""A log's orientation column check: a unit quaternion (w, x, y, z) within a tolerance.

Split from :mod:`mechppl.logs` (which re-exports both names) for its module size; NumPy
only (no JAX).
"""

from __future__ import annotations

import numpy as np

#: A quaternion's length may be off 1 by this much (a log's 3–4 printed decimals); the
#: value of :data:`mechppl.models.pose.QUAT_TOL` (tested equal; this module needs no JAX).
QUAT_TOL = 1e-3


def check_quaternion(q, what: str = "orientation") -> np.ndarray:
    """``q`` as a finite (4,) unit quaternion (w, x, y, z) within :data:`QUAT_TOL`, as given
    (not renormalised); ValueError naming ``what`` if not."""
    try:
        a = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a quaternion (w, x, y, z); got {q!r}") from None
    if a.shape != (4,):
        raise ValueError(
            f"{what} must have shape (4,), a quaternion (w, x, y, z), scalar first; got "
            f"shape {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinite values: {a}")
    n = float(np.linalg.norm(a))
    if abs(n - 1.0) > QUAT_TOL:
        raise ValueError(
            f"{what} has length {n:.6g}; a unit quaternion (w, x, y, z) within {QUAT_TOL:g} "
            "of length 1 is needed (ROS's x, y, z, w reordered)"
        )
    return a


__all__ = ["QUAT_TOL", "check_quaternion"]
