"""mechppl — Bayesian identification and comparison of kinematic mechanisms.

See ``README.md`` for a tour and ``docs/`` for the design decisions.

The names below are imported on first use (a module ``__getattr__``, PEP 562), so that
``import mechppl`` — and ``mechppl --version``, which runs through it — does not import
JAX; ``from mechppl import Identifier`` works as before.
"""

from __future__ import annotations

import importlib

try:  # the installed distribution's version (pyproject.toml), or a marker when not installed
    from importlib.metadata import PackageNotFoundError as _NotFound
    from importlib.metadata import version as _dist_version

    __version__ = _dist_version("mechppl")
except _NotFound:  # pragma: no cover - running from a source tree without installing
    __version__ = "0+unknown"

#: public name -> the module it lives in
_LAZY = {
    "domain": None,  # a submodule
    "Identifier": "mechppl.app.identifier",
    **{
        n: "mechppl.models"
        for n in (
            "INSTANCES",
            "TABLE_3_2",
            "TABLE_3_3",
            "Controller",
            "Mechanism",
            "Noise",
            "World",
            "get_instance",
            "get_noise",
            "get_type",
        )
    },
}

__all__ = [*_LAZY, "__version__"]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'mechppl' has no attribute {name!r}")
    where = _LAZY[name]
    value = (
        importlib.import_module(f"mechppl.{name}")
        if where is None
        else getattr(importlib.import_module(where), name)
    )
    globals()[name] = value
    return value


def __dir__():
    return sorted({*globals(), *_LAZY})
