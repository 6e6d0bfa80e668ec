"""Which rows of a log the types cannot explain, and what they do to the posterior.

A row is an *outlier* when its one-step-ahead standardised residual r_t (2-D, from the
model-quality check of every checked type, :class:`~mechppl.analysis.model_quality.ModelCheck`)
is beyond what each type's predictive allows: the χ²(2) upper tail of |r_t|² below
``alpha / T`` (Bonferroni over the T rows) for *every* checked type. Such a row is
reported by its number (1-based, the log's data row) with the type posterior computed
with and without it (the filter run again over the log, the row's update skipped).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Outliers(NamedTuple):
    """Attributes: rows (1-based data rows), p_values (per row, the largest χ²(2) tail
    over the checked types), posterior / posterior_without ((K,) type posteriors with
    and without those rows), types (K,)."""

    rows: tuple
    p_values: tuple
    posterior: np.ndarray
    posterior_without: np.ndarray
    types: tuple

    def note(self, n_rows: int) -> str:
        rows = ", ".join(str(r) for r in self.rows)
        word = "row" if len(self.rows) == 1 else "rows"

        def top(p):
            k = np.argsort(-p, kind="stable")[:3]
            return ", ".join(f"{self.types[i]} {p[i]:.4f}" for i in k)

        return (
            f"{word} {rows} of {n_rows}: no type explains {'it' if len(self.rows) == 1 else 'them'}"
            f" (χ² p ≤ {max(self.p_values):.1e} for every checked type); posterior with "
            f"{'it' if len(self.rows) == 1 else 'them'}: {top(self.posterior)}; without: "
            f"{top(self.posterior_without)}"
        )


def outlier_rows(checks: dict, alpha: float = 0.01) -> tuple[list[int], list[float]]:
    """0-based rows no checked type explains, and each row's largest χ²(2) tail p-value."""
    from scipy import stats

    if not checks:
        return [], []
    res = [np.asarray(c.residuals, float) for c in checks.values()]
    T = res[0].shape[0]
    p = np.stack([stats.chi2.sf(np.sum(np.nan_to_num(r, nan=np.inf) ** 2, -1), 2) for r in res])
    worst = p.max(axis=0)  # the most lenient type's tail
    rows = [int(t) for t in np.nonzero(worst < alpha / T)[0]]
    return rows, [float(worst[t]) for t in rows]
