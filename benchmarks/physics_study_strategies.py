"""Do the active strategies load the spring or reach the stop sooner than random? (issue
#24 "Must show"; docs/physics_types.md, "The bundled study: strategies against springs and
stops").

Run:  mechppl study physics-types.toml --out runs/physics   (the bundled config)
      PYTHONPATH=. python benchmarks/physics_study_strategies.py runs/physics/results.nc

Per strategy and true type, from the study's ``results.nc``: the mean P(true type) after 2,
5 and 10 pushes, how many mechanisms' log Bayes factor of the true physics type over its
plain twin (revolute, prismatic) reached log 10 by push 10, and the median push at which
those did. The same drawn mechanisms under every strategy (a paired comparison).
"""

import sys

import numpy as np
import xarray as xr

ds = xr.open_dataset(sys.argv[1])
plain = {"revolute-spring": "revolute", "prismatic-stops": "prismatic"}
tt = ds.true_type.values
print(
    "| strategy | true type | mean P(true type) after 2 / 5 / 10 pushes | BF ≥ 10 vs plain "
    "by push 10 | median pushes to BF ≥ 10 (those that reach it) |"
)
print("|---|---|---|---|---|")
for s in ds.strategy.values:
    for t in plain:
        m = tt == t
        p = ds.p_true_type.sel(strategy=s).values[m, 0, :]  # (M, step)
        le = ds.log_type_evidence.sel(strategy=s)
        bf = (le.sel(type=t) - le.sel(type=plain[t])).values[m, 0, :]  # (M, step)
        hit = bf >= np.log(10)
        reached = hit.any(1)
        first = np.where(reached, hit.argmax(1), -1)
        med = np.median(first[reached]) if reached.any() else float("nan")
        means = " / ".join(f"{p[:, k].mean():.2f}" for k in (2, 5, 10))
        print(f"| {s} | {t} | {means} | {reached.sum()}/{m.sum()} | {med:g} |")
