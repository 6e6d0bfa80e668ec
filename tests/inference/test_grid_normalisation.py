"""The grid posterior stays a distribution under extreme observations (issue #8 item 1).

At |log evidence| ~ 1e9 (an observation 1e4 m away) log 2 is below float32 resolution, so
the textbook ``lj − logsumexp(lj)`` gave each of two tied pairs probability 1 (sum 2; 3 at
1e6 m, 6 at 1e7 m for Table 3.2). The filter now normalises max-first
(:func:`mechppl.inference.grid.log_normalise`); these tests fail on the old form.
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp as np_lse

from mechppl.inference.base import NoHypothesisExplainsData
from mechppl.inference.grid import GridFilter, log_normalise
from mechppl.models import TABLE_3_2, TABLE_3_3
from mechppl.models.noise import Noise

KEY = jax.random.PRNGKey(0)
TOL = 2e-6  # float32: a sum of ≤ 10 terms each within a few ulp of its value


@pytest.fixture(scope="module")
def filters():
    return {
        "3.2": GridFilter(TABLE_3_2),
        "3.3": GridFilter(TABLE_3_3),
        # its six closed-form pairs: the old form already summed to 2, 4 and 6 at 1e4, 1e6
        # and 1e7 m there, without the latches' compiles
        "3.3-closed-form": GridFilter([m for m in TABLE_3_3 if m.kind.closed_form]),
    }


def _quiet_update(filt, s, target, obs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoHypothesisExplainsData)
        return filt.update(KEY, s, jnp.asarray(target, jnp.float32), jnp.asarray(obs, jnp.float32))


def _assert_distribution(filt, s):
    p = np.asarray(filt.posterior(s), dtype=np.float64)
    assert not np.any(np.isnan(p))
    assert np.all((p >= 0.0) & (p <= 1.0 + TOL)), p
    assert p.sum() == pytest.approx(1.0, abs=TOL), p
    tp = np.asarray(filt.type_posterior(s), dtype=np.float64)
    assert not np.any(np.isnan(tp)) and tp.sum() == pytest.approx(1.0, abs=TOL), tp
    lp = np.asarray(filt.log_posterior(s), dtype=np.float64)
    assert np_lse(lp) == pytest.approx(0.0, abs=TOL)
    # each pair's cell belief is normalised too (the same fix inside _update)
    for g, lb in zip(filt.groups, s.log_belief, strict=True):
        lb = np.asarray(lb, dtype=np.float64)
        assert not np.any(np.isnan(lb))
        sums = np.exp(np_lse(np.where(g.mask, lb, -np.inf), axis=-1))
        np.testing.assert_allclose(sums, 1.0, atol=TOL)
    # the read-outs built on log_posterior: entropy in [0, log n_cells], mean handle finite
    h = float(filt.state_entropy(s))
    assert 0.0 <= h + 1e-4 and h <= np.log(filt.n_cells) + 1e-4
    eh = np.asarray(filt.expected_handle(s))
    assert np.all(np.isfinite(eh)) and np.all(np.abs(eh) <= 0.15 + 0.03 + 1e-4)


@pytest.mark.slow  # the fix itself: test_log_normalise_ties_at_large_magnitude (default)
def test_reported_case_ties_share_the_mass(filters):
    """The issue's numbers: Table 3.2, target (0.12, 0), observation (1e4, 0). Free and
    Latch 2 have bit-identical float32 evidence there, so each gets exactly 1/2 (old: 1
    each, sum 2); at 1e7 m all six tie at -5e15 and the posterior is uniform (old: sum 6)."""
    f = filters["3.2"]
    s = _quiet_update(f, f.init(KEY), (0.12, 0.0), (1e4, 0.0))
    le = np.asarray(s.log_evidence)
    assert le[0] == le[5]  # the float32 tie behind the bug
    p = np.asarray(f.posterior(s))
    np.testing.assert_allclose(p, [0.5, 0, 0, 0, 0, 0.5], atol=1e-6)
    _assert_distribution(f, s)
    s7 = _quiet_update(f, f.init(KEY), (0.12, 0.0), (1e7, 0.0))
    np.testing.assert_allclose(np.asarray(f.posterior(s7)), np.full(6, 1 / 6), atol=1e-6)
    f3 = filters["3.3"]
    s3 = _quiet_update(f3, f3.init(KEY), (0.12, 0.0), (1e4, 0.0))
    _assert_distribution(f3, s3)  # old: sum 4


def test_log_normalise_ties_at_large_magnitude():
    x = jnp.array([-5e9, -5e9, -5e9 - 1024.0, -jnp.inf], dtype=jnp.float32)
    lp, lz = log_normalise(x)
    np.testing.assert_allclose(np.exp(np.asarray(lp)), [0.5, 0.5, 0.0, 0.0], atol=1e-7)
    assert float(lz) == pytest.approx(-5e9, rel=1e-7)
    # the textbook form this replaces fails on the same input (the bug, for the record)
    old = np.exp(np.asarray(x - jax.scipy.special.logsumexp(x)))
    assert old.sum() == pytest.approx(2.0)
    # ordinary magnitudes: the same value as x - logsumexp(x) to float precision
    y = jnp.array([[0.3, -2.0, 1.7], [-40.0, -41.0, -39.5]], dtype=jnp.float32)
    lp2, lz2 = log_normalise(y, axis=-1)
    ref = np.asarray(y, np.float64) - np_lse(np.asarray(y, np.float64), axis=-1, keepdims=True)
    np.testing.assert_allclose(np.asarray(lp2), ref, atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(lz2), np_lse(np.asarray(y, np.float64), axis=-1), atol=1e-5
    )


@pytest.mark.parametrize(
    "closed_form",
    # by default Table 3.2's closed-form pairs (one normalisation code for every group; the
    # latches' steps are most of the compile), the whole table as the slow variant
    [
        pytest.param(True, id="closed-form"),
        pytest.param(False, id="table-3.2", marks=pytest.mark.slow),
    ],
)
def test_tiny_sigma_trans_transition_rows_stay_normalised(closed_form):
    """The per-source transition normalisation uses the same max-first form: with σ_trans at
    the floor (1e-4 m, |log w| ~ 1e4) each pair's predicted mass still sums to one."""
    pairs = [m for m in TABLE_3_2 if m.kind.closed_form or not closed_form]
    with pytest.warns(UserWarning, match="sigma_trans"):
        f = GridFilter(pairs, noise=Noise(1e-4, 0.1))
    s = f.init(KEY)
    for tg in ((0.015, 0.0), (0.12, -0.12), (0.045, 0.105)):
        for lp in f.predict(s, jnp.array(tg)):
            np.testing.assert_allclose(
                np.exp(np_lse(np.asarray(lp, np.float64), axis=-1)), 1.0, atol=TOL
            )


def _coordinate():
    """A wide range of magnitudes, both signs: 0, 1e-8 m ... 1e7 m."""
    mag = st.floats(min_value=-8.0, max_value=7.0).map(lambda e: 10.0**e)
    sign = st.sampled_from([-1.0, 1.0])
    return st.one_of(st.just(0.0), st.builds(lambda m, s: m * s, mag, sign))


_target = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
_obs = st.tuples(_coordinate(), _coordinate())


@pytest.mark.parametrize("table", ["3.3-closed-form", pytest.param("3.3", marks=pytest.mark.slow)])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.lists(st.tuples(_target, _obs), min_size=1, max_size=3))
def test_posterior_is_a_distribution_under_any_observation(filters, table, steps):
    # Table 3.3 (by default its closed-form pairs, the whole table slow): it holds every type
    # of Table 3.2 (and more ties: the old form summed to 4 there, 2 on Table 3.2), and each
    # filter is a compile of its own; the Table 3.2 case of the report is
    # test_reported_case_ties_share_the_mass (slow)
    f = filters[table]
    s = f.init(KEY)
    for target, obs in steps:
        s = _quiet_update(f, s, target, obs)
        _assert_distribution(f, s)
