"""An independent float64 NumPy grid filter: the transitions of a model-parameter pair and
the forward recursion over its cells, for any per-cell observation density.

Nothing here reads the grid filter's own transition or update code: the transitions are the
model's nominal steps (``mechppl.models.simulate``) from every cell, a Gaussian of σ_trans
between handles, normalised per source row; the recursion is the textbook forward
algorithm in log space (SciPy ``logsumexp``), started in the pair's first cell (its start).
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from mechppl.models.simulate import handles, nominal_step


def transitions(filt, i, targets) -> np.ndarray:
    """Row-stochastic transition matrices (T, n, n) of pair ``i`` of a ``GridFilter``, one
    per target. Rows are padded (with the start cell, as the filter pads its groups) to 256
    so the batched model step compiles once per type, not once per cell count."""
    m = filt.hypotheses[i]
    cfg, hc = filt.cells(i)
    n = cfg.shape[0]
    pad = np.concatenate([cfg, np.repeat(cfg[:1], max(0, 256 - n), axis=0)])
    out = []
    for tg in targets:
        nxt = np.asarray(
            nominal_step(m.kind, np.asarray(m.theta), pad, np.asarray(tg)), dtype=float
        )[:n]
        nh = np.asarray(handles(m.kind, np.asarray(m.theta), nxt), dtype=float).reshape(-1, 2)
        d2 = np.sum((nh[:, None, :] - hc[None, :, :]) ** 2, axis=-1)
        lw = -0.5 * d2 / filt.noise.sigma_trans**2
        out.append(np.exp(lw - logsumexp(lw, axis=1, keepdims=True)))
    return np.array(out)


def log_evidence(filt, i, targets, obs, log_lik) -> float:
    """log p(o_{1:T}) [nats] of pair ``i``: ``log_lik(cells (n, 2), target, o) -> (n,)``
    the per-cell log density of one observation (−inf allowed). Once no cell explains an
    observation the evidence is −inf and the belief is the prediction alone."""
    _, hc = filt.cells(i)
    la = np.full(hc.shape[0], -np.inf)
    la[0] = 0.0
    total = 0.0
    for T, tg, o in zip(transitions(filt, i, targets), targets, obs, strict=True):
        with np.errstate(divide="ignore"):
            pred = logsumexp(la[:, None] + np.log(T), axis=0)
        post = pred + log_lik(hc, np.asarray(tg, float), np.asarray(o, float))
        z = logsumexp(post)
        if not np.isfinite(z):
            total, la = -np.inf, pred
            continue
        total += z
        la = post - z
    return float(total)
