"""revolute-3d's evidence by Laplace importance sampling (``mechppl.inference.refine``;
issue #23; docs/spatial.md, "revolute-3d refined").

References that share no integrator with the sampler:

* a vertical hinge under a tight "vertical ± 0.5°" axis prior: its evidence is the planar
  revolute's over the same (r, α₀) box — the exact quadrature filter on the xy
  observations — times the z observations' N(0, σ_obs²) (the circle lies in z = 0), up to
  the prior's 0.25° spread against the data's few degrees (measured |Δ| ≤ 0.0094 nats at
  se 0.0064–0.0066; ``benchmarks/audit_refine_reference.py``);
* the same log under the uniform axis prior and under a broad "vertical ± 60°" cone:
  Z_uniform = 2 Z_cone E[(1/4π) / vMF(n)] over the cone's posterior (the axis's two signs,
  each of prior density 1/4π per unit area; the cone's draws reweighted), which checks the
  uniform run's two modes, each in its own chart, against the cone run's one.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.inference.marginal import step_log_lik
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.refine import refine_revolute_3d
from mechppl.inference.run import run_filter
from mechppl.metric import noise_free_handles
from mechppl.models import Mechanism, Noise, get_type
from mechppl.models.instances_3d import lift
from mechppl.models.observation import Gaussian
from mechppl.models.sphere import axis_prior, cone_concentration

S_T, S_O = 0.01, 0.01
R2, R3 = get_type("revolute"), get_type("revolute-3d")
N_DRAWS = 2**12


@pytest.fixture(scope="module")
def door():
    """12 pushes on a vertical door (r = 0.35 m, α₀ = 2.2) lifted to 3-D, σ_obs 1 cm."""
    rng = np.random.default_rng(7)
    tg = np.round(rng.uniform(-0.15, 0.15, (12, 3)), 3)
    ob = noise_free_handles(lift(Mechanism(R2, (0.35, 2.2))), tg) + rng.normal(0, S_O, (12, 3))
    q = QuadratureFilter(("revolute",), noise=Noise(S_T, S_O))
    st, _ = run_filter(q, jax.random.key(0), tg[:, :2], ob[:, :2])
    z = float(np.sum(-0.5 * ob[:, 2] ** 2 / S_O**2 - 0.5 * np.log(2 * np.pi * S_O**2)))
    return tg, ob, float(q.log_evidence(st)[0]) + z


def _starts(prior, tg, ob, n=8):
    """The n best of 4096 prior draws by likelihood (what the bank's heaviest are)."""
    th = prior.sample(jax.random.key(1), (4096,))
    f32 = jnp.float32
    ll = jax.vmap(
        lambda t: jnp.sum(
            jax.vmap(lambda a, o: step_log_lik(R3, t, a, o, S_T, Gaussian(S_O)))(
                jnp.asarray(tg, f32), jnp.asarray(ob, f32)
            )
        )
    )(th)
    return np.asarray(th)[np.argsort(-np.asarray(ll))[:n]]


def _refine(door, prior, seed=2):
    tg, ob, _ = door
    return refine_revolute_3d(
        R3, _starts(prior, tg, ob), tg, ob, S_T, Gaussian(S_O), jax.random.key(seed),
        prior=prior, n_draws=N_DRAWS,
    )  # fmt: skip


def test_a_vertical_cone_gives_the_planar_quadrature_evidence(door):
    r = _refine(door, R3.prior(axis=axis_prior((0, 0, 1), 0.5)))
    assert not r.unreliable and r.khat < 0.7 and r.ess > 0.2 * N_DRAWS, r
    assert abs(r.log_z - door[2]) < 4 * r.se + 0.01, (r.log_z, door[2], r.se)
    assert len(r.modes) >= 1
    n = np.asarray(R3.axes(jnp.asarray(r.modes[0]))[2])
    assert abs(n[2]) > math.cos(math.radians(1.0))  # the mode's axis vertical


def test_uniform_against_a_broad_cone_counts_both_signs_of_the_axis(door):
    """The uniform prior's two modes (n and −n), each carried by its own chart."""
    uni = _refine(door, R3.default_prior())
    kappa = cone_concentration(60.0, 0.95)
    cone = _refine(door, R3.prior(axis=axis_prior((0, 0, 1), 60.0)))
    # Z_uniform(n_z > 0) / Z_cone = E_cone posterior[(1/4π) / vMF(n)] (the cone's mass at
    # n_z < 0 is e^{−2κ} = 6e-6), from the cone's own weighted draws; the other sign: × 2
    n_z = np.cos(cone.theta[:, 0])
    log_vmf = math.log(kappa / (2 * math.pi * (1 - math.exp(-2 * kappa)))) + kappa * (n_z - 1)
    w = np.exp(cone.log_w)
    want = math.log(2) + math.log(np.sum(w * np.exp(-math.log(4 * math.pi) - log_vmf)))
    got = uni.log_z - cone.log_z
    assert abs(got - want) < 4 * math.hypot(uni.se, cone.se) + 0.03, (got, want, uni, cone)
    axes = np.array([np.asarray(R3.axes(jnp.asarray(m))[2]) for m in uni.modes])
    assert (axes[:, 2] > 0.99).any() and (axes[:, 2] < -0.99).any(), axes  # both signs


def test_refusals():
    tg = np.zeros((3, 3))
    with pytest.raises(ValueError, match="starts must be 1 to 16"):
        refine_revolute_3d(R3, np.zeros((0, 4)), tg, tg, S_T, Gaussian(S_O), jax.random.key(0))


def test_the_chart_round_trips_and_its_area_element_is_the_sphere_s():
    """φ ↦ (n, c, r) and back in a chart centred away from the pole (and at it): the same
    hinge to 1e-12; log |dμ/dφ| − log(dr/ds) against |∂n/∂v₁ × ∂n/∂v₂| by forward
    differentiation (the area the chart's square dv₁ dv₂ covers on S²)."""
    from mechppl.inference import refine as R

    @jax.jit
    def trip(base, phi, box):
        Q, b0 = R._base_of(base)
        chart = R._Chart(Q, b0)
        phi = phi.at[3].add(b0)
        theta, log_j, inside = R._from_chart(chart, phi, box)
        back, log_j2 = R._to_chart(chart, theta, box)
        J = jax.jacfwd(lambda v: R._chart_frame(Q, v)[0][:, 2])(phi[:2])  # (3, 2)
        return phi, back, log_j, log_j2, inside, J

    with jax.enable_x64(True):
        box = (jnp.asarray(0.05), jnp.asarray(0.8))
        for base in ([0.0, 0.0, 0.3, 1.0], [1.2, -2.0, 0.4, -0.5]):
            out = trip(jnp.asarray(base), jnp.asarray([0.3, -0.2, 0.7, 0.4]), box)
            phi, back, log_j, log_j2, inside, J = (np.asarray(a) for a in out)
            assert bool(inside)
            np.testing.assert_allclose(back, phi, atol=1e-12)
            assert float(log_j2) == pytest.approx(float(log_j), abs=1e-12)
            area = np.linalg.norm(np.cross(J[:, 0], J[:, 1]))
            s = float(phi[2])
            log_dr = math.log(0.75) - math.log1p(math.exp(-s)) - math.log1p(math.exp(s))
            assert float(log_j) - log_dr == pytest.approx(math.log(area), abs=1e-10)
