"""``mechppl study``: the thesis's chapter-3 studies, a CONFIG.toml study, thesis-5.4 (the
particle filter) and thesis-5.4-robot (the physics world) (:mod:`mechppl.cli`)."""

from __future__ import annotations

from pathlib import Path

from mechppl.cli.common import (
    SIGMA_RANGE,
    STEPS,
    _add_no_cache,
    _add_seed,
    _add_world,
    _check_dir,
    _check_file,
    _int_in,
    _positive_float,
    _short,
)
from mechppl.domain import STRATEGY_NAMES
from mechppl.noise_presets import LEARNED, NOISE_PRESETS

#: Bounds of the counts: runs per true pair, samples per action (STEPS: mechppl.cli.common).
TRIALS = (1, 100)  # a study vmaps all runs at once: about 2 MB per run and strategy
K = (1, 1000)
#: The studies of ``mechppl.studies.thesis.STUDIES`` (static, so ``--help`` stays cheap;
#: a test checks they agree).
STUDY_NAMES = ("thesis-3.5", "thesis-3.6")
#: Studies outside mechppl.studies.thesis: the robot experiments in the physics world
#: (mechppl.studies.robot; docs/physics.md)
PHYSICS_STUDY_NAMES = ("thesis-5.4-robot",)
#: The particle-filter study of thesis §5.4.2 (mechppl.studies.chapter5; docs/smc.md)
CH5_STUDY_NAMES = ("thesis-5.4",)
#: its strategies
CH5_STRATEGY_CHOICES = STRATEGY_NAMES
CH5_REJUVENATION = ("none", "mh", "jitter")
CH5_PROPOSALS = ("bootstrap", "adapted")
#: the noise presets and "learned"
STUDY_NOISE_CHOICES = (*NOISE_PRESETS, LEARNED)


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
    """Every study ``mechppl study`` runs: the thesis studies and the bundled configs."""
    from mechppl.studies.config import bundled_configs

    names = [*STUDY_NAMES, *CH5_STUDY_NAMES, *PHYSICS_STUDY_NAMES]
    configs = ", ".join(f"{n}.toml" for n in bundled_configs())
    return (
        f"{', '.join(names)}, a bundled config ({configs}) or a CONFIG.toml file "
        "(see mechppl study --list)"
    )


def _list_studies() -> int:
    from mechppl.studies.config import bundled_configs

    reporters = {
        **{n: "the table beside the thesis's (mechppl.studies.thesis)" for n in STUDY_NAMES},
        **{n: "strategies and calibration (mechppl.studies.chapter5)" for n in CH5_STUDY_NAMES},
        **{n: "the physics world (mechppl.studies.robot)" for n in PHYSICS_STUDY_NAMES},
    }
    print("bundled study configs: mechppl study NAME.toml runs one through the study runner")
    print("(its dataset, summary and figures; resumable, --dask; docs/studies.md):")
    for name, path in bundled_configs().items():
        print(f"  {name + '.toml':<17} {path}")
    print("thesis studies (mechppl study NAME [--trials ...]: the same runner, the config's")
    print("settings with the command's options, and a report of their own):")
    for name, what in reporters.items():
        config = f"; settings: {name}.toml" if name in bundled_configs() else ""
        print(f"  {name:<17} {what}{config}")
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
        args.no_cache = True  # a listing compiles nothing: no cache folder, no JAX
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

    sigmas = ("sigma_obs", "sigma_trans", "world_sigma_obs", "world_sigma_trans")
    noise = {n: getattr(args, n) for n in sigmas}
    study_noise(args.noise, **noise)  # a bad combination is a usage error before any work
    for f in files:  # an old folder in the way of a file would fail only at the end
        _check_file(str(out / f), "--out")
    kw = dict(seed=args.seed, trials=args.trials, steps=args.steps, k=args.k, noise=args.noise)
    kw |= noise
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


# --- the parser -------------------------------------------------------------------------


def add_study_parser(sub) -> None:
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
        "'learned': sigma_trans and sigma_obs marginalised over a grid of 3 x 9 values "
        "(docs/grid.md)",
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
    _add_no_cache(p)
    p.set_defaults(prepare=_prepare_study)
