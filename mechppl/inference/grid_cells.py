"""The grid filter's configuration cells (:class:`~mechppl.inference.grid.GridFilter`).

:func:`candidate_configs` lays a regular grid of canonical configurations through the start
x₀ (by the type's grid rule, :mod:`mechppl.inference.grid_rules`); :func:`build_cells`
keeps those whose handle lies in the workspace widened by a margin, x₀ first;
:func:`_handles` maps configurations to handles; :func:`_pair_cells` and
:func:`_group_cells` give every pair its cells and pack the pairs of one type into a padded
:class:`_Group`. Units: metres (angles in radians); shapes (n, n_config) per pair,
(G, n, ·) per type group.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from mechppl.domain import WORKSPACE_HALF_WIDTH
from mechppl.inference.grid_rules import get_grid_rule
from mechppl.models.base import Mechanism, MechanismType

#: Default spacing of the configuration grid [m of handle travel].
DEFAULT_RESOLUTION: float = 0.03
#: Default margin around the workspace inside which cells are kept [m].
DEFAULT_MARGIN: float = 0.03


class _Group(NamedTuple):
    """The pairs of one type, padded to the group's largest grid."""

    kind: MechanismType
    pairs: tuple[int, ...]  # indices into the hypothesis list
    theta: np.ndarray  # (G, p)
    configs: np.ndarray  # (G, n, c); padding = x0
    handles: np.ndarray  # (G, n, 2)
    mask: np.ndarray  # (G, n) bool


# --------------------------------------------------------------------------- cell grids
def candidate_configs(mech: Mechanism, resolution: float) -> np.ndarray:
    """Canonical configurations (N, n_config) of a regular grid through the start x₀.

    Built by the type's grid rule (:func:`mechppl.inference.grid_rules.get_grid_rule`):
    the registered one — the six thesis types have theirs: spacing ``resolution`` metres
    of handle travel per axis (angles: resolution/radius, rounded so the circle closes) —
    else the default :func:`~mechppl.inference.grid_rules.regular_grid_rule`. Cells are not
    yet restricted to the workspace.

    Raises:
        ValueError: a rule returning the wrong shape or non-finite values; the default rule
        refusing a type it cannot grid (register a rule, or pass ``cells=`` instead).
    """
    kind = mech.kind
    rule = get_grid_rule(kind)
    cand = np.asarray(rule(mech, float(resolution)), dtype=float)
    if cand.ndim != 2 or cand.shape[1] != kind.n_config:
        raise ValueError(
            f"the grid rule of {kind.name!r} must return configurations of shape "
            f"(n, {kind.n_config}); got {cand.shape}"
        )
    if not np.all(np.isfinite(cand)):
        raise ValueError(f"the grid rule of {kind.name!r} returned NaN or infinite cells")
    return cand


def build_cells(
    mech: Mechanism, resolution: float = DEFAULT_RESOLUTION, margin: float = DEFAULT_MARGIN
) -> np.ndarray:
    """The grid cells (n, n_config) of one pair: candidate configurations whose handle lies
    in the workspace square widened by ``margin``; the start x₀ is always cell 0.

    Raises:
        ValueError: a non-positive resolution or negative margin.
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres; got {resolution!r}")
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a non-negative number of metres; got {margin!r}")
    cand = candidate_configs(mech, resolution)
    kind = mech.kind
    x0 = np.asarray(mech.start(), dtype=float)[None, :]
    if cand.shape[0] == 0:
        return x0
    hs = _handles(kind, np.asarray(mech.theta, dtype=float), cand)
    keep = np.all(np.abs(hs) <= WORKSPACE_HALF_WIDTH + margin + 1e-9, axis=1)
    cand = cand[keep]
    # put x0 first (it is on the grid by construction; drop its duplicate)
    if cand.shape[1]:
        d = np.max(np.abs(cand - x0), axis=1)
        cand = cand[d > 1e-9]
    else:
        cand = cand[:0]
    return np.concatenate([x0, cand], axis=0)


# ----------------------------------------------------------------------------- helpers
def _handles(kind: MechanismType, theta: np.ndarray, configs: np.ndarray) -> np.ndarray:
    """Handles (N, 2) of configurations (N, c) through the cached jitted ``batch_handle``;
    rows are padded to a power of two so few shapes are ever compiled."""
    from mechppl.models.simulate import batch_handle

    n = configs.shape[0]
    m = 1 << max(int(n - 1).bit_length(), 4)
    cp = np.zeros((m, configs.shape[1]))
    cp[:n] = configs
    if n:
        cp[n:] = configs[0]
    th = np.broadcast_to(np.asarray(theta, dtype=float), (m, kind.n_params))
    return np.asarray(batch_handle(kind)(jnp.asarray(th), jnp.asarray(cp)))[:n]


def _pair_cells(
    hyps: Sequence[Mechanism], cells: dict | None, resolution: float, margin: float
) -> tuple[list[np.ndarray], bool]:
    """Each pair's cells (n_i, n_config): ``cells[i]`` or ``cells[name]`` where given (the
    first row must be the start configuration), else :func:`build_cells`; and whether any
    grid was built (not given).

    Raises:
        ValueError: given cells that are empty.
    """
    cells = dict(cells or {})
    per, built = [], False
    for i, m in enumerate(hyps):
        c = cells.get(i, cells.get(m.name))
        if c is None:
            c = build_cells(m, resolution, margin)
            built = True
        else:
            c = np.asarray(c, dtype=float).reshape(-1, m.kind.n_config)
            if c.shape[0] == 0:
                raise ValueError(f"cells for {m.name} are empty")
        per.append(c)
    return per, built


def _group_cells(hyps: Sequence[Mechanism], per: Sequence[np.ndarray]) -> tuple[_Group, ...]:
    """The pairs grouped by type, in order of first appearance: per group θ (G, p), the
    cells padded to the group's largest grid (G, n, c) (padding = x₀), their handles
    (G, n, 2) and the mask (G, n) of real cells."""
    # group by type (static python loop over types, never over cells)
    kinds: list[MechanismType] = []
    for m in hyps:
        if m.kind not in kinds:
            kinds.append(m.kind)
    groups = []
    for kind in kinds:
        idx = tuple(i for i, m in enumerate(hyps) if m.kind == kind)
        n = max(per[i].shape[0] for i in idx)
        G, c = len(idx), kind.n_config
        theta = np.stack(
            [np.asarray(hyps[i].theta, dtype=float).reshape(kind.n_params) for i in idx]
        )
        conf = np.zeros((G, n, c))
        mask = np.zeros((G, n), dtype=bool)
        for g, i in enumerate(idx):
            ci = per[i]
            conf[g] = ci[0]
            conf[g, : ci.shape[0]] = ci
            mask[g, : ci.shape[0]] = True
        hand = np.stack([_handles(kind, theta[gi], conf[gi]) for gi in range(G)])
        groups.append(_Group(kind, idx, theta, conf, hand, mask))
    return tuple(groups)
