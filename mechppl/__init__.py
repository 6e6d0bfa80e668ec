"""mechppl — Bayesian identification and comparison of kinematic mechanisms.

See ``README.md`` for a tour and ``docs/`` for the design decisions.
"""

from mechppl import domain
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

__version__ = "0.1.0"

__all__ = [
    "domain", "INSTANCES", "TABLE_3_2", "TABLE_3_3", "Controller", "Mechanism", "Noise",
    "World", "get_instance", "get_noise", "get_type", "__version__",
]
