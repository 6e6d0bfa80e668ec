"""revolute-3d refined against an exact reference (docs/spatial.md, "revolute-3d refined").

Run:  PYTHONPATH=. python benchmarks/audit_refine_reference.py

A vertical door (r = 0.35 m, α₀ = 2.2) lifted to 3-D, 12 pushes uniform in ±0.15 m, σ_obs
1 cm (seed 7), filter σ_trans 1 cm. Under a "vertical ± 0.5°" and "± 0.1°" axis prior the
refined log evidence is compared with the planar quadrature filter's exact evidence on the
same (r, α₀) box plus the z observations' N(0, σ_obs²) (the circle lies in z = 0), for two
seeds of the sampler's draws. Prints per row: the cone, the seed, the seconds, the
difference [nats], its se, the Pareto k, the ESS and the number of modes.
"""

import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.marginal import step_log_lik
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.refine import refine_revolute_3d
from mechppl.inference.run import run_filter
from mechppl.metric import noise_free_handles
from mechppl.models import Mechanism, Noise, get_type
from mechppl.models.instances_3d import lift
from mechppl.models.observation import Gaussian
from mechppl.models.sphere import axis_prior


def main() -> None:
    warnings.simplefilter("ignore")
    R2, R3 = get_type("revolute"), get_type("revolute-3d")
    m3 = lift(Mechanism(R2, (0.35, 2.2)))
    rng = np.random.default_rng(7)
    tg = np.round(rng.uniform(-0.15, 0.15, (12, 3)), 3)
    ob = noise_free_handles(m3, tg) + rng.normal(0, 0.01, (12, 3))
    s_t, s_o = 0.01, 0.01
    q = QuadratureFilter(("revolute",), noise=Noise(s_t, s_o))
    st, _ = run_filter(q, jax.random.key(0), tg[:, :2], ob[:, :2])
    z = np.sum(-0.5 * ob[:, 2] ** 2 / s_o**2 - 0.5 * np.log(2 * np.pi * s_o**2))
    ref = float(q.log_evidence(st)[0]) + float(z)
    print(f"reference (planar quadrature + z): {ref:.6f} nats")
    print("| cone [°] | seed | s | log Z − ref | se | Pareto k | ESS | modes |")
    print("|---|---|---|---|---|---|---|---|")
    f32 = jnp.float32
    for within in (0.5, 0.1):
        prior = R3.prior(axis=axis_prior((0, 0, 1), within))
        th = prior.sample(jax.random.key(1), (4096,))
        ll = jax.vmap(
            lambda t: jnp.sum(
                jax.vmap(lambda a, o: step_log_lik(R3, t, a, o, s_t, Gaussian(s_o)))(
                    jnp.asarray(tg, f32), jnp.asarray(ob, f32)
                )
            )
        )(th)
        starts = np.asarray(th)[np.argsort(-np.asarray(ll))[:8]]
        for seed in (1, 2):
            t0 = time.perf_counter()
            r = refine_revolute_3d(
                R3, starts, tg, ob, s_t, Gaussian(s_o), jax.random.key(seed), prior=prior
            )
            print(
                f"| {within:g} | {seed} | {time.perf_counter() - t0:.1f} | {r.log_z - ref:+.4f} | "
                f"{r.se:.4f} | {r.khat:.2f} | {r.ess:.0f} | {len(r.modes)} |"
            )


if __name__ == "__main__":
    main()
