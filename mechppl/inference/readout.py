"""Read-outs of a built-in filter's state that ``mechppl identify`` and the
``Identifier`` report: a type's most probable single hypothesis (:func:`map_hypothesis`)
and its parameters' weighted summary as plain numbers (:func:`param_summary`).
"""

from __future__ import annotations

import numpy as np

from mechppl.inference.bank_readout import pooled_particles
from mechppl.inference.base import HasMapHypothesis
from mechppl.inference.circular import AXIS_ROW_UNITS
from mechppl.inference.grid import GridFilter
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.smc import ParticleBank
from mechppl.models.base import Mechanism


def map_hypothesis(filt, state, type_name: str):
    """The most probable single hypothesis of type ``type_name`` (a ``Mechanism``): the MAP
    particle of the bank (replicates pooled when ``state`` is batched,
    :func:`~mechppl.inference.bank_readout.pooled_particles`), the MAP pair of the grid
    filter, the MAP θ cell of the quadrature filter, a registered filter's own
    (:class:`~mechppl.inference.base.HasMapHypothesis`); ``None`` for another filter."""
    if isinstance(filt, HasMapHypothesis):
        return filt.map_hypothesis(state, type_name)
    if isinstance(filt, ParticleBank):
        h = filt.hypothesis_names.index(type_name)
        theta, _, i = pooled_particles(filt, state, h)
        return Mechanism(filt.types[h], tuple(theta[i]), label=f"MAP particle ({type_name})")
    if isinstance(filt, GridFilter):
        post = np.asarray(filt.posterior(state), dtype=float)
        cand = [h for h, t in enumerate(filt.hypothesis_types) if t == type_name]
        return filt.hypotheses[max(cand, key=lambda h: post[h])]
    if isinstance(filt, QuadratureFilter):
        i = filt.hypothesis_names.index(type_name)
        j = int(np.argmax(np.asarray(state.log_w[i])))
        theta = np.asarray(filt.grids[i].theta[j], dtype=float)
        return Mechanism(filt.kinds[i], tuple(theta), label=f"MAP cell ({type_name})")
    return None


def param_summary(table, kind, type_name: str) -> dict:
    """One type's rows of :func:`~mechppl.inference.evidence.weighted_summary`'s table (or
    of :func:`~mechppl.inference.evidence.summary_rows`' ``(index, rows, columns)``) as
    ``{param: {"mean", "sd", "hdi_lo", "hdi_hi", "map", "unit", "period"}}`` (a direction
    on S² adds the axis rows of :func:`~mechppl.inference.circular.axis_rows`)
    (``TypeEstimate.summary`` of :mod:`mechppl.app.identify`); ``kind``: the type (its
    parameters' units)."""
    if isinstance(table, tuple):  # summary_rows' (index, rows, columns)
        index, rows, cols = table
        pairs = [(i, r) for i, r in zip(index, rows, strict=True) if r["type"] == type_name]
    else:
        cols = list(table.columns)
        pairs = list(table[table["type"] == type_name].iterrows())
    units = {**AXIS_ROW_UNITS, **dict(zip(kind.param_names, kind.param_units, strict=True))}
    return {
        idx.split(".", 1)[1]: {
            "mean": float(row["mean"]),
            "sd": float(row["sd"]),
            "hdi_lo": float(row[cols[4]]),
            "hdi_hi": float(row[cols[5]]),
            "map": float(row["map"]),
            "unit": units[idx.split(".", 1)[1]],
            "period": None if not np.isfinite(row["period"]) else float(row["period"]),
        }
        for idx, row in pairs
    }


__all__ = ["map_hypothesis", "param_summary"]
