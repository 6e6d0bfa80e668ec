"""Companion of bench_smc.py, run inside benchmarks/.venv-particles (NumPy < 2, `particles`).

The same bootstrap filter as mechppl's bank, written for Chopin's `particles` library with
the independent NumPy model code of the test oracle tests/oracles/numpy_kinematics.py
(loaded by path: this environment has no JAX, and the oracle is not part of the package).
Reads the data from an .npz, prints one JSON line per (type, N): seconds per step and the
library's log evidence.

usage: python _bench_smc_particles.py DATA.npz N [N ...]
"""

import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np
import particles

HERE = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location(
    "numpy_kinematics", HERE.parent / "tests" / "oracles" / "numpy_kinematics.py"
)
nk = importlib.util.module_from_spec(spec)
spec.loader.exec_module(nk)


class BankMember(particles.FeynmanKac):
    """One type's bootstrap filter. Particle = row (θ, x); time t = action t (0-based)."""

    def __init__(self, name, targets, obs, sigma_trans, sigma_obs, seed):
        super().__init__(T=len(targets))
        self.name, self.targets, self.obs = name, targets, obs
        self.st, self.so = sigma_trans, sigma_obs
        self.p = nk.MODELS[name][0]
        self.rng = np.random.default_rng(seed)

    def _split(self, z):
        return z[:, : self.p], z[:, self.p :]

    def _move(self, t, th, x):
        return nk.transition(self.rng, self.name, th, x, self.targets[t], self.st)

    def M0(self, N):
        th = nk.prior_sample(self.rng, self.name, N)
        x = self._move(0, th, nk.MODELS[self.name][3](th))
        return np.concatenate([th, x], axis=1)

    def M(self, t, xp):
        th, x = self._split(xp)
        return np.concatenate([th, self._move(t, th, x)], axis=1)

    def logG(self, t, xp, x):
        th, xx = self._split(x)
        return nk.log_lik(self.name, th, xx, self.obs[t], self.so)


def main():
    data = np.load(sys.argv[1])
    targets, obs = data["targets"], data["observations"]
    st, so = float(data["sigma_trans"]), float(data["sigma_obs"])
    names = [str(s) for s in data["types"]]
    np.random.seed(0)  # noqa: NPY002  (particles resamples with the global generator)
    for name in names:  # warm-up (imports, caches), not timed
        particles.SMC(
            fk=BankMember(name, targets, obs, st, so, 0),
            N=100,
            resampling="systematic",
            ESSrmin=0.5,
            collect=None,
        ).run()
    for n in map(int, sys.argv[2:]):
        for name in names:
            fk = BankMember(name, targets, obs, st, so, seed=n)
            alg = particles.SMC(
                fk=fk,
                N=n,
                resampling="systematic",
                ESSrmin=0.5,
                collect=None,
                store_history=False,
                verbose=False,
            )
            t0 = time.perf_counter()
            alg.run()
            dt = (time.perf_counter() - t0) / len(targets)
            print(
                json.dumps({"type": name, "n": n, "s_per_step": dt, "log_z": float(alg.logLt)}),
                flush=True,
            )


if __name__ == "__main__":
    main()
