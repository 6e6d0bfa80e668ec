"""The one observation model (issue #9 item 4; SPEC §4, thesis Eq. 4.7).

Oracles: SciPy's multivariate normal and the analytic disc density 1/(π r²); numerical
integration over a grid; sample moments, the disc's radial CDF r²/R² (KS test) and the
exact old sampling expressions of the world, the grid filter and the particle bank.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from mechppl.inference.base import diagnose_unexplained, unexplained_log_lik
from mechppl.models import FREE, TABLE_3_2, Disc, Gaussian, Noise, World
from mechppl.models.observation import DiscDistribution, resolve_observation
from mechppl.models.program import mechanism_program, simulate_dataset
from mechppl.models.world import world_transition

KEY = jax.random.key(0)
RNG = np.random.default_rng(0)
OBS = RNG.normal(0.0, 0.05, (5, 3, 2))
HANDLE = RNG.normal(0.0, 0.05, (3, 2))
FULL = np.array([[0.004, 0.0015], [0.0015, 0.002]])


# ---------------------------------------------------------------------------- densities
@pytest.mark.parametrize("x64", [False, True])
@pytest.mark.parametrize("model", [Gaussian(0.03), Gaussian(cov=FULL)], ids=["iso", "full"])
def test_gaussian_log_prob_matches_scipy(model, x64):
    with jax.enable_x64(x64):
        dt = jnp.float64 if x64 else jnp.float32
        lp = model.log_prob(jnp.asarray(OBS, dt), jnp.asarray(HANDLE, dt))
        assert lp.shape == (5, 3) and lp.dtype == dt
        ref = np.array(
            [
                [
                    stats.multivariate_normal(HANDLE[j], model.matrix).logpdf(OBS[i, j])
                    for j in range(3)
                ]
                for i in range(5)
            ]
        )
        tol = 1e-12 if x64 else 2e-5
        np.testing.assert_allclose(np.asarray(lp, float), ref, rtol=tol, atol=tol)
        np.testing.assert_allclose(model.logpdf(OBS, HANDLE), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("x64", [False, True])
def test_disc_log_prob_is_the_analytic_density_on_the_closed_disc(x64):
    r = 0.25  # dyadic: the boundary points below are exact in float32 and float64
    model = Disc(r)
    with jax.enable_x64(x64):
        dt = jnp.float64 if x64 else jnp.float32
        h = jnp.asarray([0.5, -0.25], dt)
        obs = jnp.asarray(
            [[0.5, -0.25], [0.75, -0.25], [0.5, 0.0], [0.76, -0.25], [0.7, -0.1], [2.0, 2.0]], dt
        )
        lp = model.log_prob(obs, h)
        assert lp.dtype == dt
        inside = -math.log(math.pi * r**2)
        np.testing.assert_allclose(np.asarray(lp[:3], float), inside, rtol=1e-6)
        assert np.all(np.isneginf(np.asarray(lp[3:4])))
        d = np.linalg.norm(np.asarray(obs, float) - np.asarray(h, float), axis=-1)
        expect = np.where(d**2 <= r * r, inside, -np.inf)
        np.testing.assert_allclose(np.asarray(lp, float), expect, rtol=1e-6)
        # NumPy float64 version: the same closed disc
        np.testing.assert_allclose(model.logpdf(np.asarray(obs), np.asarray(h)), expect)


def test_log_prob_broadcasts_over_leading_axes():
    g, d = Gaussian(0.02), Disc(0.05)
    for m in (g, d):
        a = m.log_prob(jnp.asarray(OBS), jnp.asarray(HANDLE[0]))
        assert a.shape == (5, 3)
        b = m.log_prob(jnp.asarray(OBS[0, 0]), jnp.asarray(HANDLE))
        assert b.shape == (3,)
        assert m.logpdf(OBS, HANDLE).shape == (5, 3)
    # the isotropic Gaussian takes 3-D points too (tests/models/test_pose.py checks its
    # density against SciPy); a 4-vector, mixed dimensions and a 3-D disc are refused
    with pytest.raises(ValueError, match=r"points \(…, 2\) or \(…, 3\)"):
        g.log_prob(jnp.zeros(4), jnp.zeros(4))
    with pytest.raises(ValueError, match=r"of one dimension"):
        g.log_prob(jnp.zeros(3), jnp.zeros(2))
    with pytest.raises(ValueError, match=r"points \(…, 2\) \[m\]"):
        d.log_prob(jnp.zeros(3), jnp.zeros(3))
    with pytest.raises(ValueError, match=r"points \(…, 2\) \[m\]"):
        Gaussian(cov=FULL).log_prob(jnp.zeros(3), jnp.zeros(3))


@pytest.mark.parametrize(
    "model", [Gaussian(0.05), Gaussian(cov=FULL), Disc(0.07)], ids=["iso", "full", "disc"]
)
def test_density_integrates_to_one(model):
    # midpoint rule over a square holding > 1 − 1e-9 of the mass (≥ 6 σ on every axis)
    h = 0.001
    xs = np.arange(-0.4, 0.4, h) + h / 2
    grid = np.stack(np.meshgrid(xs, xs, indexing="ij"), -1)
    centre = np.array([0.01, -0.02])
    jax_total = float(jnp.sum(jnp.exp(model.log_prob(jnp.asarray(grid), jnp.asarray(centre)))))
    np_total = float(np.sum(np.exp(model.logpdf(grid, centre))))
    # the disc's edge cells make an O((h/r)^1.3) error; the Gaussian is smooth
    tol = 2e-3 if isinstance(model, Disc) else 1e-6
    assert np_total * h * h == pytest.approx(1.0, abs=tol)
    assert jax_total * h * h == pytest.approx(1.0, abs=max(tol, 1e-4))


# ---------------------------------------------------------------------------- sampling
def test_gaussian_sample_is_exactly_the_old_expression():
    """The world's, the grid's and the bank's draw: ``h + σ · normal(key, shape, dtype)``."""
    for s in (0.01, 0.1, 0.0, 0.037):
        g = Gaussian(s)
        for i in range(5):
            k = jax.random.key(i)
            h = jnp.asarray(RNG.normal(0, 0.1, 2), jnp.float32)
            old = h + s * jax.random.normal(k, (2,), dtype=h.dtype)
            np.testing.assert_array_equal(np.asarray(g.sample(k, h)), np.asarray(old))
            hb = jnp.asarray(HANDLE, jnp.float32)
            oldb = hb + s * jax.random.normal(k, hb.shape, hb.dtype)
            np.testing.assert_array_equal(np.asarray(g.sample(k, hb)), np.asarray(oldb))
    with jax.enable_x64(True):
        h = jnp.asarray([0.1, 0.2], jnp.float64)
        old = h + 0.01 * jax.random.normal(KEY, (2,), h.dtype)
        out = Gaussian(0.01).sample(KEY, h)
        assert out.dtype == jnp.float64
        np.testing.assert_array_equal(np.asarray(out), np.asarray(old))


def test_disc_sample_is_exactly_the_banks_old_draw():
    r = 0.03
    for i in range(5):
        k = jax.random.key(i)
        h = jnp.asarray(RNG.normal(0, 0.1, 2), jnp.float32)
        ku, kr = jax.random.split(k)
        ang = jax.random.uniform(ku, (), h.dtype, 0.0, 2 * jnp.pi)
        rad = r * jnp.sqrt(jax.random.uniform(kr, (), h.dtype))
        old = h + rad * jnp.stack([jnp.cos(ang), jnp.sin(ang)])
        np.testing.assert_array_equal(np.asarray(Disc(r).sample(k, h)), np.asarray(old))


def test_gaussian_sample_moments():
    n = 200_000
    for model in (Gaussian(0.02), Gaussian(cov=FULL)):
        h = jnp.broadcast_to(jnp.asarray([0.1, -0.05]), (n, 2))
        x = np.asarray(model.sample(jax.random.key(1), h), float)
        se = np.sqrt(np.diag(model.matrix) / n)
        np.testing.assert_allclose(x.mean(0), [0.1, -0.05], atol=5 * se.max())
        np.testing.assert_allclose(np.cov(x.T), model.matrix, rtol=0.02, atol=0.02 * FULL.max())


def test_disc_samples_are_uniform_on_the_disc():
    r, n = 0.03, 20_000
    h = jnp.broadcast_to(jnp.asarray([0.1, -0.05]), (n, 2))
    x = np.asarray(Disc(r).sample(jax.random.key(2), h), float) - np.array([0.1, -0.05])
    d = np.linalg.norm(x, axis=1)
    assert np.all(d <= r * (1 + 1e-6))
    # uniform over the area: P(‖o − h‖ ≤ ρ) = ρ²/r²; the angle is uniform
    assert stats.kstest(d, lambda rho: np.clip(rho / r, 0, 1) ** 2).pvalue > 1e-3
    ang = np.arctan2(x[:, 1], x[:, 0])
    assert stats.kstest(ang, stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue > 1e-3
    np.testing.assert_allclose(x.mean(0), 0.0, atol=5 * r / 2 / math.sqrt(n))


# ----------------------------------------------------------------------- NumPyro form
@pytest.mark.parametrize(
    "model", [Gaussian(0.02), Gaussian(cov=FULL), Disc(0.06)], ids=["iso", "full", "disc"]
)
def test_numpyro_distribution_matches_log_prob(model):
    h = jnp.asarray(HANDLE)
    d = model.distribution(h)
    assert d.event_shape == (2,) and d.batch_shape == (3,)
    obs = jnp.asarray(OBS)
    np.testing.assert_allclose(
        np.asarray(d.log_prob(obs)), np.asarray(model.log_prob(obs, h)), rtol=1e-5, atol=1e-5
    )
    s = d.sample(KEY, (4,))
    assert s.shape == (4, 3, 2)
    if isinstance(model, Disc):
        assert isinstance(d, DiscDistribution)
        np.testing.assert_array_equal(np.asarray(d.sample(KEY)), np.asarray(model.sample(KEY, h)))
        assert np.all(np.isfinite(np.asarray(d.log_prob(s))))
        # a pytree: it crosses jit as an argument
        out = jax.jit(lambda dd, o: dd.log_prob(o))(d, obs)
        np.testing.assert_array_equal(np.asarray(out), np.asarray(d.log_prob(obs)))


def test_program_with_disc_observations():
    tg = np.array([[0.12, 0.0], [0.12, 0.12], [0.0, 0.12]])
    disc = Disc(0.02)
    ds = simulate_dataset(KEY, FREE, tg, Noise(0.01, 0.01), num_samples=50, observation=disc)
    # free: the configuration is the handle position
    d = np.linalg.norm(ds["obs"] - ds["x"], axis=-1)
    assert np.all(d <= 0.02 * (1 + 1e-6)) and d.max() > 0.01
    from numpyro.infer.util import log_density

    lp, _ = log_density(
        mechanism_program,
        (FREE, jnp.asarray(tg), Noise(0.01, 0.01), jnp.asarray(ds["obs"][0])),
        {"observation": disc},
        {"x": jnp.asarray(ds["x"][0])},
    )
    lp_gauss, _ = log_density(
        mechanism_program,
        (FREE, jnp.asarray(tg), Noise(0.01, 0.01), jnp.asarray(ds["obs"][0])),
        {},
        {"x": jnp.asarray(ds["x"][0])},
    )
    lp_x = lp_gauss - float(
        jnp.sum(Gaussian(0.01).log_prob(jnp.asarray(ds["obs"][0]), jnp.asarray(ds["x"][0])))
    )
    assert float(lp) == pytest.approx(float(lp_x) + 3 * disc.log_density, rel=1e-5)
    with pytest.raises(ValueError, match="disagree"):
        simulate_dataset(KEY, FREE, tg, Noise(0.01, 0.01), observation=Gaussian(0.02))


# ------------------------------------------------------------------------ validation
def test_validation_errors():
    for bad in (-0.01, float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="sigma must be a finite, non-negative number"):
            Gaussian(bad)
    with pytest.raises(ValueError, match="exactly one of sigma"):
        Gaussian()
    with pytest.raises(ValueError, match="exactly one of sigma"):
        Gaussian(0.1, cov=np.eye(2))
    with pytest.raises(ValueError, match="single number"):
        Gaussian(np.array([0.1, 0.2]))
    with pytest.raises(ValueError, match="single number"):
        Gaussian(True)
    with pytest.raises(ValueError, match="number of metres"):
        Gaussian("0.1")
    with pytest.raises(ValueError, match="positive definite"):
        Gaussian(cov=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(ValueError, match="positive definite"):
        Gaussian(cov=0.0)
    with pytest.raises(ValueError, match="symmetric"):
        Gaussian(cov=[[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(ValueError, match=r"finite \(2, 2\) matrix"):
        Gaussian(cov=np.eye(3))
    with pytest.raises(ValueError, match=r"finite \(2, 2\) matrix"):
        Gaussian(cov=[[np.nan, 0.0], [0.0, 1.0]])
    for bad in (0.0, -0.03, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="radius must be a positive finite number"):
            Disc(bad)
    with pytest.raises(ValueError, match="no single sigma"):
        _ = Gaussian(cov=FULL).sigma
    noiseless = Gaussian(0.0)  # a noiseless world samples the handle itself ...
    np.testing.assert_array_equal(np.asarray(noiseless.sample(KEY, jnp.ones(2))), [1.0, 1.0])
    for f in (  # ... but has no density
        lambda: noiseless.log_prob(jnp.zeros(2), jnp.zeros(2)),
        lambda: noiseless.logpdf(np.zeros(2), np.zeros(2)),
        lambda: noiseless.distribution(jnp.zeros(2)),
        noiseless.unexplained_floor,
    ):
        with pytest.raises(ValueError, match="noiseless"):
            f()
    with pytest.raises(ValueError, match="concrete"):
        jax.jit(lambda s: Gaussian(s).sigma)(0.1)


def test_hashable_equal_and_static_under_jit():
    assert Gaussian(0.01) == Gaussian(0.01) and hash(Gaussian(0.01)) == hash(Gaussian(0.01))
    assert Gaussian(cov=np.eye(2)) == Gaussian(1.0) and Gaussian(cov=0.25) == Gaussian(0.5)
    assert Gaussian(cov=FULL) == Gaussian(cov=FULL.tolist())
    assert hash(Gaussian(cov=FULL)) == hash(Gaussian(cov=FULL.copy()))
    assert Gaussian(0.01) != Gaussian(0.02) and Gaussian(0.03) != Disc(0.03)
    assert Disc(0.03) == Disc(np.float64(0.03)) and hash(Disc(0.03)) == hash(Disc(0.03))
    assert len({Gaussian(0.01), Gaussian(0.01), Disc(0.01), Disc(0.01)}) == 2
    assert Gaussian(cov=np.eye(2)).isotropic and not Gaussian(cov=FULL).isotropic
    np.testing.assert_array_equal(Gaussian(0.5).matrix, 0.25 * np.eye(2))
    traces = []

    def f(model, o):
        traces.append(model)
        return model.log_prob(o, jnp.zeros(2))

    jf = jax.jit(f, static_argnums=0)
    jf(Gaussian(0.01), jnp.ones(2))
    jf(Gaussian(0.01), jnp.zeros(2))
    jf(Disc(0.01), jnp.zeros(2))
    assert len(traces) == 2  # equal models share one compilation


def test_descriptions_floors_and_diagnosis():
    assert str(Gaussian(0.01)) == "gaussian (sigma_obs = 0.01 m)"
    assert Disc(0.03).describe() == "disc (radius 0.03 m)"
    assert repr(Gaussian(0.01)) == "Gaussian(0.01)" and repr(Disc(0.03)) == "Disc(0.03)"
    assert "cov = [[0.004, 0.0015], [0.0015, 0.002]] m²" in str(Gaussian(cov=FULL))
    assert Gaussian(0.01).unexplained_floor() == float(unexplained_log_lik(0.01))
    assert Gaussian(0.01).unexplained_floor() == pytest.approx(-6.44, abs=0.01)
    assert Disc(0.03).unexplained_floor() == -math.log(math.pi * 0.03**2) - 1.0
    # the full-covariance floor: Mahalanobis d² is χ²(2) too
    full = Gaussian(cov=FULL)
    lp0 = float(full.logpdf(np.zeros(2), np.zeros(2)))
    assert full.unexplained_floor() == pytest.approx(lp0 + math.log(1e-6))
    msg = diagnose_unexplained(np.int32(1), np.int32(4), Gaussian(0.1))
    assert "1 of 4 observations" in msg and "(sigma_obs = 0.1 m, tail 1e-06)" in msg
    msg = diagnose_unexplained(np.array([0, 2]), np.array([4, 4]), Disc(0.03))
    assert "in 1 of 2 runs" in msg and "(disc radius 0.03 m)" in msg


def test_resolve_observation_precedence():
    assert resolve_observation(None, 0.01, "x") == Gaussian(0.01)
    assert resolve_observation(Gaussian(0.01), 0.01, "x") == Gaussian(0.01)
    assert resolve_observation(Disc(0.03), 0.01, "x") == Disc(0.03)  # sigma_obs unused
    with pytest.raises(ValueError, match=r"Gaussian\(sigma\) or Disc\(radius\)"):
        resolve_observation("disc", 0.01, "x")
    with pytest.raises(ValueError, match="disagree"):
        resolve_observation(Gaussian(0.02), 0.01, "the world")
    with pytest.raises(ValueError, match="isotropic"):
        resolve_observation(Gaussian(cov=FULL), 0.01, "the world")


# ------------------------------------------------------------------------------ world
def test_world_with_disc_observations_stays_within_the_radius():
    m = TABLE_3_2[2]
    tg = np.array([[0.12, 0.0], [0.12, 0.12], [0.0, 0.12], [-0.1, 0.05]] * 10)
    w = World(m, noise=Noise(0.01, 0.01), observation=Disc(0.03))
    run = w.run(jax.random.key(3), tg)
    d = np.linalg.norm(run.observations - run.handles[1:], axis=1)
    assert np.all(d <= 0.03 * (1 + 1e-5)) and d.max() > 0.015
    x1, o1 = w.step(KEY, w.start(), jnp.asarray([0.12, 0.0]))
    xr, orf = world_transition(
        m.kind,
        w.controller,
        KEY,
        m.theta_array,
        w.start(),
        jnp.asarray([0.12, 0.0]),
        0.01,
        Disc(0.03),
    )
    np.testing.assert_allclose(np.asarray(o1), np.asarray(orf), atol=1e-7)  # jit vs eager


def test_world_observation_default_and_precedence():
    m = TABLE_3_2[2]
    assert World(m).observation == Gaussian(0.01)
    assert World(m, observation=Gaussian(0.01)) == World(m)
    tg = np.array([[0.12, 0.0], [0.12, 0.12]])
    a = World(m, observation=Gaussian(0.01)).run(KEY, tg).observations
    np.testing.assert_array_equal(a, World(m).run(KEY, tg).observations)
    assert World(m, noise=Noise(0.0, 0.0)).observation == Gaussian(0.0)
    with pytest.raises(ValueError, match="disagree"):
        World(m, observation=Gaussian(0.02))
    with pytest.raises(ValueError, match=r"Gaussian\(sigma\) or Disc\(radius\)"):
        World(m, observation="disc")
    with pytest.raises(ValueError, match="observation model"):
        world_transition(
            m.kind, World(m).controller, KEY, m.theta_array, m.start(), jnp.zeros(2), 0.0, 0.01
        )
