"""Closed forms behind the static evidence (:mod:`mechppl.analysis.static`): the stable
log Φ difference of the Gaussian's box integral, and the disc observation model's exact
chord length (a line's θ-interval inside the disc) and circle–rectangle area. NumPy/SciPy,
float64, lengths in the line's parameter, areas in m².
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special


def _log_diff_ndtr(a, b):
    """log(Φ(b) − Φ(a)) for a < b, stable in both tails."""
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    # use the upper tail where both are positive (symmetry)
    flip = a > 0
    aa = np.where(flip, -b, a)
    bb = np.where(flip, -a, b)
    la, lb = special.log_ndtr(aa), special.log_ndtr(bb)
    with np.errstate(divide="ignore", invalid="ignore"):
        return lb + np.log1p(-np.exp(la - lb))


def chord_length(o, rho, direction, offset, lo, hi) -> np.ndarray:
    """Length (in θ) of {θ ∈ [lo, hi] : ‖θ·direction + offset − o‖ < ρ} for o (N, 2).

    Closed form: the roots of a quadratic in θ, clipped to the box.
    """
    o = np.atleast_2d(np.asarray(o, float))
    v = np.asarray(direction, float)
    y = o - np.asarray(offset, float)
    vv = float(v @ v)
    t0 = y @ v / vv  # foot of the perpendicular
    d2 = np.sum(y * y, -1) - vv * t0**2  # squared distance to the line
    half = np.sqrt(np.clip(rho**2 - d2, 0, None) / vv)
    return np.clip(np.minimum(hi, t0 + half) - np.maximum(lo, t0 - half), 0, None)


def _int_clip_circle(x0, x1, r, a, b) -> float:
    """∫_{x0}^{x1} clip(c(x), a, b) dx with c(x) = √(r² − x²) for |x| ≤ r else 0 (a ≤ b).

    Closed form: piecewise, between the points where c crosses a or b, the integrand is a
    constant or c itself, whose antiderivative is ½(x c(x) + r² asin(x/r)).
    """
    if x1 <= x0:
        return 0.0
    pts = {x0, x1, -r, r}
    for lev in (a, b):
        if 0 <= lev <= r:
            w = math.sqrt(r * r - lev * lev)
            pts.update((-w, w))
    pts = sorted(p for p in pts if x0 <= p <= x1)

    def c(x):
        return math.sqrt(max(r * r - x * x, 0.0)) if abs(x) <= r else 0.0

    def prim(x):
        x = min(max(x, -r), r)
        return 0.5 * (x * math.sqrt(max(r * r - x * x, 0.0)) + r * r * math.asin(x / r))

    total = 0.0
    for u, v in zip(pts[:-1], pts[1:], strict=True):
        mid = c(0.5 * (u + v))
        if mid <= a:
            total += a * (v - u)
        elif mid >= b:
            total += b * (v - u)
        else:
            total += prim(v) - prim(u)
    return total


def circle_rectangle_area(centre, r, lower, upper) -> float:
    """Exact area of the disc of radius ``r`` about ``centre`` (2,) ∩ the box [lower, upper].

    Closed form: ∫ [clip(c, a, b) − clip(−c, a, b)] dx over the box's x-range in the
    circle's frame, each term a finite sum of elementary antiderivatives.
    """
    cx, cy = float(centre[0]), float(centre[1])
    x0, x1 = lower[0] - cx, upper[0] - cx
    a, b = lower[1] - cy, upper[1] - cy
    top = _int_clip_circle(x0, x1, r, a, b)
    bottom = -_int_clip_circle(x0, x1, r, -b, -a)
    return max(top - bottom, 0.0)


__all__ = ["chord_length", "circle_rectangle_area"]
