"""Calibration scores (mechppl.analysis.calibration; issue #10 item 3) against hand-worked
numbers and synthetic forecasters of known calibration."""

import numpy as np
import pytest

from mechppl.analysis.calibration import (
    consistency_ece,
    expected_calibration_error,
    log_score,
    reliability,
)


def test_hand_worked_ece_and_log_score():
    # two hypotheses, four runs, truth 0, 1, 0, 0: entries (0.85 T, 0.15 F),
    # (0.85 F, 0.15 T), (0.65 T, 0.35 F), (0.65 T, 0.35 F). Two bins: low = {.15 F, .15 T,
    # .35 F, .35 F} (forecast sum 1.0, 1 event), high = {.85 T, .85 F, .65 T, .65 T} (3.0, 3)
    # -> ECE 0. Ten bins, each value its own: .15: |0.3 - 1|, .35: |0.7 - 0|, .65: |1.3 - 2|,
    # .85: |1.7 - 1| -> 4 x 0.7 / 8.
    probs = np.array([[0.85, 0.15], [0.85, 0.15], [0.65, 0.35], [0.65, 0.35]])
    truth = np.array([0, 1, 0, 0])
    assert expected_calibration_error(probs, truth, n_bins=2) == pytest.approx(0.0, abs=1e-12)
    assert expected_calibration_error(probs, truth, n_bins=10) == pytest.approx(2.8 / 8)
    r = reliability(probs, truth, n_bins=10)
    assert r.count.sum() == 8 and r.count[8] == 2 and r.count[1] == 2 and r.count[0] == 0
    assert r.frequency[8] == pytest.approx(0.5) and r.forecast[6] == pytest.approx(0.65)
    assert np.isnan(r.forecast[0]) and np.isnan(r.frequency[0])
    want = -(np.log(0.85) + np.log(0.15) + 2 * np.log(0.65)) / 4
    assert log_score(probs, truth) == pytest.approx(want)
    # top label: MAP forecasts .85 (right), .85 (wrong), .65, .65 (both right)
    assert expected_calibration_error(probs, truth, n_bins=10, top_label=True) == pytest.approx(
        (abs(1.7 - 1) + abs(1.3 - 2)) / 4
    )


def test_calibrated_forecaster_within_its_consistency_band_and_overconfident_one_outside():
    """Forecasts drawn from a Dirichlet, truth drawn from the forecast: calibrated by
    construction, so its ECE lies inside the 99.9 % consistency quantile; sharpening the
    same forecasts (p^3, renormalised) makes them overconfident and the ECE leaves it."""
    rng = np.random.default_rng(1)
    probs = rng.dirichlet(np.full(5, 0.5), size=3000)
    truth = (rng.random((3000, 1)) > np.cumsum(probs, 1)).sum(1)
    null = consistency_ece(probs, n_resamples=300, seed=2)
    q = np.quantile(null, 0.999)
    assert expected_calibration_error(probs, truth) < q
    sharp = probs**3 / (probs**3).sum(1, keepdims=True)
    assert expected_calibration_error(sharp, truth) > 3 * q
    # and the log score prefers the calibrated forecaster
    assert log_score(probs, truth) < log_score(sharp, truth)


def test_bad_input():
    with pytest.raises(ValueError, match=r"shape \(N, H\)"):
        reliability(np.ones(3), np.zeros(3, int))
    with pytest.raises(ValueError, match="truth must have shape"):
        reliability(np.full((3, 2), 0.5), np.zeros(2, int))
    with pytest.raises(ValueError, match="indices"):
        reliability(np.full((3, 2), 0.5), np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="probabilities"):
        reliability(np.array([[np.nan, 1.0]]), np.array([0]))
    with pytest.raises(ValueError, match="n_bins"):
        reliability(np.full((3, 2), 0.5), np.zeros(3, int), n_bins=0)
