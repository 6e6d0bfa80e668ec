"""LOO beside the evidence on the chapter-4 situations (issue #14 item 5; thesis §4.2).

SPEC §8's worked examples are single observations, where LOO's leave-one-out predictive is
the prior predictive and elpd_loo = log p(o | M) exactly; so each situation is made
sequential:

* **Occam** (§4.2.2, free vs prismatic, prior boxes of SPEC §8): T = 5 observations
  o_t ~ N(o*, 0.1² I) of one configuration, on the prismatic line (0.1, 0) and off it by
  0.04, 0.08 and 0.15 m — exact posterior draws (`static_iid_fit`), closed-form evidence.
* **Projection** (§4.2.3, free vs scaled free): the same, at (0.1, 0.1) and (0.75, 0.75).
* **Tangent revolute** (§4.2.1): Table 3.2's revolute door, 6 pushes along its tangent at
  the origin (±3, ±5, ±4 cm: near) or ±12, ±18, ±15 cm (far), `Noise(0.02, 0.01)`,
  `World` seed 0; the four closed-form types fitted by `sample_posterior` (NUTS on the
  collapsed programs; 4 chains), evidence and exact LOO from the quadrature grid.

    python examples/loo_vs_evidence.py [--no-tangent] [--json docs/figures/loo_vs_evidence.json]

Prints one markdown table per situation (for docs/analysis.md).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np

from mechppl.analysis.loo import grid_loo, loo_beside_evidence, markdown, static_iid_fit
from mechppl.analysis.occam import occam_models
from mechppl.analysis.projection import projection_models

SIGMA, T_STATIC = 0.1, 5
STATIC = [
    ("occam, on the line (0.1, 0)", occam_models, (0.1, 0.0)),
    ("occam, off by 0.04 m (0.1, 0.04)", occam_models, (0.1, 0.04)),
    ("occam, off by 0.08 m (0.1, 0.08)", occam_models, (0.1, 0.08)),
    ("occam, off by 0.15 m (0.1, 0.15)", occam_models, (0.1, 0.15)),
    ("projection, near (0.1, 0.1)", projection_models, (0.1, 0.1)),
    ("projection, far (0.75, 0.75)", projection_models, (0.75, 0.75)),
]
TANGENT = {"near": (0.03, -0.03, 0.05, -0.05, 0.04, -0.04), "far": (0.12, -0.12, 0.18, -0.18)}
TANGENT["far"] += (0.15, -0.15)
TYPES = ("free", "fixed", "revolute", "prismatic")


def static_rows(seed=0):
    out = []
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((T_STATIC, 2))  # the same noise in every situation
    for title, models, truth in STATIC:
        o = np.asarray(truth) + SIGMA * noise
        fits = {m.name: static_iid_fit(m, o, SIGMA, seed=seed) for m in models()}
        df = loo_beside_evidence(
            {n: f.idata for n, f in fits.items()},
            {n: f.log_evidence for n, f in fits.items()},
            exact_loo={n: f.exact_loo for n, f in fits.items()},
        )
        out.append((title, df))
    return out


def tangent_rows(seed=0):
    import jax

    from mechppl.analysis.model_quality import TANGENT_DIRECTION, TANGENT_REVOLUTE
    from mechppl.inference.mcmc import sample_posterior
    from mechppl.models import Noise, World

    noise = Noise(0.02, 0.01)
    out = []
    for name, dists in TANGENT.items():
        targets = np.asarray(dists)[:, None] * TANGENT_DIRECTION
        run = World(TANGENT_REVOLUTE, noise=noise).run(jax.random.PRNGKey(seed), targets)
        obs = np.asarray(run.observations, float)
        fits, lz, ex = {}, {}, {}
        for k, kind in enumerate(TYPES):
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                fits[kind] = sample_posterior(
                    kind, targets, obs, noise, key=jax.random.PRNGKey(100 + k)
                )
            lz[kind], ex[kind] = grid_loo(kind, targets, obs, noise)
            a = fits[kind].log_likelihood.attrs
            print(
                f"  {name} {kind}: {a['method']} r_hat {a['r_hat_max']:.3f} "
                f"ESS {a['ess_bulk_min']:.0f} ({time.perf_counter() - t0:.1f} s)",
                flush=True,
            )
        df = loo_beside_evidence(fits, lz, exact_loo=ex)
        out.append((f"tangent revolute, {name} ({len(dists)} pushes)", df))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-tangent", action="store_true", help="the static situations only")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    tables = static_rows()
    if not args.no_tangent:
        tables += tangent_rows()
    rec = []
    for title, df in tables:
        print()
        print(markdown(df, title))
        print(f"\nsame winner: {df.attrs['same_winner']}")
        rec.append({"situation": title, "rows": df.reset_index(names="model").to_dict("records")})
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rec, f, indent=1)


if __name__ == "__main__":
    main()
