"""JAX's persistent compilation cache for mechppl's commands and the online ``Identifier``.

XLA compiling is most of a short run (``mechppl identify`` on a small log, the demo's first
posterior): :func:`enable_compilation_cache` points JAX's on-disk cache at a folder, so a
second process that compiles the same program reads the executable back instead of
compiling it again. Only XLA's compile is cached; tracing and lowering still run in every
process. The results are the same executables, so the same numbers, bit for bit.

The folder (:func:`cache_dir`), first match wins:

1. ``MECHPPL_NO_CACHE`` set to anything but ``""``, ``0``, ``false``, ``no``, ``off``: no
   cache at all (nothing is created, JAX's configuration is left alone);
2. the ``path`` given to :func:`enable_compilation_cache`;
3. ``$MECHPPL_CACHE_DIR``;
4. ``$XDG_CACHE_HOME/mechppl/jax`` when ``XDG_CACHE_HOME`` is an absolute path;
5. ``~/.cache/mechppl/jax``.

Deleting the folder clears the cache (it grows without a bound: a few megabytes per set of
options, 2.4 MB for the default ``identify``, and a new set per mechppl or JAX version).
JAX treats the cache as trusted code, so the folders created here are the user's only
(mode 0700).

No JAX import at module top: ``import mechppl.cache`` is cheap (``mechppl --version``).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path

#: the environment variables (module docstring)
ENV_DIR = "MECHPPL_CACHE_DIR"
ENV_OFF = "MECHPPL_NO_CACHE"
#: values of ``MECHPPL_NO_CACHE`` that leave the cache on
_OFF_FALSE = ("", "0", "false", "no", "off")
#: programs that compiled faster than this [s] are not written (JAX's
#: ``jax_persistent_cache_min_compile_time_secs``, default 1 s): 0, every program, as
#: measured (docs/decisions.md, "The compilation cache"): the 100 of ``identify``'s 109
#: programs that compile in under 1 s took 6.3 s to compile and 0.58 s to read back; and
#: with no threshold, no program near it is written by one run and not by the next
MIN_COMPILE_TIME_S = 0.0
#: executables smaller than this [bytes] are not written
#: (``jax_persistent_cache_min_entry_size_bytes``; -1 would mean "no bound, and JAX may
#: not override it"; 0 lets JAX pick, which is also no bound on the CPU)
MIN_ENTRY_BYTES = 0

_warned: set[str] = set()  # folders already warned about (one warning per folder)


class CompilationCacheWarning(UserWarning):
    """The cache folder could not be used; the work runs without the cache."""


def cache_disabled(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``MECHPPL_NO_CACHE`` turns the cache off (``environ``: default
    ``os.environ``)."""
    env = os.environ if environ is None else environ
    return env.get(ENV_OFF, "").strip().lower() not in _OFF_FALSE


def cache_dir(path=None, environ: Mapping[str, str] | None = None) -> Path | None:
    """The cache folder (module docstring's order), or None when ``MECHPPL_NO_CACHE``
    turns it off. Pure: reads ``environ`` (default ``os.environ``) and the home folder,
    creates nothing."""
    env = os.environ if environ is None else environ
    if cache_disabled(env):
        return None
    if path is not None and str(path).strip():
        return Path(path).expanduser()
    if env.get(ENV_DIR, "").strip():
        return Path(env[ENV_DIR]).expanduser()
    xdg = env.get("XDG_CACHE_HOME", "").strip()
    if xdg and os.path.isabs(xdg):  # the XDG spec: a relative value is ignored
        return Path(xdg) / "mechppl" / "jax"
    home = env.get("HOME", "").strip()
    return (Path(home) if home else Path.home()) / ".cache" / "mechppl" / "jax"


def _usable(folder: Path) -> None:
    """Create ``folder`` (0700) and write and remove a probe file in it, or OSError."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    if not folder.is_dir():
        raise NotADirectoryError(f"not a folder: {folder}")
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
        pass


def enable_compilation_cache(path=None) -> Path | None:
    """Turn JAX's persistent compilation cache on for this process; return its folder.

    Args:
        path: the folder; default :func:`cache_dir`'s (``$MECHPPL_CACHE_DIR``, the XDG
            cache folder, ``~/.cache/mechppl/jax``). ``MECHPPL_NO_CACHE`` overrides it.

    Returns:
        The folder in use, or None when the cache stays off: ``MECHPPL_NO_CACHE``, JAX's own
        ``jax_enable_compilation_cache`` off, or a folder that cannot be created or written
        (then one :class:`CompilationCacheWarning` per folder and process, and the work
        runs uncached — never an error).

    Sets ``jax_compilation_cache_dir``, ``jax_persistent_cache_min_compile_time_secs``
    (:data:`MIN_COMPILE_TIME_S`) and ``jax_persistent_cache_min_entry_size_bytes``
    (:data:`MIN_ENTRY_BYTES`). Idempotent: a process keeps the first folder; when
    ``jax_compilation_cache_dir`` was already set (by the user's own code, JAX's
    ``JAX_COMPILATION_CACHE_DIR``, or an earlier call) nothing is changed and that
    folder is returned. Call it before the first compile for the whole run to be cached
    (JAX opens the folder at its first compile after the folder is set).
    """
    folder = cache_dir(path)
    if folder is None:
        return None
    import jax

    if not jax.config.jax_enable_compilation_cache:
        return None
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    try:
        _usable(folder)
    except (OSError, RuntimeError) as err:  # RuntimeError: pathlib's symlink loop
        if str(folder) not in _warned:
            _warned.add(str(folder))
            reason = getattr(err, "strerror", None) or str(err)
            warnings.warn(
                f"compilation cache {str(folder)!r}: {reason}; running without it "
                f"(set {ENV_DIR} to another folder, or {ENV_OFF}=1)",
                CompilationCacheWarning,
                stacklevel=2,
            )
        return None
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", MIN_ENTRY_BYTES)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return folder


__all__ = [
    "ENV_DIR",
    "ENV_OFF",
    "MIN_COMPILE_TIME_S",
    "MIN_ENTRY_BYTES",
    "CompilationCacheWarning",
    "cache_dir",
    "cache_disabled",
    "enable_compilation_cache",
]
