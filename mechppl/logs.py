"""Recorded robot logs: the file format ``mechppl identify`` reads and ``mechppl simulate
--log`` writes (``docs/logs.md``).

A log is one row per push: the commanded absolute target and the handle position observed
after it, both in the **robot's start frame** (the gripper's position when it grasped the
handle is the origin; SPEC §2), in metres:

=========== ========================================================================
column      meaning
=========== ========================================================================
target_x    commanded target, x [m] (inside the workspace [-0.15, 0.15]²)
target_y    commanded target, y [m]
obs_x       observed handle position after the push, x [m]
obs_y       observed handle position after the push, y [m]
t           optional: time of the observation [s], non-decreasing (informational)
=========== ========================================================================

A **3-D log** (issue #23 item 7; the 3-D types of :mod:`mechppl.models.spatial`) adds
``target_z`` and ``obs_z`` [m] (both or neither; targets in the workspace box
``[-0.15, 0.15]² x [-0.15, 0.15]``, :func:`mechppl.domain.in_workspace`). Either kind may
carry the gripper's orientation after each push as a unit quaternion, scalar first,
``obs_qw, obs_qx, obs_qy, obs_qz`` (all four or none; :data:`QUAT_TOL` is the unit-length
tolerance, that of :data:`mechppl.models.pose.QUAT_TOL`; ROS's ``x, y, z, w`` reordered):
read, checked and carried in :attr:`RobotLog.orientations`, not yet used by the filters.
Either kind may carry the force the gripper exerted at rest after each push [N] (#24 item
2), ``force_x, force_y`` (and ``force_z`` in a 3-D log; all or none), in
:attr:`RobotLog.forces`; ``mechppl identify --force-sigma`` uses them.

* **CSV** (``.csv``): a header row naming the columns (any order, case-insensitive), then
  one row per push; lines starting with ``#`` and blank lines are skipped (``simulate``
  writes its provenance there).
* **JSON** (``.json``): a list of row objects ``[{"target_x": ..., ...}, ...]``, or an
  object whose ``"rows"`` member is such a list (other members are metadata and ignored).

Every check names the row (1-based data row; for CSV also the file line) and the column:
a missing or unknown column (or a JSON key given twice), a value that is not a number,
NaN, infinite or beyond :data:`MAX_ABS_POSITION` (10 m) of the start, a target outside
the workspace, time going backwards, one of target_z/obs_z without the other, a
quaternion column without the other three, a quaternion of length off 1 by more than
:data:`QUAT_TOL`, and a first observation farther from the first target than the origin
is (plus :data:`START_TOLERANCE`) — the mark of a log in the robot's base frame rather
than its start frame, or in millimetres. Any problem is a ``ValueError`` with one line;
:func:`read_log` never returns a partly read log. Writing (:func:`write_log`) is atomic
(:func:`mechppl.io.atomic_write`).

This module needs only NumPy (no JAX): reading and checking a log is instant.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from mechppl.domain import WORKSPACE_HALF_WIDTH, describe_workspace, workspace_bounds
from mechppl.log_quaternion import QUAT_TOL, check_quaternion

#: The required columns, in the order :func:`write_log` writes them.
COLUMNS: tuple[str, ...] = ("target_x", "target_y", "obs_x", "obs_y")
#: The required columns of a 3-D log, in the order :func:`write_log` writes them.
COLUMNS_3D: tuple[str, ...] = ("target_x", "target_y", "target_z", "obs_x", "obs_y", "obs_z")
#: The columns that make a log 3-D (both or neither).
Z_COLUMNS: tuple[str, ...] = ("target_z", "obs_z")
#: The optional orientation: a unit quaternion (w, x, y, z), scalar first (all or none).
QUATERNION_COLUMNS: tuple[str, ...] = ("obs_qw", "obs_qx", "obs_qy", "obs_qz")
#: The optional gripper force at rest [N] (all of a log's dimension or none).
FORCE_COLUMNS: tuple[str, ...] = ("force_x", "force_y", "force_z")
#: The largest |force| component accepted [N]: beyond it a value is a unit mistake.
MAX_ABS_FORCE = 1e4
#: The optional time column [s].
TIME_COLUMN = "t"
#: File extensions by format.
FORMATS = {".csv": "csv", ".json": "json"}
#: At most this many rows. Time is linear in the rows: a 50,000-row log took 1 min 54 s with
#: ``--particles 100 --replicates 2 --check-top 1`` and would take over an hour with the
#: default bank (measured, docs/logs.md "Costs").
MAX_ROWS = 100_000
#: Largest log file read [bytes].
MAX_BYTES = 64 * 2**20
#: Slack [m] of the start-frame check: the compliant controller never moves the handle away
#: from the target (docs/decisions.md), so from the origin the first observation lies
#: within ‖target_1‖ of the first target, up to noise; 0.1 m is 4σ of the thesis's
#: largest world transition noise (0.025 m, ch. 5) and 10σ of its observation noise.
START_TOLERANCE = 0.1
#: The largest |value| of any position in a log [m]: no handle a robot arm pushes is 10 m
#: from where it was grasped; beyond it a value is a unit or column mistake (1e39 m
#: overflows the filters' float32 to inf and every log evidence to -inf).
MAX_ABS_POSITION = 10.0
#: Targets may leave the workspace by this much [m]: float32 rounding of 0.15 m (a
#: target a float32 controller chose on the boundary) is 6e-9 m.
WORKSPACE_SLACK = 1e-6


class RobotLog(NamedTuple):
    """A validated log.

    Attributes:
        targets: (T, D) commanded absolute targets [m], float64; D = 2 (planar) or 3.
        observations: (T, D) observed handle positions [m], float64.
        times: (T,) observation times [s], or ``None`` when the log has no ``t`` column.
        source: where it came from (a file name), for messages.
        orientations: (T, 4) the gripper's observed orientation after each push, unit
            quaternions (w, x, y, z) within :data:`QUAT_TOL` as read (not renormalised),
            or ``None`` when the log has no ``obs_q*`` columns. Carried, not yet used by
            the filters (docs/logs.md).
        forces: (T, D) the gripper's force at rest after each push [N], or ``None``.
    """

    targets: np.ndarray
    observations: np.ndarray
    times: np.ndarray | None = None
    source: str = "log"
    orientations: np.ndarray | None = None
    forces: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return int(self.targets.shape[0])

    @property
    def dim(self) -> int:
        """The size D of a target and an observed position: 2 or 3."""
        return int(self.targets.shape[1])


def log_columns(
    dim: int = 2, orientation: bool = False, time: bool = False, force: bool = False
) -> tuple:
    """The columns of a log, in the order :func:`write_log` writes them: the positions
    (:data:`COLUMNS` or :data:`COLUMNS_3D`), then :data:`QUATERNION_COLUMNS`, then the
    force (``force_x, force_y[, force_z]``), then ``t``."""
    cols = (COLUMNS if dim == 2 else COLUMNS_3D) + (QUATERNION_COLUMNS if orientation else ())
    return cols + (FORCE_COLUMNS[:dim] if force else ()) + ((TIME_COLUMN,) if time else ())


def _layout(index) -> tuple[int, bool, bool, bool]:
    """``(dim, orientation, time, force)`` of a checked column index (:func:`_columns`)."""
    dim = 3 if "obs_z" in index else 2
    return dim, "obs_qw" in index, TIME_COLUMN in index, "force_x" in index


def _where(source: str, row: int, line: int | None) -> str:
    at = f"line {line} (row {row})" if line is not None else f"row {row}"
    return f"{source} {at}"


def _number(value, source: str, row: int, line: int | None, column: str, text: bool) -> float:
    """A finite float from a CSV cell (``text``: a str) or a JSON value, or ValueError."""
    where = f"{_where(source, row, line)}, column {column}"
    if isinstance(value, str) and not text:
        raise ValueError(f"{where}: expected a number [m]; got the string {_show(value)}")
    if isinstance(value, bool) or value is None:
        raise ValueError(f"{where}: expected a number [m]; got {json.dumps(value)}")
    if isinstance(value, str):
        text = value.strip()
        if not text:
            raise ValueError(f"{where}: empty cell; expected a number")
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"{where}: {_show(text)} is not a number") from None
    elif isinstance(value, (int, float)):
        try:
            v = float(value)
        except OverflowError:
            raise ValueError(f"{where}: the number is too large") from None
    else:
        raise ValueError(f"{where}: expected a number; got a JSON {type(value).__name__}")
    if not math.isfinite(v):
        raise ValueError(f"{where}: {_show(value)} is not finite (NaN or infinite)")
    return v


def _show(value, n: int = 30) -> str:
    r = repr(value)
    return r if len(r) <= n else r[: n - 4] + "...'"


def _columns(names, source: str, line: int | None) -> dict[str, int]:
    """Column name -> index from a header (CSV) or a row's keys (JSON)."""
    where = f"{source} line {line} (header)" if line is not None else f"{source}"
    index: dict[str, int] = {}
    allowed = (*COLUMNS_3D, *QUATERNION_COLUMNS, *FORCE_COLUMNS, TIME_COLUMN)
    for i, raw in enumerate(names):
        name = str(raw).strip().lower()
        if name not in allowed:
            shown = _show(str(raw).strip()) if str(raw).strip() else "an empty name"
            raise ValueError(
                f"{where}: unknown column {shown}; the columns are "
                f"{', '.join(COLUMNS)} and optionally {TIME_COLUMN}; a 3-D log adds "
                f"{', '.join(Z_COLUMNS)}; the orientation is {', '.join(QUATERNION_COLUMNS)}; "
                f"the force [N] {', '.join(FORCE_COLUMNS)} (docs/logs.md)"
            )
        if name in index:
            raise ValueError(f"{where}: column {name} appears twice")
        index[name] = i
    z = [c for c in Z_COLUMNS if c in index]
    if len(z) == 1:
        other = Z_COLUMNS[1 - Z_COLUMNS.index(z[0])]
        raise ValueError(
            f"{where}: column {z[0]} without {other}; a 3-D log needs both "
            f"{', '.join(Z_COLUMNS)} (a planar log neither)"
        )
    q = [c for c in QUATERNION_COLUMNS if c in index]
    if q and len(q) < len(QUATERNION_COLUMNS):
        gone = [c for c in QUATERNION_COLUMNS if c not in index]
        raise ValueError(
            f"{where}: the orientation needs all four of {', '.join(QUATERNION_COLUMNS)} "
            f"(a unit quaternion, scalar first); missing {', '.join(gone)}"
        )
    f = [c for c in FORCE_COLUMNS if c in index]
    want = FORCE_COLUMNS[: 3 if z else 2]
    if f and f != list(want):
        raise ValueError(
            f"{where}: the force of a {3 if z else 2}-D log is {', '.join(want)} [N], all or "
            f"none; got {', '.join(f)}"
        )
    need = COLUMNS_3D if z else COLUMNS
    missing = [c for c in need if c not in index]
    if missing:
        raise ValueError(
            f"{where}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"a log needs {', '.join(need)} (optional {TIME_COLUMN})"
        )
    return index


def parse_csv(text: str, source: str = "log.csv") -> RobotLog:
    """Parse and validate a CSV log (module docstring); ``ValueError`` naming row and column."""
    if "\x00" in text:
        raise ValueError(f"{source}: not a text file (it contains NUL bytes)")
    reader = csv.reader(io.StringIO(text, newline=""), skipinitialspace=True, strict=True)
    index = None
    rows, lines = [], []
    try:
        for fields in reader:
            line = reader.line_num
            if not fields or all(not f.strip() for f in fields):
                continue
            if fields[0].lstrip().startswith("#"):
                continue
            if index is None:
                index = _columns(fields, source, line)
                width = len(fields)
                continue
            row = len(rows) + 1
            if len(fields) != width:
                raise ValueError(
                    f"{_where(source, row, line)}: {len(fields)} field(s) but the header "
                    f"names {width} columns"
                )
            if row > MAX_ROWS:
                raise ValueError(f"{source}: more than {MAX_ROWS} rows")
            rows.append(fields)
            lines.append(line)
    except csv.Error as err:
        raise ValueError(f"{source} line {reader.line_num}: malformed CSV ({err})") from None
    if index is None:
        raise ValueError(
            f"{source}: no header row; the first line must name the columns "
            f"{','.join(COLUMNS)} (optional {TIME_COLUMN})"
        )
    table = [
        {name: (fields[i], row, line) for name, i in index.items()}
        for row, (fields, line) in enumerate(zip(rows, lines, strict=True), start=1)
    ]
    return _finish(table, _layout(index), source, text=True)


class _Object(dict):
    """A JSON object that remembers the keys it was given more than once."""

    duplicates: tuple = ()


def _object(pairs) -> _Object:
    out = _Object(pairs)
    if len(out) != len(pairs):
        seen: set = set()
        out.duplicates = tuple(k for k, _ in pairs if k in seen or seen.add(k))
    return out


def parse_json(text: str, source: str = "log.json") -> RobotLog:
    """Parse and validate a JSON log (module docstring); ``ValueError`` naming the row."""
    try:
        data = json.loads(text, object_pairs_hook=_object)
    except json.JSONDecodeError as err:
        raise ValueError(
            f"{source}: not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})"
        ) from None
    except RecursionError:
        raise ValueError(f"{source}: the JSON is nested too deeply") from None
    except ValueError as err:  # e.g. an integer literal beyond Python's digit limit
        raise ValueError(f"{source}: not valid JSON ({' '.join(str(err).split())})") from None
    if isinstance(data, _Object) and data.duplicates:
        raise ValueError(f"{source}: key {_show(data.duplicates[0])} appears twice in the object")
    if isinstance(data, dict):
        if "rows" not in data:
            raise ValueError(
                f'{source}: a JSON log is a list of rows or an object with a "rows" list; '
                f'this object has no "rows" (keys: {_show(sorted(map(str, data))[:5], 60)})'
            )
        data = data["rows"]
    if not isinstance(data, list):
        raise ValueError(
            f"{source}: a JSON log is a list of row objects; got a JSON {type(data).__name__}"
        )
    if len(data) > MAX_ROWS:
        raise ValueError(f"{source}: more than {MAX_ROWS} rows")
    table, layout = [], None
    for row, item in enumerate(data, start=1):
        if not isinstance(item, dict):
            raise ValueError(
                f"{source} row {row}: expected an object with "
                f"{', '.join(COLUMNS)}; got a JSON {type(item).__name__}"
            )
        if isinstance(item, _Object) and item.duplicates:
            raise ValueError(
                f"{source} row {row}: key {_show(item.duplicates[0])} appears twice (JSON "
                "keeps the last silently; give each column once)"
            )
        index = _columns(list(item), f"{source} row {row}", None)
        here = _layout(index)
        if layout is None:
            layout = here
        for j, cols in enumerate((Z_COLUMNS, QUATERNION_COLUMNS, (TIME_COLUMN,), FORCE_COLUMNS)):
            if here[j] != layout[j]:
                named = f"column {cols[0]}" if len(cols) == 1 else f"columns {', '.join(cols)}"
                raise ValueError(f"{source} row {row}: {named} must be in every row or in none")
        table.append({str(k).strip().lower(): (v, row, None) for k, v in item.items()})
    return _finish(table, layout, source, text=False)


def _finish(table, layout, source: str, *, text: bool) -> RobotLog:
    if not table:
        raise ValueError(f"{source}: the log has no rows (at least one push is needed)")
    dim, has_q, has_t, has_f = layout
    cols = log_columns(dim, has_q, has_t, has_f)
    values = np.empty((len(table), len(cols)))
    for r, cells in enumerate(table):
        for j, c in enumerate(cols):
            v, row, line = cells[c]
            values[r, j] = _number(v, source, row, line, c, text)
    q = values[:, 2 * dim : 2 * dim + 4] if has_q else None
    r = 2 * dim + 4 * has_q
    f = values[:, r : r + dim] if has_f else None
    tg, ob, t = values[:, 0:dim], values[:, dim : 2 * dim], values[:, -1] if has_t else None
    log = RobotLog(tg, ob, t, source, q, f)
    lines = [cells[COLUMNS[0]][2] for cells in table]
    return check_log(log, lines=lines)


def _point(v) -> str:
    """``(x, y)`` or ``(x, y, z)`` [m] to 4 significant digits, for messages."""
    return "(" + ", ".join(f"{float(c):.4g}" for c in v) + ")"


def check_log(log: RobotLog, *, lines=None) -> RobotLog:
    """Validate a log's values (workspace, time order, start frame, orientation); return it.

    Args:
        log: the log (arrays of any float dtype; converted to float64): (T, 2) or (T, 3)
            targets and observations, optional (T,) times and (T, 4) orientations.
        lines: optional file line of each row, for messages.

    Raises:
        ValueError: one line naming the first bad row and column.
    """
    src = log.source
    tg = np.asarray(log.targets, dtype=float)
    ob = np.asarray(log.observations, dtype=float)
    if tg.ndim != 2 or tg.shape[1] not in (2, 3) or ob.shape != tg.shape or tg.shape[0] == 0:
        raise ValueError(
            f"{src}: targets and observations must be two matching non-empty (T, 2) arrays "
            f"(or (T, 3) in 3-D); got {tg.shape} and {ob.shape}"
        )
    if tg.shape[0] > MAX_ROWS:
        raise ValueError(f"{src}: more than {MAX_ROWS} rows")
    dim = tg.shape[1]
    cols = log_columns(dim)
    times = None if log.times is None else np.asarray(log.times, dtype=float)
    if times is not None and times.shape != (tg.shape[0],):
        raise ValueError(f"{src}: times must have shape ({tg.shape[0]},); got {times.shape}")
    quat = getattr(log, "orientations", None)
    quat = None if quat is None else np.asarray(quat, dtype=float)
    if quat is not None and quat.shape != (tg.shape[0], 4):
        raise ValueError(
            f"{src}: orientations must have shape ({tg.shape[0]}, 4) (unit quaternions "
            f"w, x, y, z); got {quat.shape}"
        )

    force = getattr(log, "forces", None)
    force = None if force is None else np.asarray(force, dtype=float)
    if force is not None and force.shape != tg.shape:
        raise ValueError(
            f"{src}: forces must have shape {tg.shape} (the gripper's force [N] per push); "
            f"got {force.shape}"
        )

    def at(i):
        return _where(src, i + 1, None if lines is None else lines[i])

    checked = [(tg, cols[:dim]), (ob, cols[dim:])]
    checked += [(quat, QUATERNION_COLUMNS)] if quat is not None else []
    for arr, names in (*checked, *([(force, FORCE_COLUMNS)] if force is not None else [])):
        bad = ~np.isfinite(arr)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(f"{at(i)}, column {names[j]}: {arr[i, j]!r} is not finite")
    if times is not None and not np.all(np.isfinite(times)):
        i = int(np.argmax(~np.isfinite(times)))
        raise ValueError(f"{at(i)}, column {TIME_COLUMN}: {times[i]!r} is not finite")
    w = WORKSPACE_HALF_WIDTH
    if dim == 2:
        outside = np.abs(tg) > w + WORKSPACE_SLACK
        box = f"[-{w}, {w}]²"
    else:
        lo, hi = workspace_bounds(3)
        outside = (tg < lo - WORKSPACE_SLACK) | (tg > hi + WORKSPACE_SLACK)
        box = f"box {describe_workspace(3)}"
    if outside.any():
        i, j = np.argwhere(outside)[0]
        raise ValueError(
            f"{at(i)}, column {cols[j]}: target {_point(tg[i])} m is outside "
            f"the workspace {box} m (targets are in metres, in the robot's start frame)"
        )
    far = np.abs(ob) > MAX_ABS_POSITION  # (the targets' workspace is tighter)
    if far.any():
        i, j = np.argwhere(far)[0]
        raise ValueError(
            f"{at(i)}, column {cols[dim + j]}: {ob[i, j]:.6g} m is beyond "
            f"±{MAX_ABS_POSITION:g} m of the start (positions are in metres, in the robot's "
            "start frame; docs/logs.md)"
        )
    if force is not None and (np.abs(force) > MAX_ABS_FORCE).any():
        i, j = np.argwhere(np.abs(force) > MAX_ABS_FORCE)[0]
        raise ValueError(
            f"{at(i)}, column {FORCE_COLUMNS[j]}: {force[i, j]:.6g} N is beyond "
            f"±{MAX_ABS_FORCE:g} N (forces are in newtons; docs/logs.md)"
        )
    if quat is not None:
        length = np.sqrt(np.sum(quat**2, axis=1))
        off = np.abs(length - 1.0) > QUAT_TOL
        if off.any():
            i = int(np.argmax(off))
            raise ValueError(
                f"{at(i)}, columns {', '.join(QUATERNION_COLUMNS)}: the orientation "
                f"({', '.join(f'{v:.6g}' for v in quat[i])}) has length {length[i]:.6g}; a "
                f"unit quaternion (w, x, y, z), scalar first, within {QUAT_TOL:g} of length "
                "1 is needed (ROS's x, y, z, w reordered; docs/logs.md)"
            )
    if times is not None and tg.shape[0] > 1:
        back = np.diff(times) < 0
        if back.any():
            i = int(np.argmax(back)) + 1
            raise ValueError(
                f"{at(i)}, column {TIME_COLUMN}: time goes backwards ({times[i]:.6g} s after "
                f"{times[i - 1]:.6g} s); rows must be in the order the pushes were made"
            )
    # the handle starts at the origin; the controller never moves it away from the target
    if dim == 2:  # (hypot: the planar numbers as they always were)
        d_first = float(np.hypot(*(ob[0] - tg[0])))
        reach = float(np.hypot(*tg[0]))
    else:
        d_first = float(np.linalg.norm(ob[0] - tg[0]))
        reach = float(np.linalg.norm(tg[0]))
    if d_first > reach + START_TOLERANCE:
        raise ValueError(
            f"{at(0)}, columns {', '.join(cols[dim:])}: the first observed position "
            f"{_point(ob[0])} m is {d_first:.3g} m from the first target, but a "
            f"handle starting at the origin ends within {reach:.3g} m of it (+{START_TOLERANCE} m "
            "for noise): is the log in the robot's start frame and in metres? (docs/logs.md)"
        )
    return RobotLog(tg, ob, times, src, quat, force)


def read_log(path) -> RobotLog:
    """Read and validate a ``.csv`` or ``.json`` log file (module docstring).

    Raises:
        ValueError: a path that is not a readable file, an unknown extension, or any
            problem in the content (one line naming row and column).
    """
    p = Path(path)
    name = str(path)
    fmt = FORMATS.get(p.suffix.lower())
    if fmt is None:
        raise ValueError(
            f"log {name!r}: unknown format {p.suffix or '(no extension)'!r}; a log is a "
            ".csv or .json file (docs/logs.md)"
        )
    try:
        if not p.exists():
            raise ValueError(f"log {name!r}: no such file")
        if not p.is_file():
            raise ValueError(f"log {name!r} is {'a folder' if p.is_dir() else 'not a file'}")
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise ValueError(f"log {name!r}: {size} bytes; at most {MAX_BYTES} are read")
        raw = p.read_bytes()
    except OSError as err:
        raise ValueError(f"log {name!r}: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ValueError(f"log {name!r}: not UTF-8 text (byte {err.start})") from None
    return parse_csv(text, name) if fmt == "csv" else parse_json(text, name)


def format_log(log: RobotLog, fmt: str = "csv", comments=()) -> str:
    """The text of a log in ``fmt`` (``"csv"`` or ``"json"``); floats exactly (``repr``).

    ``comments``: lines written as ``# ...`` before the CSV header, or as the JSON
    object's ``"meta"`` list.
    """
    tg, ob = np.asarray(log.targets, float), np.asarray(log.observations, float)
    quat, force = getattr(log, "orientations", None), getattr(log, "forces", None)
    cols = log_columns(tg.shape[1], quat is not None, log.times is not None, force is not None)
    data = [*tg.T, *ob.T]
    for extra in (quat, force):
        data += [] if extra is None else [*np.asarray(extra, float).T]
    if log.times is not None:
        data.append(np.asarray(log.times, float))
    rows = np.stack(data, axis=1)
    if fmt == "csv":
        out = [f"# {' '.join(str(c).split())}" for c in comments]
        out.append(",".join(cols))
        out += [",".join(repr(float(v)) for v in r) for r in rows]
        return "\n".join(out) + "\n"
    if fmt == "json":
        payload = {
            "meta": [str(c) for c in comments],
            "rows": [{c: float(v) for c, v in zip(cols, r, strict=True)} for r in rows],
        }
        return json.dumps(payload, indent=1) + "\n"
    raise ValueError(f"unknown log format {fmt!r}; choose 'csv' or 'json'")


def log_format_of(path, what: str = "log") -> str:
    """``"csv"`` or ``"json"`` from ``path``'s extension, or ValueError naming ``what``."""
    fmt = FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise ValueError(
            f"{what} {str(path)!r}: a log file ends in .csv or .json; got "
            f"{Path(path).suffix or 'no extension'!r}"
        )
    return fmt


def write_log(path, log: RobotLog, comments=()) -> Path:
    """Write ``log`` to ``path`` (format by extension) atomically; return the path."""
    from mechppl.io import write_text

    return write_text(path, format_log(log, log_format_of(path), comments))


__all__ = [
    "COLUMNS",
    "COLUMNS_3D",
    "FORCE_COLUMNS",
    "QUATERNION_COLUMNS",
    "QUAT_TOL",
    "Z_COLUMNS",
    "MAX_ABS_POSITION",
    "MAX_ROWS",
    "START_TOLERANCE",
    "TIME_COLUMN",
    "RobotLog",
    "check_log",
    "check_quaternion",
    "format_log",
    "log_columns",
    "log_format_of",
    "parse_csv",
    "parse_json",
    "read_log",
    "write_log",
]
