"""The model checks' programs compiled ahead (issue #22: ``identify`` waits on XLA, not on
inference): :class:`CheckCompiles` compiles the sampled check's program of each candidate
type on a background thread while the filter runs, and :func:`precompile_checks` a set of
them at once, a thread per core. The programs are those
:func:`mechppl.analysis.model_quality.model_check` then calls; the numbers are unchanged.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.analysis.model_quality import (
    CHECK_SAMPLES,
    _check_chunk,
    _single_type_filter,
)
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.run import CHUNK, chunk_size


def _check_compiler(filt, targets, observations, num_samples, chunk):
    """``one(type_name)``: compile the sampled check's chunk program (:func:`_check_chunk`)
    of the filter restricted to a type, for these shapes and dtypes — the program
    :func:`model_check` then calls (JAX's in-memory cache, and the persistent one where it
    is on, hold it) when called with a raw ``uint32`` key, as ``identify`` calls it (a
    typed ``jax.random.key`` is another program). A failure is left to the check itself
    (it compiles as before)."""
    dt = jnp.dtype(getattr(filt, "dtype", None) or jnp.result_type(float))
    tg, ob = np.asarray(targets), np.asarray(observations)
    c = chunk_size(tg.shape[0], chunk)
    shapes = (
        jax.ShapeDtypeStruct((c,) + tg.shape[1:], dt),
        jax.ShapeDtypeStruct((c,) + ob.shape[1:], dt),
        jax.ShapeDtypeStruct((c,), jnp.bool_),
    )

    def one(type_name):
        try:
            single = _single_type_filter(filt, type_name)
            carry = jax.eval_shape(lambda k: (k, single.init(k)), jax.random.PRNGKey(0))
            _check_chunk.lower(single, int(num_samples), carry, *shapes).compile()
        except Exception:  # noqa: BLE001 — the check compiles it again and reports
            return

    return one


class CheckCompiles:
    """The model checks' programs compiled ahead, while the filter runs.

    XLA compiles without holding the GIL, and on a 2-core machine the filter's own compile
    keeps about one core busy: so the checks' programs (one per checked type, each as large
    as the filter's) compile on a background thread from the start (``start``: every
    candidate type, in order), and once the leading types are known (``need``) the ones not
    yet begun compile at once, a thread per core, and the unneeded ones are dropped. The
    programs are the ones the checks then call, with the same keys: the numbers are
    unchanged; only when they compile moves. Off (``start`` compiles nothing) for the
    quadrature filter (its check is exact), a single core, or a machine already loaded
    (load average ≥ cores − 0.5: there a speculative compile would take a busy core);
    ``speculate`` overrides that rule.
    """

    def __init__(
        self,
        filt,
        type_names,
        targets,
        observations,
        *,
        num_samples=CHECK_SAMPLES,
        chunk=CHUNK,
        speculate: bool | None = None,
    ):
        import os
        from concurrent.futures import ThreadPoolExecutor

        cores = os.cpu_count() or 1
        try:
            load = os.getloadavg()[0]
        except OSError:  # pragma: no cover - no load average on this platform
            load = 0.0
        idle = cores > 1 and load < cores - 0.5
        self.active = not isinstance(filt, QuadratureFilter) and (
            idle if speculate is None else bool(speculate)
        )
        self._one = _check_compiler(filt, targets, observations, num_samples, chunk)
        self._futures = {}
        self._pool = None
        if self.active:
            self._pool = ThreadPoolExecutor(max_workers=1)
            self._futures = {t: self._pool.submit(self._one, t) for t in type_names}

    def need(self, type_names) -> None:
        """Wait until the programs of ``type_names`` are compiled (those not yet begun:
        now, in parallel); drop the rest."""
        import os
        from concurrent.futures import ThreadPoolExecutor

        if not self.active:
            return
        for t, f in self._futures.items():
            if t not in type_names:
                f.cancel()
        now = [t for t in type_names if t not in self._futures or self._futures[t].cancel()]
        if now:
            with ThreadPoolExecutor(max_workers=max(1, min(len(now), os.cpu_count() or 1))) as ex:
                list(ex.map(self._one, now))
        for t in type_names:
            if t in self._futures and not self._futures[t].cancelled():
                self._futures[t].result()
        self._pool.shutdown(wait=False, cancel_futures=True)


def precompile_checks(
    filt, type_names, targets, observations, *, num_samples=CHECK_SAMPLES, chunk=CHUNK
) -> int:
    """Compile the sampled check's programs of ``type_names`` at once, a thread per core
    (:class:`CheckCompiles` without the speculative start). Returns how many were
    compiled (0 for the quadrature filter or fewer than two types)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    if isinstance(filt, QuadratureFilter) or len(type_names) < 2:
        return 0
    one = _check_compiler(filt, targets, observations, num_samples, chunk)
    with ThreadPoolExecutor(max_workers=max(1, min(len(type_names), os.cpu_count() or 1))) as ex:
        list(ex.map(one, type_names))
    return len(type_names)
