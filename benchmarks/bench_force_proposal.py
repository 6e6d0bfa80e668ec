"""The adapted proposal under an observed gripper force, against the bootstrap (#24 item 2).

The adapted proposal's closed forms integrate the position alone. The candidate keeps the
position-adapted draw x ~ q(x) ∝ p(x | θ, ·) p(o | x) and multiplies its weight by the
force density p(o_F | F(q, h(x))) at the drawn handle — a valid importance weight,
E_q[Ẑ_pos p(o_F | x)] = ∫ p(x | ·) p(o | x) p(o_F | x) dx — registered here as
``"adapted-weighted"``. The bank ships ``proposal="adapted"`` as the draw from the fused
position (``bank_kernels.fused_proposal``: below the cap the pair is one position
observation of σ = (σ_o⁻² + k_g² σ_F⁻²)^(−1/2), the increment exact). This measures log Ẑ
of a prismatic of given φ (the test's data, tests/inference/test_force_filters.py: 4
pushes, σ_o 1 cm, σ_F 0.5 N, k_g 300 N/m) and of a door of given θ (the same targets) by
the three, float64, against the grid filter at 0.5 mm cells (exact for this model to the
discretisation) — the baseline is the same run's bootstrap.

    PYTHONPATH=. python benchmarks/bench_force_proposal.py [--particles 1000 10000] [--reps 8]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def _register_weighted() -> None:
    """``proposal="adapted-weighted"``: the position-adapted draw, its weight times the
    force density of the drawn configuration."""
    from mechppl.inference import bank_kernels
    from mechppl.inference.bank_pose import force_part, split

    def builder(bank, h):
        kind, n = bank.types[h], bank.n_particles

        def propagate(key, theta, x, target, obs):
            pos, _ = split(bank, obs)
            x, w = bank_kernels._adapted_draws(
                bank, kind, key, theta, x, target, pos, bank.observation
            )
            x, w = x.astype(theta.dtype), w.astype(theta.dtype)
            hs = jax.vmap(kind.handle)(theta, x).reshape(n, kind.dim)
            w = w + bank.force.log_prob(force_part(bank, obs), hs, target).astype(w.dtype)
            ll = bank_kernels._observation_log_lik(bank, kind, theta, x, obs, target)
            return x, w, ll

        return bank_kernels.Proposal("adapted-weighted", True, propagate, bank_kernels._never)

    bank_kernels.register_proposal("adapted-weighted", builder)


def _revolute_case():
    """A door of given θ = (r 0.25 m, α₀ 0), the test's targets, its kinematic handles
    observed by ``Pose(1 cm, force=GF)`` (key 3): (mechanism, observations (4, 4))."""
    from mechppl.models import REVOLUTE, Mechanism
    from mechppl.models.simulate import handles, nominal_step
    from tests.inference.test_force_filters import TARGETS

    th = np.array([0.25, 0.0])
    x, hs = np.zeros(1), []
    for t in TARGETS:
        x = np.asarray(nominal_step(REVOLUTE, th, x[None], t), float)[0]
        hs.append(np.asarray(handles(REVOLUTE, th, x[None]), float).reshape(2))
    return Mechanism(REVOLUTE, th), np.array(hs)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--reps", type=int, default=8)
    args = ap.parse_args(argv)
    import numpyro.distributions as dist

    from mechppl.inference import GridFilter, ParticleBank, run_filter
    from mechppl.models import PRISMATIC, Gaussian, Mechanism, Noise
    from mechppl.models.pose import Pose
    from tests.inference.test_force_filters import GF, PHI, SO, TARGETS, _data

    _register_weighted()
    jax.config.update("jax_enable_x64", True)
    noise = Noise(0.01, SO)
    model = Pose(Gaussian(SO), force=GF)
    door, door_h = _revolute_case()
    door_obs = np.asarray(model.sample(jax.random.key(3), door_h, target=TARGETS), float)
    eps = 1e-7
    cases = [
        ("prismatic", Mechanism(PRISMATIC, (PHI,)), _data(2), [PHI]),
        ("revolute", door, door_obs, [0.25, 0.0]),
    ]
    for name, mech, obs, theta in cases:
        grid = GridFilter([mech], noise=noise, resolution=0.0005, margin=0.0, observation=model)
        exact = float(run_filter(grid, jax.random.key(0), TARGETS, obs)[0].log_evidence[0])
        print(f"\n{name}: grid (0.5 mm cells) log Z = {exact:.4f}")
        lo, hi = jnp.array(theta) - eps, jnp.array(theta) + eps
        prior = dist.Uniform(lo, hi).to_event(1)
        print(
            f"{'proposal':>17} {'particles':>9} {'mean log Z':>11} {'bias':>8} {'SD':>7} {'s':>6}"
        )
        for n in args.particles:
            for prop in ("bootstrap", "adapted", "adapted-weighted"):
                bank = ParticleBank(
                    (mech.kind,), n, noise=noise, priors=(prior,), observation=model,
                    proposal=prop, dtype="float64",
                )  # fmt: skip
                t0 = time.perf_counter()
                st, _ = bank.run_replicates(jax.random.key(1), TARGETS, obs, args.reps)
                lz = np.asarray(st.types[0].log_z, float)
                dt = time.perf_counter() - t0
                print(
                    f"{prop:>17} {n:>9} {lz.mean():>11.4f} {lz.mean() - exact:>8.3f} "
                    f"{lz.std(ddof=1):>7.3f} {dt:>6.1f}"
                )


if __name__ == "__main__":
    main()
