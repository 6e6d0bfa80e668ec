"""The spatial types (models/spatial.py) and the priors on S² (models/sphere.py).

References: the planar types' own ``step`` (the plane z = 0 is the special case), an
independent NumPy float64 kinematics by Rodrigues' formula (tests/oracles/numpy_spatial.py),
the von Mises–Fisher's analytic cone mass and mean cosine, and Monte Carlo with a binomial
tolerance.
"""

import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import numpy_spatial as ref
import pytest

import mechppl.models.spatial as spatial
from mechppl.models import (
    DEFAULT_CONTROLLER,
    FREE,
    PRISMATIC,
    REVOLUTE,
    THESIS_TYPES,
    Controller,
    Mechanism,
    batch_step,
    controller_flow,
    get_type,
    handles,
    nominal_step,
)
from mechppl.models.base import check_prior_anchored
from mechppl.models.spatial import FIXED_3D, FREE_3D, PRISMATIC_3D, REVOLUTE_3D, SPATIAL_TYPES
from mechppl.models.sphere import (
    AxisPrior,
    angles_from_axis,
    axis_from_angles,
    axis_prior,
    cone_concentration,
    cone_mass,
    frame,
    uniform_axis,
)

N = 500  # random cases per check
SHORT = Controller(delta=0.001, substeps=60)  # reach 6 cm: the clipped branch


def _uniform(key, shape, lo, hi):
    return np.asarray(jax.random.uniform(key, shape, minval=lo, maxval=hi), dtype=float)


# ------------------------------------------------------------------- the plane as a case
@pytest.mark.parametrize("controller", [DEFAULT_CONTROLLER, SHORT], ids=["reach", "short"])
def test_vertical_revolute_is_the_planar_revolute(controller):
    """revolute-3d with a vertical axis, targets in z = 0: the planar revolute's handles
    (x, y, 0) to 1e-6 m — tilt 0 at any azimuth, and the downward axis (tilt π) built from
    the same pivot by ``from_explicit``."""
    ks = jax.random.split(jax.random.PRNGKey(1), 5)
    th2 = np.asarray(REVOLUTE.default_prior().sample(ks[0], (N,)), float)
    az = _uniform(ks[1], (N,), -np.pi, np.pi)
    alpha = _uniform(ks[2], (N,), -np.pi, np.pi)
    tg = _uniform(ks[3], (N, 2), -0.3, 0.3)
    x2 = nominal_step(REVOLUTE, th2, alpha[:, None], tg, controller)
    want = np.concatenate([np.asarray(handles(REVOLUTE, th2, x2)), np.zeros((N, 1))], axis=1)
    tg3 = np.concatenate([tg, np.zeros((N, 1))], axis=1)
    # tilt 0: θ₃ = (0, any azimuth, r, α₀), the same configuration angle
    th3 = np.stack([np.zeros(N), az, th2[:, 0], th2[:, 1]], axis=1)
    x3 = nominal_step(REVOLUTE_3D, th3, alpha[:, None], tg3, controller)
    got = np.asarray(handles(REVOLUTE_3D, th3, x3))
    np.testing.assert_allclose(got, want, atol=1e-6)
    # tilt π: the same hinge seen from below. Its frame R(π, 0) is a half-turn about y,
    # (e₁, e₂) = (−e_x, e_y), so a planar angle α is π − α; from_explicit finds the same θ
    wrap = lambda a: (a + np.pi) % (2 * np.pi) - np.pi  # noqa: E731
    down = np.stack([np.full(N, np.pi), np.zeros(N), th2[:, 0], wrap(np.pi - th2[:, 1])], 1)
    for i in range(0, N, 100):
        p = REVOLUTE.explicit(th2[i])["pivot"]
        got_th = REVOLUTE_3D.from_explicit(pivot=(*p, 0.0), axis=(0, 0, -1))
        np.testing.assert_allclose(wrap(got_th - down[i]), 0.0, atol=1e-6)
    x3 = nominal_step(REVOLUTE_3D, down, wrap(np.pi - alpha)[:, None], tg3, controller)
    np.testing.assert_allclose(np.asarray(handles(REVOLUTE_3D, down, x3)), want, atol=1e-6)


@pytest.mark.parametrize("controller", [DEFAULT_CONTROLLER, SHORT], ids=["reach", "short"])
def test_horizontal_prismatic_is_the_planar_prismatic(controller):
    """prismatic-3d with a horizontal direction (tilt π/2, azimuth φ, and its reverse φ + π
    with β → −β), targets in z = 0: the planar prismatic's handles (x, y, 0) to 1e-6 m."""
    ks = jax.random.split(jax.random.PRNGKey(2), 3)
    phi = _uniform(ks[0], (N,), 0.0, np.pi)
    beta = _uniform(ks[1], (N,), -0.3, 0.3)
    tg = _uniform(ks[2], (N, 2), -0.3, 0.3)
    x2 = nominal_step(PRISMATIC, phi[:, None], beta[:, None], tg, controller)
    want = np.concatenate([np.asarray(handles(PRISMATIC, phi[:, None], x2)), np.zeros((N, 1))], 1)
    tg3 = np.concatenate([tg, np.zeros((N, 1))], axis=1)
    for sign, shift in ((1.0, 0.0), (-1.0, np.pi)):
        th3 = np.stack([np.full(N, np.pi / 2), phi + shift], axis=1)
        x3 = nominal_step(PRISMATIC_3D, th3, sign * beta[:, None], tg3, controller)
        got = np.asarray(handles(PRISMATIC_3D, th3, x3))
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_free_and_fixed_in_the_plane():
    """free-3d and fixed-3d with targets in z = 0: the planar free and fixed, (x, y, 0)."""
    ks = jax.random.split(jax.random.PRNGKey(3), 2)
    x = _uniform(ks[0], (N, 2), -0.2, 0.2)
    tg = _uniform(ks[1], (N, 2), -0.4, 0.4)
    for ctl in (DEFAULT_CONTROLLER, SHORT):
        want = np.asarray(nominal_step(FREE, np.zeros((N, 0)), x, tg, ctl))
        pad = np.zeros((N, 1))
        got = np.asarray(
            nominal_step(FREE_3D, np.zeros((N, 0)), np.c_[x, pad], np.c_[tg, pad], ctl)
        )
        np.testing.assert_allclose(got, np.c_[want, pad], atol=1e-6)
    h = np.asarray(handles(FIXED_3D, np.zeros((N, 0)), np.zeros((N, 0))))
    assert h.shape == (N, 3) and not h.any()


# ------------------------------------------------------------------ the NumPy reference
def _revolute_cases(n, seed, dtype):
    ks = jax.random.split(jax.random.PRNGKey(seed), 3)
    th = np.asarray(REVOLUTE_3D.default_prior().sample(ks[0], (n,)), float)
    alpha = _uniform(ks[1], (n,), -np.pi, np.pi)
    tg = _uniform(ks[2], (n, 3), -0.3, 0.3)
    return [jnp.asarray(a, dtype) for a in (th, alpha[:, None], tg)]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_revolute_against_rodrigues_reference(dtype):
    """handle(θ, α) and handle(step(θ, α, q)) against the NumPy Rodrigues reference on random
    θ (uniform axis), α and targets: 1e-12 m in float64, 2e-5 m in float32 (pushes whose
    unlimited turn is within 1e-3 rad of ±π — a tie the two sides may break apart — left
    out)."""
    with jax.enable_x64(dtype == "float64"):
        th, x, tg = _revolute_cases(N, 4, dtype)
        assert th.dtype == jnp.dtype(dtype)
        tol = 1e-12 if dtype == "float64" else 2e-5
        th_np, x_np, tg_np = (np.asarray(a, float) for a in (th, x, tg))
        h = np.asarray(handles(REVOLUTE_3D, th, x))
        for ctl in (DEFAULT_CONTROLLER, SHORT):
            x1 = np.asarray(batch_step(REVOLUTE_3D, ctl)(th, x, tg))
            assert x1.dtype == np.dtype(dtype)
            h1 = np.asarray(handles(REVOLUTE_3D, th, x1))
            kept = 0
            for i in range(N):
                np.testing.assert_allclose(
                    h[i], ref.revolute_handle(th_np[i], x_np[i, 0]), atol=tol
                )
                if abs(abs(ref.revolute_turn(th_np[i], x_np[i, 0], tg_np[i])) - np.pi) < 1e-3:
                    continue
                want = ref.revolute_push(th_np[i], x_np[i, 0], tg_np[i], ctl.reach)
                np.testing.assert_allclose(h1[i], want, atol=tol)
                kept += 1
            assert kept > 0.99 * N


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_prismatic_against_reference(dtype):
    """handle(step(θ, β, q)) against the NumPy reference on random directions, β, targets."""
    with jax.enable_x64(dtype == "float64"):
        ks = jax.random.split(jax.random.PRNGKey(5), 3)
        th = PRISMATIC_3D.default_prior().sample(ks[0], (N,)).astype(dtype)
        beta = jax.random.uniform(ks[1], (N, 1), dtype, -0.3, 0.3)
        tg = jax.random.uniform(ks[2], (N, 3), dtype, -0.3, 0.3)
        tol = 1e-12 if dtype == "float64" else 2e-6
        for ctl in (DEFAULT_CONTROLLER, SHORT):
            h1 = np.asarray(handles(PRISMATIC_3D, th, batch_step(PRISMATIC_3D, ctl)(th, beta, tg)))
            want = [
                ref.prismatic_push(np.asarray(th[i], float), float(beta[i, 0]), tg[i], ctl.reach)
                for i in range(N)
            ]
            np.testing.assert_allclose(h1, np.array(want), atol=tol)


@pytest.mark.parametrize("kind", [FREE_3D, REVOLUTE_3D, PRISMATIC_3D], ids=lambda k: k.name)
def test_closed_form_is_the_substepped_flow(kind):
    """SPEC §2: each ``step`` agrees with 100 calls of its ``substep`` to 1 mm."""
    ks = jax.random.split(jax.random.PRNGKey(6), 3)
    n = N
    th = kind.default_prior().sample(ks[0], (n,)) if kind.n_params else jnp.zeros((n, 0))
    x = jax.vmap(kind.start)(th)
    if kind is FREE_3D:
        x = jax.random.uniform(ks[1], (n, 3), minval=-0.15, maxval=0.15)
    tg = jax.random.uniform(ks[2], (n, 3), minval=-0.15, maxval=0.15)
    flow = jax.jit(
        jax.vmap(
            lambda t, xx, q: kind.handle(t, controller_flow(kind, t, xx, q, DEFAULT_CONTROLLER))
        )
    )
    closed = jax.vmap(lambda t, xx, q: kind.handle(t, kind.step(t, xx, q)))
    d = np.linalg.norm(np.asarray(flow(th, x, tg)) - np.asarray(closed(th, x, tg)), axis=1)
    assert d.max() < 1e-3


# ------------------------------------------------------------------- the priors on S²
def test_cone_concentration_closed_form():
    """κ(10°, 95 %) = −ln 0.05 / (1 − cos 10°) = 197.19 (e^{−2κ} negligible), and every
    solved κ gives back its cone mass; a cone wider than the uniform's 95 % one (154.16°)
    has no κ."""
    assert cone_concentration(10) == pytest.approx(
        -math.log(0.05) / (1 - math.cos(math.radians(10)))
    )
    assert cone_concentration(10) == pytest.approx(197.188, abs=1e-3)
    for psi in (1, 10, 45, 90, 120, 150):
        for m in (0.5, 0.95):
            if m > (1 - math.cos(math.radians(psi))) / 2 + 1e-9:
                assert cone_mass(cone_concentration(psi, m), psi) == pytest.approx(m, abs=1e-12)
    assert cone_mass(0.0, 60) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="uniform prior"):
        cone_concentration(155)
    with pytest.raises(ValueError, match="mass"):
        cone_concentration(10, 1.0)


@pytest.mark.parametrize(
    "mean, within",
    [((0, 0, 1), 10.0), ((1, 0, 0), 5.0), ((1, -2, 0.5), 45.0), ((0, 0, -1), 120.0)],
)
def test_axis_prior_cone_by_monte_carlo(mean, within):
    """95 % of 100 000 draws of ``axis_prior(mean, within)`` lie within ``within``° of the
    mean (binomial: |p̂ − 0.95| < 4 se, se = √(0.95·0.05/n) = 6.9e-4); their mean cosine to
    the mean is the Langevin coth κ − 1/κ (< 4 se); every draw is in the support with a
    finite log density."""
    n = 100_000
    prior = axis_prior(mean, within)
    draws = prior.sample(jax.random.PRNGKey(7), (n,))
    assert draws.shape == (n, 2)
    mu = np.asarray(mean, float) / np.linalg.norm(mean)
    u = np.asarray(axis_from_angles(draws[:, 0], draws[:, 1]), float)
    cos = u @ mu
    frac = np.mean(cos >= math.cos(math.radians(within)))
    assert abs(frac - 0.95) < 4 * math.sqrt(0.95 * 0.05 / n)
    kappa = float(prior.concentration)
    langevin = 1 / math.tanh(kappa) - 1 / kappa
    assert abs(cos.mean() - langevin) < 4 * cos.std() / math.sqrt(n)
    lp = np.asarray(prior.log_prob(draws))
    assert np.all(np.isfinite(lp))
    t, a = np.asarray(draws[:, 0]), np.asarray(draws[:, 1])
    assert t.min() >= 0 and t.max() <= np.pi and a.min() >= -np.pi and a.max() <= np.pi


@pytest.mark.parametrize("prior", [axis_prior(), axis_prior((1, 1, 0), 30), uniform_axis()])
def test_axis_prior_density_integrates_to_one(prior):
    """∫∫ exp(log_prob) dt da over [0, π] × [−π, π] = 1 (midpoint rule in float64, 1e-4),
    and −inf outside the support."""
    with jax.enable_x64(True):
        nt, na = 6000, 720
        t = (np.arange(nt) + 0.5) * np.pi / nt
        a = -np.pi + (np.arange(na) + 0.5) * 2 * np.pi / na
        tt, aa = np.meshgrid(t, a, indexing="ij")
        val = jnp.stack([jnp.asarray(tt.ravel()), jnp.asarray(aa.ravel())], -1)
        p = AxisPrior(np.asarray(prior.mean_direction), float(prior.concentration))
        total = float(jnp.sum(jnp.exp(p.log_prob(val)))) * (np.pi / nt) * (2 * np.pi / na)
    assert total == pytest.approx(1.0, abs=1e-4)
    out = jnp.array([[-0.1, 0.0], [3.2, 0.0], [1.0, 3.2]])
    assert np.all(np.isneginf(np.asarray(prior.log_prob(out))))


def test_uniform_axis_is_uniform():
    """Uniform on S²: cos(tilt) ~ U(−1, 1) and azimuth ~ U(−π, π) (means within 4 se)."""
    n = 100_000
    d = np.asarray(uniform_axis().sample(jax.random.PRNGKey(8), (n,)))
    se = math.sqrt(1 / 3 / n)
    assert abs(np.cos(d[:, 0]).mean()) < 4 * se
    assert abs(d[:, 1].mean()) < 4 * np.pi * se
    assert np.mean(d[:, 0] <= np.pi / 3) == pytest.approx(0.25, abs=4 * math.sqrt(0.25 * 0.75 / n))


def test_type_priors_in_their_own_names():
    """Each type's prior: event shape (n_params,), its draws anchored, the stated axis prior
    on the first two parameters and uniform boxes on the rest."""
    rev = REVOLUTE_3D.prior(axis=axis_prior((0, 0, 1), 10), r=(0.2, 0.4))
    assert rev.event_shape == (4,) and REVOLUTE_3D.default_prior().event_shape == (4,)
    assert PRISMATIC_3D.prior(direction=((1, 0, 0), 10)).event_shape == (2,)
    th = np.asarray(rev.sample(jax.random.PRNGKey(9), (N,)))  # the cases' shape: no recompile
    assert np.mean(th[:, 0] <= math.radians(10)) == pytest.approx(0.95, abs=4 * 0.0098)
    assert th[:, 2].min() >= 0.2 and th[:, 2].max() <= 0.4
    assert abs(th[:, 3]).max() <= np.pi
    assert np.isneginf(float(rev.log_prob(jnp.array([0.1, 0.0, 0.5, 0.0]))))  # r outside
    for kind in SPATIAL_TYPES:
        check_prior_anchored(kind)
        if kind.n_params:
            t = kind.default_prior().sample(jax.random.PRNGKey(10), (N,))
            h = handles(kind, t, t[:, 3:] if kind is REVOLUTE_3D else jnp.zeros((N, 1)))
            np.testing.assert_allclose(np.asarray(h), 0.0, atol=2e-6)
    with pytest.raises(ValueError, match="axis prior"):
        REVOLUTE_3D.prior(axis="vertical")


# ---------------------------------------------------------- explicit parameters, validation
def test_explicit_round_trip_and_refusals():
    """from_explicit ∘ explicit is the identity on the mechanism; impossible geometries say
    why."""
    th = REVOLUTE_3D.from_explicit(pivot=(0.0, 0.3, 0.0), axis=(1, 0, 0))  # a lid along x
    m = Mechanism(REVOLUTE_3D, th)
    e = REVOLUTE_3D.explicit(m.theta)
    np.testing.assert_allclose(e["pivot"], (0.0, 0.3, 0.0), atol=1e-6)  # float32
    np.testing.assert_allclose(e["axis"], (1.0, 0.0, 0.0), atol=1e-6)
    assert e["radius"] == pytest.approx(0.3) and e["tilt_deg"] == pytest.approx(90.0)
    np.testing.assert_allclose(REVOLUTE_3D.from_explicit(e["pivot"], e["axis"]), th, atol=1e-6)
    # the lid turns in the plane x = 0: a push up and back lifts the handle off z = 0
    h = np.asarray(m.handle(m.step(m.start(), jnp.array([0.05, 0.1, 0.1]))))
    assert abs(h[0]) < 1e-6 and h[2] > 0.05
    assert np.linalg.norm(h - np.array([0.0, 0.3, 0.0])) == pytest.approx(0.3, abs=1e-6)
    with pytest.raises(ValueError, match="off the circle's plane"):
        REVOLUTE_3D.from_explicit(pivot=(0.3, 0.0, 0.0), axis=(1, 0, 1))
    with pytest.raises(ValueError, match="not reachable"):
        REVOLUTE_3D.from_explicit(pivot=(0.3, 0.0, 0.0), axis=(0, 0, 1), radius=0.2)
    with pytest.raises(ValueError, match="nonzero direction"):
        REVOLUTE_3D.from_explicit(pivot=(0.3, 0.0, 0.0), axis=(0, 0, 0))
    with pytest.raises(ValueError, match="radius r must be positive"):
        Mechanism(REVOLUTE_3D, (0.0, 0.0, -0.1, 0.0))
    th = PRISMATIC_3D.from_explicit(direction=(0, 3, 4), point=(0, -0.3, -0.4))
    np.testing.assert_allclose(PRISMATIC_3D.explicit(th)["direction"], (0, 0.6, 0.8), atol=1e-6)
    with pytest.raises(ValueError, match="misses it"):
        PRISMATIC_3D.from_explicit(direction=(1, 0, 0), point=(0, 0.1, 0))
    with pytest.raises(ValueError, match=r"\(0, 0, 0\)"):
        FIXED_3D.from_explicit(position=(0, 0, 0.1))
    assert "direction=(0, 0.6, 0.8)" in Mechanism(PRISMATIC_3D, th).describe()


def test_locus_lies_on_the_mechanism():
    th = REVOLUTE_3D.from_explicit(pivot=(0.1, 0.2, -0.2), axis=(2, -1, 0))
    pivot, n, r = ref.revolute_geometry(th)
    pts = REVOLUTE_3D.locus(th)
    assert pts.shape == (200, 3)
    np.testing.assert_allclose(np.linalg.norm(pts - pivot, axis=1), r, atol=1e-6)
    np.testing.assert_allclose((pts - pivot) @ n, 0.0, atol=1e-6)
    line = PRISMATIC_3D.locus(np.array([0.3, 1.0]))
    np.testing.assert_allclose(np.cross(line, ref.direction(0.3, 1.0)), 0.0, atol=1e-6)
    assert FREE_3D.locus(()).shape == (8, 3) and FIXED_3D.locus(()).shape == (1, 3)


def test_chart_and_frame():
    """n(t, a) and back; R(t, a) a rotation with R e_z = n, R(0, a) = I, R(−t, a) = R(t, a + π)."""
    ks = jax.random.split(jax.random.PRNGKey(11), 2)
    t = _uniform(ks[0], (100,), 0.0, np.pi)
    a = _uniform(ks[1], (100,), -np.pi, np.pi)
    with jax.enable_x64(True):
        n = np.asarray(axis_from_angles(jnp.asarray(t), jnp.asarray(a)))
        t2, a2 = angles_from_axis(n)
        np.testing.assert_allclose(t2, t, atol=1e-12)
        np.testing.assert_allclose(a2, a, atol=1e-12)
        for ti, ai, ni in zip(t[:20], a[:20], n[:20], strict=True):
            R = np.asarray(frame(ti, ai))
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) == pytest.approx(1.0)
            np.testing.assert_allclose(R[:, 2], ni, atol=1e-12)
            np.testing.assert_allclose(frame(-ti, ai), frame(ti, ai + np.pi), atol=1e-12)
            np.testing.assert_array_equal(np.asarray(frame(0.0, ai)), np.eye(3))


# --------------------------------------------------------------------- registry and dim
def test_registry_and_dimension():
    """The spatial types are found by name (registered on import of their module) and by
    ``module:attr``; every planar type keeps dim 2 and its printed form."""
    for kind in SPATIAL_TYPES:
        assert get_type(kind.name) is kind and kind.dim == 3
    assert get_type("mechppl.models.spatial:REVOLUTE_3D") is REVOLUTE_3D
    assert spatial.SPATIAL_TYPES[2].name == "revolute-3d"
    for kind in THESIS_TYPES:
        assert kind.dim == 2 and "dim" not in repr(kind)
    with pytest.raises(ValueError, match=r"target must end in \(3,\)"):
        nominal_step(REVOLUTE_3D, np.zeros(4) + 0.1, np.zeros(1), np.zeros(2))


def test_docs_spatial_example_runs(capsys):
    """docs/spatial.md's first Python block runs as written and prints the lid's axis (the
    second, the pose model's, runs in tests/models/test_pose.py; the third, the loop's, in
    tests/studies/test_loop_3d.py; the fourth, orientation in the loop, in
    tests/inference/test_bank_pose.py)."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "spatial.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```", doc, re.S | re.M)
    assert len(blocks) == 4
    exec(compile(blocks[0], "docs/spatial.md", "exec"), {})
    out = capsys.readouterr().out
    assert "[1. 0. 0.] vMF about (0, 0, 1), κ = 197.2 (95 % within 10°)" in out


def test_check_anchored_in_three_dimensions():
    """A 3-D type whose start misses the origin, or whose handle is not (3,), is refused
    with the 3-D origin and shape in the message."""
    from dataclasses import dataclass, field

    from mechppl.models import MechanismType

    @dataclass(frozen=True)
    class Off(MechanismType):
        name: str = field(default="off-3d", init=False)
        dim: int = field(default=3, init=False)
        flat: bool = False

        def start(self, theta):
            return jnp.zeros((0,))

        def handle(self, theta, x):
            return jnp.array([0.0, 0.0]) if self.flat else jnp.array([0.0, 0.0, 0.01])

    with pytest.raises(ValueError, match=r"starts at \(0, 0, 0.01\), not \(0, 0, 0\)"):
        Mechanism(Off(), ())
    with pytest.raises(ValueError, match=r"shape \(3,\); got shape \(2,\)"):
        Mechanism(Off(flat=True), ())


def test_planar_filters_and_worlds_refuse_a_spatial_type():
    """The grid filter refuses a 3-D type by name, before any trace, instead of failing
    inside on a shape, and the quadrature filter a 3-D type it does not cover; the
    particle bank takes 3-D types (slice 3) but not mixed with planar ones
    (tests/inference/test_bank_3d.py), and the kinematic world runs them (slice 4:
    tests/studies/test_loop_3d.py)."""
    from mechppl.inference import GridFilter, ParticleBank
    from mechppl.inference.quadrature import QuadratureFilter
    from mechppl.models import Mechanism
    from mechppl.models.world import World

    door = Mechanism(REVOLUTE_3D, REVOLUTE_3D.from_explicit(pivot=(0, 0.4, 0), axis=(1, 0, 0)))
    msg = "works in the plane .* 'revolute-3d' is a 3-D type"
    with pytest.raises(ValueError, match=r"one dimension.*'revolute-3d' \(3-D\)"):
        ParticleBank(types=("revolute", REVOLUTE_3D), n_particles=8)
    with pytest.raises(ValueError, match="the grid filter " + msg):
        GridFilter([door])
    # the quadrature filter takes free-3d, fixed-3d, prismatic-3d (test_quadrature_3d.py)
    # and refuses revolute-3d, naming the particle bank
    with pytest.raises(ValueError, match="not revolute-3d .* use the particle bank"):
        QuadratureFilter(types=(REVOLUTE_3D,))
    assert World(door).dim == 3
