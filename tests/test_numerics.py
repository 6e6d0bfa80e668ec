"""The one tolerance for "a distribution" (``mechppl.numerics``) and its use by the
calibration checks: float32 sums of normalised probabilities are within a few ulps of 1,
not 1e-9 (docs/studies.md's example type posterior reached 1 + 1.19e-7)."""

import numpy as np
import pytest

from mechppl.analysis.calibration import log_score, reliability
from mechppl.numerics import DISTRIBUTION_ULPS, distribution_tolerance

EPS32 = float(np.finfo(np.float32).eps)


def _float32_type_posteriors(rng, n_rows, n_pairs):
    """Pair posteriors normalised in float32, summed in float32 over the pairs of one type
    (the other type gets the rest): what a grid filter's type posterior is."""
    w = rng.random((n_rows, n_pairs + 1)).astype(np.float32) ** 8
    w[:, :n_pairs] *= np.float32(1e3)  # most mass on the first type's pairs
    p = w / w.sum(1, keepdims=True, dtype=np.float32)
    first = p[:, :n_pairs].sum(1, dtype=np.float32)
    return np.stack([first, p[:, n_pairs]], axis=1)


def test_the_tolerance_is_a_few_float32_ulps_per_term():
    assert distribution_tolerance(3) == pytest.approx(DISTRIBUTION_ULPS * 3 * EPS32)
    assert distribution_tolerance(1) == pytest.approx(4 * 1.1920929e-7)
    # float64 values computed in float32 keep float32's slack
    assert distribution_tolerance(3, np.float64) == distribution_tolerance(3, np.float32)
    assert distribution_tolerance(0) == distribution_tolerance(1)


@pytest.mark.parametrize("n_pairs", [3, 16, 200])
def test_float32_type_posteriors_overshoot_1_by_ulps_and_stay_within_the_tolerance(n_pairs):
    """The overshoot the old 1e-9 slack refused is real (measured here, fixed seed) and
    bounded by the shared tolerance."""
    rng = np.random.default_rng(20261220)
    tp = _float32_type_posteriors(rng, 20_000, n_pairs)
    over = tp.astype(float).max() - 1.0
    assert over > 1e-9  # float32 rounding puts some entries above 1 (>= 1 ulp)
    assert over <= distribution_tolerance(n_pairs + 1)
    truth = np.zeros(tp.shape[0], dtype=int)
    # the calibration functions accept them (ValueError with the old 1 + 1e-9 check)
    r = reliability(tp, truth, n_terms=n_pairs + 1)
    assert r.count.sum() == tp.size
    np.testing.assert_allclose(
        log_score(tp, truth, n_terms=n_pairs + 1),
        -np.mean(np.log(np.clip(tp[:, 0].astype(float), 1e-300, 1))),
    )


def test_three_revolute_pairs_summed_in_float32_pass_by_default():
    """docs/studies.md's case: a type of three pairs, the default n_terms (H columns)."""
    p = np.array([[0.33333334, 0.33333334, 0.33333343, 0.0]], np.float32)
    tp = np.array([[p[0, :3].sum(dtype=np.float32), p[0, 3]]], np.float32)
    assert float(tp[0, 0]) == pytest.approx(1.0000001192, abs=1e-10)
    assert reliability(tp, np.array([0])).ece == 0.0  # clipped to 1: a perfect forecast


@pytest.mark.parametrize("bad", [1.0 + 1e-5, -1e-5, np.nan, np.inf, 2.0])
def test_what_is_not_a_probability_is_still_refused(bad):
    p = np.array([[0.5, 0.5], [bad, 0.0]])
    with pytest.raises(ValueError, match="row 1, column 0"):
        reliability(p, np.array([0, 1]))
    with pytest.raises(ValueError, match="finite probabilities"):
        log_score(p, np.array([0, 1]))
