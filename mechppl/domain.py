"""The robot's domain: workspace, action sets and the evaluation sequence (SPEC §2, §7).

Units are metres. The plane is the robot's frame with the gripper's start pose at the
origin.

* Workspace: the square ``[-0.15, 0.15]^2`` (thesis §3.2.2).
* Absolute actions: targets on the 3x3 grid ``{-0.12, 0, 0.12}^2`` (Fig. 3-2a).
* Relative actions: 8 displacements of 0.12 m at angles ``k*pi/4`` from the current
  handle position (Fig. 3-2b). An action whose target leaves the workspace is never
  chosen (:func:`valid_relative_mask`).
* The 24-target actuation sequence of §5.4.1 / Fig. 5-3 (:data:`EVAL24`).

In 3-D (issue #23 item 3; ``docs/decisions.md``, "The 3-D workspace and action sets"):

* Workspace: the box ``[-0.15, 0.15]^2 x [-0.15, 0.15]`` (:data:`WORKSPACE_Z_RANGE`): the
  planar square lifted with a stated z range.
* Absolute actions: the 27 targets ``{-0.12, 0, 0.12}^3`` (:data:`ABSOLUTE_TARGETS_3D`).
* Relative actions: 18 displacements of 0.12 m along a Fibonacci set of directions
  (:func:`fibonacci_directions`, :data:`RELATIVE_DISPLACEMENTS_3D`), whose median
  nearest-neighbour angle (45.4°) is the planar set's 45°.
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

#: The workspace's z range in 3-D [m]: the planar square lifted to the box
#: [-h, h]^2 x [z_lo, z_hi] (``docs/decisions.md``).
WORKSPACE_Z_RANGE: tuple[float, float] = (-0.15, 0.15)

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

#: Absolute action targets in 3-D, shape (27, 3) [m]: the planar grid's levels
#: {-0.12, 0, 0.12} in x, y and z, row-major over z, then y, then x.
ABSOLUTE_TARGETS_3D: np.ndarray = np.array(
    [(x, y, z) for z in (0.12, 0.0, -0.12) for y in (0.12, 0.0, -0.12) for x in (-0.12, 0.0, 0.12)],
    dtype=float,
)
ABSOLUTE_TARGETS_3D.setflags(write=False)

#: How many directions the 3-D relative set has: the Fibonacci set whose median
#: nearest-neighbour angle (45.4°) is closest to the planar set's 45°.
RELATIVE_DIRECTIONS_3D: int = 18


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (the Fibonacci set), (n, 3).

    Direction i has z_i = 1 − (2i + 1)/n (equal-area bands) and azimuth i·π(3 − √5) (the
    golden angle), so no two share a band and none is a pole.

    Raises:
        ValueError: ``n`` < 1.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"a Fibonacci set needs at least one direction; got n = {n}")
    i = np.arange(n)
    z = 1.0 - (2.0 * i + 1.0) / n
    r = np.sqrt(1.0 - z * z)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


#: Relative action displacements in 3-D, shape (18, 3) [m]: 0.12 m (the planar set's
#: radius) along :func:`fibonacci_directions` (18).
RELATIVE_DISPLACEMENTS_3D: np.ndarray = RELATIVE_STEP * fibonacci_directions(RELATIVE_DIRECTIONS_3D)
RELATIVE_DISPLACEMENTS_3D.setflags(write=False)

#: Numerical slack when testing workspace membership [m].
_WS_TOL = 1e-9


def in_workspace(points, half_width: float = WORKSPACE_HALF_WIDTH):
    """Whether points lie in the closed workspace: the square, or in 3-D the box.

    Args:
        points: array (..., D) [m], NumPy or JAX; D = 2 (the square ``[-h, h]^2``) or 3
            (the box ``[-h, h]^2 x`` :data:`WORKSPACE_Z_RANGE`).
        half_width: half-width h of the square [m].

    Returns:
        Boolean array (...,).
    """
    if isinstance(points, np.ndarray):
        xp = np
    else:
        import jax.numpy as xp
    if points.shape[-1] != 3:
        return xp.all(xp.abs(points) <= half_width + _WS_TOL, axis=-1)
    lo, hi = workspace_bounds(3, half_width)
    return xp.all((points >= lo - _WS_TOL) & (points <= hi + _WS_TOL), axis=-1)


def workspace_bounds(dim: int, half_width: float = WORKSPACE_HALF_WIDTH):
    """The workspace's corners ``(low (D,), high (D,))`` [m] for D = ``dim`` (2 or 3).

    Raises:
        ValueError: another ``dim``.
    """
    if dim == 2:
        return np.full(2, -half_width), np.full(2, half_width)
    if dim == 3:
        z_lo, z_hi = WORKSPACE_Z_RANGE
        return np.array([-half_width, -half_width, z_lo]), np.array([half_width, half_width, z_hi])
    raise ValueError(f"the workspace is 2-D (the square) or 3-D (the box); got dim = {dim}")


def describe_workspace(dim: int) -> str:
    """The workspace in words, for error messages: ``[-0.15, 0.15]^2`` or the box."""
    h = WORKSPACE_HALF_WIDTH
    if dim == 2:
        return f"[-{h}, {h}]^2"
    z_lo, z_hi = WORKSPACE_Z_RANGE
    return f"[-{h}, {h}]^2 x [{z_lo}, {z_hi}]"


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
            3-D types).
        workspace: also require every target to lie in the workspace (the square, or in
            3-D the box, :func:`in_workspace`).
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
    if workspace and dim not in (2, 3):
        raise ValueError(f"the workspace is 2-D or 3-D; check {dim}-D {name} with workspace=False")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if workspace:
        bad = ~in_workspace(arr)
        if np.any(bad):
            i = int(np.argmax(bad))
            point = ", ".join(f"{v:.4g}" for v in arr[i])
            raise ValueError(
                f"{name}[{i}] = ({point}) is outside the workspace {describe_workspace(dim)}"
            )
    return arr


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_PAIR = re.compile(rf"^\s*({_NUM})\s*,\s*({_NUM})\s*$")
_TRIPLE = re.compile(rf"^\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*$")


def check_point(v, what: str, dim: int = 2) -> np.ndarray:
    """``v`` as a finite (D,) float array (x, y[, z]) [m], D = ``dim`` (2 or 3); ValueError
    naming ``what`` if not."""
    xyz, count = ("(x, y)", "two") if dim == 2 else ("(x, y, z)", "three")
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {count} numbers {xyz} [m]; got {v!r}") from None
    if a.shape != (dim,):
        raise ValueError(f"{what} must have shape ({dim},) {xyz} [m]; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinite values: {a}")
    return a


def parse_targets(text: str, dim: int = 2) -> np.ndarray:
    """Parse ``"x,y;x,y;..."`` (or ``"eval24"``) into a (T, 2) array of targets [m]; with
    ``dim=3``, ``"x,y,z;..."`` into (T, 3) in the box (``"eval24"``: the 24 targets at
    z = 0).

    Raises:
        ValueError: a malformed string, naming the offending item.
    """
    text = text.strip()
    if text.lower() == "eval24":
        return EVAL24.copy() if dim == 2 else np.pad(EVAL24, ((0, 0), (0, 1)))
    shape = "'x,y;x,y;...'" if dim == 2 else "'x,y,z;x,y,z;...'"
    if not text:
        raise ValueError(f"targets string is empty; expected {shape} or 'eval24'")
    pattern = _PAIR if dim == 2 else _TRIPLE
    out = []
    for i, item in enumerate(text.split(";")):
        if not item.strip() and i == len(text.split(";")) - 1:
            continue  # allow a trailing ';'
        m = pattern.match(item)
        if m is None:
            what = "'x,y' with two numbers" if dim == 2 else "'x,y,z' with three numbers"
            raise ValueError(f"malformed target #{i + 1} {item.strip()!r}: expected {what}")
        out.append(tuple(float(g) for g in m.groups()))
    return check_targets(np.array(out), dim=dim)
