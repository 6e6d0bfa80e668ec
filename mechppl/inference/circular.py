"""Summaries of weighted samples of parameters, circular ones on their own circle.

One helper for every reported mean, SD and interval of θ — the bank
(:meth:`~mechppl.inference.ParticleBank.posterior_mean`), the weighted summary and the
ArviZ export (:mod:`mechppl.inference.evidence`), ``mechppl identify`` and the
:class:`~mechppl.Identifier`.

**The period is the type's** (:func:`param_periods`): ``MechanismType.param_periods``
(the prismatic axis φ is an axis, period π; the revolute α₀, the latches' α_L and α_axis
are directions, period 2π), whatever prior the particles were drawn from — a user prior on
φ over [−0.3, 0.3] is still an axis. A type that declares none (a custom type) falls back
to its units: a ``rad`` parameter whose prior spans exactly π has period π, any other
``rad`` parameter 2π, everything else is linear.

**Centred on the mode** (:func:`summarise`): the values are read in the branch of the mode
m (the MAP particle's value), u = m + wrap(v − m) ∈ [m − P/2, m + P/2). The mean is the
circular mean arg Σ w e^{2πiv/P}, reported in that branch; the SD is that of the wrapped
differences about the mean; the interval is the shortest arc on the circle holding at
least ``prob`` of the weight *and the mode*, reported in the mode's branch (lo ≤ m ≤ hi;
its bounds may lie outside the prior's support by less than a period). On the line
(period None) the same: the shortest interval that holds ``prob`` and the mode. So the
MAP is never outside its own interval; the mean can be, when the weight sits on few
distinct θ (a zero-width interval is one atom of more than ``prob``).

**Axes on S²** (a type with ``axis_params``, the 3-D revolute and prismatic): the axis is
n ~ −n, so its chart coordinates (tilt, azimuth) are not averaged. :func:`axial_mean`
gives the principal eigenvector of the weighted scatter matrix Σ w n nᵀ under the sign
rule of :func:`axis_sign` (n_z > 0, then n_x > 0, then n_y > 0), its angle from vertical
in degrees and the spread; :func:`fold_axes` names every particle with the axis on the
mean's side (the same mechanism), so the remaining parameters (the revolute's α₀ is
measured in the axis's frame) are summarised consistently; :func:`axis_rows` adds the
axis as a unit vector, its tilt and its spread in degrees to the summary.

Before this, the prismatic φ of a drawer along x (MAP 3.131 rad ≡ −0.011) was averaged
with period 2π (the prior's support was not read through ``to_event``) and reported
"mean +1.4686 ± 1.5542, HDI [0.005, 3.137]": 84° off its own MAP.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class ParamSummary(NamedTuple):
    """One parameter's weighted summary (units of the parameter; see the module).

    Attributes:
        mode: the reference value (the MAP particle's); mean, sd: circular for a period;
        lo, hi: the shortest interval holding ``prob`` and the mode (mode's branch);
        period: the period (None: linear).
    """

    mode: float
    mean: float
    sd: float
    lo: float
    hi: float
    period: float | None


def _support_bounds(prior, j):
    """The prior's support bounds of parameter ``j`` (through ``Independent``/``to_event``)."""
    c = getattr(prior, "support", None)
    while c is not None and not hasattr(c, "lower_bound") and hasattr(c, "base_constraint"):
        c = c.base_constraint
    out = []
    for name in ("lower_bound", "upper_bound"):
        try:
            b = np.asarray(getattr(c, name), dtype=float)
            out.append(float(b.reshape(-1)[j] if b.ndim else b))
        except (AttributeError, IndexError, TypeError, ValueError, NotImplementedError):
            out.append(None)
    return out[0], out[1]


def param_periods(kind, prior=None) -> tuple:
    """The period of each parameter of ``kind`` (None: not circular).

    The type's own ``param_periods`` when it declares them (the built-in types do), else
    from the units and ``prior`` (module docstring).
    """
    declared = tuple(getattr(kind, "param_periods", ()) or ())
    if len(declared) == kind.n_params:
        return tuple(None if p is None else float(p) for p in declared)
    out = []
    for j, unit in enumerate(kind.param_units):
        if unit != "rad":
            out.append(None)
            continue
        lo, hi = _support_bounds(prior, j) if prior is not None else (None, None)
        if lo is not None and hi is not None and abs((hi - lo) - math.pi) < 1e-6:
            out.append(math.pi)
        else:
            out.append(2 * math.pi)
    return tuple(out)


def wrap(d, period):
    """d wrapped into [−P/2, P/2)."""
    return (np.asarray(d, dtype=float) + period / 2) % period - period / 2


def weighted_mode(values, weights) -> float:
    """The value of the largest weight (the MAP particle's; the first on a tie)."""
    w = np.asarray(weights, dtype=float).ravel()
    return float(np.asarray(values, dtype=float).ravel()[int(np.argmax(w))])


def circular_mean(values, weights, period, mode) -> float:
    """The weighted circular mean, in the branch of ``mode`` (``mode`` itself when the
    resultant vanishes)."""
    v = np.asarray(values, dtype=float)
    w = np.asarray(weights, dtype=float)
    z = np.sum(w * np.exp(2j * np.pi * (v - mode) / period))
    if abs(z) < 1e-12 * max(float(np.sum(w)), 1e-300):
        return float(mode)
    return float(mode + wrap(np.angle(z) * period / (2 * np.pi), period))


def _shortest_with(x, w, prob, point, period):
    """Shortest [x_i, x_j] (sorted x, weights w summing to 1) holding ``prob`` and
    ``point``; on a circle (``period``) x lies in [point − P/2, point + P/2) and the arc
    may wrap past x's end (then hi > point + P/2)."""
    m = x.size
    if period is None:
        ext, wext = x, w
        starts = np.nonzero(x <= point)[0]
    else:
        ext, wext = np.concatenate([x, x + period]), np.concatenate([w, w])
        starts = np.arange(m)
    cum = np.cumsum(wext)
    before = cum - wext
    # the first end whose mass from i reaches prob (float slack 1e-12) ...
    j_mass = np.searchsorted(cum, before[starts] + prob - 1e-12, side="left")
    # ... and that reaches the point (for an arc starting after it: the point + P)
    need = point if period is None else np.where(x[starts] <= point, point, point + period)
    j_pt = np.searchsorted(ext, need - 1e-12 * max(1.0, abs(point)), side="left")
    j = np.maximum(j_mass, j_pt)
    lim = ext.size if period is None else starts + m
    ok = j < lim
    if not ok.any():
        return float(x[0]), float(x[-1])
    i, j = starts[ok], j[ok]
    width = ext[j] - x[i]
    k = int(np.argmin(width))
    lo, hi = float(x[i[k]]), float(ext[j[k]])
    if period is not None and lo > point:  # the arc holds the point as point + P
        lo, hi = lo - period, hi - period
    # (x_j + P) − P can round one ulp off x_j: the interval holds the point by construction
    return min(lo, point), max(hi, point)


def summarise(values, weights, period=None, *, mode=None, prob: float = 0.94) -> ParamSummary:
    """The weighted mean, SD and interval of one parameter (module docstring).

    Args:
        values: (M,) the samples; weights: (M,) non-negative, positive sum.
        period: the parameter's period (None: linear).
        mode: the reference value (default :func:`weighted_mode`).
        prob: the interval's probability, in (0, 1).
    """
    if not 0 < float(prob) < 1:
        raise ValueError(f"prob must be in (0, 1); got {prob!r}")
    v = np.asarray(values, dtype=float).ravel()
    w = np.asarray(weights, dtype=float).ravel()
    if v.shape != w.shape or v.size == 0:
        raise ValueError(f"values and weights must be equal, non-empty (M,); got {v.shape}")
    if not (np.all(w >= 0) and np.sum(w) > 0):
        raise ValueError("weights must be non-negative with a positive sum")
    w = w / np.sum(w)
    m0 = weighted_mode(v, w) if mode is None else float(mode)
    if period is None:
        mean = float(np.sum(w * v))
        sd = float(np.sqrt(max(np.sum(w * (v - mean) ** 2), 0.0)))
        u = v
    else:
        per = float(period)
        mean = circular_mean(v, w, per, m0)
        sd = float(np.sqrt(max(np.sum(w * wrap(v - mean, per) ** 2), 0.0)))
        u = m0 + wrap(v - m0, per)
    keep = w > 0
    o = np.argsort(u[keep], kind="stable")
    lo, hi = _shortest_with(u[keep][o], w[keep][o], float(prob), m0, period)
    return ParamSummary(m0, mean, sd, lo, hi, None if period is None else float(period))


# ------------------------------------------------------------------ axes on S²
#: the units of the rows :func:`axis_rows` adds to a type's summary (beside its θ's)
AXIS_ROW_UNITS = {"axis_x": "", "axis_y": "", "axis_z": "", "tilt_deg": "deg", "spread_deg": "deg"}
#: |n_z| at or below this counts as horizontal for the sign rule (:func:`axis_sign`)
HORIZONTAL_TOL = 1e-9


class AxisSummary(NamedTuple):
    """The weighted mean of an axial sample (n ~ −n; :func:`axial_mean`).

    Attributes:
        axis: (3,) the mean axis, a unit vector under the sign rule of :func:`axis_sign`.
        tilt_deg: its angle from vertical (+z) [°], in [0, 90] by the sign rule.
        spread_deg: the weighted RMS angle [°] of the folded sample to the mean axis.
        within_deg: the smallest cone about the mean axis holding ``prob`` of the weight [°].
        resultant: the largest eigenvalue λ₁ ∈ [1/3, 1] of the scatter matrix Σ w n nᵀ
            (1: every axis the same).
    """

    axis: tuple
    tilt_deg: float
    spread_deg: float
    within_deg: float
    resultant: float


def axis_sign(m) -> np.ndarray:
    """The representative of the axis ±m (3,) reported (``docs/decisions.md``): n_z > 0;
    for a horizontal axis (|n_z| ≤ :data:`HORIZONTAL_TOL`) n_x > 0, then n_y > 0."""
    m = np.asarray(m, dtype=float)
    for k, tol in ((2, HORIZONTAL_TOL), (0, 0.0), (1, 0.0)):
        if abs(m[k]) > tol:
            return m if m[k] > 0 else -m
    return m


def axes_from_chart(tilt, azimuth) -> np.ndarray:
    """n(t, a) = (sin t cos a, sin t sin a, cos t) (..., 3) in float64 NumPy."""
    t, a = np.asarray(tilt, dtype=float), np.asarray(azimuth, dtype=float)
    return np.stack([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)], axis=-1)


def angles_from_unit(n) -> tuple[float, float]:
    """(tilt ∈ [0, π], azimuth ∈ [−π, π]) [rad] of a direction (3,) (float64 NumPy)."""
    n = np.asarray(n, dtype=float)
    return float(np.arctan2(np.hypot(n[0], n[1]), n[2])), float(np.arctan2(n[1], n[0]))


def line_angle_deg(a, b, *, signed: bool = False) -> float:
    """The angle [°] between two directions (3,): in [0, 90] between their lines (a
    hinge about −n is the same hinge), or in [0, 180] with ``signed``."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    c = float(np.dot(a, b))
    c = c if signed else abs(c)
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def axial_mean(vectors, weights, prob: float = 0.94) -> AxisSummary:
    """The mean axis of weighted axes n_i ~ −n_i (M, 3) (any nonzero lengths), weights (M,):
    the principal eigenvector of the scatter matrix Σ w n nᵀ (which n ↦ −n leaves
    unchanged), under :func:`axis_sign`, with the spread of the angles ψ_i =
    atan2(‖n_i × m‖, |n_i · m|) ∈ [0°, 90°] to it."""
    n = np.asarray(vectors, dtype=float).reshape(-1, 3)
    w = np.asarray(weights, dtype=float).ravel()
    if n.shape[0] != w.size or w.size == 0 or not (np.all(w >= 0) and np.sum(w) > 0):
        raise ValueError("axial_mean needs (M, 3) axes and (M,) non-negative weights, sum > 0")
    norms = np.linalg.norm(n, axis=1, keepdims=True)
    if not (np.all(np.isfinite(norms)) and np.all(norms > 0)):
        raise ValueError("axial_mean needs finite, nonzero axes (a zero row has no direction)")
    n = n / norms
    w = w / np.sum(w)
    scatter = (n * w[:, None]).T @ n
    evals, evecs = np.linalg.eigh(scatter)
    m = axis_sign(evecs[:, -1] / np.linalg.norm(evecs[:, -1]))
    psi = np.degrees(np.arctan2(np.linalg.norm(np.cross(n, m), axis=1), np.abs(n @ m)))
    order = np.argsort(psi, kind="stable")
    cum = np.cumsum(w[order])
    within = float(psi[order][min(int(np.searchsorted(cum, prob - 1e-12)), psi.size - 1)])
    tilt = float(np.degrees(np.arctan2(np.hypot(m[0], m[1]), m[2])))
    return AxisSummary(
        tuple(float(v) for v in m),
        tilt,
        float(np.sqrt(np.sum(w * psi**2))),
        within,
        float(evals[-1]),
    )


def fold_axes(kind, theta, weights, prob: float = 0.94):
    """The particles θ (M, p) of a type with a direction on S² (``kind.axis_params``), each
    named with the axis on the mean axis's side (``kind.flip_axis`` where n·m < 0: the same
    mechanism), and the :class:`AxisSummary`: ``(theta_folded (M, p), summary)``. The chart
    coordinates of the folded particles lie near the mean's, so they can be summarised;
    the mean axis itself is the scatter matrix's (:func:`axial_mean`), not a chart mean."""
    i, j = kind.axis_params
    th = np.array(theta, dtype=float)
    n = axes_from_chart(th[:, i], th[:, j])
    s = axial_mean(n, weights, prob)
    flip = (n @ np.asarray(s.axis)) < 0
    if np.any(flip):
        th[flip] = np.asarray(kind.flip_axis(th[flip]), dtype=float)
    return th, s


def axis_rows(kind, theta_folded, weights, summary: AxisSummary, i_map: int, prob: float = 0.94):
    """The rows a type with a direction adds to its summary (:data:`AXIS_ROW_UNITS`), each a
    :class:`ParamSummary`: ``axis_x``, ``axis_y``, ``axis_z`` (the mean axis's components as
    the mean; SD and interval of the folded particles' components), ``tilt_deg`` (the mean
    axis's angle from vertical; SD and interval of the folded particles' tilts) and
    ``spread_deg`` (the RMS angle to the mean axis as the mean, 0 as the SD, the interval
    [0, the cone holding ``prob``]; the MAP particle's angle as the mode)."""
    i, j = kind.axis_params
    th = np.asarray(theta_folded, dtype=float)
    n = axes_from_chart(th[:, i], th[:, j])
    m = np.asarray(summary.axis)
    rows = {}
    for k, name in enumerate(("axis_x", "axis_y", "axis_z")):
        ps = summarise(n[:, k], weights, None, mode=n[i_map, k], prob=prob)
        rows[name] = ps._replace(mean=float(m[k]))
    tilts = np.degrees(th[:, i])
    ps = summarise(tilts, weights, None, mode=tilts[i_map], prob=prob)
    rows["tilt_deg"] = ps._replace(mean=summary.tilt_deg)
    psi_map = math.degrees(
        math.atan2(float(np.linalg.norm(np.cross(n[i_map], m))), abs(float(n[i_map] @ m)))
    )
    rows["spread_deg"] = ParamSummary(
        psi_map, summary.spread_deg, 0.0, 0.0, summary.within_deg, None
    )
    return rows


def centred(values: np.ndarray, period: float | None) -> np.ndarray:
    """Angles unwrapped around their circular mean (for r_hat / ESS); others unchanged."""
    if period is None:
        return values
    z = np.exp(2j * np.pi * values / period)
    c = np.angle(z.mean()) * period / (2 * np.pi)
    return c + (values - c + period / 2) % period - period / 2


__all__ = [
    "AXIS_ROW_UNITS",
    "AxisSummary",
    "ParamSummary",
    "angles_from_unit",
    "axial_mean",
    "axis_rows",
    "axis_sign",
    "line_angle_deg",
    "fold_axes",
    "centred",
    "circular_mean",
    "param_periods",
    "summarise",
    "weighted_mode",
    "wrap",
]
