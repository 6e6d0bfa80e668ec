"""Observations no hypothesis explains, and absurd filter noise (issue #8 item 6, grid part).

Before: an observation 100 m away gave a confident posterior with only ``n_underflow``
recording it, and σ_obs = 1e-10 m was accepted. Now ``GridState.n_unexplained`` counts
steps whose best log-likelihood over every pair's predicted cells is below
``unexplained_log_lik(σ_obs)`` (tail 1e-6), the filter says so (``explains_data``,
``diagnosis``) and warns on concrete paths; tiny noise is refused.
"""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.inference import run_filter
from mechppl.inference.base import NoHypothesisExplainsData, unexplained_log_lik
from mechppl.inference.grid import MIN_SIGMA, GridFilter
from mechppl.models import FIXED, FREE, TABLE_3_2, Mechanism, World, get_noise
from mechppl.models.noise import Noise

KEY = jax.random.PRNGKey(0)


@pytest.fixture(
    scope="module",
    params=[
        # by default Table 3.2's closed-form pairs (the flag is a max over every pair's
        # predicted cells; the latches' steps are most of the filter's compile), Table 3.2
        # itself as the slow variant of the same tests
        pytest.param("closed-form", id="closed-form"),
        pytest.param("table-3.2", id="table-3.2", marks=pytest.mark.slow),
    ],
)
def f32(request):
    if request.param == "closed-form":
        return GridFilter([m for m in TABLE_3_2 if m.kind.closed_form])
    return GridFilter(TABLE_3_2)


@pytest.fixture(scope="module")
def fixed_only():
    return GridFilter([Mechanism(FIXED, ())])


def _update(f, s, target, obs):
    return f.update(KEY, s, jnp.asarray(target, jnp.float32), jnp.asarray(obs, jnp.float32))


def test_observation_100_m_away_is_flagged_and_warned(f32):
    s0 = f32.init(KEY)
    assert f32.explains_data(s0) and int(s0.n_unexplained) == 0
    with pytest.warns(NoHypothesisExplainsData, match="1 of 1 observations lie beyond"):
        s = _update(f32, s0, (0.12, 0.0), (100.0, 0.0))
    assert int(s.n_unexplained) == 1 and not f32.explains_data(s)
    assert f32.diagnosis(s) == (
        "no hypothesis explains the data: 1 of 1 observations lie beyond what the noise "
        "model allows (sigma_obs = 0.1 m, tail 1e-06); the posterior only ranks wrong "
        "models (check units, the noise setting, or add a mechanism type)"
    )
    # a sensible observation next does not add to the count, and is not warned about
    with warnings.catch_warnings():
        warnings.simplefilter("error", NoHypothesisExplainsData)
        s2 = _update(f32, s, (0.0, 0.12), (0.0, 0.1))
    assert int(s2.n_unexplained) == 1 and int(s2.t) == 2
    assert "1 of 2 observations" in f32.diagnosis(s2)


def test_world_data_under_the_thesis_noise_are_explained(f32):
    targets = np.array(
        [[0.12, -0.12], [0.12, 0.12], [-0.12, 0.12], [0.0, -0.12], [0.12, 0.0], [-0.12, -0.12]]
    )
    for i, mech in enumerate(TABLE_3_2):
        run = World(mech, noise=get_noise("thesis-ch3").world).run(jax.random.PRNGKey(i), targets)
        with warnings.catch_warnings():
            warnings.simplefilter("error", NoHypothesisExplainsData)
            s = f32.init(KEY)
            for t, o in zip(targets, run.observations, strict=True):
                s = _update(f32, s, t, o)
        assert int(s.n_unexplained) == 0 and f32.explains_data(s), mech.name
        assert f32.diagnosis(s).startswith("every observation is explained: 0 of 6")


def test_floor_is_the_chi2_tail_distance(fixed_only):
    """One cell at the origin: unexplained iff |o|²/σ² > −2 log(1e-6) = 27.63, i.e.
    |o| > 5.2565 σ_obs = 0.52565 m at σ_obs = 0.1 m."""
    f = fixed_only
    assert f.unexplained_floor == pytest.approx(float(unexplained_log_lik(0.1)), rel=1e-6)
    d = 0.1 * math.sqrt(-2.0 * math.log(1e-6))
    assert d == pytest.approx(0.52565, abs=1e-5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoHypothesisExplainsData)
        inside = _update(f, f.init(KEY), (0.12, 0.0), (0.0, d - 2e-3))
        outside = _update(
            f, f.init(KEY), (0.12, 0.0), (-(d + 2e-3) / math.sqrt(2), (d + 2e-3) / math.sqrt(2))
        )
    assert int(inside.n_unexplained) == 0
    assert int(outside.n_unexplained) == 1


def test_only_predicted_cells_count():
    """The free pair's grid has a cell at (-0.12, 0), but after pushing to (0.12, 0) with
    σ_trans = σ_obs = 0.01 m its prediction puts ~exp(-288) there: an observation at
    (-0.12, 0) is one the hypothesis does not explain, though some cell sits on it."""
    f = GridFilter([Mechanism(FREE, ())], noise=Noise(0.01, 0.01))
    cfg, hc = f.cells(0)
    assert np.min(np.linalg.norm(hc - [-0.12, 0.0], axis=1)) < 1e-6
    with pytest.warns(NoHypothesisExplainsData):
        s = _update(f, f.init(KEY), (0.12, 0.0), (-0.12, 0.0))
    assert int(s.n_unexplained) == 1
    s_ok = _update(f, f.init(KEY), (0.12, 0.0), (0.115, 0.004))
    assert int(s_ok.n_unexplained) == 0


def _predictive_draws_flagged(f, first_obs):
    """Flags raised by 2000 observations drawn from ``f``'s own predictive after one step."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoHypothesisExplainsData)
        s = _update(f, f.init(KEY), (0.12, -0.12), first_obs)
    tg = jnp.array([0.12, 0.12])
    keys = jax.random.split(jax.random.PRNGKey(5), 2000)

    def flagged(k):
        o = f.sample_observation(k, s, tg)
        return f.update(k, s, tg, o).n_unexplained - s.n_unexplained

    return np.asarray(jax.jit(jax.vmap(flagged))(keys))


def test_draws_from_a_small_filters_own_predictive_are_explained():
    """Under the model the flag fires with probability <= 2e-6 per step: 2000 observations
    drawn from the predictive (after one step) give no flag. Free and fixed: a predictive
    spread over the free pair's 169 cells plus the fixed one, without the latches'
    compiles (Table 3.2's six pairs: the slow test below)."""
    f = GridFilter([Mechanism(FREE, ()), Mechanism(FIXED, ())])
    n = _predictive_draws_flagged(f, (0.11, -0.1))
    assert n.shape == (2000,) and int(n.sum()) == 0


@pytest.mark.slow  # default cover: the free/fixed twin above (same property, small filter)
def test_draws_from_the_filters_own_predictive_are_explained(f32):
    n = _predictive_draws_flagged(f32, (0.11, -0.1))
    assert n.shape == (2000,) and int(n.sum()) == 0


def test_runs_warn_when_concrete_and_stay_quiet_under_jit(fixed_only):
    f = fixed_only
    targets = np.array([[0.12, 0.0], [0.0, 0.12], [0.12, 0.12]])
    obs = np.array([[0.0, 0.01], [100.0, 0.0], [0.02, 0.0]])
    with pytest.warns(NoHypothesisExplainsData, match="1 of 3 observations"):
        s, tr = run_filter(f, KEY, targets, obs)
    assert int(s.n_unexplained) == 1
    np.testing.assert_array_equal(np.asarray(tr.n_unexplained), [0, 0, 1, 1])
    # many runs: vmap the one run function, then warn once on the batched states
    with warnings.catch_warnings():
        warnings.simplefilter("error", NoHypothesisExplainsData)
        sb, _ = jax.vmap(run_filter, in_axes=(None, None, 0, 0))(
            f, KEY, jnp.stack([targets, targets]), jnp.stack([obs, np.zeros_like(obs)])
        )
    with pytest.warns(NoHypothesisExplainsData, match="in 1 of 2 runs: 1 of 6 observations"):
        assert f.warn_if_unexplained(sb)
    np.testing.assert_array_equal(np.asarray(sb.n_unexplained), [1, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("error", NoHypothesisExplainsData)
        n = jax.jit(lambda t, o: run_filter(f, KEY, t, o)[0].n_unexplained)(targets, obs)
        ok, _ = run_filter(f, KEY, targets, np.zeros_like(obs))
    assert int(n) == 1 and int(ok.n_unexplained) == 0


def test_absurd_noise_is_refused():
    for noise, name in (
        (Noise(0.01, 1e-10), "sigma_obs"),
        (Noise(1e-10, 0.1), "sigma_trans"),
        (Noise(0.01, float("nan")), "sigma_obs"),
        (Noise(0.01, -0.1), "sigma_obs"),
        (Noise(float("inf"), 0.1), "sigma_trans"),
        (Noise(0.01, 0.0), "sigma_obs"),
    ):
        with pytest.raises(ValueError, match=name):
            GridFilter(TABLE_3_2, noise=noise)
    with pytest.raises(ValueError, match="below the grid filter's floor"):
        GridFilter(TABLE_3_2, noise=Noise(0.01, 0.5 * MIN_SIGMA))
    assert MIN_SIGMA == 1e-4
    # at the floor it is accepted
    GridFilter([Mechanism(FIXED, ())], noise=Noise(0.01, MIN_SIGMA))


def test_sigma_trans_far_below_resolution_warns():
    with pytest.warns(UserWarning, match=r"sigma_trans = 0.002 m is below 0.1 x the grid"):
        GridFilter([Mechanism(FIXED, ())], noise=Noise(0.002, 0.1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        GridFilter([Mechanism(FIXED, ())], noise=Noise(0.003, 0.1))  # = 0.1 x 0.03: fine
        GridFilter([Mechanism(FIXED, ())], noise=Noise(0.002, 0.1), resolution=0.02)
