"""Registry of mechanism types by name (``"free"``, ``"revolute"``, ``"latch-1"``, ...)."""

from __future__ import annotations

import difflib
import importlib

from mechppl.models.base import MechanismType
from mechppl.models.latch import Latch1, Latch2
from mechppl.models.simple import Fixed, Free, Prismatic, Revolute

_TYPES: dict[str, MechanismType] = {}
_ALIASES = {
    "revprisl": "latch-1",
    "prisprisl": "latch-2",
    "latch1": "latch-1",
    "latch2": "latch-2",
    "door": "revolute",
}


#: Opt-in types: not registered (nor listed) until first named, then imported from their
#: module, which registers them — so the planar registry, its listings and every planar
#: number stay what they were, while a study or ``identify --types`` can name them plainly.
_OPT_IN = {
    **dict.fromkeys(
        ("free-3d", "fixed-3d", "revolute-3d", "prismatic-3d", "latch-1-3d", "latch-2-3d"),
        "mechppl.models.spatial",
    ),
    **dict.fromkeys(("revolute-stops", "prismatic-stops"), "mechppl.models.stops"),
    **dict.fromkeys(("revolute-spring", "prismatic-spring"), "mechppl.models.springs"),
    **dict.fromkeys(("revolute-friction", "prismatic-friction"), "mechppl.models.friction"),
}


def register_type(kind: MechanismType, *, overwrite: bool = False) -> MechanismType:
    """Add a (user-defined) mechanism type to the registry under ``kind.name``."""
    if not isinstance(kind, MechanismType):
        raise TypeError(f"expected a MechanismType instance; got {type(kind).__name__}")
    if not kind.name:
        raise ValueError("a mechanism type needs a non-empty name")
    if kind.name in _TYPES and not overwrite:
        raise ValueError(f"a mechanism type named {kind.name!r} is already registered")
    _TYPES[kind.name] = kind
    return kind


def get_type(name: str | MechanismType) -> MechanismType:
    """Look up a mechanism type by name (case-insensitive; ``RevPrisL`` etc. accepted; an
    opt-in type — the spatial ones, those with stops, springs or friction — imported on
    first use), or import a user type as ``"module:attr"`` (``"mypkg.types:SLIDER"``),
    which registers it under its name (so TOML studies and ``identify --types`` can name it
    that way).

    Raises:
        ValueError: unknown name, with the closest known names; for ``"module:attr"``, a
        module that cannot be imported, a missing attribute, an attribute that is not a
        :class:`MechanismType`, or another type already registered under its name.
    """
    if isinstance(name, MechanismType):
        return name
    if ":" in str(name):
        return _import_type(str(name).strip())
    key = str(name).strip().lower()
    if key not in _TYPES:
        key = _ALIASES.get(key, key)
    if key not in _TYPES and key in _OPT_IN:
        importlib.import_module(_OPT_IN[key])  # registers it
    if key not in _TYPES:
        known = [*_TYPES, *(k for k in _OPT_IN if k not in _TYPES)]
        close = difflib.get_close_matches(key, known, n=3)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        opt = ", ".join(k for k in _OPT_IN if k not in _TYPES)
        more = f"; opt-in: {opt}" if opt else ""
        raise ValueError(
            f"unknown mechanism type {name!r}{hint} (known: {', '.join(_TYPES)}{more})"
        )
    return _TYPES[key]


def _import_type(path: str) -> MechanismType:
    module, _, attr = path.partition(":")
    if not module or not attr:
        raise ValueError(f"a user type is named 'module:attr'; got {path!r}")
    try:
        mod = importlib.import_module(module)
    except ImportError as err:
        raise ValueError(
            f"mechanism type {path!r}: cannot import module {module!r} ({err})"
        ) from None
    if not hasattr(mod, attr):
        raise ValueError(f"mechanism type {path!r}: module {module!r} has no attribute {attr!r}")
    kind = getattr(mod, attr)
    if not isinstance(kind, MechanismType):
        raise ValueError(f"mechanism type {path!r} is a {type(kind).__name__}, not a MechanismType")
    if _TYPES.get(kind.name) is not kind:
        try:
            register_type(kind)
        except ValueError as err:
            raise ValueError(f"mechanism type {path!r}: {err}") from None
    return kind


def type_names() -> tuple[str, ...]:
    return tuple(_TYPES)


def opt_in_names() -> tuple[str, ...]:
    """The opt-in types' names (registered on first use by :func:`get_type`)."""
    return tuple(_OPT_IN)


FREE = register_type(Free())
FIXED = register_type(Fixed())
REVOLUTE = register_type(Revolute())
PRISMATIC = register_type(Prismatic())
LATCH1 = register_type(Latch1())
LATCH2 = register_type(Latch2())

#: The six types of the thesis, in Table 3.1's order.
THESIS_TYPES: tuple[MechanismType, ...] = (FREE, FIXED, REVOLUTE, PRISMATIC, LATCH1, LATCH2)
