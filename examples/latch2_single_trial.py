"""Thesis §3.5.1, Fig. 3-3: a single entropy-driven trial on Table 3.2's Latch 2.

The filter holds Table 3.2's six pairs (one per type) and chooses absolute actions by
expected entropy (SELECTACTION). The thesis's first three actions were (0.12, -0.12),
(0.12, 0.12), (-0.12, 0.12): slide the handle out of the catch, raise it, then push it
against the catch's outer wall — which only Latch 2 explains. We print the actions, check
the handle leaves the catch and Latch 2 is identified, and save the Fig. 3-3 figure.

Run: ``python examples/latch2_single_trial.py [--seed N] [--out latch2_single_trial.png]``
"""

import argparse

import jax.numpy as jnp

from mechppl.models import get_instance
from mechppl.studies.demo import run_demo

THESIS_FIRST_ACTIONS = [(0.12, -0.12), (0.12, 0.12), (-0.12, 0.12)]


def main(seed: int = 0, out: str = "latch2_single_trial.png", steps: int = 10) -> dict:
    true = get_instance("table-3.2/latch-2")
    r = run_demo(
        instance=true,
        seed=seed,
        steps=steps,
        out=out,
        strategy="entropy",
        actions="absolute",
        hypotheses="table-3.2",
        k=20,
    )
    inside = [bool(true.kind.in_catch(true.theta_array, jnp.asarray(c))) for c in r["configs"]]
    left = next((t for t, v in enumerate(inside) if not v), None)
    first = [tuple(round(float(v), 2) for v in t) for t in r["targets"][:3]]
    print(f"first three actions: {first} (thesis: {THESIS_FIRST_ACTIONS})")
    print(
        f"handle left the catch after action {left}; identified {r['identified']} "
        f"with P = {r['posterior'].max():.3f}"
    )
    r["left_catch_at"] = left
    return r


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--out", default="latch2_single_trial.png")
    a = ap.parse_args()
    main(a.seed, a.out, a.steps)
