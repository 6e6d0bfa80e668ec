"""Old module names kept for one release after a move: ``alias(__name__, new)`` makes the
old name the new module (the same object) and warns with a ``DeprecationWarning``."""

import importlib
import sys
import warnings


def alias(old: str, new: str) -> None:
    warnings.warn(f"{old} moved to {new}", DeprecationWarning, stacklevel=3)
    sys.modules[old] = importlib.import_module(new)


def deprecated(module: str, names: dict, *, stacklevel: int = 2):
    """A module ``__getattr__`` for names kept one release: ``names[name] = (value, why)``;
    reading ``name`` warns ``why`` (``DeprecationWarning``) and returns ``value()``."""

    def __getattr__(name: str):
        if name in names:
            value, why = names[name]
            warnings.warn(why, DeprecationWarning, stacklevel=stacklevel)
            return value()
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__
