"""Old module names kept for one release after a move: ``alias(__name__, new)`` makes the
old name the new module (the same object) and warns with a ``DeprecationWarning``."""

import importlib
import sys
import warnings


def alias(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}", DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)
