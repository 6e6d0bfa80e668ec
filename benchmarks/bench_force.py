"""Position only against position + force on physics-world logs (#24 item 2, "Must show").

Two mechanisms in the ideal physics world (MuJoCo; gripper 2000 N/m, cap 20 N): a door with
a closing spring (``revolute-spring``, pivot (0, 0.3) m, k_s = 100 N/m) and a drawer with an
end stop (``prismatic-stops``, φ = 0, stops −0.25 / +0.06 m) — and a drawer with dry
friction (``prismatic-friction``, φ = 0.3 rad, F_c = 6 N), its log from the type's own
quasi-static motion (MuJoCo's ``frictionloss`` creeps; docs/physics_types.md), the force
the gripper's spring law at the resting handle, with the same noises. Each is pushed to the same
``--pushes`` random workspace targets; the world observes the handle (σ_o 1 cm) and the
gripper's force at rest (σ_F 0.5 N, ``Pose(position, force=GripperForce(...))``). The
particle bank (bootstrap, ``--particles`` per type, σ_trans ``--sigma-trans``) runs over
{plain, physics type} per mechanism, once on the positions alone (the baseline, the same
run) and once with the force, ``--reps`` seeds each. Printed per mechanism and mode: the
log Bayes factor physics-type vs plain after each push (mean over seeds), the first push
with BF ≥ 10 on every seed, and the physics parameter's error at the end (posterior mean
of the physics type over its particles: k_s, the stop at +x with mirrored axes folded).

    PYTHONPATH=. python benchmarks/bench_force.py [--pushes 10] [--particles 4000]
        [--reps 3] [--sigma-trans 0.005] [--rejuvenation none|jitter]
        [--proposal bootstrap|adapted]
"""

from __future__ import annotations

import argparse
import math
import time

import jax
import numpy as np


def _stiffness(theta, w) -> float:
    """The posterior mean of k_s [N/m] = exp(log_k) (θ = (r, α₀, log_k))."""
    return float(np.sum(w * np.exp(theta[:, 2])))


def _far_stop(theta, w) -> float:
    """The posterior mean of the stop on the true drawer's +x side [m]: θ = (φ, β_min,
    β_max) with φ ∈ [0, π), and a particle near φ = π is the same drawer mirrored
    ((φ + π, −β_max, −β_min)), whose +x stop is −β_min — folded before averaging."""
    mirrored = theta[:, 0] > math.pi / 2
    return float(np.sum(w * np.where(mirrored, -theta[:, 1], theta[:, 2])))


def _friction(theta, w) -> float:
    """The posterior mean of F_c [N] (θ = (φ, F_c))."""
    return float(np.sum(w * theta[:, 1]))


def _model_log(mech, tg, gf, key: int) -> np.ndarray:
    """Observations (T, 4) of ``mech``'s own quasi-static motion (the type's closed form,
    :func:`mechppl.metric.noise_free_handles`; MuJoCo's frictionloss creeps and is not the
    reference for dry friction, docs/physics_types.md): the handle + N(0, 1 cm²), the
    gripper's force at rest F(q, h) + N(0, σ_F²)."""
    from mechppl.metric import noise_free_handles

    rng = np.random.default_rng(key)
    h = noise_free_handles(mech, tg)
    f = np.asarray(gf.force(h, tg), float)
    return np.concatenate(
        [h + rng.normal(0, 0.01, h.shape), f + rng.normal(0, gf.sigma_force, f.shape)], -1
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pushes", type=int, default=10)
    ap.add_argument("--particles", type=int, default=4000)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--sigma-trans", type=float, default=0.005)
    ap.add_argument("--sigma-force", type=float, default=0.5)
    ap.add_argument("--rejuvenation", choices=("none", "jitter"), default="none")
    ap.add_argument("--proposal", choices=("bootstrap", "adapted"), default="bootstrap")
    args = ap.parse_args(argv)
    from mechppl.inference import ParticleBank
    from mechppl.models import Mechanism, Noise, get_type
    from mechppl.models.force import GripperForce
    from mechppl.models.observation import Gaussian
    from mechppl.models.pose import Pose
    from mechppl.physics import PhysicsWorld

    gf = GripperForce(2000.0, 20.0, args.sigma_force)
    pose = Pose(Gaussian(0.01), force=gf)
    tg = np.random.default_rng(5).uniform(-0.15, 0.15, (args.pushes, 2))
    spring, stops = get_type("revolute-spring"), get_type("prismatic-stops")
    fric = get_type("prismatic-friction")
    cases = [
        ("door + spring", Mechanism(spring, spring.from_explicit((0.0, 0.3), 100.0)),
         get_type("revolute"), "k_s [N/m]", _stiffness, 100.0),
        ("drawer + stop", Mechanism(stops, stops.from_explicit(0.0, -0.25, 0.06)),
         get_type("prismatic"), "far stop [m]", _far_stop, 0.06),
        ("drawer + dry friction (model log)", Mechanism(fric, fric.from_explicit(0.3, 6.0)),
         get_type("prismatic"), "F_c [N]", _friction, 6.0),
    ]  # fmt: skip
    noise = Noise(args.sigma_trans, 0.01)
    print(
        f"ideal physics, {args.pushes} pushes, {args.particles} particles per type, "
        f"{args.reps} seeds, sigma_trans {args.sigma_trans:g} m, sigma_obs 0.01 m, "
        f"sigma_F {args.sigma_force:g} N (gripper 2000 N/m, cap 20 N), rejuvenation "
        f"{args.rejuvenation}, proposal {args.proposal}"
    )
    for label, mech, plain, pname, read, truth in cases:
        if mech.kind is fric:
            obs = _model_log(mech, tg, gf, 1)
        else:
            world = PhysicsWorld(mech, noise=Noise(0.0, 0.01), physics="ideal", observation=pose)
            obs = np.asarray(world.run(jax.random.key(1), tg).observations, float)
        for mode in ("position", "position + force"):
            force = mode != "position"
            bank = ParticleBank(
                (plain, mech.kind),
                args.particles,
                noise=noise,
                force=gf if force else None,
                rejuvenation=None if args.rejuvenation == "none" else args.rejuvenation,
                proposal=args.proposal,
            )
            ob = obs if force else obs[:, :2]
            t0 = time.perf_counter()
            bfs, est = [], []
            for r in range(args.reps):
                state, trace = bank.run(jax.random.key(100 + r), tg, ob)
                le = np.asarray(trace.log_evidence, float)
                bfs.append(le[:, 1] - le[:, 0])
                tp = state.types[1]
                w = np.exp(np.asarray(tp.log_w, float))
                est.append(read(np.asarray(tp.theta, float), w / w.sum()))
            dt = time.perf_counter() - t0
            bfs = np.array(bfs)
            ok = np.all(bfs >= math.log(10.0), axis=0)
            first = int(np.argmax(ok)) + 1 if ok.any() else None
            est = np.array(est)
            err = est - truth
            rel = (
                f" ({100 * np.abs(err).mean() / truth:.1f} %)"
                if pname[:3] in ("k_s", "F_c")
                else ""
            )
            print(f"\n{label}: {mode}  ({dt:.1f} s)")
            print("  log BF per push: " + " ".join(f"{v:.1f}" for v in bfs.mean(0)))
            print(f"  first push with BF >= 10 on every seed: {first}")
            print(
                f"  {pname}: truth {truth:g}, estimates {', '.join(f'{v:.4g}' for v in est)}; "
                f"mean |error| {np.abs(err).mean():.3g}{rel}"
            )


if __name__ == "__main__":
    main()
