"""The NumPyro programs (SPEC §5): datasets by Predictive, log density by hand."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro.handlers import substitute
from numpyro.infer.util import log_density
from scipy import stats

from mechppl.models import Noise, get_instance, mechanism_program, simulate_dataset
from mechppl.models.registry import FIXED, LATCH1, PRISMATIC, REVOLUTE

TARGETS = np.array([[0.12, 0.0], [0.12, 0.12], [-0.12, 0.12]])
NOISE = Noise(0.02, 0.03)


def _revolute_nominal_numpy(theta, alpha, target):
    r, a0 = theta
    p = -r * np.array([np.cos(a0), np.sin(a0)])
    goal = np.arctan2(target[1] - p[1], target[0] - p[0])
    err = (goal - alpha + np.pi) % (2 * np.pi) - np.pi
    return alpha + np.clip(err, -0.5 / r, 0.5 / r)


def test_log_density_equals_hand_written_scipy_revolute(key):
    """log p(θ, x_1:T, o_1:T) from NumPyro equals the same density written out with SciPy."""
    theta = np.array([0.3, 0.4])
    xs = np.array([[0.35], [0.5], [0.9]])
    obs = np.array([[0.01, 0.02], [0.03, 0.05], [0.0, 0.1]])
    lp, _ = log_density(
        substitute(mechanism_program, data={"theta": jnp.asarray(theta), "x": jnp.asarray(xs)}),
        (REVOLUTE, jnp.asarray(TARGETS), NOISE),
        {"obs": jnp.asarray(obs)},
        {},
    )
    ref = stats.uniform(0.05, 0.75).logpdf(theta[0]) + stats.uniform(-np.pi, 2 * np.pi).logpdf(
        theta[1]
    )
    r, a0 = theta
    p = -r * np.array([np.cos(a0), np.sin(a0)])
    x_prev = a0
    for x, o, t in zip(xs[:, 0], obs, TARGETS, strict=True):
        nom = _revolute_nominal_numpy(theta, x_prev, t)
        ref += stats.norm(nom, NOISE.sigma_trans / r).logpdf(x)
        h = p + r * np.array([np.cos(x), np.sin(x)])
        ref += stats.norm(h, NOISE.sigma_obs).logpdf(o).sum()
        x_prev = x
    assert float(lp) == pytest.approx(ref, abs=2e-3)


def test_log_density_latch_and_fixed(key):
    mech = get_instance("table-3.2/latch-1")
    th = np.asarray(mech.theta)
    xs = np.array([[0.0, 0.08], [0.02, 0.06], [0.03, 0.07]])
    obs = np.zeros((3, 2))
    lp, _ = log_density(
        substitute(mechanism_program, data={"theta": jnp.asarray(th), "x": jnp.asarray(xs)}),
        (LATCH1, jnp.asarray(TARGETS), NOISE),
        {"obs": jnp.asarray(obs)},
        {},
    )
    ref = np.log(1 / 0.75) + np.log(1 / (2 * np.pi)) + np.log(1 / 0.10)
    x_prev = np.asarray(mech.start())
    # the model's step, jitted: eager, each latch step traces and compiles its sub-step
    # loop anew (seconds a call); jitted it compiles once for the three steps
    step = jax.jit(LATCH1.step)
    for x, o, t in zip(xs, obs, TARGETS, strict=True):
        nom = np.asarray(step(jnp.asarray(th), jnp.asarray(x_prev), jnp.asarray(t)))
        scale = np.array([NOISE.sigma_trans / (th[0] + nom[1]), NOISE.sigma_trans])
        ref += stats.norm(nom, scale).logpdf(x).sum()
        ref += (
            stats.norm(np.asarray(LATCH1.handle(jnp.asarray(th), jnp.asarray(x))), NOISE.sigma_obs)
            .logpdf(o)
            .sum()
        )
        x_prev = x
    assert float(lp) == pytest.approx(ref, abs=5e-3)
    # fixed: no latent at all, the evidence is the observation density at the origin
    lpf, _ = log_density(
        mechanism_program,
        (FIXED, jnp.asarray(TARGETS), NOISE),
        {"obs": jnp.asarray(obs + 0.01)},
        {},
    )
    assert float(lpf) == pytest.approx(stats.norm(0, 0.03).logpdf(0.01) * 6, abs=1e-4)


def test_predictive_datasets_have_the_right_law(key):
    """Predictive draws: shapes, and for prismatic the first observation's spread is
    σ_obs² + σ_trans² along the axis (β₁ ~ N(u·a, σ_trans²), θ uniform)."""
    out = simulate_dataset(key, PRISMATIC, TARGETS, NOISE, num_samples=4000)
    assert out["obs"].shape == (4000, 3, 2) and out["x"].shape == (4000, 3, 1)
    assert out["theta"].shape == (4000, 1)
    u = np.stack([np.cos(out["theta"][:, 0]), np.sin(out["theta"][:, 0])], 1)
    beta = out["x"][:, 0, 0]
    nominal = u @ TARGETS[0]
    z = (beta - nominal) / NOISE.sigma_trans
    assert abs(z.mean()) < 0.05 and z.std() == pytest.approx(1.0, rel=0.04)
    resid = out["obs"][:, 0] - beta[:, None] * u
    assert resid.std() == pytest.approx(NOISE.sigma_obs, rel=0.04)


def test_program_rejects_bad_input(key):
    with pytest.raises(ValueError, match="positive"):
        simulate_dataset(key, PRISMATIC, TARGETS, Noise(0.0, 0.01))
    with pytest.raises(ValueError, match="unknown mechanism type"):
        simulate_dataset(key, "hinge", TARGETS, NOISE)
    with pytest.raises(ValueError, match="outside the workspace"):
        simulate_dataset(key, PRISMATIC, [[0.5, 0.0]], NOISE)
    with pytest.raises(ValueError, match="shape"):
        log_density(
            mechanism_program,
            (PRISMATIC, jnp.asarray(TARGETS), NOISE),
            {"obs": jnp.zeros((2, 2))},
            {},
        )
