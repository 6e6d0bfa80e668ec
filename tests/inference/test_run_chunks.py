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


class _Compiles:
    """Counts XLA compilations (``jax_log_compiles``'s "Finished XLA compilation" lines)
    inside a ``with`` block."""

    def __enter__(self):
        import logging

        self.names: list[str] = []
        outer = self

        class Handler(logging.Handler):
            def emit(self, record):
                msg = record.getMessage()
                if msg.startswith("Finished XLA compilation of "):
                    outer.names.append(msg.split()[4])

        self._handler = Handler(level=logging.DEBUG)
        self._logger = logging.getLogger("jax")
        self._level, self._prop = self._logger.level, self._logger.propagate
        self._logger.addHandler(self._handler)
        self._logger.setLevel(logging.DEBUG)
        self._logger.propagate = False
        self._ctx = jax.log_compiles(True)
        self._ctx.__enter__()
        return self

    def __exit__(self, *exc):
        self._ctx.__exit__(*exc)
        self._logger.removeHandler(self._handler)
        self._logger.setLevel(self._level)
        self._logger.propagate = self._prop
        return False


@pytest.mark.filterwarnings("ignore::mechppl.inference.base.NoHypothesisExplainsData")
def test_run_log_starts_with_one_program_per_replicate_count(bank):
    """The start of a run (keys, the vmapped prior, its posterior) is one compiled program:
    a new replicate count compiles the start, the step keys' split and the chunk — not one
    eager program per operation and leaf shape (26 programs in all before). The numbers
    are ``run_replicates``'s (the test above)."""
    rng = np.random.default_rng(6)
    tg = rng.uniform(-0.12, 0.12, (20, 2))
    ob = tg + rng.normal(0, 0.005, (20, 2))
    key = jax.random.PRNGKey(12)
    run_log(bank, key, tg, ob, 2)  # the chunk of the test above; the eager helpers once
    with _Compiles() as c:
        run = run_log(bank, key, tg, ob, 3)
    assert sorted(c.names) == ["jit(_run_chunks)", "jit(_start)", "jit(_threefry_split)"]
    np.testing.assert_array_equal(run.posterior[:, 0], np.ones((3, 1)))  # one type: p = 1
    assert run.posterior.shape == (3, 21, 1)


def test_take_replicate_reads_rows_without_compiling(bank):
    """``take_replicate`` / ``replicate_states`` give each leaf's row bit for bit (dtype
    kept, JAX arrays) and compile nothing, where indexing compiles a slice per leaf shape."""
    from mechppl.inference.bank_readout import replicate_states, take_replicate

    states = jax.vmap(bank.init)(jax.random.split(jax.random.PRNGKey(3), 3))
    with _Compiles() as c:
        rows = replicate_states(states)
        one = take_replicate(states, 2)
    assert c.names == []
    assert len(rows) == 3
    for i, row in enumerate([*rows, one]):
        for x, y in zip(
            jax.tree_util.tree_leaves(row), jax.tree_util.tree_leaves(states), strict=True
        ):
            assert isinstance(x, jax.Array) and x.dtype == y.dtype
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y)[min(i, 2)])
