"""The robot's domain: workspace, action sets and the evaluation sequence (SPEC §2, §7).

Units are metres. The plane is the robot's frame with the gripper's start pose at the
origin.

* Workspace: the square ``[-0.15, 0.15]^2`` (thesis §3.2.2).
* Absolute actions: targets on the 3x3 grid ``{-0.12, 0, 0.12}^2`` (Fig. 3-2a).
* Relative actions: 8 displacements of 0.12 m at angles ``k*pi/4`` from the current
  handle position (Fig. 3-2b). An action whose target leaves the workspace is never
  chosen (:func:`valid_relative_mask`).
* The 24-target actuation sequence of §5.4.1 / Fig. 5-3 (:data:`EVAL24`).
"""

from __future__ import annotations

import re

import numpy as np

# JAX is imported where an array function needs it, not at module top: ``mechppl.logs``
# (reading and checking a robot's log) imports this module and works without JAX.

#: The action-selection strategies of the thesis (SPEC §6; §3.3, §3.6.2, §5.4.2), as
#: :mod:`mechppl.actions` registers them; a name list here so the command line offers them
#: without importing JAX.
STRATEGY_NAMES: tuple[str, ...] = ("random", "entropy", "racing", "infogain")

#: Half-width of the square workspace [m].
WORKSPACE_HALF_WIDTH: float = 0.15

#: Absolute action targets, shape (9, 2) [m], row-major over y then x.
ABSOLUTE_TARGETS: np.ndarray = np.array(
    [(x, y) for y in (0.12, 0.0, -0.12) for x in (-0.12, 0.0, 0.12)], dtype=float
)
ABSOLUTE_TARGETS.setflags(write=False)

#: Relative action displacements, shape (8, 2) [m]: 0.12 m at angles k*pi/4, k = 0..7.
RELATIVE_STEP: float = 0.12
RELATIVE_DISPLACEMENTS: np.ndarray = RELATIVE_STEP * np.stack(
    [np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1
)
RELATIVE_DISPLACEMENTS.setflags(write=False)

_B = np.array(
    [
        (0.12, 0.0),
        (0.12, -0.12),
        (0.0, -0.12),
        (-0.12, -0.12),
        (-0.12, 0.0),
        (-0.12, 0.12),
        (0.0, 0.12),
        (0.12, 0.12),
    ]
)
#: The 24 actuation targets of thesis §5.4.1, Fig. 5-3 (clockwise B1, B1/2, B1, B2, ...), (24, 2).
EVAL24: np.ndarray = np.concatenate([np.stack([b, b / 2, b]) for b in _B], axis=0)
EVAL24.setflags(write=False)

#: Numerical slack when testing workspace membership [m].
_WS_TOL = 1e-9


def in_workspace(points, half_width: float = WORKSPACE_HALF_WIDTH):
    """Whether points lie in the closed workspace square.

    Args:
        points: array (..., 2) [m], NumPy or JAX.
        half_width: half-width of the square [m].

    Returns:
        Boolean array (...,).
    """
    if isinstance(points, np.ndarray):
        xp = np
    else:
        import jax.numpy as xp
    return xp.all(xp.abs(points) <= half_width + _WS_TOL, axis=-1)


def valid_relative_mask(position, displacements=RELATIVE_DISPLACEMENTS):
    """Which relative actions keep their target in the workspace.

    Args:
        position: current handle position (..., 2) [m].
        displacements: (A, 2) displacements [m].

    Returns:
        Boolean mask (..., A).
    """
    import jax.numpy as jnp

    position = jnp.asarray(position)
    targets = position[..., None, :] + jnp.asarray(displacements)
    return in_workspace(targets)


def check_targets(
    targets, *, workspace: bool = True, name: str = "targets", dim: int = 2
) -> np.ndarray:
    """Validate an action sequence of absolute targets and return it as a float array.

    Args:
        targets: array-like (T, D) or (D,) [m], D = ``dim`` (2 in the plane; 3 for the
            3-D types, whose workspace is not defined yet: ``workspace=False`` then).
        workspace: also require every target to lie in the (planar) workspace.
        name: what to call the argument in error messages.

    Returns:
        ``np.ndarray`` of shape (T, D).

    Raises:
        ValueError: wrong shape, non-finite values, or a target outside the workspace.
    """
    arr = np.asarray(targets, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[-1] != dim:
        raise ValueError(f"{name} must have shape (T, {dim}); got {np.shape(targets)}")
    if workspace and dim != 2:
        raise ValueError(f"the workspace is planar; check {dim}-D {name} with workspace=False")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if workspace:
        bad = ~in_workspace(arr)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(
                f"{name}[{i}] = ({arr[i, 0]:.4g}, {arr[i, 1]:.4g}) is outside the workspace "
                f"[-{WORKSPACE_HALF_WIDTH}, {WORKSPACE_HALF_WIDTH}]^2"
            )
    return arr


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PAIR = re.compile(rf"^\s*({_NUM})\s*,\s*({_NUM})\s*$")


def check_point(v, what: str) -> np.ndarray:
    """``v`` as a finite (2,) float array (x, y) [m]; ValueError naming ``what`` if not."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be two numbers (x, y) [m]; got {v!r}") from None
    if a.shape != (2,):
        raise ValueError(f"{what} must have shape (2,) (x, y) [m]; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinite values: {a}")
    return a


def parse_targets(text: str) -> np.ndarray:
    """Parse ``"x,y;x,y;..."`` (or ``"eval24"``) into a (T, 2) array of targets [m].

    Raises:
        ValueError: a malformed string, naming the offending item.
    """
    text = text.strip()
    if text.lower() == "eval24":
        return EVAL24.copy()
    if not text:
        raise ValueError("targets string is empty; expected 'x,y;x,y;...' or 'eval24'")
    out = []
    for i, item in enumerate(text.split(";")):
        if not item.strip() and i == len(text.split(";")) - 1:
            continue  # allow a trailing ';'
        m = _PAIR.match(item)
        if m is None:
            raise ValueError(
                f"malformed target #{i + 1} {item.strip()!r}: expected 'x,y' with two numbers"
            )
        out.append((float(m.group(1)), float(m.group(2))))
    return check_targets(np.array(out))
