"""The row no type explains (mechppl.analysis.outliers; docs/logs.md "One bad row"):
found by its residuals in every checked type, reported by row number with the posterior
with and without it."""

import warnings

import numpy as np
import pytest
from scipy import stats

from mechppl.analysis.model_quality import ModelCheck
from mechppl.analysis.outliers import outlier_rows


def _check(res):
    res = np.asarray(res, float)
    z = np.zeros_like(res)
    return ModelCheck(res, z, float((res**2).sum()), res.size, 1.0, 1.0, 0.0, z[:, 0], False)


def test_a_row_beyond_every_types_predictive_is_the_outlier():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(24, 2)), rng.normal(size=(24, 2))
    a[1], b[1] = [14.0, 0.0], [0.0, 9.0]  # row 2: 14 and 9 sigma
    rows, p = outlier_rows({"free": _check(a), "revolute": _check(b)}, alpha=0.01)
    assert rows == [1]
    assert p[0] == pytest.approx(stats.chi2.sf(81.0, 2))  # the more lenient type's tail
    b[1] = [0.5, 0.5]  # one type explains it: not an outlier
    assert outlier_rows({"free": _check(a), "revolute": _check(b)})[0] == []
    assert outlier_rows({}) == ([], [])


@pytest.mark.slow
def test_a_1_4_m_jump_in_row_2_of_a_door_log_is_reported_with_its_effect():
    """A simulated Table 3.3 door (thesis-ch5 world noise), eval24 targets, row 2's
    observation moved 1.4 m: the exact quadrature filter then gives free = 1.0000; the
    report names row 2 of 24 and the posterior without it (revolute). ~35 s on 2 cores."""
    import jax

    from mechppl.app.identify import identify, make_filter
    from mechppl.domain import EVAL24
    from mechppl.logs import RobotLog, check_log
    from mechppl.models import World, get_instance, get_noise

    w = World(get_instance("table-3.3/revolute-1"), noise=get_noise("thesis-ch5").world)
    ob = np.asarray(w.run(jax.random.PRNGKey(3), EVAL24).handles[1:], float)
    ob[1] += [1.4, 0.0]
    f = make_filter("quadrature", types=("free", "revolute", "prismatic"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = identify(check_log(RobotLog(np.asarray(EVAL24), ob, None, "door.csv")), f)
    assert r.posterior[r.types.index("free")] > 0.999  # what the row does
    assert r.outliers is not None and r.outliers.rows == (2,)
    assert r.outliers.posterior_without[r.types.index("revolute")] > 0.99
    assert "row 2 of 24" in r.verdict and "without: revolute 1.0000" in r.verdict


@pytest.mark.slow
def test_the_particle_bank_reports_the_row_and_the_posterior_without_it():
    """The same door log (row 2 moved 1.4 m) through the particle bank (free, revolute,
    prismatic; 500 particles, 2 replicates): the bank flags the row as unexplained, the
    outlier report names row 2 of 24, and the posterior without it favours the true
    revolute type, within 0.1 of the exact quadrature filter run on the log with row 2
    deleted (an independent filter: skipping a row's update is deleting the row)."""
    import jax

    from mechppl.app.identify import _first, identify, make_filter, run_log
    from mechppl.domain import EVAL24
    from mechppl.logs import RobotLog, check_log
    from mechppl.models import World, get_instance, get_noise

    w = World(get_instance("table-3.3/revolute-1"), noise=get_noise("thesis-ch5").world)
    tg = np.asarray(EVAL24)
    ob = np.asarray(w.run(jax.random.PRNGKey(3), tg).handles[1:], float)
    ob[1] += [1.4, 0.0]
    types = ("free", "revolute", "prismatic")
    bank = make_filter("particle", types=types, n_particles=500)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = identify(check_log(RobotLog(tg, ob, None, "door.csv")), bank, replicates=2)
    assert r.filter == "particle" and r.types == types
    assert r.outliers is not None and r.outliers.rows == (2,)
    assert r.outliers.p_values[0] < 0.01 / 24
    rev = types.index("revolute")
    assert r.posterior[rev] < 0.01  # with the row, the true type loses
    assert r.outliers.posterior_without[rev] > 0.9  # without it, it leads
    assert "row 2 of 24" in r.verdict
    # the reference: the exact quadrature filter on the 23 other rows
    quad = make_filter("quadrature", types=types)
    keep = [i for i in range(24) if i != 1]
    run = run_log(quad, jax.random.PRNGKey(0), tg[keep], ob[keep], 1)
    ref = np.asarray(quad.posterior(_first(run.states)), float)
    assert ref[rev] > 0.99
    np.testing.assert_allclose(r.outliers.posterior_without, ref, atol=0.1)
