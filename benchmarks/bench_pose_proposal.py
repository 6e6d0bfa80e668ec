"""The adapted proposal under an observed orientation, against the bootstrap (issue #23).

A turning grasp's closed form no longer integrates the orientation factor. The candidate
kept the position-adapted draw of the leaf angle and multiplied its weight by
p(q | R(θ, x)) of the drawn angle (unbiased, not exact): registered here as the proposal
``"adapted-weighted"``. The bank ships the other choice — the transition (bootstrap) for
a turning type (``docs/spatial.md``, "Orientation in the bank"), so with the orientation on
``"adapted"`` is the bootstrap for the lid. This measures log Ẑ of a lid with a known axis
(θ = (r, α₀) uniform; the test's data, tests/inference/test_bank_pose.py) by the three,
position only and with σ_rot = 5°, against the NumPy quadrature
(tests/oracles/numpy_pose_evidence.py, with the orientation) — the baseline is the same
run's bootstrap.

    PYTHONPATH=. python benchmarks/bench_pose_proposal.py [--particles 1000 10000] [--reps 8]
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from tests.inference.test_bank_pose import LID_RANGE, fixed_axis_prior, lid_data
from tests.oracles.numpy_pose_evidence import hinge_log_evidence


def _register_weighted() -> None:
    """``proposal="adapted-weighted"``: the position-adapted draw, its weight times the
    orientation likelihood of the drawn configuration (the candidate that lost)."""
    from mechppl.inference import bank_checks, bank_kernels
    from mechppl.inference.bank_pose import rotation_log_lik, split

    def builder(bank, h):
        kind = bank.types[h]

        def propagate(key, theta, x, target, obs):
            pos, q = split(bank, obs)
            x, w = bank_kernels._adapted_draws(
                bank, kind, key, theta, x, target, pos, bank.observation
            )
            x, w = x.astype(theta.dtype), w.astype(theta.dtype)
            if q is not None:
                w = w + rotation_log_lik(bank, kind, theta, x, q)
            ll = bank_kernels._observation_log_lik(bank, kind, theta, x, obs, target)
            return x, w, ll

        return bank_kernels.Proposal("adapted-weighted", True, propagate, bank_kernels._never)

    bank_kernels.register_proposal("adapted-weighted", builder)
    check = bank_checks._check_spatial

    def allow(bank, types, obs_model):  # the 3-D check names the built-in two only
        if bank.proposal != "adapted-weighted":
            check(bank, types, obs_model)

    bank_checks._check_spatial = allow


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--particles", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--reps", type=int, default=8)
    args = ap.parse_args(argv)
    from mechppl.inference.smc import ParticleBank
    from mechppl.models.spatial import REVOLUTE_3D

    _register_weighted()
    d = lid_data()
    t0 = time.perf_counter()
    exact = hinge_log_evidence((1, 0, 0), d.targets, d.obs, *d.sigmas, LID_RANGE)
    print(f"quadrature log Z (with orientation) = {exact:.4f} ({time.perf_counter() - t0:.1f} s)")
    print("| particles | orientation | proposal | log Ẑ (mean ± se) | − exact | replicate SD | s |")
    print("|---|---|---|---|---|---|---|")
    for n in args.particles:
        for sd in (None, 5.0):
            for prop in ("bootstrap", "adapted", "adapted-weighted"):
                bank = ParticleBank(
                    (REVOLUTE_3D,),
                    n,
                    noise=d.noise,
                    priors=(fixed_axis_prior(),),
                    proposal=prop,
                    orientation_sigma_deg=sd,
                )
                obs = d.obs if sd else d.obs[:, :3]
                t0 = time.perf_counter()
                st, _ = bank.run_replicates(jax.random.key(0), d.targets, obs, args.reps)
                lz = np.asarray(bank.log_evidence(st), float)[0]
                dt = time.perf_counter() - t0
                se = lz.std(ddof=1) / np.sqrt(len(lz))
                off = f"{lz.mean() - exact:+.3f}" if sd else "—"
                print(
                    f"| {n} | {'5°' if sd else 'off'} | {prop} | {lz.mean():.3f} ± {se:.3f} | "
                    f"{off} | {lz.std(ddof=1):.3f} | {dt:.1f} |"
                )


if __name__ == "__main__":
    main()
