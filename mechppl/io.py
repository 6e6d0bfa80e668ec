"""Output files: validated before any work starts, written atomically.

Every command that writes files checks each output path first
(:func:`check_output_file`, :func:`check_output_dir`), so a bad path costs the user no
minutes of computation, and writes each file through :func:`atomic_write` (a temporary
name in the same folder, then :func:`os.replace`), so a failure never leaves a
half-written file that a later run could mistake for a finished one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


class OutputPathError(ValueError):
    """An output path that cannot be written (a user error: exit code 2 in the CLI)."""


def _check_parent(path: Path, what: str) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        # allow a missing parent only if its nearest existing ancestor is a writable folder
        anc = parent
        while not anc.exists():
            anc = anc.parent
        if not anc.is_dir():
            raise OutputPathError(f"{what} {str(path)!r}: {str(anc)!r} is a file, not a folder")
        if not os.access(anc, os.W_OK | os.X_OK):
            raise OutputPathError(f"{what} {str(path)!r}: folder {str(anc)!r} is not writable")
        return
    if not parent.is_dir():
        raise OutputPathError(f"{what} {str(path)!r}: {str(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {str(path)!r}: folder {str(parent)!r} is not writable")


def _writable_fs(path: Path, what: str) -> bool:
    """False for pseudo file systems (``/proc``, ``/sys``) where files cannot be created."""
    try:
        p = path.resolve()
    except (OSError, RuntimeError) as err:  # a symlink loop
        raise OutputPathError(f"{what} {str(path)!r}: too many levels of symbolic links") from err
    return not any(str(p).startswith(root) for root in ("/proc/", "/sys/", "/dev/"))


def check_output_file(path, what: str = "output file") -> Path:
    """Check that ``path`` can be created or replaced as a regular file; return it.

    Raises:
        OutputPathError: the path is a folder, its parent is a file or not writable, or
            it lies on a pseudo file system.
    """
    if str(path).strip() in ("", "."):
        raise OutputPathError(f"{what}: empty path")
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{what} {str(path)!r} is a folder, not a file")
    if not _writable_fs(path, what):
        raise OutputPathError(f"{what} {str(path)!r}: cannot write files there")
    _check_parent(path, what)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputPathError(f"{what} {str(path)!r} exists and is not writable")
    return path


def check_output_dir(path, what: str = "output folder") -> Path:
    """Check that ``path`` is, or can be created as, a writable folder; return it.

    Raises:
        OutputPathError: the path is a file, an ancestor is a file, or it is not writable.
    """
    if str(path).strip() == "":
        raise OutputPathError(f"{what}: empty path")
    path = Path(path)
    if not _writable_fs(path, what):
        raise OutputPathError(f"{what} {str(path)!r}: cannot write files there")
    if path.exists():
        if not path.is_dir():
            raise OutputPathError(f"{what} {str(path)!r} is a file, not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputPathError(f"{what} {str(path)!r} is not writable")
        return path
    _check_parent(path, what)
    return path


@contextlib.contextmanager
def atomic_write(path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    Creates missing parent folders. On an exception the temporary file is removed and
    ``path`` is left as it was. The temporary name ends in ``suffix`` (default:
    ``path``'s own), so writers that choose a format by extension (matplotlib) work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.",
        suffix=".tmp" + (path.suffix if suffix is None else suffix),
        dir=path.parent,
    )
    os.close(fd)
    tmp = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a finished file follows the umask
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; return the path."""
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return Path(path)
