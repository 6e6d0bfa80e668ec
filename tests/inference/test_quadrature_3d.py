"""The quadrature filter in 3-D (issue #23 item 4, "the quadrature filter where the
dimension allows"; ``docs/spatial.md``, "The quadrature filter in 3-D"): free-3d, fixed-3d
and prismatic-3d, the direction's cells an equal-area Fibonacci lattice on S².

References, none of them mechppl's: the prismatic-3d evidence by the oracle's own lattice
sum of a full-covariance 3-D Gaussian (``tests/oracles/numpy_spatial_evidence.py``,
2¹⁷ points; 2¹⁶ and 2²⁰ agree to 2e-10 on these data), the fixed body's by a NumPy sum,
the free body's by a Kalman filter
(``tests/oracles/numpy_kalman.py``). The drawer's data and targets are
``test_bank_3d_exact.py``'s (σ_T 2 cm, σ_O 1 cm, 10 pushes in [−0.2, 0.2]³).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpy_kalman import kalman_log_evidence
from numpy_spatial_evidence import prismatic_log_evidence

from mechppl.inference.quadrature import QuadratureFilter, sphere_cells, theta_grid
from mechppl.inference.run import run_filter
from mechppl.models.noise import Noise, perturb
from mechppl.models.spatial import FIXED_3D, FREE_3D, PRISMATIC_3D, REVOLUTE_3D

SIGMA_O = 0.01
NOISE = Noise(0.02, SIGMA_O)
TARGETS = np.random.default_rng(3).uniform(-0.2, 0.2, (10, 3))
DRAWER = PRISMATIC_3D.from_explicit(direction=(math.cos(0.6), math.sin(0.6), 0.0))
CELLS = 2**14  # converged here: 2^14, 2^16 and 2^18 cells agree to 1e-5 nats (measured)


def _observations(theta, seed):
    th = jnp.asarray(theta, jnp.float32)
    x, out = PRISMATIC_3D.start(th), []
    for k, a in zip(jax.random.split(jax.random.key(seed), len(TARGETS)), TARGETS, strict=True):
        k1, k2 = jax.random.split(k)
        step = PRISMATIC_3D.step(th, x, jnp.asarray(a, jnp.float32))
        x = perturb(PRISMATIC_3D, k1, th, step, NOISE.sigma_trans)
        h = PRISMATIC_3D.handle(th, x)
        out.append(np.asarray(h + SIGMA_O * jax.random.normal(k2, h.shape), float))
    return np.array(out)


@pytest.fixture(scope="module")
def run():
    obs = _observations(DRAWER, 1)
    grids = {"prismatic-3d": theta_grid(PRISMATIC_3D, (CELLS,))}
    filt = QuadratureFilter((FREE_3D, FIXED_3D, PRISMATIC_3D), noise=NOISE, grids=grids)
    state, _ = run_filter(filt, jax.random.key(0), TARGETS, obs)
    return filt, state, obs


def test_evidence_against_independent_references(run):
    filt, state, obs = run
    lz = np.asarray(filt.log_evidence(state), float)
    ref = prismatic_log_evidence(TARGETS, obs, NOISE.sigma_trans, SIGMA_O, 2**17)
    assert lz[2] == pytest.approx(ref, abs=2e-4)  # float32 over 10 steps; measured 1e-5
    fixed = np.sum(-0.5 * np.sum(obs**2, 1) / SIGMA_O**2 - 1.5 * np.log(2 * np.pi * SIGMA_O**2))
    assert lz[1] == pytest.approx(fixed, rel=1e-6)
    eye = np.eye(3)
    free = kalman_log_evidence(
        obs,
        0 * eye,
        TARGETS,
        NOISE.sigma_trans**2 * eye,
        eye,
        SIGMA_O**2 * eye,
        np.zeros(3),
        0 * eye,
    )
    assert lz[0] == pytest.approx(free, abs=2e-4)
    assert np.asarray(filt.posterior(state))[2] > 0.999


def test_the_posterior_direction_is_the_drawers_line(run):
    """The most probable cell's line lies within 3° of the drawer's (u and −u one line)."""
    filt, state, _ = run
    lw = np.asarray(state.log_w[2])
    t, a = np.asarray(filt.grids[2].theta)[np.argmax(lw)]
    u = np.array([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)])
    true = np.array([math.cos(0.6), math.sin(0.6), 0.0])
    assert math.degrees(math.acos(min(1.0, abs(u @ true)))) < 3.0


def test_sphere_cells_are_an_equal_area_lattice():
    """n points, unit mass each 1/n; the z's are the midpoints 1 − (2i + 1)/n (equal area:
    uniform in z, Archimedes); the uniform prior's log masses all −log n."""
    th = sphere_cells(1000)
    z = np.cos(th[:, 0])
    np.testing.assert_allclose(np.sort(z)[::-1], 1 - (2 * np.arange(1000) + 1) / 1000, atol=1e-12)
    g = theta_grid(PRISMATIC_3D, (1000,))
    np.testing.assert_allclose(np.asarray(g.log_prior), -math.log(1000), rtol=1e-6)


def test_refusals_name_the_way_out():
    with pytest.raises(ValueError, match="revolute-3d.*particle bank"):
        QuadratureFilter((FIXED_3D, REVOLUTE_3D), noise=NOISE)
    with pytest.raises(ValueError, match="share one dimension"):
        QuadratureFilter(("fixed", FIXED_3D), noise=NOISE)


def test_exact_predictive_check_in_3d(run):
    """``predictive_check`` on the 3-D cells: 3 degrees of freedom per push; the drawer's
    own log passes (its χ² p and PIT p above 0.01), the fixed body fails it."""
    from mechppl.analysis.model_quality import predictive_check

    filt, _, obs = run
    out = predictive_check(
        ["prismatic-3d", "fixed-3d"],
        TARGETS,
        obs,
        NOISE,
        grids={"prismatic-3d": filt.grids[2]},
        nodes=128,
    )
    drawer, pin = out["prismatic-3d"], out["fixed-3d"]
    assert drawer.dof == pin.dof == 3 * len(TARGETS)
    assert drawer.p_value > 0.01 and drawer.pit_p_value > 0.01, (drawer.p_value, drawer.pit_p_value)
    assert pin.p_value < 1e-6


def test_float64_against_the_oracle_to_1e_8():
    """Under x64 the filter's cells, weights and evidence are float64 and the drawer's
    evidence matches the oracle's lattice sum over the same number of points to 1e-8 nats
    (the two Fibonacci lattices are the same points; float32: 2e-4, above)."""
    obs = _observations(DRAWER, 1)
    with jax.enable_x64(True):
        grids = {"prismatic-3d": theta_grid(PRISMATIC_3D, (CELLS,))}
        filt = QuadratureFilter((FIXED_3D, PRISMATIC_3D), noise=NOISE, grids=grids)
        state, _ = run_filter(filt, jax.random.key(0), jnp.asarray(TARGETS), jnp.asarray(obs))
        lz = filt.log_evidence(state)
        assert lz.dtype == jnp.float64
        ref = prismatic_log_evidence(TARGETS, obs, NOISE.sigma_trans, SIGMA_O, CELLS)
        assert float(lz[1]) == pytest.approx(ref, abs=1e-8)


@pytest.mark.parametrize("scale", [10.0, 1e3])
def test_far_observations_give_finite_evidence(scale):
    """Observations ``scale`` × farther than the drawer's reach (10 m, 1 km): every cell's
    log-likelihood is ≈ −‖o‖²/2σ², finite (no NaN, no −inf through logsumexp), and the
    posterior normalised (the quadrature filter counts no unexplained steps: identify's
    exact check is what fails such a log)."""
    obs = _observations(DRAWER, 1) * scale + scale
    grids = {"prismatic-3d": theta_grid(PRISMATIC_3D, (2**10,))}
    filt = QuadratureFilter((FIXED_3D, PRISMATIC_3D), noise=NOISE, grids=grids)
    state, _ = run_filter(filt, jax.random.key(0), TARGETS, obs)
    lz = np.asarray(filt.log_evidence(state), float)
    assert np.all(np.isfinite(lz)), lz
    post = np.asarray(filt.posterior(state), float)
    assert np.all(np.isfinite(post)) and post.sum() == pytest.approx(1.0, abs=1e-5)
    fixed = np.sum(-0.5 * np.sum(obs**2, 1) / SIGMA_O**2 - 1.5 * np.log(2 * np.pi * SIGMA_O**2))
    assert lz[0] == pytest.approx(fixed, rel=1e-5)
