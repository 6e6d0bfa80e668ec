"""``run_log``'s chunks (:mod:`mechppl.inference.run`): a log shorter than ``CHUNK`` is
padded to a power of two (masked steps keep the state and key), so logs of nearby lengths
share one compiled program and the numbers are those of the unpadded run."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from mechppl.inference import run as run_mod
from mechppl.inference.run import CHUNK, chunk_size, run_log
from mechppl.inference.smc import ParticleBank


def test_chunk_sizes():
    got = [chunk_size(n) for n in (1, 7, 8, 9, 17, 24, 32, 33, 127, 128, 129, 10_000)]
    assert got == [8, 8, 8, 16, 32, 32, 32, 64, 128, 128, 128, 128]
    assert CHUNK == 128
    assert chunk_size(24, chunk=5) == 5 and chunk_size(3, chunk=5) == 5


@pytest.fixture(scope="module")
def bank():
    return ParticleBank(types=("free",), n_particles=16)


# 16 free-body particles need not explain these pushes: what is checked is the compile
# count and the equality with the unpadded run
@pytest.mark.filterwarnings("ignore::mechppl.inference.base.NoHypothesisExplainsData")
def test_logs_of_nearby_lengths_share_one_compile_and_keep_their_numbers(bank):
    rng = np.random.default_rng(5)
    tg = rng.uniform(-0.12, 0.12, (27, 2))
    ob = tg + rng.normal(0, 0.005, (27, 2))
    key = jax.random.PRNGKey(11)
    before = run_mod._run_chunks._cache_size()
    a = run_log(bank, key, tg[:20], ob[:20], 2)
    mid = run_mod._run_chunks._cache_size()
    b = run_log(bank, key, tg, ob, 2)
    assert mid - before <= 1 and run_mod._run_chunks._cache_size() == mid  # 20 and 27: one
    for run, n in ((a, 20), (b, 27)):
        states, trace = bank.run_replicates(key, tg[:n], ob[:n], 2)
        for x, y in zip(
            jax.tree_util.tree_leaves(run.states), jax.tree_util.tree_leaves(states), strict=True
        ):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-7)
        assert run.posterior.shape == (2, n + 1, 1)
