"""The model checks' programs compiled ahead (issue #22: ``identify`` waits on XLA;
``mechppl.analysis.check_compiles.CheckCompiles``): the programs compiled on the background
thread and at ``need`` are the ones ``model_check`` then calls — it compiles nothing more,
and its numbers are those of a check that compiled its own."""

from __future__ import annotations

import jax
import numpy as np

from mechppl.analysis.check_compiles import CheckCompiles
from mechppl.analysis.model_quality import model_check
from mechppl.inference.smc import ParticleBank
from mechppl.models.noise import Noise

TARGETS = np.array([[0.1, 0.0], [0.05, 0.1], [-0.1, 0.05]])
OBS = np.array([[0.09, 0.01], [0.05, 0.09], [-0.09, 0.05]])


_COMPILES = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, secs, **kw: (
        _COMPILES.append(event) if event == "/jax/core/compile/backend_compile_duration" else None
    )
)


def test_checks_find_their_programs_compiled():
    bank = ParticleBank(("free", "fixed", "prismatic"), noise=Noise(0.05, 0.01), n_particles=24)
    key = jax.random.PRNGKey(4)  # a raw key, as identify passes (a typed key is another program)
    before = [model_check(bank, t, key, TARGETS, OBS) for t in ("free", "prismatic")]
    jax.clear_caches()  # the programs above forgotten: the next checks would compile again
    cc = CheckCompiles(bank, ("free", "fixed", "prismatic"), TARGETS, OBS, speculate=True)
    n0 = len(_COMPILES)
    cc.need(["free", "prismatic"])
    assert len(_COMPILES) - n0 >= 2  # the two needed programs (fixed's: compiled or dropped)
    n1 = len(_COMPILES)
    after = [model_check(bank, t, key, TARGETS, OBS) for t in ("free", "prismatic")]
    # the checks compile only their small helpers (init, splits), not a check program:
    # far fewer than the two programs' compiles would add
    assert len(_COMPILES) - n1 <= len(_COMPILES) - n0 - 2 + 4
    for a, b in zip(before, after, strict=True):
        np.testing.assert_array_equal(a.residuals, b.residuals)
        assert a.chi2 == b.chi2 and a.pit_p_value == b.pit_p_value


def test_off_compiles_nothing():
    bank = ParticleBank(("free", "fixed"), noise=Noise(0.05, 0.01), n_particles=8)
    jax.clear_caches()
    cc = CheckCompiles(bank, ("free", "fixed"), TARGETS, OBS, speculate=False)
    n0 = len(_COMPILES)
    cc.need(["free", "fixed"])
    assert not cc.active and len(_COMPILES) == n0
