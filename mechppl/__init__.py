"""mechppl — Bayesian identification and comparison of kinematic mechanisms.

See ``README.md`` for a tour and ``docs/`` for the design decisions.
"""

from mechppl import domain
from mechppl.identifier import Identifier
from mechppl.models import (
    INSTANCES,
    TABLE_3_2,
    TABLE_3_3,
    Controller,
    Mechanism,
    Noise,
    World,
    get_instance,
    get_noise,
    get_type,
)

try:  # the installed distribution's version (pyproject.toml), or a marker when not installed
    from importlib.metadata import PackageNotFoundError as _NotFound
    from importlib.metadata import version as _dist_version

    __version__ = _dist_version("mechppl")
except _NotFound:  # pragma: no cover - running from a source tree without installing
    __version__ = "0+unknown"

__all__ = [
    "domain",
    "Identifier",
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
    "__version__",
]
