"""The numbers a user reads (pure functions, no filter run): the claim rule of the
verdict, a pooled posterior inside its own interval, and circular parameters summarised on
their own circle (SPEC §5, "Estimates"; docs/logs.md, "the verdict").

Before: ``evidence_from_replicates`` reported the pooled posterior with the quantile range
of the *per-replicate* posteriors (latch-1 0.9395 with [0.0000, 0.8500]); the verdict said
"identified" at any p (0.236 on a one-row log); the prismatic axis was averaged with period
2π (an axis along x, MAP 3.131 rad, reported with mean 1.4686: 84° off).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from mechppl.app.identify import pushes_suggested, verdict_of
from mechppl.inference.circular import param_periods, summarise
from mechppl.inference.evidence import evidence_from_replicates, pooled_posterior_interval
from mechppl.models import get_type


def _pit(lo, hi, n=8):
    """(n, 2) PIT values spread evenly over [lo, hi] (x and y interleaved)."""
    return np.linspace(lo, hi, 2 * n).reshape(n, 2)


class _Check:
    """A model check that passes (χ² central, PIT uniform)."""

    chi2, dof, p_value, pit_p_value = 16.0, 16, 0.45, 0.5
    pit = _pit(0.03, 0.97)
    residuals = np.zeros((8, 2))


NAMES = ("free", "revolute", "latch-1")


def _verdict(p, lo, hi, *, checks=None, unreliable=None):
    p, lo, hi = (np.asarray(a, float) for a in (p, lo, hi))
    order = [int(k) for k in np.argsort(-p, kind="stable")]
    checks = {NAMES[order[0]]: _Check()} if checks is None else checks
    return verdict_of(
        NAMES, p, lo, hi, order, checks, 0, "", unreliable=unreliable, level=0.9, n_steps=1
    )


@pytest.mark.parametrize(
    "p, lo, hi, claim",
    [
        ([0.382, 0.236, 0.382], [0.1, 0.1, 0.1], [0.6, 0.5, 0.6], False),  # a one-row log
        ([0.2, 0.236, 0.564], [0.0, 0.0, 0.1], [0.5, 0.5, 0.9], False),
        ([0.0, 0.517, 0.483], [0.0, 0.3, 0.2], [0.0, 0.7, 0.6], False),
        ([0.0, 0.993, 0.007], [0.0, 0.0, 0.0], [0.0, 1.0, 1.0], False),  # README latch.csv
        ([0.0, 0.96, 0.04], [0.0, 0.949, 0.03], [0.0, 0.97, 0.05], False),  # lo just below
        ([0.0, 0.97, 0.03], [0.0, 0.95, 0.02], [0.0, 0.98, 0.05], True),
        ([0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], True),
    ],
)
def test_identified_only_when_the_interval_clears_the_level(p, lo, hi, claim):
    explained, identified, text = _verdict(p, lo, hi)
    assert explained and identified is claim
    assert text.startswith("identified:") is claim
    assert ("not yet identified" in text) is (not claim)
    if not claim:
        assert text.startswith("leading: ")
    b = int(np.argmax(p))
    assert f"p = {p[b]:.3g}, 90% interval [{lo[b]:.3f}, {hi[b]:.3f}]" in text


def test_no_claim_without_a_passing_check_or_with_unreliable_evidence():
    p, lo, hi = [0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]
    assert not _verdict(p, lo, hi, checks={})[1]
    assert "no model-quality check run" in _verdict(p, lo, hi, checks={})[2]
    _, ok, text = _verdict(p, lo, hi, unreliable=np.array([False, False, True]))
    assert not ok and "the evidence of latch-1 is unreliable" in text

    class Bad(_Check):  # every observation beyond the predictive's draws
        chi2, p_value, pit_p_value = 200.0, 1e-12, 1e-12
        pit = np.tile([0.0, 1.0], (8, 1))

    _, ok, text = _verdict(p, lo, hi, checks={"revolute": Bad()})
    assert not ok and text.startswith("no hypothesis explains the log")


def test_an_over_wide_predictive_passes_and_a_one_sided_pit_fails():
    """The rule of issue #24 item 3 (one-sided PIT tests; docs/logs.md, "The model-quality
    verdict, calibrated"). A door under the ch. 5 filter (χ² = 3.0 on 16 dof) whose PIT
    piles in the middle — the two-sided KS test's p = 2e-4, which the old rule read as "the
    check does not pass", so nothing was claimed — now passes ("overdispersed": the filter's
    noise is conservative). The sinusoid through the free body (test_identify's 32 pushes:
    χ² = 0.8 on 64 dof, PIT p = 4.3e-12, every x PIT on one side) was "overdispersed but
    does not pass" ("leading: free … not yet identified"); its PIT is biased, which the new
    rule reads as a misfit: the one checked type fails, "no hypothesis explains the log"."""
    from mechppl.app.identify import assess, check_passes

    class Door(_Check):
        chi2, dof, p_value, pit_p_value = 3.0, 16, 1.0, 2e-4
        pit = _pit(0.3, 0.7)

    class Sinusoid(_Check):
        chi2, dof, p_value, pit_p_value = 0.8, 64, 1.0, 4.3e-12
        pit = np.stack([np.linspace(0.2, 0.4, 32), np.linspace(0.45, 0.55, 32)], 1)
        residuals = np.zeros((32, 2))

    assert assess(Door()) == "overdispersed" and check_passes(Door())
    assert assess(Sinusoid()) == "misfit" and not check_passes(Sinusoid())
    assert assess(_Check()) == "fits" and check_passes(_Check())
    p, lo, hi = [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]
    explained, ok, text = _verdict(p, lo, hi, checks={"free": Sinusoid()})
    assert not explained and not ok
    assert text.startswith("no hypothesis explains the log: the one checked type fails")
    assert "bias p = " in text
    explained, ok, text = _verdict(p, lo, hi, checks={"free": Door()})
    assert explained and ok and text.startswith("identified: free")
    assert "the filter's noise is conservative" in text


def test_pushes_suggested_extrapolates_the_log_odds():
    # log-odds logit(0.75) = log 3 after 4 pushes; logit(0.95) = log 19 needs 4·log19/log3
    assert pushes_suggested(0.75, 4) == math.ceil(4 * math.log(19) / math.log(3)) - 4
    assert pushes_suggested(0.236, 1) is None and pushes_suggested(0.97, 10) == 0
    _, _, text = _verdict([0.1, 0.75, 0.15], [0.0, 0.6, 0.1], [0.2, 0.85, 0.3])
    assert "about 2 more pushes suggested" in text  # one push: ceil(log 19 / log 3) − 1


class _Bank:
    """What ``evidence_from_replicates`` reads of a bank: names, the type prior and what
    ``rejuvenation`` does per type (none here)."""

    def __init__(self, h):
        self.hypothesis_names = tuple(f"t{i}" for i in range(h))
        self.rejuvenation_moves = ("none",) * h
        self._lp = np.full(h, -math.log(h))

    def log_type_prior(self):
        import jax.numpy as jnp

        return jnp.asarray(self._lp)


def test_the_pooled_estimate_lies_in_its_interval_where_it_did_not():
    # two types, 4 replicates: the pooled (log-mean-exp) evidence of each type is carried
    # by its best replicate, so p0 = 0.9985 while the per-replicate posteriors of type 0
    # are 0.043, 0.083, 0.154, 0.999 — their 90 % quantile range [0.049, 0.872], the old
    # interval, excluded the estimate it was printed beside
    lz = np.array([[0.0, 3.1], [-2.4, -0.7], [-5.7, -3.3], [11.0, 4.2]])
    est = evidence_from_replicates(_Bank(2), lz, 0.9)
    pooled = logsumexp(lz, axis=0) - math.log(4)
    p0 = 1 / (1 + math.exp(pooled[1] - pooled[0]))
    assert est.posterior[0] == pytest.approx(p0, abs=1e-12) and p0 > 0.998
    assert np.quantile(1 / (1 + np.exp(lz[:, 1] - lz[:, 0])), 0.95) < 0.88  # the old hi
    assert est.posterior_lo[0] <= est.posterior[0] <= est.posterior_hi[0]
    assert est.posterior_lo[0] < 0.5  # honest: without the one high replicate, type 1 leads


@settings(max_examples=150, deadline=None)
@given(
    data=st.lists(
        st.lists(st.floats(-40, 40, allow_nan=False), min_size=3, max_size=3),
        min_size=1,
        max_size=12,
    ),
    dead=st.integers(0, 3),
    level=st.floats(0.5, 0.99),
)
def test_every_pooled_posterior_lies_inside_its_interval(data, dead, level):
    lz = np.asarray(data)
    if dead < 3:
        lz[:, dead] = -np.inf  # a type dead in every replicate
    est = evidence_from_replicates(_Bank(3), lz, level)
    assert np.all(est.posterior_lo - 1e-12 <= est.posterior)
    assert np.all(est.posterior <= est.posterior_hi + 1e-12)
    assert est.posterior.sum() == pytest.approx(1.0, abs=1e-12)
    lo, hi = pooled_posterior_interval(np.full(3, -math.log(3)), lz, level)
    # the same function (the bank's prior is float32: equal to ~1e-7)
    np.testing.assert_allclose(lo, est.posterior_lo, atol=1e-6)
    np.testing.assert_allclose(hi, est.posterior_hi, atol=1e-6)


def test_periods_come_from_the_type_whatever_the_prior():
    import numpyro.distributions as dist

    pri = get_type("prismatic")
    assert param_periods(pri) == (math.pi,)
    # a user prior on the axis narrower than π: still an axis
    assert param_periods(pri, dist.Uniform(np.array([-0.3]), np.array([0.3])).to_event(1)) == (
        math.pi,
    )
    assert param_periods(get_type("revolute")) == (None, 2 * math.pi)
    assert param_periods(get_type("latch-1")) == (None, 2 * math.pi, None)
    assert param_periods(get_type("latch-2")) == (2 * math.pi, None, None)


def _wrapped_normal(rng, centre, sd, period, n=4000):
    v = rng.normal(centre, sd, n)
    return v % period, np.ones(n)  # sampled in [0, P), as the prior's support


@pytest.mark.parametrize("period", [math.pi, 2 * math.pi])
@pytest.mark.parametrize("centre", [0.0, 0.01, -0.02, 1.0])
def test_circular_summary_near_the_cut(period, centre):
    """Samples of an angle whose posterior straddles the support's cut (0 ≡ P): the mean
    is the circular mean in the mode's branch, the SD that of the wrapped differences, the
    HDI about ±1.88 sd around it (94 %) and holding the mode; an independent oracle:
    NumPy's circular mean of the unwrapped normal draws."""
    rng = np.random.default_rng(7)
    v, w = _wrapped_normal(rng, centre, 0.05, period)
    s = summarise(v, w, period)
    assert s.lo <= s.mode <= s.hi
    assert abs(((s.mean - centre) + period / 2) % period - period / 2) < 0.005
    assert abs(s.mean - s.mode) < period / 2
    assert s.sd == pytest.approx(0.05, rel=0.05)
    assert s.hi - s.lo == pytest.approx(2 * 1.881 * 0.05, rel=0.08)
    # the linear (period-blind) reading of the same draws is what the old code reported
    if abs(centre) < 0.05:
        assert abs(np.mean(v) - centre) > 0.3


@settings(max_examples=100, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 60),
    period=st.sampled_from([None, math.pi, 2 * math.pi]),
    prob=st.floats(0.5, 0.99),
)
def test_the_map_is_inside_its_interval_always(seed, n, period, prob):
    rng = np.random.default_rng(seed)
    v = rng.uniform(-4, 4, n)
    w = rng.exponential(1.0, n) ** 3
    s = summarise(v, w, period, prob=prob)
    assert s.lo <= s.mode <= s.hi
    keep = w / w.sum()
    if period is None:
        inside = (v >= s.lo - 1e-12) & (v <= s.hi + 1e-12)
    else:
        d = (v - s.lo + 1e-9) % period  # the end points are sample values: float slack
        inside = d <= (s.hi - s.lo) + 2e-9
        assert s.hi - s.lo < period
    assert keep[inside].sum() >= prob - 1e-9


@pytest.mark.parametrize("seed", [398, 902, 6491])
def test_the_map_stays_inside_an_arc_shifted_back_by_a_period(seed):
    """Draws where the shortest arc holds the MAP as MAP + 2π and is shifted back by 2π:
    (x + P) − P rounded one ulp below the MAP (3.7174597573840487 < …0495 at seed 398),
    found by the property test above; the interval now holds it exactly."""
    rng = np.random.default_rng(seed)
    n, prob = int(rng.integers(1, 61)), float(rng.uniform(0.5, 0.99))
    r2 = np.random.default_rng(seed)
    v, w = r2.uniform(-4, 4, n), r2.exponential(1.0, n) ** 3
    s = summarise(v, w, 2 * math.pi, prob=prob)
    assert s.lo <= s.mode <= s.hi


def test_axial_mean_refuses_an_axis_of_zero_length():
    from mechppl.inference.circular import axial_mean

    with pytest.raises(ValueError, match="nonzero axes"):
        axial_mean(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]), np.ones(2))
