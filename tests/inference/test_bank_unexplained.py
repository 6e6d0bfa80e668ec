"""Observations no hypothesis explains, and absurd noise, in the particle bank (issue #8
item 6, bank part).

Before: an observation 100 m away gave ``free = 1.000`` silently, and σ_obs = 1e-10 m was
accepted. Now ``BankState.n_unexplained`` counts the steps whose best per-particle
log-likelihood over every type and particle is below ``unexplained_log_lik(σ_obs)``
(tail 1e-6), the bank says so (``explains_data``, ``diagnosis``, ``BankTrace``), warns
``NoHypothesisExplainsData`` from ``run`` / ``run_replicates`` / ``update``, the evidence
table carries a note, and noise below 1e-6 m is refused.
"""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechppl.inference.base import NoHypothesisExplainsData, unexplained_log_lik
from mechppl.inference.evidence import evidence_table, replicate_evidence, single_run_evidence
from mechppl.inference.smc import DEFAULT_TYPES, MIN_SIGMA, ParticleBank
from mechppl.models import FIXED, FREE, TABLE_3_2, Noise, World, get_noise
from mechppl.models.observation import Disc

NOISE = get_noise("thesis-ch5")
TARGETS = np.array([[0.12, 0.0], [0.12, -0.12], [0.0, -0.12], [-0.12, 0.12]])


#: the bank's closed-form types: the flag is a max over every type's particles, and
#: latch-1's sub-stepped step would double the bank's compile (its likelihood is checked
#: in test_smc.py); the default five-type bank is the slow variant of the same tests
CLOSED_FORM = ("free", "fixed", "revolute", "prismatic")


@pytest.fixture(
    scope="module",
    params=[
        pytest.param(CLOSED_FORM, id="closed-form"),
        pytest.param(DEFAULT_TYPES, id="five-types", marks=pytest.mark.slow),
    ],
)
def bank(request):
    return ParticleBank(types=request.param, n_particles=500)


def test_observation_100_m_away_is_flagged_and_warned(bank):
    obs = np.array([[0.1, 0.0], [100.0, 0.0], [0.0, -0.1], [-0.1, 0.1]])
    with pytest.warns(
        NoHypothesisExplainsData, match=r"no hypothesis explains the data: 1 of 4 observations"
    ):
        s, tr = bank.run(jax.random.key(0), TARGETS, obs)
    assert int(s.n_unexplained) == 1 and not bank.explains_data(s)
    np.testing.assert_array_equal(np.asarray(tr.unexplained), [False, True, False, False])
    floor = bank.unexplained_floor
    assert floor == pytest.approx(float(unexplained_log_lik(0.01)), rel=1e-12)
    # (computed by jnp: float32 unless x64 is on)
    assert floor == pytest.approx(-math.log(2 * math.pi * 1e-4) + math.log(1e-6), rel=1e-6)
    best = np.asarray(tr.best_log_lik)
    assert best[1] < -1e7 and np.all(best[[0, 2, 3]] > floor)
    # the posterior is still a normalised answer — the flag is what tells it apart
    post = np.asarray(bank.posterior(s))
    assert post.sum() == pytest.approx(1.0, abs=1e-6) and np.all(np.isfinite(post))
    assert "sigma_obs = 0.01 m, tail 1e-06" in bank.diagnosis(s)


def test_online_update_warns_at_the_step_only(bank):
    s = bank.init(jax.random.key(1))
    assert bank.explains_data(s) and int(s.n_unexplained) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", NoHypothesisExplainsData)
        s = bank.update(jax.random.key(2), s, TARGETS[0], [0.1, 0.0])
    with pytest.warns(NoHypothesisExplainsData, match=r"latest is observation 2 at \(100, 0\)"):
        s = bank.update(jax.random.key(3), s, TARGETS[1], [100.0, 0.0])
    with warnings.catch_warnings():  # a sensible observation next: no new warning
        warnings.simplefilter("error", NoHypothesisExplainsData)
        s = bank.update(jax.random.key(4), s, TARGETS[2], [0.0, -0.1])
    assert int(s.n_unexplained) == 1 and int(s.t) == 3
    assert bank.diagnosis(s).startswith("no hypothesis explains the data: 1 of 3 observations")


def test_world_data_under_the_thesis_noise_are_explained(bank):
    # Table 3.2's six mechanisms under the ch. 5 world noise: nothing is flagged
    for i, mech in enumerate(TABLE_3_2):
        obs = World(mech, noise=NOISE.world).run(jax.random.key(i), TARGETS).observations
        with warnings.catch_warnings():
            warnings.simplefilter("error", NoHypothesisExplainsData)
            s, tr = bank.run(jax.random.key(10 + i), TARGETS, obs)
        assert bank.explains_data(s), (mech.name, np.asarray(tr.best_log_lik))
        assert bank.diagnosis(s).startswith("every observation is explained: 0 of 4")


def test_floor_is_the_chi2_tail_distance():
    """Fixed alone (its handle is exactly the origin): unexplained iff |o|²/σ² > −2 log 1e-6
    = 27.631, i.e. |o| > 5.2565 σ_obs = 0.052565 m at σ_obs = 0.01 m."""
    b = ParticleBank(types=(FIXED,), n_particles=4)
    d = 0.01 * math.sqrt(-2 * math.log(1e-6))
    assert d == pytest.approx(0.052565, abs=1e-6)
    tg = np.zeros((2, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoHypothesisExplainsData)
        s, tr = b.run(jax.random.key(0), tg, [[d * 0.999, 0.0], [0.0, d * 1.001]])
    np.testing.assert_array_equal(np.asarray(tr.unexplained), [False, True])
    assert int(s.n_unexplained) == 1


def test_disc_model_unexplained_iff_no_disc_holds_the_observation():
    b = ParticleBank(
        types=(FREE, FIXED),
        n_particles=200,
        observation=Disc(0.03),
        noise=Noise(0.05, 0.01),
    )
    with pytest.warns(NoHypothesisExplainsData):
        s, tr = b.run(jax.random.key(0), [[0.12, 0.0], [0.0, 0.0]], [[0.1, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(np.asarray(tr.unexplained), [False, True])
    assert np.isneginf(float(tr.best_log_lik[1]))
    assert b.unexplained_floor == pytest.approx(-math.log(math.pi * 0.03**2) - 1.0)


@pytest.mark.slow  # the single-run flag and warning are checked by default
def test_replicates_and_evidence_table_carry_the_flag():
    bank = ParticleBank(types=("free", "fixed", "prismatic"), n_particles=200)
    obs = np.array([[0.1, 0.0], [0.1, -0.1], [100.0, 0.0], [-0.1, 0.1]])
    with pytest.warns(NoHypothesisExplainsData, match="in 3 of 3 runs"):
        est = replicate_evidence(bank, jax.random.key(0), TARGETS, obs, n_replicates=3)
    assert est.n_unexplained == 1
    table = evidence_table(est)
    assert "[!] no hypothesis explains the data" in table.splitlines()[0]
    assert table.splitlines()[-1].startswith("note: no hypothesis explains the data — at 1 ")
    with pytest.warns(NoHypothesisExplainsData):
        s, _ = bank.run(jax.random.key(1), TARGETS, obs)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # collapsed lineages, not the point
        one = single_run_evidence(bank, s)
    assert one.n_unexplained == 1 and "note: no hypothesis" in evidence_table(one)
    # explained data: no note
    good = World(TABLE_3_2[3], noise=NOISE.world).run(jax.random.key(0), TARGETS).observations
    assert TABLE_3_2[3].kind.name == "prismatic"
    est = replicate_evidence(bank, jax.random.key(2), TARGETS, good, n_replicates=2)
    assert est.n_unexplained == 0 and "no hypothesis" not in evidence_table(est)


@pytest.mark.parametrize("field", ["sigma_obs", "sigma_trans"])
def test_absurd_noise_is_refused(field):
    def make(v):
        nz = Noise(0.1, 0.01)._replace(**{field: v})
        return ParticleBank(types=(FREE,), n_particles=8, noise=nz)

    for bad in (1e-7, 1e-10):
        with pytest.raises(ValueError, match=rf"noise\.{field} = .* below the smallest"):
            make(bad)
    for bad in (0.0, -0.01, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=rf"{field} must be finite and positive"):
            make(bad)
    assert getattr(make(MIN_SIGMA).noise, field) == MIN_SIGMA == 1e-6
    with pytest.raises(
        ValueError, match="disc radius = 1e-07 m is below the smallest accepted 1e-06 m"
    ):
        ParticleBank(types=(FREE,), n_particles=8, observation=Disc(1e-7))


# ------------------------------------------------------------- posterior property test
_coord = st.one_of(
    st.just(0.0),
    st.builds(
        lambda s, e: s * 10.0**e,
        st.sampled_from([-1.0, 1.0]),
        st.floats(-9.0, 7.0, allow_nan=False),
    ),
)
_obs = st.lists(st.tuples(_coord, _coord), min_size=4, max_size=4)
_offset = st.sampled_from([0.0, 1e-9, 1e-6, 1e-3, 1.0, 1e3, 1e7])


@pytest.mark.parametrize(
    "dtype,sigma_obs",
    [
        pytest.param("float32", MIN_SIGMA, marks=pytest.mark.slow),
        ("float32", 0.01),
        pytest.param("float64", MIN_SIGMA, marks=pytest.mark.slow),
    ],
)
@settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(obs=_obs, offset=_offset, seed=st.integers(0, 1000))
def test_property_posterior_is_a_distribution(dtype, sigma_obs, obs, offset, seed):
    """Any observations up to 1e7 m (tiny and huge, plus a common offset up to 1e7 m), in
    float32 and float64, at the smallest accepted σ_obs: the type posterior is finite,
    non-negative and sums to one (1e-5 float32, 1e-12 float64), the log evidences and best
    log-likelihoods are never NaN, and a step observed more than 3 m + 6 σ_obs from the
    origin (beyond every particle's reach) is flagged and warned. At float32 and σ_obs =
    0.01 m the bank is the module's default one (closed-form types, 500 particles, the same
    four targets): its compiled run serves every example; the slow variants run the
    five-type bank."""
    default = (dtype, sigma_obs) == ("float32", 0.01)
    types = CLOSED_FORM if default else DEFAULT_TYPES
    b = ParticleBank(types=types, n_particles=500, noise=Noise(0.1, sigma_obs), dtype=dtype)
    o = np.asarray(obs, dtype=float) + offset
    with jax.enable_x64(dtype == "float64"), warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always", NoHypothesisExplainsData)
        s, tr = b.run(jax.random.key(seed), TARGETS, o)
        post = np.asarray(b.posterior(s), dtype=float)
        lz = np.asarray(tr.log_evidence, dtype=float)
        best = np.asarray(tr.best_log_lik, dtype=float)
        assert post.dtype == float and s.types[0].log_w.dtype == jnp.dtype(dtype)
    assert np.all(np.isfinite(post)) and np.all(post >= 0)
    assert abs(post.sum() - 1.0) < (1e-5 if dtype == "float32" else 1e-12)
    assert not np.any(np.isnan(lz)) and not np.any(np.isnan(best))
    far = np.hypot(o[:, 0], o[:, 1]) > 3.0 + 6 * sigma_obs
    assert np.all(np.asarray(tr.unexplained)[far])
    warned = any(issubclass(w.category, NoHypothesisExplainsData) for w in rec)
    assert warned == (not b.explains_data(s))
    if far.any():
        assert warned and int(s.n_unexplained) >= int(far.sum())
