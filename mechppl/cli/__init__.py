"""The ``mechppl`` command line: ``simulate``, ``instances``, ``demo``, ``study``, ``identify``.

Every command runs in two phases. *Prepare* parses and checks all of the input — names,
targets, seeds, counts, option combinations and every output path (:mod:`mechppl.io`) —
and does no computation; *work* then runs the simulation, demo or study and writes the
files (atomically). So a mistake in the input costs no minutes of computation and leaves
no file behind.

Exit codes: 0 success; 2 a mistake in the input, reported as one line
``mechppl: error: ...`` (never a traceback); 1 a failure while working — one line for an
operating-system error (disk full, a folder removed meanwhile), a traceback only for a bug;
130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from mechppl.cli.common import (
    FIGURE_FORMATS,
    PHYSICS_CHOICES,
    SEED_MAX,
    SIGMA_RANGE,
    STEPS,
    WORLD_CHOICES,
    _add_seed,
    _add_world,
    _check_dir,
    _check_figure,
    _check_file,
    _distinct,
    _int_in,
    _one_line,
    _Parser,
    _positive_float,
    _short,
    _use_compilation_cache,
)
from mechppl.cli.demo import add_demo_parser
from mechppl.cli.identify import add_identify_parser
from mechppl.cli.simulate import (
    TARGETS_MAX,
    add_instances_parser,
    add_simulate_parser,
    simulate_command,
)
from mechppl.cli.study import (
    CH5_PROPOSALS,
    CH5_REJUVENATION,
    CH5_STRATEGY_CHOICES,
    CH5_STUDY_NAMES,
    PHYSICS_STUDY_NAMES,
    STUDY_NAMES,
    STUDY_NOISE_CHOICES,
    TRIALS,
    K,
    add_study_parser,
)

__all__ = [  # the command line's names, as when it was one module (mechppl/cli.py)
    "CH5_PROPOSALS",
    "CH5_REJUVENATION",
    "CH5_STRATEGY_CHOICES",
    "CH5_STUDY_NAMES",
    "COMMANDS",
    "FIGURE_FORMATS",
    "K",
    "PHYSICS_CHOICES",
    "PHYSICS_STUDY_NAMES",
    "SEED_MAX",
    "SIGMA_RANGE",
    "STEPS",
    "STUDY_NAMES",
    "STUDY_NOISE_CHOICES",
    "TARGETS_MAX",
    "TRIALS",
    "WORLD_CHOICES",
    "_add_seed",
    "_add_world",
    "_check_dir",
    "_check_figure",
    "_check_file",
    "_distinct",
    "_int_in",
    "_positive_float",
    "_short",
    "build_parser",
    "main",
    "simulate_command",
]

COMMANDS = ("simulate", "instances", "demo", "study", "identify")


def _version() -> str:
    from mechppl import __version__

    return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mechppl",
        description="mechppl: Bayesian identification and comparison of kinematic mechanisms "
        "(see README.md). Errors in the input are one line and exit code 2; "
        "nothing is computed or written until all of the input is checked.",
    )
    parser.add_argument("--version", action="version", version=f"mechppl {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    add_simulate_parser(sub)
    add_instances_parser(sub)
    add_demo_parser(sub)
    add_study_parser(sub)
    add_identify_parser(sub)
    return parser


def _exit_code(code) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _quiet_broken_pipe() -> int:
    """Standard output was closed by its reader (``mechppl study --list | head -1``): stop
    quietly with the shell's status for SIGPIPE, 141, and keep Python's exit from
    complaining when it flushes."""
    import os

    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return 141


def main(argv=None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv == ["--version"]:  # fast: no parser, no JAX (importlib.metadata only)
        try:
            print(f"mechppl {_version()}")
        except BrokenPipeError:
            return _quiet_broken_pipe()
        return 0
    try:
        code = _main(argv)
        sys.stdout.flush()  # a closed pipe shows here, not in Python's exit
        return code
    except BrokenPipeError:
        return _quiet_broken_pipe()


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, or a usage error already printed
        return _exit_code(e.code)
    if args.command is None:
        print(
            f"mechppl: error: no command given; choose one of {', '.join(COMMANDS)} "
            "(see mechppl --help)",
            file=sys.stderr,
        )
        return 2
    from mechppl.io import OutputPathError

    try:
        work = args.prepare(args)
    except BrokenPipeError:
        raise
    except (ValueError, OSError) as err:  # a mistake in the input (OutputPathError too)
        print(f"mechppl: error: {_one_line(err)}", file=sys.stderr)
        return 2
    if getattr(args, "no_cache", True) is False:  # a command that compiles (--no-cache)
        _use_compilation_cache()
    try:
        return int(work() or 0)
    except BrokenPipeError:
        raise
    except OutputPathError as err:  # found late: another study took the folder meanwhile
        print(f"mechppl: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mechppl: interrupted", file=sys.stderr)
        return 130
    except OSError as err:  # the file system failed us after the checks
        print(f"mechppl: error: {_one_line(err)}", file=sys.stderr)
        return 1
