"""Calibration of posterior probabilities over hypotheses (docs/grid.md, "Calibration in every
study").

A filter is *calibrated* when, of all the times it puts probability p on a hypothesis, that
hypothesis is the true one a fraction p of the time. The filter's Bayes posterior is
calibrated by construction when the world is drawn from the filter's own model and prior
(thesis ch. 3's studies draw the true pair uniformly, the filter's prior); a mismatch —
e.g. a filter σ_obs of 0.10 m against a world whose observation noise is 0.01 m (thesis
§3.2.5) — shows up here, not in the log evidence.

Every function takes probabilities ``probs`` (N, H) (rows: runs, or runs × steps) and the
true hypothesis ``truth`` (N,) int, and scores every (row, hypothesis) entry: the
*all-hypotheses* reliability of probabilistic forecasting (each P(h) is a forecast of the
event "h is true"). The top-label variant (the MAP's probability only) is
``top_label=True``.

* :func:`reliability` — binned mean forecast vs observed frequency, the counts, and the
  expected calibration error ECE = Σ_b (n_b / n) |mean forecast_b − frequency_b|;
* :func:`log_score` — mean −log P(true) [nats] (the proper score; 0 is perfect);
* :func:`consistency_ece` — the ECE's distribution when the forecasts *are* calibrated
  (truth resampled from each row's own forecast: Bröcker & Smith 2007's consistency
  resampling), so a measured ECE has a tolerance derived from the data, not guessed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mechppl.numerics import distribution_tolerance, is_probability

#: floor of P(true) in the log score, so a zero forecast of the truth scores −log(1e-300)
_P_FLOOR = 1e-300


class Reliability(NamedTuple):
    """A reliability table.

    Attributes:
        edges: (B+1,) bin edges on [0, 1].
        forecast: (B,) mean forecast probability per bin (NaN where empty).
        frequency: (B,) observed frequency of the event per bin (NaN where empty).
        count: (B,) entries per bin.
        ece: expected calibration error (weights n_b / n).
    """

    edges: np.ndarray
    forecast: np.ndarray
    frequency: np.ndarray
    count: np.ndarray
    ece: float


def _check(probs, truth, n_terms=None) -> tuple[np.ndarray, np.ndarray]:
    raw = np.asarray(probs)
    p = np.asarray(raw, dtype=float)
    y = np.asarray(truth)
    if p.ndim != 2 or p.shape[1] < 1:
        raise ValueError(f"probs must have shape (N, H); got {p.shape}")
    if y.shape != (p.shape[0],):
        raise ValueError(f"truth must have shape ({p.shape[0]},) to match probs; got {y.shape}")
    # an entry may be a float32 sum of normalised terms (a type's pairs): n_terms of them,
    # by default H (mechppl.numerics)
    n = p.shape[1] if n_terms is None else int(n_terms)
    ok = is_probability(p, n, raw.dtype)
    if not np.all(ok):
        i, j = np.argwhere(~ok)[0]
        tol = distribution_tolerance(n, raw.dtype)
        raise ValueError(
            f"probs must be finite probabilities in [0, 1] (slack {tol:.2g}); "
            f"row {i}, column {j} is {p[i, j]!r}"
        )
    if not np.issubdtype(y.dtype, np.integer) or np.any((y < 0) | (y >= p.shape[1])):
        raise ValueError(f"truth must hold hypothesis indices in 0..{p.shape[1] - 1}")
    return np.clip(p, 0.0, 1.0), y


def _events(p, y, top_label: bool):
    if top_label:
        top = p.argmax(1)
        return p[np.arange(p.shape[0]), top], (top == y).astype(float)
    onehot = np.zeros_like(p)
    onehot[np.arange(p.shape[0]), y] = 1.0
    return p.ravel(), onehot.ravel()


def _binned(f, o, n_bins: int):
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    b = np.clip(np.digitize(f, edges[1:-1], right=False), 0, n_bins - 1)
    count = np.bincount(b, minlength=n_bins).astype(float)
    fs = np.bincount(b, weights=f, minlength=n_bins)
    os_ = np.bincount(b, weights=o, minlength=n_bins)
    return edges, b, count, fs, os_


def reliability(
    probs, truth, *, n_bins: int = 10, top_label: bool = False, n_terms: int | None = None
) -> Reliability:
    """The reliability table and ECE of forecasts ``probs`` (N, H) of truth ``truth`` (N,).

    Bins are equal-width on [0, 1] (a forecast of exactly 1 falls in the last bin).
    ``n_terms``: how many normalised float32 terms an entry sums at most (default H; a
    type posterior over P pairs: P), for the slack of
    :func:`mechppl.numerics.distribution_tolerance`.
    """
    if int(n_bins) < 1:
        raise ValueError(f"n_bins must be a positive integer; got {n_bins!r}")
    p, y = _check(probs, truth, n_terms)
    f, o = _events(p, y, top_label)
    edges, _, count, fs, os_ = _binned(f, o, int(n_bins))
    with np.errstate(invalid="ignore", divide="ignore"):
        forecast = np.where(count > 0, fs / count, np.nan)
        frequency = np.where(count > 0, os_ / count, np.nan)
    ece = float(np.abs(fs - os_).sum() / f.size)
    return Reliability(edges, forecast, frequency, count.astype(int), ece)


def expected_calibration_error(probs, truth, *, n_bins: int = 10, top_label: bool = False):
    """ECE = Σ_b (n_b / n) |mean forecast_b − frequency_b| (see :func:`reliability`)."""
    return reliability(probs, truth, n_bins=n_bins, top_label=top_label).ece


def log_score(probs, truth, *, n_terms: int | None = None) -> float:
    """Mean −log P(true hypothesis) [nats] over the rows (P floored at 1e-300;
    ``n_terms`` as :func:`reliability`'s)."""
    p, y = _check(probs, truth, n_terms)
    return float(-np.mean(np.log(np.maximum(p[np.arange(p.shape[0]), y], _P_FLOOR))))


def consistency_ece(
    probs, *, n_bins: int = 10, n_resamples: int = 1000, seed: int = 0, top_label: bool = False
) -> np.ndarray:
    """ECEs (n_resamples,) of the same forecasts with the truth drawn from each row's own
    forecast — the ECE of a *calibrated* forecaster with exactly these forecasts.

    A measured ECE above, say, the 99.9 % quantile of these rejects calibration at 0.1 %.
    The rows must be independent (e.g. one step of independent runs).
    """
    p = np.asarray(probs, dtype=float)
    _check(p, np.zeros(p.shape[0], dtype=int))
    p = np.clip(p, 0.0, None)
    p = p / p.sum(1, keepdims=True)
    rng = np.random.default_rng(int(seed))
    cdf = np.cumsum(p, 1)
    out = np.empty(int(n_resamples))
    for i in range(int(n_resamples)):
        u = rng.random((p.shape[0], 1))
        y = np.minimum((u > cdf).sum(1), p.shape[1] - 1)
        out[i] = reliability(p, y, n_bins=n_bins, top_label=top_label).ece
    return out


def reliability_figure(tables: dict, *, title: str = "reliability"):
    """Reliability diagram: observed frequency against mean forecast per bin, one line per
    entry of ``tables`` (label -> :class:`Reliability`), the diagonal for reference, the
    bin counts below on a log axis. Returns a pyplot-free ``Figure``."""
    from mechppl.plotting import new_figure, outside_legend

    fig = new_figure((7.5, 6.0))
    ax, axc = fig.subplots(2, 1, height_ratios=(3, 1), sharex=True)
    ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls="--", label="calibrated")
    for i, (label, r) in enumerate(tables.items()):
        ok = r.count > 0
        ax.plot(
            r.forecast[ok],
            r.frequency[ok],
            "o-",
            ms=4,
            color=f"C{i}",
            label=f"{label} (ECE {r.ece:.3f})",
        )
        centres = 0.5 * (r.edges[1:] + r.edges[:-1])
        width = (r.edges[1] - r.edges[0]) / (len(tables) + 1)
        axc.bar(centres + (i - len(tables) / 2) * width, r.count, width=width, color=f"C{i}")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_ylabel("observed frequency of the event")
    ax.set_title(title, fontsize=10)
    outside_legend(ax, fontsize=8)
    axc.set_yscale("log")
    axc.set_xlabel("forecast probability P(hypothesis)")
    axc.set_ylabel("entries")
    return fig


__all__ = [
    "Reliability",
    "consistency_ece",
    "expected_calibration_error",
    "log_score",
    "reliability",
    "reliability_figure",
]
