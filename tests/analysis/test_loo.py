"""LOO beside the evidence (issue #14 item 5): mechppl.analysis.loo.

Default suite: the static chapter-4 situations (closed forms, exact posterior draws; no
JAX compile): the closed-form evidence against static.py's, PSIS-LOO against the exact
leave-one-out, and the two disagreements (projection near the origin: evidence log 4 for
the scaled model, LOO a tie; Occam 0.08 m off the line: evidence prismatic, LOO free).
Slow: the tangent revolute with sample_posterior (NUTS) beside the exact grid LOO.
"""

import math

import numpy as np
import pytest

from mechppl.analysis.loo import (
    grid_loo,
    loo_beside_evidence,
    markdown,
    static_iid_fit,
    static_log_evidence,
)
from mechppl.analysis.occam import occam_models
from mechppl.analysis.projection import projection_models
from mechppl.analysis.static import log_marginal_likelihood, observation_model

SIGMA = 0.1
NOISE = np.random.default_rng(0).standard_normal((5, 2))  # the example script's noise


def _table(models, truth):
    o = np.asarray(truth) + SIGMA * NOISE
    fits = {m.name: static_iid_fit(m, o, SIGMA, seed=0) for m in models()}
    df = loo_beside_evidence(
        {n: f.idata for n, f in fits.items()},
        {n: f.log_evidence for n, f in fits.items()},
        exact_loo={n: f.exact_loo for n, f in fits.items()},
    )
    return df, fits


@pytest.mark.parametrize("o", [(0.1, 0.1), (0.1, 1.5), (0.75, 0.75)])
def test_static_evidence_is_the_closed_form_of_static_py(o):
    ob = observation_model("gaussian", cov=SIGMA**2)
    for m in occam_models() + projection_models():
        ref = log_marginal_likelihood(m, ob, o, method="closed")
        assert static_log_evidence(m, [o], SIGMA) == pytest.approx(ref, abs=1e-9)


def test_static_evidence_of_two_observations_by_quadrature():
    """Two observations of the prismatic model: log Z by 1-D quadrature over θ on a fine grid."""
    free, pri = occam_models()
    o = np.array([[0.1, 0.02], [0.2, -0.05]])
    th = np.linspace(-1, 1, 200_001)
    ll = -0.5 * ((o[:, :1] - th) ** 2).sum(0) / SIGMA**2 - 2 * math.log(2 * math.pi * SIGMA**2)
    ll = ll - 0.5 * (o[:, 1] ** 2).sum() / SIGMA**2
    ref = math.log(np.trapezoid(np.exp(ll), th) / 2)
    assert static_log_evidence(pri, o, SIGMA) == pytest.approx(ref, abs=1e-6)


def test_psis_loo_matches_the_exact_leave_one_out():
    df, fits = _table(occam_models, (0.1, 0.0))
    for n in df.index:
        assert df.loc[n, "elpd_loo"] == pytest.approx(df.loc[n, "exact_loo"], abs=0.1)
        assert df.loc[n, "pareto_k_max"] < 0.7
    # the Occam factor of free's extra dimension: log(2 / (σ √(2π/T))) = 2.88 nats
    occ = math.log(2 / (SIGMA * math.sqrt(2 * math.pi / 5)))
    assert df.loc["free", "d_log_evidence"] == pytest.approx(occ, abs=0.05)
    assert 0 < df.loc["free", "d_loo"] < 1.5  # LOO: the same winner, by far less
    assert df.attrs["same_winner"]
    assert "| prismatic |" in markdown(df)


def test_projection_near_evidence_prefers_the_scaled_model_loo_ties():
    df, _ = _table(projection_models, (0.1, 0.1))
    assert df.index[0] == "scaled_free"
    assert df.loc["free", "d_log_evidence"] == pytest.approx(math.log(4), abs=0.01)
    assert abs(df.loc["free", "exact_loo"] - df.loc["scaled_free", "exact_loo"]) < 0.01
    far, _ = _table(projection_models, (0.75, 0.75))
    assert far.index[0] == "free" and far.attrs["same_winner"]
    assert far.loc["scaled_free", "d_loo"] > 20


def test_occam_off_the_line_evidence_and_loo_disagree():
    df, _ = _table(occam_models, (0.1, 0.08))
    assert df.index[0] == "prismatic" and df.loc["free", "d_log_evidence"] > 1.0
    assert df.loc["free", "exact_loo"] > df.loc["prismatic", "exact_loo"]
    assert not df.attrs["same_winner"]


def test_bad_input_is_one_line():
    free, _ = occam_models()
    with pytest.raises(ValueError, match="shape"):
        static_log_evidence(free, [0.1, 0.2, 0.3], SIGMA)
    with pytest.raises(ValueError, match="sigma"):
        static_log_evidence(free, [(0.1, 0.2)], 0.0)
    with pytest.raises(ValueError, match="same models"):
        loo_beside_evidence({"free": None}, {"free": 0.0})


# ------------------------------------------------------------------ slow: the tangent door
@pytest.mark.slow
def test_tangent_revolute_nuts_loo_beside_the_grid():
    """The tangent door with NUTS fits (examples/loo_vs_evidence.py, measured 2026-12-17):
    the parameter-free types' LOO is their evidence exactly; PSIS-LOO of the NUTS fits is
    within 0.3 nats of the exact grid LOO wherever Pareto k̂ < 0.7 (it is flagged where it is
    not); both criteria pick the same winner near (free) and far (revolute), and LOO widens
    the revolute's far margin (the Occam factor it does not charge)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))
    from loo_vs_evidence import tangent_rows

    (_, near), (_, far) = tangent_rows()
    for df in (near, far):
        for n in ("free", "fixed"):  # equal up to float32 rounding of sums of ~500 nats
            ev = df.loc[n, "log_evidence"]
            assert df.loc[n, "elpd_loo"] == pytest.approx(ev, rel=1e-6, abs=1e-6)
            assert df.loc[n, "exact_loo"] == pytest.approx(ev, rel=1e-6, abs=1e-6)
        for n in ("revolute", "prismatic"):
            if abs(df.loc[n, "elpd_loo"] - df.loc[n, "exact_loo"]) > 0.3:
                assert df.loc[n, "pareto_k_max"] > 0.7, df
        assert df.attrs["same_winner"]
    assert near.index[0] == "free" and far.index[0] == "revolute"
    d_ev = far.loc["revolute", "log_evidence"] - far.loc["free", "log_evidence"]
    d_loo = far.loc["revolute", "exact_loo"] - far.loc["free", "exact_loo"]
    assert d_loo > d_ev + 1.0


def test_grid_loo_of_the_fixed_body_is_its_per_step_likelihood():
    """No parameters: log p(o_t | o_−t) = log p(o_t), and they sum to log Z."""
    from mechppl.models import Noise

    tg = np.array([(0.05, 0.0), (0.0, 0.05)])
    ob = np.array([(0.001, 0.002), (-0.003, 0.0)])
    nz = Noise(0.02, 0.01)
    log_z, loo = grid_loo("fixed", tg, ob, nz)
    ref = -0.5 * (ob**2).sum(1) / 0.01**2 - math.log(2 * math.pi * 0.01**2)
    np.testing.assert_allclose(loo, ref, atol=1e-9)
    assert log_z == pytest.approx(loo.sum(), abs=1e-9)
