"""Output files: validated before any work starts, written atomically, never through a link.

Every command that writes files checks each output path first
(:func:`check_output_file`, :func:`check_output_dir`, :func:`check_distinct`), so a bad
path costs the user no minutes of computation, and writes each file through
:func:`atomic_write` (a temporary name in the *resolved* target's folder, then
:func:`os.replace` onto the resolved target), so a failure never leaves a half-written
file that a later run could mistake for a finished one.

The rules (docs/hardening.md, "Outputs never replace what they don't own"):

* every output path is resolved (:func:`os.path.realpath`) before anything else; the
  file is written at the resolved place;
* a path that is, or resolves into, a pseudo file system (:data:`PSEUDO_FS`: ``/proc``,
  ``/sys``, ``/dev``), or names a device, FIFO or socket, is refused — so is a
  standard-stream name such as ``/dev/stdout`` (commands that write JSON take ``-`` for
  standard output instead);
* an output *file* that is a symbolic link is refused: replacing it would put a regular
  file where the link was (and writing through it would change a file the command does
  not own);
* an output that is one of the command's inputs, or two outputs that are one file, are
  refused, compared by ``os.stat`` device and inode (hard links, ``./x`` and ``x``), or
  by resolved path for files not yet there.

Errors of the operating system while writing (disk full, a folder removed meanwhile)
come out as an :class:`OSError` naming the target file and the errno
(:func:`atomic_write`); :func:`write_bytes_checked` also checks the free space first.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path


class OutputPathError(ValueError):
    """An output path that cannot be written (a user error: exit code 2 in the CLI)."""


#: Roots of the pseudo file systems where mechppl never creates or replaces a file (a
#: path under one, as written or once resolved, is refused). Tests add a stand-in root.
PSEUDO_FS: tuple[str, ...] = ("/proc", "/sys", "/dev")
#: Names of the standard streams (as written, made absolute): refused with a pointer to ``-``.
_STREAM = re.compile(
    r"^/(dev/(stdout|stderr|stdin|tty|fd/\d+)|proc/(self|thread-self|\d+)/fd/\d+)$"
)
#: Bytes of room kept free beyond a file's size when :func:`write_bytes_checked` checks.
FREE_MARGIN = 1 << 20


def _under(path: str, roots) -> str | None:
    for root in roots:
        r = root.rstrip("/") or "/"
        if path == r or path.startswith(r + "/"):
            return r
    return None


def is_special_file(path) -> bool:
    """True if ``path`` (links followed) exists and is a device, FIFO or socket."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def resolve_output(path, what: str = "output file", *, folder: bool = False) -> Path:
    """The resolved form of an output path, or :class:`OutputPathError`.

    Refuses an empty path, a standard-stream name (``/dev/stdout``; use ``-``), a path
    that is or resolves into a pseudo file system (:data:`PSEUDO_FS`), a device, FIFO
    or socket, a loop of symbolic links, and (unless ``folder``) a symbolic link.
    """
    text = str(path)
    if text.strip() == "" or (not folder and text.strip() == "."):  # Path("") is "."
        raise OutputPathError(f"{what}: empty path")
    absolute = os.path.abspath(text)  # ./x and x, a/../x: one spelling; links not followed
    if _STREAM.match(absolute):
        raise OutputPathError(
            f"{what} {text!r} names a standard stream, not a file; write - for standard "
            "output where the command takes it (e.g. --json -)"
        )
    try:
        os.stat(text)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise OutputPathError(f"{what} {text!r}: a loop of symbolic links") from None
        if err.errno == errno.ENAMETOOLONG:
            raise OutputPathError(f"{what} {text!r}: {err.strerror}") from None
    real = os.path.realpath(text)
    for p in (absolute, real):
        root = _under(p, PSEUDO_FS)
        if root is not None:
            shown = "" if p == absolute else f" (it resolves to {p!r})"
            raise OutputPathError(
                f"{what} {text!r}: cannot write files under {root}, a pseudo file system{shown}"
            )
    if not folder and os.path.islink(text):
        raise OutputPathError(
            f"{what} {text!r} is a symbolic link (to {os.readlink(text)!r}); mechppl "
            "replaces output files, never links: name the file itself"
        )
    if is_special_file(real):
        raise OutputPathError(f"{what} {text!r} is a device, FIFO or socket, not a regular file")
    return Path(real)


def _check_parent(path: Path, what: str, shown: str) -> None:
    parent = path.parent
    if not parent.exists():
        # allow a missing parent only if its nearest existing ancestor is a writable folder
        anc = parent
        while not anc.exists():
            anc = anc.parent
        if not anc.is_dir():
            raise OutputPathError(f"{what} {shown!r}: {str(anc)!r} is a file, not a folder")
        if not os.access(anc, os.W_OK | os.X_OK):
            raise OutputPathError(f"{what} {shown!r}: folder {str(anc)!r} is not writable")
        return
    if not parent.is_dir():
        raise OutputPathError(f"{what} {shown!r}: {str(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {shown!r}: folder {str(parent)!r} is not writable")


def _existing_parent_is_file(text: str) -> str | None:
    """The first existing ancestor of ``text`` that is not a folder (``afile/sub.json``)."""
    p = Path(os.path.abspath(text)).parent
    while not os.path.lexists(p):
        p = p.parent
    return None if os.path.isdir(p) else str(p)


def check_output_file(path, what: str = "output file") -> Path:
    """Check that ``path`` can be created or replaced as a regular file; return it resolved.

    Raises:
        OutputPathError: the path is empty, a folder, a symbolic link, a device, on a
            pseudo file system, or its parent is a file or not writable.
    """
    text = str(path)
    real = resolve_output(path, what)
    blocker = _existing_parent_is_file(text)
    if blocker is not None:
        raise OutputPathError(f"{what} {text!r}: {blocker!r} is a file, not a folder")
    if real.is_dir():
        raise OutputPathError(f"{what} {text!r} is a folder, not a file")
    _check_parent(real, what, text)
    if real.exists() and not os.access(real, os.W_OK):
        raise OutputPathError(f"{what} {text!r} exists and is not writable")
    return real


def check_output_dir(path, what: str = "output folder") -> Path:
    """Check that ``path`` is, or can be created as, a writable folder; return it resolved.

    A symbolic link to a folder is followed (the files go inside; the link stays).

    Raises:
        OutputPathError: the path is a file, an ancestor is a file, it lies on a pseudo
            file system, or it is not writable.
    """
    text = str(path)
    if text.strip() == "":
        raise OutputPathError(f"{what}: empty path")
    real = resolve_output(path, what, folder=True)
    blocker = _existing_parent_is_file(text)
    if blocker is not None:
        raise OutputPathError(f"{what} {text!r}: {blocker!r} is a file, not a folder")
    if os.path.lexists(real):
        if not real.is_dir():
            raise OutputPathError(f"{what} {text!r} is a file, not a folder")
        if not os.access(real, os.W_OK | os.X_OK):
            raise OutputPathError(f"{what} {text!r} is not writable")
        return real
    _check_parent(real, what, text)
    return real


def file_identity(path) -> tuple:
    """What makes two paths one file: ``os.stat``'s device and inode when it exists (hard
    links, every spelling), else the resolved path."""
    real = os.path.realpath(path)  # as the file is written: sub/../x is x even without sub/
    try:
        st = os.stat(real)
    except OSError:
        return ("path", real)
    return ("inode", st.st_dev, st.st_ino)


def check_distinct(outputs: Mapping[str, object], inputs: Mapping[str, object] = ()) -> None:
    """Refuse an output that is one of the inputs, or two outputs that are one file.

    ``outputs`` and ``inputs`` map an option's name (``"--json"``, ``"LOG"``) to its path.

    Raises:
        OutputPathError: naming both options and the path.
    """
    seen: dict[tuple, str] = {}
    for option, p in dict(inputs).items():
        seen.setdefault(file_identity(p), f"the input {option}")
    for option, p in outputs.items():
        key = file_identity(p)
        if key in seen:
            raise OutputPathError(f"{seen[key]} and {option} name the same file {str(p)!r}")
        seen[key] = option


def _named(err: OSError, path) -> OSError:
    """``err`` re-made to name ``path`` (the target, not a temporary name) and its errno."""
    if err.errno is None:
        return OSError(f"{path}: {err}")
    return OSError(err.errno, err.strerror or os.strerror(err.errno), str(path))


@contextlib.contextmanager
def atomic_write(path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the resolved target's folder; on success rename it there.

    ``path`` is resolved first (:func:`os.path.realpath`): the temporary file and the
    rename both happen in the folder of the file the path names, so a link in the path's
    folders is never replaced. A ``path`` that is itself a symbolic link is refused
    (:class:`OutputPathError`). Creates missing parent folders. On an exception the
    temporary file is removed and the target is left as it was; an :class:`OSError` comes
    out naming ``path`` and the errno. The temporary name ends in ``suffix`` (default:
    ``path``'s own), so writers that choose a format by extension (matplotlib) work.
    """
    shown = Path(path)
    if os.path.islink(shown):
        raise OutputPathError(
            f"{str(shown)!r} is a symbolic link; mechppl replaces output files, never links"
        )
    real = Path(os.path.realpath(shown))
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f".{real.name}.",
            suffix=".tmp" + (real.suffix if suffix is None else suffix),
            dir=real.parent,
        )
    except OSError as err:
        raise _named(err, shown) from None
    os.close(fd)
    tmp = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a finished file follows the umask
        yield tmp
        os.replace(tmp, real)
    except BaseException as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OSError) and not isinstance(err, OutputPathError):
            raise _named(err, shown) from None
        raise


def write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; return the path."""
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_bytes_checked(path, data) -> Path:
    """Write ``data`` (bytes) to ``path`` atomically after checking the free space.

    Raises :class:`OSError` ``ENOSPC`` naming ``path`` when its folder has less than
    ``len(data)`` + :data:`FREE_MARGIN` bytes free (nothing is written), and any error of
    the write itself as :func:`atomic_write` does.
    """
    data = memoryview(data).cast("B")
    real = Path(os.path.realpath(path))
    folder = real.parent
    while not folder.exists():
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    if free < data.nbytes + FREE_MARGIN:
        raise OSError(
            errno.ENOSPC,
            f"No space left on device ({data.nbytes} bytes to write, {free} free)",
            str(path),
        )
    with atomic_write(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    return Path(path)


def write_netcdf(ds, path) -> Path:
    """Write the xarray dataset ``ds`` to ``path`` as netCDF-4 (h5netcdf), atomically.

    The file is made in memory first (HDF5 never writes to the disk, so a full disk is a
    clean :class:`OSError` naming ``path``, never an HDF5 error or a crash in its
    library), the free space is checked against its size, then it is written as
    :func:`write_bytes_checked` does.
    """
    try:
        data = ds.to_netcdf(engine="h5netcdf")
    except MemoryError:
        raise OSError(
            errno.ENOMEM, "Not enough memory to build the netCDF file", str(path)
        ) from None
    except OSError as err:
        raise _named(err, path) from None
    except RuntimeError as err:  # HDF5's errors come as OSError or RuntimeError
        raise OSError(f"{path}: {err}") from None
    return write_bytes_checked(path, data)


# --- study folders: owned by one run at a time ----------------------------------------------

#: The lock file in a study's output folder: ``fcntl.flock``-ed while a study runs, and
#: holding the settings of the run that owns the folder (JSON). It is left in place: a
#: lock file removed while held lets two runs lock two files of one name.
LOCK_NAME = ".mechppl.lock"
#: Arguments of a study function that change no number (left out of a run's identity).
NOT_SETTINGS = ("out", "progress", "figures", "verbose", "batch", "workers")


class FolderBusyError(OutputPathError):
    """Another study is running in the output folder (exit code 2 in the CLI)."""


def _jsonable(v):
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return repr(v)


def package_version() -> str:
    """The installed mechppl version (``mechppl.__version__``, ``"0+unknown"`` in a source
    tree that is not installed) -- the one version every output records."""
    from mechppl import __version__

    return __version__


def run_identity(fn, *args, **kwargs) -> dict:
    """What makes a run of the study function ``fn`` its own: ``fn``'s name and every
    argument that changes a number (defaults filled in; :data:`NOT_SETTINGS` left out)."""
    import inspect

    fn = inspect.unwrap(fn)
    bound = inspect.signature(fn).bind(*args, **kwargs)
    bound.apply_defaults()
    settings = {k: _jsonable(v) for k, v in bound.arguments.items() if k not in NOT_SETTINGS}
    return {"run": f"{fn.__module__}.{fn.__qualname__}", "mechppl": package_version(), **settings}


def _read_owner(folder: Path) -> dict | None:
    import json

    try:
        return json.loads((folder / LOCK_NAME).read_text())
    except (OSError, ValueError):
        return None


#: The folders whose lock this process holds now (a second open file of the lock would
#: conflict with our own flock).
_HELD: set[str] = set()


def _lock_is_held(folder: Path) -> int | None:
    """The pid in the lock file if another run holds its lock now, else None."""
    import fcntl

    if os.path.realpath(folder) in _HELD:
        return None
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = _read_owner(folder) or {}
        return int(owner.get("pid", -1))
    finally:
        os.close(fd)  # closing releases a lock this check took
    return None


def _differences(a: dict, b: dict) -> str:
    keys = [k for k in sorted(set(a) | set(b)) if k != "pid" and a.get(k) != b.get(k)]
    return ", ".join(f"{k} {a.get(k)!r} there, {b.get(k)!r} here" for k in keys[:3])


def check_folder_busy(out, what: str = "--out") -> None:
    """Refuse ``out`` if a study holds its lock now (:class:`FolderBusyError`)."""
    folder = Path(out)
    pid = _lock_is_held(folder) if folder.is_dir() else None
    if pid is not None:
        raise FolderBusyError(
            f"{what} {str(out)!r}: another study is running in this folder (pid {pid}); "
            "wait for it to finish or choose another folder"
        )


def check_folder_free(out, identity: dict, what: str = "--out") -> None:
    """Refuse ``out`` if a study runs in it now, or it is not empty and holds another run.

    A folder is free when it does not exist, holds nothing (but :data:`LOCK_NAME`), or
    holds a run with the same ``identity`` (running it again writes the same numbers).

    Raises:
        FolderBusyError: a study holds the folder's lock now.
        OutputPathError: the folder holds another run, or files of no run.
    """
    folder = Path(out)
    if not folder.is_dir():
        return
    check_folder_busy(folder, what)
    check_folder_free_locked(folder, identity, what)


@contextlib.contextmanager
def own_folder(out, identity: dict | None, what: str = "--out") -> Iterator[Path]:
    """Hold ``out`` for one run: create it, take its lock (at once or
    :class:`FolderBusyError`), check it is free (:func:`check_folder_free`), record
    ``identity`` in the lock file; release the lock on exit. ``identity=None``: the lock
    alone (a config study's folder is checked by its manifest)."""
    import fcntl
    import json

    folder = Path(out)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise _named(err, folder / LOCK_NAME) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = (_read_owner(folder) or {}).get("pid", -1)
            raise FolderBusyError(
                f"{what} {str(out)!r}: another study is running in this folder (pid {pid}); "
                "wait for it to finish or choose another folder"
            ) from None
        if identity is not None:
            check_folder_free_locked(folder, identity, what)
        data = (json.dumps({**(identity or {}), "pid": os.getpid()}, indent=2) + "\n").encode()
        os.ftruncate(fd, 0)
        os.pwrite(fd, data, 0)
        key = os.path.realpath(folder)
        _HELD.add(key)
        try:
            yield folder
        finally:
            _HELD.discard(key)
    finally:
        os.close(fd)


def check_folder_free_locked(folder: Path, identity: dict, what: str) -> None:
    """:func:`check_folder_free` for the holder of the lock (no lock test)."""
    if not any(p.name != LOCK_NAME for p in folder.iterdir()):
        return
    owner = _read_owner(folder)
    owner = None if owner is None else {k: v for k, v in owner.items() if k != "pid"}
    if owner != identity:
        detail = (
            "no run of this study"
            if owner is None
            else f"another run ({_differences(owner, identity)})"
        )
        raise OutputPathError(
            f"{what} {str(folder)!r} is not empty and holds {detail}; choose a new or empty folder"
        )


def owns_out_folder(fn):
    """Decorate a study function with an ``out=`` folder: a run holds that folder
    (:func:`own_folder`) from start to finish. ``fn.check_out(*args, **kwargs)`` is the
    cheap check of the prepare phase (:func:`check_folder_free`);
    ``fn.check_out.identity(*args, **kwargs)`` the run's identity (:func:`run_identity`)."""
    import functools
    import inspect

    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def run(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        out = bound.arguments.get("out")
        if out is None:
            return fn(*args, **kwargs)
        with own_folder(out, run_identity(fn, *args, **kwargs), "--out"):
            return fn(*args, **kwargs)

    def check_out(*args, **kwargs) -> None:
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        out = bound.arguments.get("out")
        if out is not None:
            check_folder_free(out, run_identity(fn, *args, **kwargs), "--out")

    check_out.identity = functools.partial(run_identity, fn)  # what the lock file holds
    run.check_out = check_out
    return run
