"""Grid cell rules: how the exact grid filter tiles one pair's configuration space.

A *grid rule* is a plain function ``rule(mech, resolution) -> configs (n, n_config)``: the
canonical configurations of the candidate cells of one model-parameter pair
(:class:`~mechppl.models.Mechanism`), ``resolution`` metres of handle travel apart. It need
not restrict them to the workspace — :func:`mechppl.inference.grid.build_cells` keeps the
rows whose handle lies in the workspace plus the margin and puts the start x₀ first — but it
should put x₀ on the grid (the built-in rules do) so the start is a cell like the others.

Rules are looked up by the mechanism type's name in :data:`GRID_RULES`; a user-defined type
joins the grid filter with one call, no edit of the package::

    from mechppl.inference.grid_rules import register_grid_rule
    register_grid_rule("drawer", drawer_cells)

The six thesis types have the rules of ``docs/grid.md`` (their cells are what the studies
were run with: 311 cells for Table 3.2, 448 for Table 3.3 at the default resolution).

**A type without a rule** gets :func:`regular_grid_rule`: a regular grid through x₀ whose
spacing per configuration variable is ``resolution / config_scale(θ, x₀)`` (so neighbours
are ``resolution`` metres of handle travel apart at the start), spanning the whole circle
for an angular variable and ±``4 × WORKSPACE_HALF_WIDTH`` metres of handle travel for the
others, mapped through the type's ``project`` (so cells beyond a joint stop collapse onto
the stop) and de-duplicated. It is right for types whose ``config_scale`` is about constant
(sliders, fixed-radius joints, the drawer); a type whose scale varies strongly over its
configuration space, or with more than three configuration variables
(:data:`MAX_DEFAULT_CANDIDATES`), should register its own rule — the default then refuses
with a ``ValueError`` saying so. ``GridFilter(..., cells={...})`` still overrides any rule
per pair.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import WORKSPACE_HALF_WIDTH

#: A grid rule: ``(mech, resolution [m]) -> configs (n, n_config)``.
GridRule = Callable[..., np.ndarray]

#: Handle travel [m] each linear axis of a rule's grid spans on either side of x₀:
#: generous, the workspace filter of ``build_cells`` trims later.
REACH: float = WORKSPACE_HALF_WIDTH * 4
#: Largest candidate grid :func:`regular_grid_rule` builds before asking for a rule.
MAX_DEFAULT_CANDIDATES: int = 200_000

#: The registry: mechanism type name -> grid rule. Use :func:`register_grid_rule`.
GRID_RULES: dict[str, GridRule] = {}


def _steps(lo: float, hi: float, h: float) -> np.ndarray:
    """Integers k with lo <= k*h <= hi (inclusive, with slack)."""
    k0 = math.ceil(lo / h - 1e-9)
    k1 = math.floor(hi / h + 1e-9)
    return np.arange(k0, k1 + 1)


def _angle_offsets(radius: float, h: float) -> np.ndarray:
    """Angle offsets k·h/radius covering the circle once (no duplicate at ±π)."""
    n = max(int(math.floor(2 * math.pi * radius / h)), 1)
    k = np.arange(n) - n // 2
    return k * (2 * math.pi / n)


def _type_name(kind) -> str:
    return kind if isinstance(kind, str) else kind.name


def register_grid_rule(type_name, rule: GridRule, *, overwrite: bool = False) -> GridRule:
    """Register ``rule`` as the grid rule of the mechanism type named ``type_name``.

    Args:
        type_name: the type's registry name (``kind.name``), or the type itself.
        rule: ``rule(mech, resolution) -> configs (n, n_config)``, see the module docstring.
        overwrite: replace an existing rule (the built-in ones included).

    Returns:
        ``rule``, so it can be used inline.

    Raises:
        ValueError: an empty name, a name that already has a rule (without ``overwrite``),
        or a ``rule`` that is not callable with ``(mech, resolution)``.
    """
    name = _type_name(type_name)
    if not isinstance(name, str) or not name:
        raise ValueError(f"a grid rule needs a non-empty type name; got {type_name!r}")
    if not callable(rule):
        raise ValueError(f"a grid rule must be callable (mech, resolution); got {rule!r}")
    try:
        inspect.signature(rule).bind(None, None)
    except TypeError:
        raise ValueError(
            f"grid rule {rule!r} must accept (mech, resolution) -> configs (n, n_config)"
        ) from None
    except ValueError:  # no signature (some builtins): accept
        pass
    if name in GRID_RULES and not overwrite:
        raise ValueError(
            f"mechanism type {name!r} already has a grid rule; pass overwrite=True to replace it"
        )
    GRID_RULES[name] = rule
    return rule


def get_grid_rule(kind) -> GridRule:
    """The grid rule of a mechanism type (or type name): the registered one, else
    :func:`regular_grid_rule` (the default for a type without a rule)."""
    return GRID_RULES.get(_type_name(kind), regular_grid_rule)


def grid_rule_names() -> tuple[str, ...]:
    """Names of the types with a registered grid rule."""
    return tuple(GRID_RULES)


# ------------------------------------------------------------------- the default rule
def regular_grid_rule(mech, resolution: float) -> np.ndarray:
    """The default grid rule of a type without one (see the module docstring).

    A regular grid through x₀ with spacing ``resolution / config_scale(θ, x₀)`` per variable
    (the full circle for an angular one, ±:data:`REACH` metres of handle travel otherwise),
    passed through ``kind.project`` and de-duplicated.

    Raises:
        ValueError: a non-finite or zero ``config_scale`` at x₀, or more than
        :data:`MAX_DEFAULT_CANDIDATES` candidates — register a rule for the type instead.
    """
    h = float(resolution)
    kind = mech.kind
    th = jnp.asarray(np.asarray(mech.theta, dtype=float))
    x0 = np.asarray(mech.start(), dtype=float)
    c = x0.shape[0]
    if c == 0:
        return np.zeros((1, 0))
    scale = np.abs(np.asarray(kind.config_scale(th, jnp.asarray(x0)), dtype=float))
    hint = (
        f"register a grid rule for it (mechppl.inference.grid_rules.register_grid_rule"
        f"({kind.name!r}, rule)) or pass cells= to GridFilter"
    )
    if scale.shape != (c,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise ValueError(
            f"{kind.name}: the default grid rule needs a finite positive config_scale at the "
            f"start; got {scale.tolist()}; {hint}"
        )
    angular = tuple(getattr(kind, "angular", ()) or ()) + (False,) * c
    axes = []
    for i in range(c):
        if angular[i]:
            axes.append(x0[i] + _angle_offsets(scale[i], h))
        else:
            axes.append(x0[i] + _steps(-REACH, REACH, h) * (h / scale[i]))
    n = math.prod(a.size for a in axes)
    if n > MAX_DEFAULT_CANDIDATES:
        raise ValueError(
            f"{kind.name}: the default grid rule would build {n} candidate cells "
            f"(> {MAX_DEFAULT_CANDIDATES}) at resolution {h} m; {hint}"
        )
    grid = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    proj = jax.vmap(lambda x: kind.project(th, x))(jnp.asarray(grid))
    proj = np.asarray(proj, dtype=float)
    proj = proj[np.all(np.isfinite(proj), axis=1)]
    # de-duplicate (cells past a stop collapse onto it), keeping the grid's order
    _, first = np.unique(np.round(proj, 9), axis=0, return_index=True)
    return proj[np.sort(first)]


# ------------------------------------------------------------------ built-in rules
def free_rule(mech, resolution: float) -> np.ndarray:
    """free: a square grid of handle positions, ``resolution`` apart."""
    h = float(resolution)
    k = _steps(-REACH, REACH, h) * h
    X, Y = np.meshgrid(k, k, indexing="ij")
    return np.stack([X.ravel(), Y.ravel()], axis=1)


def fixed_rule(mech, resolution: float) -> np.ndarray:
    """fixed: the single (empty) configuration."""
    return np.zeros((1, 0))


def revolute_rule(mech, resolution: float) -> np.ndarray:
    """revolute: angles ``resolution / r`` apart through α₀, closing the circle."""
    r, a0 = np.asarray(mech.theta, dtype=float)
    return (a0 + _angle_offsets(r, float(resolution)))[:, None]


def prismatic_rule(mech, resolution: float) -> np.ndarray:
    """prismatic: β in steps of ``resolution`` through 0."""
    h = float(resolution)
    return (_steps(-REACH, REACH, h) * h)[:, None]


def latch1_rule(mech, resolution: float) -> np.ndarray:
    """latch-1: β from β_L down to 0 in steps of ``resolution``; per β the circle of radius
    r + β at angles ``resolution / (r + β)`` apart through α_L."""
    h = float(resolution)
    r, aL, bL = np.asarray(mech.theta, dtype=float)
    betas = bL - np.arange(0, int(math.floor(bL / h + 1e-9)) + 1) * h
    rows = []
    for b in betas:
        for a in aL + _angle_offsets(r + b, h):
            rows.append((a, b))
    return np.array(rows)


def latch2_rule(mech, resolution: float) -> np.ndarray:
    """latch-2: β₁ through β₁L over ± the type's travel; β₂ from β₂L down to 0."""
    h = float(resolution)
    _, b1L, b2L = np.asarray(mech.theta, dtype=float)
    travel = getattr(mech.kind, "travel", 0.3)
    b1 = b1L + _steps(-travel, travel, h) * h
    b2 = b2L - np.arange(0, int(math.floor(b2L / h + 1e-9)) + 1) * h
    B1, B2 = np.meshgrid(b1, b2, indexing="ij")
    return np.stack([B1.ravel(), B2.ravel()], axis=1)


for _name, _rule in (
    ("free", free_rule),
    ("fixed", fixed_rule),
    ("revolute", revolute_rule),
    ("prismatic", prismatic_rule),
    ("latch-1", latch1_rule),
    ("latch-2", latch2_rule),
):
    register_grid_rule(_name, _rule)
del _name, _rule
