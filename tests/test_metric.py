"""The actuation metric of thesis §5.4.1 (Fig. 5-3) and the confusion matrix."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mechppl.domain import EVAL24  # noqa: E402
from mechppl.metric import (  # noqa: E402
    actuation,
    actuation_error,
    confusion_matrix,
    plot_actuation,
    summarize_actuation,
)
from mechppl.models import FIXED, FREE, PRISMATIC, Mechanism, get_instance  # noqa: E402


def test_identical_mechanisms_score_zero():
    for name in ["table-3.3/revolute-1", "table-3.3/latch-1-2", "table-3.3/prismatic-2"]:
        m = get_instance(name)
        assert actuation_error(m, m) == 0.0


def test_free_vs_fixed_is_mean_target_distance():
    # free reaches every EVAL24 target exactly (all within the 0.5 m reach of the
    # controller); fixed stays at the origin: the error is the mean |target| (thesis §5.4.1)
    free, fixed = Mechanism(FREE, ()), Mechanism(FIXED, ())
    ref = np.mean(np.linalg.norm(EVAL24, axis=1))
    assert actuation_error(free, fixed) == pytest.approx(ref, abs=1e-6)
    assert ref == pytest.approx((4 * 0.12 + 4 * 0.12 * np.sqrt(2)) * 2.5 / 24, rel=1e-12)


def test_prismatic_axis_offset_closed_form():
    # two prismatic joints at angles φ1, φ2 through the origin: each target t lands at
    # (t·u_k) u_k; the distance is computed here by NumPy
    a = Mechanism(PRISMATIC, (0.3,))
    b = Mechanism(PRISMATIC, (1.1,))
    u1 = np.array([np.cos(0.3), np.sin(0.3)])
    u2 = np.array([np.cos(1.1), np.sin(1.1)])
    ref = np.mean(np.linalg.norm((EVAL24 @ u1)[:, None] * u1 - (EVAL24 @ u2)[:, None] * u2, axis=1))
    act = actuation(a, b)
    assert act.error == pytest.approx(ref, abs=1e-6)
    assert act.estimate.shape == act.truth.shape == (24, 2)


def test_estimate_is_reset_to_the_origin():
    # the metric starts the estimate at kind.start(θ) (handle at the origin), whatever
    # configuration the filter ended in: the first target (0.12, 0) from the origin
    m = get_instance("table-3.3/revolute-1")
    act = actuation(m, Mechanism(FREE, ()), targets=[[0.12, 0.0]])
    h = np.asarray(m.handle(m.step(m.start(), np.array([0.12, 0.0]))))
    np.testing.assert_allclose(act.estimate[0], h, atol=1e-7)
    np.testing.assert_allclose(act.truth[0], [0.12, 0.0], atol=1e-7)


def test_confusion_matrix_and_summary():
    t = ["free", "free", "latch-1", "revolute", "revolute"]
    e = ["free", "latch-1", "latch-1", "prismatic", "revolute"]
    m, labels = confusion_matrix(t, e, labels=["free", "revolute", "prismatic", "latch-1"])
    np.testing.assert_array_equal(m, [[1, 0, 0, 1], [0, 1, 1, 0], [0, 0, 0, 0], [0, 0, 0, 1]])
    s = summarize_actuation(t, e, [0.0, 0.1, 0.05, 0.02, 0.04])
    i = s.labels.index("revolute")
    assert s.n_runs[i] == 2 and s.n_correct[i] == 1
    assert s.mean_correct[i] == pytest.approx(0.04) and s.mean_all[i] == pytest.approx(0.03)
    assert "revolute" in s.table()
    with pytest.raises(ValueError, match="must match"):
        confusion_matrix(t, e[:-1])
    with pytest.raises(ValueError, match="not among labels"):
        confusion_matrix(t, e, labels=["free"])


def test_bad_input_and_figure(tmp_path):
    m = get_instance("table-3.3/revolute-1")
    with pytest.raises(ValueError, match="must be a mechppl Mechanism"):
        actuation_error("revolute", m)
    with pytest.raises(ValueError, match="NaN"):
        actuation_error(m, m, targets=[[np.nan, 0.0]])
    path = tmp_path / "act.png"
    plot_actuation(get_instance("table-3.3/prismatic-1"), m, path=path)
    assert path.stat().st_size > 1000
