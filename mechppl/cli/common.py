"""Shared parts of the ``mechppl`` command line (:mod:`mechppl.cli`): the constants, the
argparse types and the checks of the prepare phase that every command uses."""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

#: Seeds: what ``jax.random.PRNGKey`` and ``numpy.random.default_rng`` both take losslessly.
SEED_MAX = 2**32 - 1
#: Bounds of the actions per run (demo, study; the other counts are in mechppl.cli.study and
#: mechppl.cli.simulate).
STEPS = (1, 100)
#: Figure formats accepted for --plot / --out (matplotlib picks the format by extension).
FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg")
#: The true world of simulate / demo / the robot study (mechppl.physics: MuJoCo)
WORLD_CHOICES = ("kinematic", "physics")
PHYSICS_CHOICES = ("ideal", "realistic")
SIGMA_RANGE = (1e-4, 10.0)  # [m]: the grid filter's smallest sigma to a 10 m noise


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"mechppl: error: {_one_line(message)}\n")


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _short(text, n: int = 60) -> str:
    r = repr(text)
    return r if len(r) <= n else r[: n - 4] + "...'"


def _int_in(lo: int, hi: int, hint: str = "") -> Callable[[str], int]:
    """An argparse type: an integer in ``lo..hi``; argparse names the option on error."""

    def parse(text: str) -> int:
        try:
            v = int(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer in {lo}..{hi}{hint}; got {_short(text)}"
            ) from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(
                f"must be an integer in {lo}..{hi}{hint}; got {_short(text)}"
            )
        return v

    return parse


_seed = _int_in(0, SEED_MAX, " (0 <= seed < 2**32)")


def _positive_float(bounds: tuple[float, float], zero: bool = False) -> Callable[[str], float]:
    """An argparse type: a noise level [m] in ``bounds`` (or exactly 0 if ``zero``)."""
    lo, hi = bounds
    what = f"{'0 or ' if zero else ''}a number of metres in {lo:g}..{hi:g}"

    def parse(text: str) -> float:
        try:
            v = float(str(text).strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}; got {_short(text)}") from None
        if not (math.isfinite(v) and (lo <= v <= hi or (zero and v == 0.0))):
            raise argparse.ArgumentTypeError(f"must be {what}; got {_short(text)}")
        return v

    return parse


def _add_world(p, default="kinematic") -> None:
    p.add_argument(
        "--world",
        choices=WORLD_CHOICES,
        default=default,
        help="the true world: kinematic (the filters' own kinematics plus noise; default"
        + (" except thesis-5.4-robot, which runs in physics" if default is None else "")
        + ") or physics (MuJoCo: joints, contact, friction, a compliant gripper; "
        "docs/physics.md)",
    )
    p.add_argument(
        "--physics",
        choices=PHYSICS_CHOICES,
        default="ideal" if default is not None else "realistic",
        help="settings of --world physics: ideal (no friction, a stiff gripper) or realistic "
        f"(friction, compliance, damping); default {'ideal' if default else 'realistic'}",
    )


def _add_seed(p) -> None:
    p.add_argument(
        "--seed",
        type=_seed,
        default=0,
        metavar="N",
        help=f"PRNG seed, an integer in 0..{SEED_MAX} (default 0); the same seed "
        "gives the same run",
    )


def _add_no_cache(p) -> None:
    """``--no-cache``: a command that compiles runs without JAX's on-disk compilation cache
    (:mod:`mechppl.cache`; ``MECHPPL_NO_CACHE=1`` does it for every command)."""
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not read or write the on-disk compilation cache (default: on, in "
        "$MECHPPL_CACHE_DIR or ~/.cache/mechppl/jax; MECHPPL_NO_CACHE=1 turns it off too)",
    )


def _use_compilation_cache() -> None:
    """Enable the compilation cache for the work phase; a folder that cannot be used is
    one ``mechppl: warning: ...`` line on standard error and the command runs uncached."""
    from mechppl.cache import CompilationCacheWarning, enable_compilation_cache

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CompilationCacheWarning)
        enable_compilation_cache()
    for w in caught:
        if issubclass(w.category, CompilationCacheWarning):
            print(f"mechppl: warning: {_one_line(w.message)}", file=sys.stderr)
        else:  # not ours: as it would have been shown
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


# --- checks of the prepare phase (ValueError -> exit 2) -------------------------------


def _reason(err: Exception) -> str:
    if isinstance(err, RuntimeError):  # pathlib's "Symlink loop from ..."
        return "a loop of symbolic links"
    return getattr(err, "strerror", None) or str(err)


def _not_empty(path: str, option: str) -> None:
    if not str(path).strip():  # Path("") is Path("."): the current folder
        raise ValueError(f"{option}: empty path")


def _check_file(path: str, option: str) -> Path:
    """``path`` can be written as a regular file (mechppl.io's rule), or ValueError."""
    from mechppl.io import check_output_file

    _not_empty(path, option)
    try:
        return check_output_file(path, what=option)
    except (OSError, RuntimeError) as err:  # a name too long; a symlink loop (resolve())
        raise ValueError(f"{option} {_short(path)}: {_reason(err)}") from None


def _check_figure(path: str, option: str) -> Path:
    p = _check_file(path, option)
    ext = p.suffix[1:].lower()
    if ext not in FIGURE_FORMATS:
        raise ValueError(
            f"{option} {_short(path)}: the figure's format comes from its "
            f"extension; use one of .{', .'.join(FIGURE_FORMATS)}"
        )
    return p


def _check_dir(path: str, option: str) -> Path:
    from mechppl.io import check_output_dir

    _not_empty(path, option)
    try:
        return check_output_dir(path, what=option)
    except (OSError, RuntimeError) as err:
        raise ValueError(f"{option} {_short(path)}: {_reason(err)}") from None


def _distinct(paths: dict[str, Path], inputs: dict[str, str] | None = None) -> None:
    """No two outputs are one file, and no output is an input (by device and inode)."""
    from mechppl.io import check_distinct

    check_distinct(paths, inputs or {})
