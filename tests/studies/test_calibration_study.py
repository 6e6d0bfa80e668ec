"""Calibration when the world is the filter's own model (issue #10 item 3; slow set).

With the world's noise equal to the filter's (σ_trans 0.01 m, σ_obs 0.10 m) and the true
pair drawn uniformly (the filter's prior), the grid filter's posterior is the Bayes
posterior of (nearly) the world's model, so it must be calibrated. The tolerance is
derived, not guessed: the rows are the posteriors after 5 random actions of R independent
runs, and the consistency-resampling distribution of the ECE of *these* forecasts
(truth redrawn from each row's own forecast) gives its 99.9 % quantile q. The test asks
for ECE < q (calibration not rejected at 0.1 %) and q < 0.01 (the runs are enough that
"ECE < 0.01" is what that means). With the thesis's mismatched world (observation noise
0.01 m) the same check must reject: the filter is under-confident (docs/grid.md).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.analysis.calibration import consistency_ece, reliability
from mechppl.inference import GridFilter
from mechppl.models import TABLE_3_3, Noise
from mechppl.simulation.loop import make_closed_loop

R_PER_PAIR = 120  # 1200 runs: q(99.9 %) ~ 0.008 for these forecasts
STEPS = 5


def _posteriors(world_noise):
    filt = GridFilter(TABLE_3_3)  # the thesis's filter noise: σ_trans 0.01, σ_obs 0.10
    run = make_closed_loop(
        filt,
        TABLE_3_3,
        strategy="random",
        action_set="relative",
        steps=STEPS,
        world_noise=world_noise,
    )
    P = len(TABLE_3_3)
    wi = jnp.repeat(jnp.arange(P), R_PER_PAIR)
    keys = jax.random.split(jax.random.PRNGKey(0), P * R_PER_PAIR)
    rec = jax.jit(jax.vmap(run))(keys, wi)
    return np.asarray(rec.posterior[:, STEPS], float), np.asarray(wi)


@pytest.mark.slow
def test_matched_world_is_calibrated_and_the_thesis_world_is_not():
    post, truth = _posteriors(Noise(0.01, 0.10))
    ece = reliability(post, truth).ece
    q = float(np.quantile(consistency_ece(post, n_resamples=400, seed=1), 0.999))
    assert q < 0.01, q
    assert ece < q, (ece, q)
    post_t, truth_t = _posteriors(Noise(0.0, 0.01))
    ece_t = reliability(post_t, truth_t).ece
    q_t = float(np.quantile(consistency_ece(post_t, n_resamples=400, seed=1), 0.999))
    assert ece_t > 3 * q_t, (ece_t, q_t)  # under-confident: rejected by far
