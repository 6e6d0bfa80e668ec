"""Shared numerical tolerances (NumPy only; importing this needs no JAX).

**A distribution.** The filters compute in float32 (SPEC §6): a posterior is normalised
in float32, and a type's probability is the float32 sum of its pairs' (grid) or its
hypotheses' probabilities. Each rounding is at most half an ulp of 1, so a probability
summed from ``n_terms`` normalised float32 terms is within ``n_terms`` ulps of its exact
value; the type posterior of docs/studies.md's example (three revolute pairs) reaches
1.0000001192 = 1 + 1 ulp. :func:`distribution_tolerance` is the one slack every check of
"these are probabilities" uses: :data:`DISTRIBUTION_ULPS` ulps of the dtype per term.
"""

from __future__ import annotations

import numpy as np

#: ulps of slack per summed term in :func:`distribution_tolerance`.
DISTRIBUTION_ULPS = 4
#: The dtype the filters compute probabilities in.
PROBABILITY_DTYPE = np.float32


def distribution_tolerance(n_terms: int, dtype=PROBABILITY_DTYPE) -> float:
    """Slack of a probability (or a distribution's sum) built from ``n_terms`` terms.

    ``DISTRIBUTION_ULPS × max(n_terms, 1) × eps(dtype)``, with the dtype never finer than
    :data:`PROBABILITY_DTYPE` (values computed in float32 and stored in float64 keep their
    float32 rounding). For three float32 terms: 4 × 3 × 1.19e-7 = 1.4e-6.
    """
    dt = np.dtype(dtype)
    if not np.issubdtype(dt, np.floating):
        dt = np.dtype(PROBABILITY_DTYPE)
    eps = max(float(np.finfo(dt).eps), float(np.finfo(PROBABILITY_DTYPE).eps))
    return DISTRIBUTION_ULPS * max(int(n_terms), 1) * eps


def is_probability(p, n_terms: int, dtype=PROBABILITY_DTYPE) -> np.ndarray:
    """Elementwise: finite and in ``[-tol, 1 + tol]`` (:func:`distribution_tolerance`)."""
    p = np.asarray(p, dtype=float)
    tol = distribution_tolerance(n_terms, dtype)
    return np.isfinite(p) & (p >= -tol) & (p <= 1.0 + tol)


__all__ = ["DISTRIBUTION_ULPS", "PROBABILITY_DTYPE", "distribution_tolerance", "is_probability"]
