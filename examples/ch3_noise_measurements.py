"""The measurements behind docs/grid.md's "observation-noise finding" (issue #10).

Runs the thesis-3.6 study (Table 3.3, relative actions, 10 trials x 10 true pairs x 10
actions, seed 0) under several filter/world noise settings and prints, per setting and
strategy, P(MAP) (the thesis's Table 3.4 metric), P(true), P(true type) after 5 and 10
actions, errors, ECE and the mean log score; then the unnormalised-kernel ablation's
per-step evidence factor per type (random actions: the two filters see the same actions
and observations, so their log-evidence difference is the kernel's data-independent mass).

    python examples/ch3_noise_measurements.py --json ch3_noise.json   # ~9 min on 2 cores
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from mechppl.studies.thesis import run_study

SETTINGS = {
    # name: run_study keyword arguments
    "thesis-ch3 (filter sigma_obs 0.10, world 0.01)": {"noise": "thesis-ch3"},
    "unnormalised-kernel ablation (thesis-ch3)": {
        "noise": "thesis-ch3",
        "transition": "unnormalised-ablation",
    },
    "thesis-ch3-effective (filter 0.055, world 0.01)": {"noise": "thesis-ch3-effective"},
    "variance read literally (filter sigma_obs = sqrt(0.1) = 0.316)": {
        "noise": "thesis-ch3",
        "sigma_obs": 0.316,
    },
    "matched world (world = filter: sigma_trans 0.01, sigma_obs 0.10)": {
        "noise": "thesis-ch3",
        "world_sigma_obs": 0.10,
        "world_sigma_trans": 0.01,
    },
    "learned (world 0.01)": {"noise": "learned"},
    "learned (world 0.05)": {"noise": "learned", "world_sigma_obs": 0.05},
    "filter 0.10 (world 0.05)": {"noise": "thesis-ch3", "world_sigma_obs": 0.05},
    "filter 0.01 (world 0.05)": {"noise": "thesis-ch3", "sigma_obs": 0.01, "world_sigma_obs": 0.05},
}
KEYS = (
    "p_map_after_5",
    "p_map_after_10",
    "p_true_after_5",
    "p_true_after_10",
    "p_true_type_after_5",
    "p_true_type_after_10",
    "errors",
    "ece",
    "log_score",
)


def _random_runs(filt, world_noise, seed: int, trials: int):
    """``trials`` closed-loop runs per Table 3.3 true pair with random relative actions and
    10 steps: ``(LoopRecord with a leading runs axis, the runs' keys)``."""
    import jax
    import jax.numpy as jnp

    from mechppl.models import TABLE_3_3
    from mechppl.simulation.loop import make_closed_loop

    P = len(TABLE_3_3)
    wi = jnp.repeat(jnp.arange(P), trials)
    keys = jax.random.split(jax.random.PRNGKey(seed), P * trials)
    run = make_closed_loop(
        filt, TABLE_3_3, strategy="random", action_set="relative", steps=10, world_noise=world_noise
    )
    return jax.jit(jax.vmap(run))(keys, wi), keys


def kernel_factor(seed: int = 0, trials: int = 10) -> dict:
    """Mean and SD per type of the per-step log-evidence difference unnormalised minus
    normalised kernel (random actions, the same actions and observations)."""
    from mechppl.inference import GridFilter
    from mechppl.models import TABLE_3_3
    from mechppl.simulation.loop import WORLD_NOISE_CH3

    le = {}
    for tr in ("normalised", "unnormalised-ablation"):
        rec, _ = _random_runs(GridFilter(TABLE_3_3, transition=tr), WORLD_NOISE_CH3, seed, trials)
        le[tr] = np.asarray(rec.log_evidence, float)  # (R, T+1, H)
        le[tr + "_obs"] = np.asarray(rec.observations)
    assert np.allclose(le["normalised_obs"], le["unnormalised-ablation_obs"])
    d = np.diff(le["unnormalised-ablation"] - le["normalised"], axis=1)  # (R, T, H)
    types = [m.kind.name for m in TABLE_3_3]
    out = {}
    for t in dict.fromkeys(types):
        cols = [i for i, n in enumerate(types) if n == t]
        v = d[:, :, cols].ravel()
        v = v[np.isfinite(v)]
        out[t] = {"mean_nats_per_step": float(v.mean()), "sd": float(v.std())}
    return out


def noise_posterior(seed: int = 0, trials: int = 10) -> dict:
    """Mean P(σ_obs | o) after 10 random actions of the learned-noise filter, in the
    thesis's world (0.01 m) and in a 0.05 m world."""
    import jax

    from mechppl.inference import GridFilter, run_filter
    from mechppl.inference.noise_marginal import learned_noise
    from mechppl.models import TABLE_3_3, Noise

    filt = learned_noise(lambda n: GridFilter(TABLE_3_3, noise=n))
    out = {}
    for w in (0.01, 0.05):
        rec, keys = _random_runs(filt, Noise(0.0, w), seed, trials)
        # the loop records the marginal only: refilter the recorded data for the components
        states, _ = jax.jit(jax.vmap(lambda k, t, o: run_filter(filt, k, t, o)))(
            keys, rec.targets, rec.observations
        )
        pn = np.asarray(jax.vmap(filt.noise_posterior)(states), float).mean(0)
        out[f"world {w}"] = dict(zip(filt.labels, pn.round(3).tolist(), strict=True))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    results = {}
    for name, kw in SETTINGS.items():
        s = run_study(
            "thesis-3.6",
            seed=args.seed,
            trials=args.trials,
            out=None,
            progress=False,
            verbose=False,
            **kw,
        )
        results[name] = {st: {k: v[k] for k in KEYS} for st, v in s["strategies"].items()}
        print(f"\n{name}  ({s['total_seconds']:.0f} s)")
        print("  strategy  " + "  ".join(f"{k:>20}" for k in KEYS))
        for st, v in results[name].items():
            print(f"  {st:<8}  " + "  ".join(f"{v[k]:>20.3f}" for k in KEYS))
    factor = kernel_factor(args.seed, args.trials)
    print("\nunnormalised kernel: per-step log-evidence factor (nats), mean and SD per type")
    for t, v in factor.items():
        print(f"  {t:<10} {v['mean_nats_per_step']:+.3f}  sd {v['sd']:.3f}")
    npost = noise_posterior(args.seed, args.trials)
    print("\nlearned noise: mean P(sigma_obs | o) after 10 random actions")
    for w, v in npost.items():
        print(f"  {w}: {v}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {"settings": results, "kernel_factor": factor, "noise_posterior": npost},
                fh,
                indent=2,
            )
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
