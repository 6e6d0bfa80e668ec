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
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path

#: Seeds: what ``jax.random.PRNGKey`` and ``numpy.random.default_rng`` both take losslessly.
SEED_MAX = 2**32 - 1
#: Bounds of the counts: actions per run, runs per true pair, samples per action, targets.
STEPS = (1, 100)
TRIALS = (1, 100)  # a study vmaps all runs at once: about 2 MB per run and strategy
K = (1, 1000)
TARGETS_MAX = 1000
#: Figure formats accepted for --plot / --out (matplotlib picks the format by extension).
FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg")
#: The studies of ``mechppl.studies.thesis.STUDIES`` (static, so ``--help`` stays cheap;
#: a test checks they agree).
STUDY_NAMES = ("thesis-3.5", "thesis-3.6")
#: Studies outside mechppl.studies.thesis: the robot experiments in the physics world
#: (mechppl.studies.robot; docs/physics.md)
PHYSICS_STUDY_NAMES = ("thesis-5.4-robot",)
#: The particle-filter study of thesis §5.4.2 (mechppl.studies.chapter5; docs/smc.md)
CH5_STUDY_NAMES = ("thesis-5.4",)
#: its strategies (mechppl.studies.chapter5.CH5_STRATEGIES; a test checks they agree)
CH5_STRATEGY_CHOICES = ("random", "entropy", "racing", "infogain")
CH5_REJUVENATION = ("none", "mh", "jitter")
CH5_PROPOSALS = ("bootstrap", "adapted")
#: The true world of simulate / demo / the robot study (mechppl.physics: MuJoCo)
WORLD_CHOICES = ("kinematic", "physics")
PHYSICS_CHOICES = ("ideal", "realistic")
#: mechppl.models.noise.NOISE_PRESETS and "learned" (tests check the two agree; not
#: imported here so that --help needs no JAX)
STUDY_NOISE_CHOICES = ("thesis-ch3", "thesis-ch3-effective", "thesis-ch5", "none", "learned")
SIGMA_RANGE = (1e-4, 10.0)  # [m]: the grid filter's smallest sigma to a 10 m noise
COMMANDS = ("simulate", "instances", "demo", "study", "identify")

_TARGETS_HELP = (
    f'"x,y;x,y;..." in metres (at most {TARGETS_MAX} targets, each in the '
    "workspace [-0.15, 0.15]^2; write --targets=-0.1,0 when the first number is "
    'negative), or "eval24" (the 24 actuation targets of thesis §5.4.1, Fig. 5-3)'
)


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


# --- simulate ---------------------------------------------------------------------------


def _prepare_simulate(args):
    from mechppl.domain import parse_targets
    from mechppl.models import get_instance, get_noise
    from mechppl.models.instances import describe_instance

    mech = get_instance(args.instance)
    setting = get_noise(args.noise)
    targets = parse_targets(args.targets)
    if len(targets) > TARGETS_MAX:
        raise ValueError(f"argument --targets: at most {TARGETS_MAX} targets; got {len(targets)}")
    outs = {}
    to_stdout = args.json == "-"  # JSON alone on standard output
    if args.json is not None and not to_stdout:
        outs["--json"] = _check_file(args.json, "--json")
    if args.plot is not None:
        outs["--plot"] = _check_figure(args.plot, "--plot")
    if args.log is not None:  # a recorded-log file (mechppl.logs), for `mechppl identify`
        from mechppl.logs import log_format_of

        outs["--log"] = _check_file(args.log, "--log")
        log_format_of(args.log, "--log")
    _distinct(outs)

    def work() -> int:
        import jax
        import numpy as np

        from mechppl.io import write_text
        from mechppl.models import World

        say = (lambda *a, **k: None) if to_stdout else print  # --json -: JSON alone

        if args.world == "physics":
            from mechppl.physics import PhysicsWorld

            world = PhysicsWorld(mech, noise=setting.world, physics=args.physics)
            say(world.describe())
        else:
            world = World(mech, noise=setting.world)
        run = world.run(jax.random.PRNGKey(args.seed), targets)
        rows = run.observations
        say(f"{args.instance}: {describe_instance(args.instance)}")
        say(
            f"noise: {setting.name} (world sigma_trans={setting.world.sigma_trans} m, "
            f"sigma_obs={setting.world.sigma_obs} m), seed {args.seed}"
        )
        noisy = setting.world.sigma_obs > 0 or setting.world.sigma_trans > 0
        head = f"{'step':>4}  {'target x':>9} {'target y':>9}  {'handle x':>9} {'handle y':>9}"
        say(head + (f"  {'true x':>9} {'true y':>9}" if noisy else ""))
        for t, (tg, h, hh) in enumerate(zip(targets, rows, run.handles[1:], strict=True), start=1):
            line = f"{t:>4}  {tg[0]:>9.4f} {tg[1]:>9.4f}  {h[0]:>9.4f} {h[1]:>9.4f}"
            say(line + (f"  {hh[0]:>9.4f} {hh[1]:>9.4f}" if noisy else ""))
        if args.json is not None:
            payload = {
                "instance": args.instance,
                "type": mech.kind.name,
                "theta": dict(mech.params),
                "noise": setting.name,
                "seed": args.seed,
                "targets": np.asarray(targets).tolist(),
                "positions": np.asarray(rows).tolist(),
                "true_handles": np.asarray(run.handles[1:]).tolist(),
                "configs": np.asarray(run.configs).tolist(),
                "config_names": list(mech.kind.config_names),
            }
            text = json.dumps(payload, indent=2) + "\n"
            if to_stdout:
                print(text, end="")
            else:
                say(f"wrote {write_text(outs['--json'], text)}")
        if "--plot" in outs:
            from mechppl.plotting import draw_mechanism, new_axes, outside_legend, save_figure

            fig, ax = new_axes((7.0, 5.0))
            draw_mechanism(ax, mech, trajectory=run.handles, observations=rows, targets=targets)
            outside_legend(ax)
            say(f"wrote {save_figure(fig, outs['--plot'])}")
        if "--log" in outs:
            from mechppl.logs import RobotLog, write_log

            log = RobotLog(np.asarray(targets, float), np.asarray(rows, float))
            say(f"wrote {write_log(outs['--log'], log, comments=[simulate_command(args)])}")
        return 0

    return work


def simulate_command(args) -> str:
    """The ``mechppl simulate`` command line that makes the same log again (shell-quoted)."""
    import shlex

    parts = ["mechppl", "simulate", args.instance, f"--targets={args.targets}"]
    parts += ["--noise", args.noise, "--seed", str(args.seed)]
    if args.world != "kinematic":
        parts += ["--world", args.world, "--physics", args.physics]
    parts += ["--log", Path(args.log).name]
    return " ".join(shlex.quote(str(p)) for p in parts)


# --- instances --------------------------------------------------------------------------


def _prepare_instances(args):
    from mechppl.models import INSTANCES
    from mechppl.models.instances import describe_instance

    def work() -> int:
        print(
            "theta: the anchored parameters the filters use (the handle starts at the "
            "origin);\nthesis: the explicit parameters as printed in Tables 3.2 and 3.3."
        )
        for name in INSTANCES:
            print(f"{name:<22} {describe_instance(name)}")
        return 0

    return work


# --- demo -------------------------------------------------------------------------------


def _prepare_demo(args):
    from mechppl.models import get_instance

    if args.instance is not None:
        get_instance(args.instance)
    if args.world == "physics" and args.filter == "particle":
        raise ValueError("--world physics runs with --filter grid (the particle demo is jitted)")
    out = _check_figure(args.out, "--out")
    strategy = args.strategy or "racing"

    def work() -> int:
        from mechppl.studies.demo import run_demo

        if args.filter == "particle":
            # default: the combination that won thesis-5.4 (particle_demo.DEMO_*)
            kw = {} if args.strategy is None else {"strategy": args.strategy}
        else:
            kw = {"strategy": strategy}
        if args.world == "physics":
            kw.update(world="physics", physics=args.physics)
        run_demo(
            instance=args.instance,
            seed=args.seed,
            steps=args.steps,
            filter=args.filter,
            out=str(out),
            **kw,
        )
        return 0

    return work


# --- study ------------------------------------------------------------------------------


#: the thesis study options: their defaults, set here so that a config study can refuse
#: them (a config file says its own trials, steps, k, noise and seed)
_THESIS_OPTIONS = {
    "seed": ("--seed", 0),
    "trials": ("--trials", 10),
    "steps": ("--steps", 10),
    "k": ("--k", 10),
    "noise": ("--noise", "thesis-ch3"),
    "sigma_obs": ("--sigma-obs", None),
    "sigma_trans": ("--sigma-trans", None),
    "world_sigma_obs": ("--world-sigma-obs", None),
    "world_sigma_trans": ("--world-sigma-trans", None),
}


def _thesis_folder(args) -> str:
    """The default --out of a thesis study: its name, its noise and any noise override, so
    two README lines never share a folder (study-thesis-3.6-learned, ...)."""
    parts = [f"study-{args.name}", args.noise]
    for flag, v in (
        ("obs", args.sigma_obs),
        ("trans", args.sigma_trans),
        ("world-obs", args.world_sigma_obs),
        ("world-trans", args.world_sigma_trans),
    ):
        if v is not None:
            parts.append(f"{flag}{v:g}")
    return "-".join(parts)


def _every_study() -> str:
    """Every study ``mechppl study`` runs: the dedicated ones and the bundled configs."""
    from mechppl.studies.config import bundled_configs

    names = [*STUDY_NAMES, *CH5_STUDY_NAMES, *PHYSICS_STUDY_NAMES]
    configs = ", ".join(f"{n}.toml" for n in bundled_configs())
    return (
        f"{', '.join(names)}, a bundled config ({configs}) or a CONFIG.toml file "
        "(see mechppl study --list)"
    )


def _list_studies() -> int:
    from mechppl.studies.config import bundled_configs

    dedicated = {
        **{n: "mechppl.studies.thesis" for n in STUDY_NAMES},
        **{n: "mechppl.studies.chapter5" for n in CH5_STUDY_NAMES},
        **{n: "mechppl.studies.robot, physics world" for n in PHYSICS_STUDY_NAMES},
    }
    print("bundled study configs: mechppl study NAME.toml runs one through the generic runner")
    print("(its dataset, summary and figures; resumable, --dask; docs/studies.md):")
    for name, path in bundled_configs().items():
        print(f"  {name + '.toml':<17} {path}")
    print("dedicated thesis studies (mechppl study NAME; their own tables and options):")
    for name, where in dedicated.items():
        config = f"; same settings: {name}.toml" if name in bundled_configs() else ""
        print(f"  {name:<17} {where}{config}")
    return 0


def _prepare_config_study(args):
    """``mechppl study CONFIG.toml``: everything from the file (docs/studies.md)."""
    from mechppl.studies.runner import prepare_config_study

    given = [flag for k, (flag, _) in _THESIS_OPTIONS.items() if getattr(args, k) is not None]
    if given:
        raise ValueError(
            f"{given[0]} is an option of the thesis studies (thesis-3.5, thesis-3.6); a "
            f"config study takes it from its file ({args.name})"
        )
    if args.out is not None:
        _check_dir(args.out, "--out")
    return prepare_config_study(
        args.name,
        args.out,
        dask=args.dask,
        workers=args.workers,
        quiet=args.quiet,
        progress=not (args.quiet or args.no_progress),
    )


def _prepare_robot_study(args):
    """``mechppl study thesis-5.4-robot`` (mechppl.studies.robot)."""
    for flag, v in (("--k", args.k), ("--noise", args.noise), ("--dask", args.dask)):
        if v is not None:
            raise ValueError(f"{flag} is not an option of thesis-5.4-robot")
    out = _check_dir(args.out if args.out is not None else f"study-{args.name}", "--out")
    for f in ("table.md", "summary.json"):
        _check_file(str(out / f), "--out")
    kw = dict(
        seed=0 if args.seed is None else args.seed,
        experiments=10 if args.trials is None else args.trials,
        steps=10 if args.steps is None else args.steps,
        n_particles=args.particles,
        world="physics" if args.world is None else args.world,
        physics=args.physics,
    )
    from mechppl.studies.robot import check_robot_out

    check_robot_out(out=out, **kw)  # running now, or another run's folder

    def work() -> int:
        from mechppl.studies.robot import run_robot_study

        run_robot_study(out=out, verbose=not args.quiet, **kw)
        if not args.quiet:
            print(f"wrote {out}/: table.md, summary.json")
        return 0

    return work


def _strategy_list(text: str) -> tuple[str, ...]:
    names = tuple(x.strip() for x in str(text).split(",") if x.strip())
    bad = [x for x in names if x not in CH5_STRATEGY_CHOICES]
    if not names or bad or len(set(names)) != len(names):
        raise ValueError(
            f"--strategies must be distinct names from {', '.join(CH5_STRATEGY_CHOICES)}, "
            f"comma-separated; got {_short(text)}"
        )
    return names


def _prepare_ch5_study(args):
    """``mechppl study thesis-5.4`` (mechppl.studies.chapter5)."""
    for flag, v in (
        ("--noise", args.noise),
        ("--sigma-obs", args.sigma_obs),
        ("--sigma-trans", args.sigma_trans),
        ("--world-sigma-obs", args.world_sigma_obs),
        ("--world-sigma-trans", args.world_sigma_trans),
        ("--dask", args.dask),
        ("--world", args.world),
    ):
        if v is not None:
            raise ValueError(f"{flag} is not an option of thesis-5.4 (its noise is SPEC §4's ch-5)")
    strategies = _strategy_list(args.strategies)
    out = _check_dir(args.out if args.out is not None else f"study-{args.name}", "--out")
    files = ["results.nc", "summary.json", "table.md", "posterior.png", "actuation.png"]
    files += ["overlay_typical.png", "overlay_worst.png", "reliability.png"]
    for f in files:
        _check_file(str(out / f), "--out")
    kw = dict(
        seed=0 if args.seed is None else args.seed,
        runs=50 if args.trials is None else args.trials,
        steps=10 if args.steps is None else args.steps,
        n_particles=args.particles,
        k=10 if args.k is None else args.k,
        strategies=strategies,
        rejuvenation=None if args.rejuvenation == "none" else args.rejuvenation,
        proposal=args.proposal,
        both_latches=args.both_latches,
    )
    from mechppl.studies.chapter5 import check_ch5_out

    check_ch5_out(out=out, **kw)  # running now, or another run's folder

    def work() -> int:
        from mechppl.studies.chapter5 import run_chapter5_study

        run_chapter5_study(
            out=out,
            progress=not (args.quiet or args.no_progress),
            verbose=not args.quiet,
            **kw,
        )
        if not args.quiet:
            print(f"wrote {out}/: {', '.join(files)}")
        return 0

    return work


def _prepare_study(args):
    if args.name in PHYSICS_STUDY_NAMES:
        return _prepare_robot_study(args)
    if args.name in CH5_STUDY_NAMES:
        return _prepare_ch5_study(args)
    ch5_only = (
        args.strategies != ",".join(CH5_STRATEGY_CHOICES)
        or args.rejuvenation != "none"
        or args.proposal != "bootstrap"
        or args.both_latches
    )
    if ch5_only:
        raise ValueError(
            "--strategies, --rejuvenation, --proposal and --both-latches are options of thesis-5.4"
        )
    if args.world is not None or args.particles != 10_000:
        raise ValueError(
            "--world is an option of thesis-5.4-robot, --particles of thesis-5.4 and "
            "thesis-5.4-robot"
        )
    if args.list:
        return _list_studies
    if args.name is None:
        raise ValueError(f"argument NAME: give a study: {_every_study()}")
    if args.name not in STUDY_NAMES:
        from mechppl.studies.config import bundled_configs

        is_bundled = args.name.endswith(".toml") and args.name[:-5] in bundled_configs()
        if not (Path(args.name).is_file() or is_bundled or args.name.endswith(".toml")):
            raise ValueError(
                f"argument NAME: invalid choice: {_short(args.name)} (choose {_every_study()})"
            )
        return _prepare_config_study(args)
    if args.dask is not None:
        raise ValueError(
            f"--dask runs studies from a config file; use the bundled {args.name}.toml "
            f"(mechppl study {args.name}.toml --dask ...)"
        )
    for k, (_, default) in _THESIS_OPTIONS.items():
        if getattr(args, k) is None:
            setattr(args, k, default)
    if args.quiet:
        args.no_progress = True
    from mechppl.studies.thesis import get_study

    spec = get_study(args.name)
    out = _check_dir(args.out if args.out is not None else _thesis_folder(args), "--out")
    files = [
        "results.nc",
        "summary.json",
        "table.md",
        *(f"posterior_{s}.png" for s in spec.strategies),
        "strategies.png",
        "reliability.png",
    ]
    from mechppl.studies.thesis import study_noise

    study_noise(  # a bad combination is a usage error before any work
        args.noise,
        sigma_obs=args.sigma_obs,
        sigma_trans=args.sigma_trans,
        world_sigma_obs=args.world_sigma_obs,
        world_sigma_trans=args.world_sigma_trans,
    )
    for f in files:  # an old folder in the way of a file would fail only at the end
        _check_file(str(out / f), "--out")
    kw = dict(
        seed=args.seed,
        trials=args.trials,
        steps=args.steps,
        k=args.k,
        noise=args.noise,
        sigma_obs=args.sigma_obs,
        sigma_trans=args.sigma_trans,
        world_sigma_obs=args.world_sigma_obs,
        world_sigma_trans=args.world_sigma_trans,
    )
    from mechppl.studies.thesis import check_run_out

    check_run_out(args.name, out=out, **kw)  # running now, or another run's folder

    def work() -> int:
        from mechppl.studies.thesis import run_study

        summary = run_study(
            args.name,
            out=out,
            progress=not args.no_progress,
            **kw,
            **({"verbose": False} if args.quiet else {}),
        )
        names = summary.get("files") if isinstance(summary, dict) else None
        if not args.quiet:
            print(f"wrote {out}/: {', '.join(names or files)}")
        return 0

    return work


# --- the parser ---------------------------------------------------------------------------


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mechppl")
    except PackageNotFoundError:  # pragma: no cover - a source tree, not installed
        return "0+unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mechppl",
        description="mechppl: Bayesian identification and comparison of kinematic mechanisms "
        "(see README.md). Errors in the input are one line and exit code 2; "
        "nothing is computed or written until all of the input is checked.",
    )
    parser.add_argument("--version", action="version", version=f"mechppl {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser(
        "simulate",
        help="run targets on a thesis instance and print positions",
        description="Push a thesis instance toward each target with the compliant controller "
        "and print the observed (and, with noise, true) handle positions.",
    )
    p.add_argument("instance", help="e.g. table-3.2/latch-2 (see `mechppl instances`)")
    p.add_argument("--targets", required=True, help=_TARGETS_HELP)
    p.add_argument(
        "--noise",
        default="none",
        help="the world's noise: none (default) | thesis-ch3 | thesis-ch5",
    )
    _add_seed(p)
    p.add_argument(
        "--json",
        metavar="FILE",
        help="write targets, positions and configurations as JSON to FILE (atomically), or "
        "to standard output with --json - (then only the JSON is printed)",
    )
    p.add_argument(
        "--plot",
        metavar="FILE",
        help=f"draw the mechanism and trajectory (.{', .'.join(FIGURE_FORMATS)})",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        help="write targets and observations as a recorded log (.csv or .json; the format "
        "`mechppl identify` reads, docs/logs.md)",
    )
    _add_world(p)
    p.set_defaults(prepare=_prepare_simulate)

    p = sub.add_parser(
        "instances",
        help="list the thesis instances (Tables 3.2, 3.3)",
        description="List the thesis's instances with their anchored "
        "parameters and the thesis's explicit ones.",
    )
    p.set_defaults(prepare=_prepare_instances)

    p = sub.add_parser(
        "demo",
        help="identify a simulated mechanism step by step (grid filter + racing)",
        description="Simulate a true mechanism (a random Table 3.3 instance unless "
        "--instance), identify it step by step, print each step and save a "
        "figure. --filter grid: the exact grid filter over Table 3.3's ten pairs "
        "(thesis ch. 3) with --strategy action selection (default racing); --filter "
        "particle: the particle bank over free, fixed, revolute, prismatic and latch-1 "
        "(thesis §5.4.2; adapted proposal, MH rejuvenation, what won mechppl study "
        "thesis-5.4) with --strategy action selection (default racing; random is the "
        "thesis's own).",
    )
    p.add_argument(
        "--instance",
        default=None,
        help="true mechanism, e.g. table-3.3/latch-2-1 (default: random by seed)",
    )
    _add_seed(p)
    p.add_argument(
        "--steps",
        type=_int_in(*STEPS),
        default=10,
        metavar="N",
        help=f"number of actions, {STEPS[0]}..{STEPS[1]} (default 10)",
    )
    p.add_argument(
        "--filter",
        choices=("grid", "particle"),
        default="grid",
        help="belief filter (default grid)",
    )
    from mechppl.actions import STRATEGIES  # the registry: built-ins and registered ones

    p.add_argument(
        "--strategy",
        choices=tuple(STRATEGIES),
        default=None,
        help="action selection (default racing: with the grid filter, and with --filter "
        "particle, where racing on the adapted, rejuvenated bank won mechppl study thesis-5.4)",
    )
    p.add_argument(
        "--out", default="demo.png", metavar="FILE", help="figure file (default demo.png)"
    )
    _add_world(p)
    p.set_defaults(prepare=_prepare_demo)

    p = sub.add_parser(
        "study",
        help="run a study: a chapter-3 study of the thesis, or one from a CONFIG.toml",
        description="Run the thesis's §3.5 (Table 3.2, absolute actions, random vs entropy) "
        "or §3.6.3 (Table 3.3, relative actions, random/entropy/racing) study and "
        "write results.nc, summary.json, table.md and figures to --out; or a study "
        "described by a TOML file (docs/studies.md): resumable with the same --out, "
        "on Dask with --dask. --list shows the bundled configs.",
    )
    p.add_argument(
        "name",
        nargs="?",
        metavar="NAME|CONFIG.toml",
        help=f"{', '.join(STUDY_NAMES + CH5_STUDY_NAMES + PHYSICS_STUDY_NAMES)}, or a study "
        "config file (a "
        "bundled one by its file name, e.g. thesis-3.6.toml)",
    )
    p.add_argument("--list", action="store_true", help="list the bundled study configs")
    _add_seed(p)
    p.set_defaults(seed=None)  # resolved in _prepare_study (a config file has its own)
    p.add_argument(
        "--trials",
        type=_int_in(*TRIALS),
        default=None,
        metavar="N",
        help=f"runs per true pair per strategy, {TRIALS[0]}..{TRIALS[1]} "
        "(default 10, as the thesis; thesis-5.4: runs per true type, default 50)",
    )
    p.add_argument(
        "--steps",
        type=_int_in(*STEPS),
        default=None,
        metavar="N",
        help=f"actions per run, {STEPS[0]}..{STEPS[1]} (default 10)",
    )
    p.add_argument(
        "--k",
        type=_int_in(*K),
        default=None,
        metavar="N",
        help=f"sampled observations per action for entropy, {K[0]}..{K[1]} (default 10)",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="output folder (default study-<name>; thesis-3.5/3.6: study-<name>-<noise>, e.g. "
        "study-thesis-3.6-learned); locked while the study runs, and a folder holding "
        "another run is refused",
    )
    p.add_argument(
        "--noise",
        default=None,
        choices=[*STUDY_NOISE_CHOICES],
        help="noise of the filter and the world: a preset (thesis-ch3, the default: filter "
        "sigma_obs 0.10 m as the thesis states, world 0.01 m; thesis-ch3-effective: filter "
        "sigma_obs 0.055 m, which reproduces Table 3.4 within 0.04, not a thesis value) or "
        "'learned': sigma_obs marginalised over a grid of 9 values (docs/grid.md)",
    )
    for flag, what, zero in (
        ("--sigma-obs", "the filter's observation noise", False),
        ("--sigma-trans", "the filter's transition noise", False),
        ("--world-sigma-obs", "the simulated world's observation noise", True),
        ("--world-sigma-trans", "the simulated world's transition noise", True),
    ):
        p.add_argument(
            flag,
            type=_positive_float(SIGMA_RANGE, zero=zero),
            default=None,
            metavar="M",
            help=f"{what} [m], overriding the preset's",
        )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument(
        "--quiet", action="store_true", help="print nothing but errors (no progress bar)"
    )
    p.add_argument(
        "--dask",
        default=None,
        metavar="local|tcp://HOST:PORT",
        help="config studies: run the batches on Dask, a LocalCluster ('local') or a running "
        "scheduler",
    )
    p.add_argument(
        "--workers",
        type=_int_in(1, 64),
        default=2,
        metavar="N",
        help="workers of --dask local, 1..64 (default 2)",
    )
    _add_world(p, default=None)
    p.add_argument(
        "--particles",
        type=_int_in(1, 100_000),
        default=10_000,
        metavar="N",
        help="thesis-5.4 and thesis-5.4-robot: particles per type, 1..100000 (default 10000, "
        "as the thesis)",
    )
    p.add_argument(
        "--strategies",
        default=",".join(CH5_STRATEGY_CHOICES),
        metavar="LIST",
        help="thesis-5.4: comma-separated strategies among "
        f"{', '.join(CH5_STRATEGY_CHOICES)} (default all)",
    )
    p.add_argument(
        "--rejuvenation",
        default="none",
        choices=CH5_REJUVENATION,
        help="thesis-5.4: the particle bank's move on theta after resampling (default none, "
        "the thesis's; mh: exact Metropolis-Hastings for prismatic/revolute, jitter for "
        "latches; docs/smc.md)",
    )
    p.add_argument(
        "--proposal",
        default="bootstrap",
        choices=CH5_PROPOSALS,
        help="thesis-5.4: bootstrap (the thesis's) or adapted (locally optimal for free, "
        "prismatic, revolute)",
    )
    p.add_argument(
        "--both-latches",
        action="store_true",
        help="thesis-5.4: six types (Latch 2 in the bank and among the true mechanisms)",
    )
    p.set_defaults(prepare=_prepare_study)

    from mechppl.identify import add_identify_parser  # `mechppl identify LOG` (docs/logs.md)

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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
