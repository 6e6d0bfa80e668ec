"""A robot's control loop around ``mechppl.Identifier`` (issue #12 item 5).

The simulated world (:class:`mechppl.models.World`, a thesis instance with the chapter-5
noise) stands in for the robot: ``push(target)`` moves the hidden mechanism toward the
target and returns the noisy handle position, as a real gripper's compliant move and
position read-out would. The loop is what a robot would run:

    target = ident.propose_action(position)   # the next push (start frame, metres)
    observation = push(target)                # the robot moves and measures
    ident.update(target, observation)
    position = observation

Halfway it saves the identifier, loads it back and checks that the loaded copy continues
exactly as the original (same proposals, same posterior). Run::

    python examples/robot_loop.py                        # a Table 3.3 door, 10 pushes
    python examples/robot_loop.py --instance table-3.3/latch-2-1 --steps 15
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import jax
import numpy as np

import mechppl as mp
from mechppl.models import World, get_instance, get_noise


def make_robot(instance: str, seed: int):
    """``push(target) -> observation`` of a simulated robot holding ``instance``'s handle."""
    world = World(get_instance(instance), noise=get_noise("thesis-ch5").world)
    state = {"x": world.start(), "key": jax.random.PRNGKey(seed)}

    def push(target):
        state["key"], k = jax.random.split(state["key"])
        state["x"], obs = world.step(k, state["x"], np.asarray(target, dtype=float))
        return np.asarray(obs, dtype=float)

    return push


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", default="table-3.3/revolute-1")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--types", default=None, help="comma-separated (default: all six)")
    ap.add_argument("--strategy", default="racing")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    types = None if args.types is None else tuple(args.types.split(","))
    ident = mp.Identifier(
        filter="particle",
        strategy=args.strategy,
        seed=args.seed,
        types=types,
        n_particles=args.particles,
    )
    push = make_robot(args.instance, args.seed + 1)
    position = np.zeros(2)  # the gripper starts at the origin of its start frame
    half = args.steps // 2
    with tempfile.TemporaryDirectory() as tmp:
        saved = Path(tmp) / "identifier.npz"
        for t in range(args.steps):
            if t == half:  # e.g. the robot is interrupted: save, and resume from the file
                ident.save(saved)
                copy = mp.Identifier.load(saved)
            target = ident.propose_action(position)
            observation = push(target)
            ident.update(target, observation)
            if t >= half:  # the loaded copy sees the same pushes and must agree exactly
                assert np.array_equal(copy.propose_action(position), target)
                copy.update(target, observation)
            position = observation
            best = max(ident.posterior().items(), key=lambda kv: kv[1])
            print(
                f"push {t + 1:2d}: target ({target[0]:+.3f}, {target[1]:+.3f})  observed "
                f"({observation[0]:+.3f}, {observation[1]:+.3f})  most probable {best[0]} "
                f"{best[1]:.3f}"
            )
    same = ident.posterior() == copy.posterior()
    est = ident.estimate()
    pred = ident.predict([[0.12, 0.0], [0.0, 0.12]])
    print(f"true mechanism: {get_instance(args.instance).describe()}")
    print(f"estimate: {est.type} (p = {est.probability:.3f}): {est.mechanism.describe()}")
    print(f"predicted next handle for a push to (0.12, 0): {np.round(pred.mean[0], 3)} m")
    print(f"the identifier loaded at push {half + 1} continued identically: {same}")
    return {
        "estimate": est,
        "posterior": ident.posterior(),
        "identical": same,
        "ident": ident,
        "copy": copy,
        "half": half,
    }


if __name__ == "__main__":
    main()
