"""Chapter 4 static examples against the thesis's printed numbers (SPEC §8; thesis §4.2.2-3)."""

import math

import jax
import numpy as np
import pytest

from mechppl.analysis import (
    Disc,
    Gaussian,
    StaticModel,
    circle_rectangle_area,
    log_marginal_likelihood,
    monte_carlo_evidence,
    occam_example,
    occam_models,
    occam_ratios,
    projection_example,
    projection_models,
    projection_ratios,
)
from mechppl.analysis.static import chord_length

# (obs, evidence term free, evidence term prismatic, P(free | o)) as printed in §4.2.2
THESIS = [((0.1, 0.1), 0.058, 0.068, 0.46), ((0.1, 1.5), 0.026, 0.022, 0.54)]


@pytest.mark.parametrize("obs,ef,ep,pf", THESIS)
@pytest.mark.parametrize("method", ["closed", "quad"])
def test_occam_gaussian_thesis_numbers(obs, ef, ep, pf, method):
    """SPEC §8: evidence terms P(M)p(o|M) and P(free|o) to the printed precision."""
    c = occam_example(obs, method=method)
    assert round(c.evidence["free"], 3) == ef
    assert round(c.evidence["prismatic"], 3) == ep
    assert round(c.posterior["free"], 2) == pf
    assert round(c.posterior["prismatic"], 2) == round(1 - pf, 2)
    # evidence = P(M) p(o|M) with P(M) = 1/2
    assert c.evidence["free"] == pytest.approx(0.5 * c.marginal_likelihood["free"], rel=1e-12)


def test_occam_gaussian_closed_form_value():
    """Independent closed form: free ½·¼·(Φ(0.9)−Φ(−1.1))², prismatic ½·½·(Φ(0.9)−Φ(−1.1))φ(0.1)."""
    from scipy.stats import norm

    m = norm.cdf(0.9) - norm.cdf(-1.1)
    c = occam_example((0.1, 0.1))
    assert c.evidence["free"] == pytest.approx(m * m / 8, rel=1e-10)
    assert c.evidence["prismatic"] == pytest.approx(m * norm.pdf(0.1) / 4, rel=1e-10)


@pytest.fixture(scope="module")
def mc():
    out = {}
    for i, (obs, *_rest) in enumerate(THESIS):
        for j, m in enumerate(occam_models()):
            out[obs, m.name] = monte_carlo_evidence(
                m, Gaussian(cov=np.eye(2)), obs, jax.random.key(10 * i + j), num_samples=400_000
            )
    return out


@pytest.mark.slow  # a third route to numbers the closed form and quadrature check by default
@pytest.mark.parametrize("obs,ef,ep,pf", THESIS)
def test_occam_gaussian_monte_carlo_numpyro(mc, obs, ef, ep, pf):
    """SPEC §8: the same numbers by Monte Carlo through the NumPyro programs (4 s.e.)."""
    q = occam_example(obs)
    for name, printed in (("free", ef), ("prismatic", ep)):
        e = mc[obs, name]
        assert abs(e.mean - q.marginal_likelihood[name]) < 4 * e.se
        assert e.se < 2e-4
        assert round(0.5 * e.mean, 3) == printed
    pf_mc = mc[obs, "free"].mean / (mc[obs, "free"].mean + mc[obs, "prismatic"].mean)
    assert round(pf_mc, 2) == pf


def test_general_covariance_closed_vs_quad():
    cov = [[0.5, 0.2], [0.2, 0.8]]
    for obs in [(0.1, 0.1), (0.7, -1.2)]:
        a = occam_example(obs, cov=cov, method="closed")
        b = occam_example(obs, cov=cov, method="quad")
        for k in a.evidence:
            assert a.log_evidence[k] == pytest.approx(b.log_evidence[k], abs=1e-7)


def test_circle_rectangle_area_closed_forms():
    sq = ((-1.0, -1.0), (1.0, 1.0))
    assert circle_rectangle_area((0, 0), 0.5, *sq) == pytest.approx(math.pi * 0.25, abs=1e-14)
    assert circle_rectangle_area((1, 1), 0.5, *sq) == pytest.approx(math.pi * 0.25 / 4, abs=1e-14)
    assert circle_rectangle_area((1, 0), 0.5, *sq) == pytest.approx(math.pi * 0.25 / 2, abs=1e-14)
    assert circle_rectangle_area((0, 0), 2.0, *sq) == pytest.approx(4.0, abs=1e-14)
    assert circle_rectangle_area((3, 3), 0.5, *sq) == 0.0
    # disc centred on the edge at distance d: segment area r² acos(d/r) − d√(r²−d²) outside
    r, d = 0.5, 0.3
    seg = r * r * math.acos(d / r) - d * math.sqrt(r * r - d * d)
    assert circle_rectangle_area((1 - d, 0), r, *sq) == pytest.approx(
        math.pi * r * r - seg, abs=1e-13
    )
    # Monte Carlo cross-check on an awkward case
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (2_000_000, 2))
    c, rr = np.array([0.8, -0.6]), 0.7
    mc = 4 * np.mean(np.linalg.norm(p - c, axis=1) < rr)
    assert circle_rectangle_area(c, rr, *sq) == pytest.approx(mc, abs=4 * 4 * 0.5 / 1414)


def test_chord_length_closed_form():
    assert chord_length((0.1, 0.1), 0.5, (1, 0), (0, 0), -1, 1)[0] == pytest.approx(
        2 * math.sqrt(0.25 - 0.01)
    )
    assert chord_length((0.9, 0.0), 0.5, (1, 0), (0, 0), -1, 1)[0] == pytest.approx(0.6)
    assert chord_length((0.0, 0.6), 0.5, (1, 0), (0, 0), -1, 1)[0] == 0.0


@pytest.mark.parametrize("obs,winner", [((0.1, 0.1), "prismatic"), ((0.5, 0.485), "free")])
def test_occam_disc_figs_4_3_4_4(obs, winner):
    """Figs. 4-3/4-4: the disc model reduces to area/length ratios; the sign as drawn."""
    rho = 0.5
    for method in ("closed", "quad"):
        c = occam_example(obs, "disc", rho=rho, method=method)
        r = occam_ratios(obs, rho)
        # p(o|M) = fraction of the configuration prior inside the pull-back / (πρ²)
        for k in ("free", "prismatic"):
            assert c.marginal_likelihood[k] == pytest.approx(r[k] / (math.pi * rho**2), rel=1e-9)
        assert max(c.posterior, key=c.posterior.get) == winner
    # the fractions themselves: Fig. 4-3 disc wholly inside the square, chord 2√(ρ²−y²)
    r = occam_ratios(obs, rho)
    assert r["free"] == pytest.approx(math.pi * rho**2 / 4)
    assert r["prismatic"] == pytest.approx(math.sqrt(rho**2 - obs[1] ** 2))


@pytest.mark.parametrize("obs,winner", [((0.1, 0.1), "scaled_free"), ((0.75, 0.75), "free")])
def test_projection_disc_figs_4_5_4_6(obs, winner):
    rho = 0.5
    r = projection_ratios(obs, rho)
    for method in ("closed", "quad"):
        c = projection_example(obs, rho=rho, method=method)
        for k in ("free", "scaled_free"):
            assert c.marginal_likelihood[k] == pytest.approx(r[k] / (math.pi * rho**2), rel=1e-9)
        assert max(c.posterior, key=c.posterior.get) == winner
    assert set(c.evidence) == {"free", "scaled_free"}


def test_projection_monte_carlo():
    m_free, m_scaled = projection_models()
    # 5e4 draws: relative se 1.2 % (free) and 3 % (scaled) of evidences a factor 6 apart;
    # the bound is 4 of the estimate's own se, so it holds its meaning at any size
    for m in (m_free, m_scaled):
        e = monte_carlo_evidence(m, Disc(0.5), (0.75, 0.75), jax.random.key(3), num_samples=50_000)
        q = math.exp(log_marginal_likelihood(m, Disc(0.5), (0.75, 0.75)))
        assert abs(e.mean - q) < 4 * e.se


def test_projection_gaussian_closed_vs_quad():
    a = projection_example((0.3, -0.2), "gaussian", cov=0.25, method="closed")
    b = projection_example((0.3, -0.2), "gaussian", cov=0.25, method="quad")
    assert a.posterior["free"] == pytest.approx(b.posterior["free"], abs=1e-9)


def test_underflow_reported_in_log_space():
    c = occam_example((0.1, 60.0))
    assert c.evidence["free"] == 0.0 and set(c.underflow) == {"free", "prismatic"}
    # log evidences finite and exact: prismatic ≈ free − log-ratio of the Gaussian tails
    assert np.isfinite(c.log_evidence["free"]) and np.isfinite(c.log_evidence["prismatic"])
    q = occam_example((0.1, 60.0), method="quad")
    assert q.log_evidence["prismatic"] == pytest.approx(c.log_evidence["prismatic"], rel=1e-9)
    assert c.posterior["free"] == pytest.approx(1.0)
    assert "underflows" in str(c)


def test_bad_input():
    with pytest.raises(ValueError, match="rho"):
        occam_example((0.1, 0.1), "disc", rho=0.0)
    with pytest.raises(ValueError, match="rho"):
        occam_example((0.1, 0.1), "disc", rho=-1)
    with pytest.raises(ValueError, match="positive definite"):
        occam_example((0.1, 0.1), cov=[[1, 2], [2, 1]])
    with pytest.raises(ValueError, match="positive definite"):
        occam_example((0.1, 0.1), cov=0.0)
    with pytest.raises(ValueError, match="shape"):
        occam_example((0.1, 0.1, 0.3))
    with pytest.raises(ValueError, match="NaN"):
        occam_example((np.nan, 0.1))
    with pytest.raises(ValueError, match="no mass"):
        StaticModel("m", (0.0,), (0.0,), matrix=((1.0,), (0.0,)))
    with pytest.raises(ValueError, match="no mass"):
        StaticModel("m", (-1.0,), (1.0,), matrix=((1.0,), (0.0,)), weight=lambda t: 0 * t[:, 0])
    with pytest.raises(ValueError, match="unknown observation"):
        occam_example((0.1, 0.1), "cauchy")
    with pytest.raises(ValueError, match="zero likelihood under every model"):
        occam_example((5.0, 5.0), "disc", rho=0.5)


def test_weighted_prior_quadrature():
    """A non-uniform prior weight is normalised numerically: w(x) = 1 + x on [−1, 1]."""
    m = StaticModel(
        "tilted", (-1.0,), (1.0,), matrix=((1.0,), (0.0,)), weight=lambda t: 1 + t[:, 0]
    )
    from scipy import integrate
    from scipy.stats import norm

    ref = integrate.quad(lambda x: (1 + x) / 2 * norm.pdf(0.3 - x) * norm.pdf(0.2), -1, 1)[0]
    assert math.exp(
        log_marginal_likelihood(m, Gaussian(cov=np.eye(2)), (0.3, 0.2))
    ) == pytest.approx(ref, rel=1e-8)
