"""Write tests/inference/oracle_cache.json: the revolute quadrature oracle's log Z for the
data sets the default suite compares the particle bank with (issue #8 item 13).

    .venv/bin/python tests/inference/make_oracle_cache.py

The slow test ``test_oracle_cache_is_current_and_converged`` (``pytest -m slow``) checks
that every cached value is what the oracle computes today and that a refined grid agrees.
"""

import json
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import smc_oracles as oracle  # noqa: E402

from mechppl.models import World, get_instance, get_noise  # noqa: E402

NOISE = get_noise("thesis-ch5")
TARGETS = np.array([[0.12, 0.0], [0.12, -0.12], [0.0, -0.12], [-0.12, 0.12]])
#: (instance, seed) of the data sets of tests/inference/test_smc.py
DATASETS = [("table-3.2/revolute", 7), ("table-3.2/prismatic", 11)]


def dataset(instance, seed):
    w = World(get_instance(instance), noise=NOISE.world)
    return np.asarray(w.run(jax.random.key(seed), TARGETS).observations, dtype=float)


def entries():
    st, so = NOISE.filter
    out = []
    for inst, seed in DATASETS:
        obs = dataset(inst, seed)
        out.append(
            {
                "instance": inst,
                "seed": seed,
                "targets": TARGETS.tolist(),
                "obs": obs.tolist(),
                "st": st,
                "so": so,
                "value": oracle.revolute_log_z(TARGETS, obs, st, so),
            }
        )
    return out


if __name__ == "__main__":
    oracle.CACHE_PATH.write_text(json.dumps({"revolute_log_z": entries()}, indent=1) + "\n")
    print(f"wrote {oracle.CACHE_PATH}")
