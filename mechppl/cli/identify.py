"""``mechppl identify LOG`` (:mod:`mechppl.cli`): the argparse layer over
:func:`mechppl.app.identify.identify` (docs/logs.md)."""

from __future__ import annotations

import json
import warnings

from mechppl.app.identify import (
    DEFAULT_PROPOSAL,
    DEFAULT_REJUVENATION,
    FILTERS,
    HYPOTHESIS_SETS,
    MH_HISTORY_MAX,
    check_log_dim,
    format_report,
    identify,
    identify_figure,
    make_filter,
    to_json,
    type_names,
)
from mechppl.cli.common import (
    FIGURE_FORMATS,
    SIGMA_RANGE,
    _add_no_cache,
    _add_seed,
    _check_figure,
    _check_file,
    _distinct,
    _int_in,
    _positive_float,
)
from mechppl.io import write_text
from mechppl.logs import read_log
from mechppl.noise_presets import LEARNED, NOISE_PRESETS


def add_identify_parser(sub) -> None:
    """Register ``mechppl identify`` on the CLI's subparsers (:mod:`mechppl.cli`)."""

    p = sub.add_parser(
        "identify",
        help="identify the mechanism behind a recorded robot log (.csv or .json)",
        description="Run a filter over a recorded log (columns target_x, target_y, obs_x, "
        "obs_y in metres in the robot's start frame, optional t; a 3-D log adds target_z, "
        "obs_z and optionally obs_qw..obs_qz; docs/logs.md) and print the "
        "posterior over mechanism types with error bars, the estimated parameters, the "
        "model-quality check (chi^2, PIT) and a verdict, and save a figure. Default: the "
        "particle bank over all six types of the thesis (on a 3-D log: their six 3-D types).",
    )
    p.add_argument("log", metavar="LOG", help="the log file, .csv or .json (docs/logs.md)")
    p.add_argument(
        "--filter",
        choices=FILTERS,
        default="particle",
        help="particle (default: the particle bank), grid (exact, over a thesis "
        "table's pairs; planar) or quadrature (exact, simple types only: on a 3-D log "
        "free-3d, fixed-3d, prismatic-3d)",
    )
    p.add_argument(
        "--types",
        default=None,
        metavar="A,B,...",
        help="hypothesis types, comma-separated (default: every type the filter "
        "covers; e.g. free,revolute,latch-2)",
    )
    p.add_argument(
        "--hypotheses",
        choices=HYPOTHESIS_SETS,
        default=None,
        help="the grid filter's model-parameter pairs (default table-3.3)",
    )
    p.add_argument(
        "--particles",
        type=_int_in(10, 100_000),
        default=None,
        metavar="N",
        help="particles per type, 10..100000 (particle filter; default 2000)",
    )
    p.add_argument(
        "--replicates",
        type=_int_in(2, 64),
        default=None,
        metavar="R",
        help="independent banks for the error bars, 2..64 (particle; default 8)",
    )
    p.add_argument(
        "--noise",
        choices=(*NOISE_PRESETS, LEARNED),
        default=None,
        help="the filter's noise preset (default thesis-ch5 for particle and "
        "quadrature, thesis-ch3 for grid), or 'learned' (particle only): sigma_trans and "
        "sigma_obs marginalised over a grid of 3 x 9 values (--sigma-trans fixes "
        "sigma_trans; docs/grid.md)",
    )
    p.add_argument(
        "--proposal",
        choices=("bootstrap", "adapted"),
        default=None,
        help=f"the particle bank's proposal (default {DEFAULT_PROPOSAL}: measured the "
        "tightest honest error bars on the documented logs, docs/logs.md)",
    )
    p.add_argument(
        "--min-ess",
        type=float,
        default=None,
        metavar="N",
        help="flag a type's evidence unreliable when its reweighting ESS fell below "
        "max(1%% of --particles, N) particles (default 20, calibrated in docs/smc.md)",
    )
    p.add_argument(
        "--rejuvenation",
        choices=("none", "mh", "jitter"),
        default=None,
        help=f"the particle bank's move on theta after resampling (default "
        f"{DEFAULT_REJUVENATION or 'none'}; mh covers the first {MH_HISTORY_MAX} pushes)",
    )
    for flag, what in (("--sigma-obs", "observation"), ("--sigma-trans", "transition")):
        p.add_argument(
            flag,
            type=_positive_float(SIGMA_RANGE),
            default=None,
            metavar="M",
            help=f"the filter's {what} noise [m], overriding the preset's",
        )
    p.add_argument(
        "--orientation-sigma-deg",
        type=float,
        default=None,
        metavar="DEG",
        help="observe the log's orientations (obs_qw..obs_qz of a 3-D log) with this noise "
        "sigma_rot [deg], 0 < DEG <= 30 (particle filter, fixed noise; default: identify by "
        "position, the orientations carried but not used)",
    )
    p.add_argument(
        "--force-sigma",
        type=float,
        default=None,
        metavar="N",
        help="observe the log's gripper forces (force_x, force_y[, force_z] [N]) with this "
        "noise sigma_F [N] per component (particle filter or grid; fixed noise; default: "
        "identify by position)",
    )
    p.add_argument(
        "--gripper-stiffness",
        type=float,
        default=None,
        metavar="K",
        help="the compliant gripper's spring k_g [N/m] of --force-sigma (default 2000, the "
        "physics world's)",
    )
    p.add_argument(
        "--force-limit",
        type=float,
        default=None,
        metavar="F",
        help="the gripper's force cap [N] of --force-sigma (default 20, the physics world's)",
    )
    p.add_argument(
        "--check-top",
        type=_int_in(0, 6),
        default=3,
        metavar="N",
        help="run the model-quality check on the N most probable types, 0..6 (default 3)",
    )
    _add_seed(p)
    p.add_argument(
        "--plot",
        default="identify.png",
        metavar="FILE",
        help=f"figure file (.{', .'.join(FIGURE_FORMATS)}; default identify.png)",
    )
    p.add_argument("--no-plot", action="store_true", help="write no figure")
    p.add_argument(
        "--no-refine",
        action="store_true",
        help="keep the particle bank's revolute-3d evidence on a 3-D log (default: refined by "
        "importance sampling at its modes; docs/spatial.md, 'revolute-3d refined')",
    )
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="FILE",
        help="write the result as JSON to FILE, or with - (or alone): print only JSON to "
        "standard output (for machines)",
    )
    p.add_argument(
        "--quiet", action="store_true", help="no progress bar; print only the verdict line"
    )
    _add_no_cache(p)
    p.set_defaults(prepare=prepare_identify)


def prepare_identify(args):
    """The prepare phase of ``mechppl identify``: check everything, then return ``work``."""
    from mechppl.models import get_type, resolve_noise

    if args.filter != "particle":
        for flag, v in (
            ("--particles", args.particles),
            ("--replicates", args.replicates),
            ("--proposal", args.proposal),
            ("--rejuvenation", args.rejuvenation),
            ("--min-ess", args.min_ess),
        ):
            if v is not None:
                raise ValueError(f"{flag} needs --filter particle (got --filter {args.filter})")
    if args.hypotheses is not None and args.filter != "grid":
        raise ValueError(f"--hypotheses needs --filter grid (got --filter {args.filter})")
    types = None
    if args.types is not None:
        items = [s.strip() for s in args.types.split(",")]
        if not all(items):
            raise ValueError(f"argument --types: empty name in {args.types!r}")
        try:
            types = tuple(get_type(s).name for s in items)
        except ValueError as err:
            raise ValueError(f"argument --types: {err}") from None
        if len(set(types)) != len(types):
            raise ValueError(f"argument --types: a type is named twice in {args.types!r}")
    default_noise = "thesis-ch3" if args.filter == "grid" else "thesis-ch5"
    if args.noise == LEARNED and args.filter != "particle":
        raise ValueError(f"--noise learned needs --filter particle (got --filter {args.filter})")
    resolved = resolve_noise(
        args.noise or default_noise, sigma_obs=args.sigma_obs, sigma_trans=args.sigma_trans
    )
    nz = resolved.filter
    learned = None
    if nz is None:  # learned: the σ grids resolve_noise gives (σ_trans fixed if asked)
        from mechppl.inference.spec import noise_fields

        learned = noise_fields(resolved)["learned"]
    outs = {}
    to_stdout = args.json == "-"
    if args.json is not None and not to_stdout:
        outs["--json"] = _check_file(args.json, "--json")
    if not args.no_plot:
        outs["--plot"] = _check_figure(args.plot, "--plot")
    _distinct(outs, {"LOG": args.log})  # by device and inode: never overwrite the log
    rejuv = DEFAULT_REJUVENATION if args.rejuvenation is None else args.rejuvenation
    rejuv = None if rejuv == "none" else rejuv

    sigma_rot = args.orientation_sigma_deg
    if sigma_rot is not None:  # the filter, learned noise and σ_rot itself, before the log
        from mechppl.app.identify_reads import orientation_model

        try:
            orientation_model(sigma_rot, 0.01, filter=args.filter, learned=learned is not None)
        except ValueError as err:
            raise ValueError(f"argument --orientation-sigma-deg: {err}") from None

    force = _force_model(args, learned is not None)
    log = read_log(args.log)  # after the cheap checks: its dimension picks the default types
    if log.dim == 3 and args.filter == "grid":
        raise ValueError(
            f"--filter grid works in the plane; {args.log} is a 3-D log (target_z, obs_z): use "
            "--filter particle (the default: every 3-D type) or quadrature (free-3d, fixed-3d, "
            "prismatic-3d)"
        )
    if sigma_rot is not None and (log.dim != 3 or log.orientations is None):
        what = "a planar log" if log.dim != 3 else "a 3-D log without orientations"
        raise ValueError(
            f"argument --orientation-sigma-deg: {args.log} is {what}; the option observes "
            "the orientations of a 3-D log (columns obs_qw, obs_qx, obs_qy, obs_qz)"
        )

    if force is not None and log.forces is None:
        raise ValueError(
            f"argument --force-sigma: {args.log} has no force columns (force_x, force_y"
            "[, force_z] [N]); identify it by position (drop --force-sigma)"
        )

    def build(history: int = 16):
        return make_filter(
            args.filter,
            types=types,
            n_particles=args.particles or 2000,
            noise=nz,
            hypotheses=args.hypotheses or "table-3.3",
            proposal=args.proposal or DEFAULT_PROPOSAL,
            rejuvenation=rejuv,
            history=history,
            reliable_min_ess=args.min_ess,
            learned=learned,
            dim=log.dim,
            orientation_sigma_deg=sigma_rot,
            force=force,
        )

    filt = build()
    check_log_dim(filt, log)  # --types of the other dimension
    if args.filter == "particle" and rejuv == "mh":  # its likelihood covers the whole log
        filt = build(min(max(16, log.n_steps), MH_HISTORY_MAX))
    check_top = min(args.check_top, len(type_names(filt)))

    def work() -> int:
        from mechppl.inference.base import NoHypothesisExplainsData
        from mechppl.plotting import save_figure

        with warnings.catch_warnings():  # the verdict says it, in one place
            warnings.simplefilter("ignore", NoHypothesisExplainsData)
            ident = identify(
                log,
                filt,
                seed=args.seed,
                replicates=args.replicates or 8,
                check_top=check_top,
                progress=not (args.quiet or to_stdout),
                refine=not args.no_refine,
            )
        payload = json.dumps(to_json(ident), indent=2) + "\n"
        written = []
        if "--plot" in outs:
            written.append(save_figure(identify_figure(ident), outs["--plot"], dpi=110))
        if "--json" in outs:
            written.append(write_text(outs["--json"], payload))
        if to_stdout:
            print(payload, end="")
        elif args.quiet:
            print(ident.verdict)
        else:
            print(format_report(ident))
            for w in written:
                print(f"wrote {w}")
        return 0

    return work


def _force_model(args, learned: bool):
    """The ``GripperForce`` of ``--force-sigma`` (k_g and the cap from their flags, else the
    physics world's defaults), or None; ValueError naming the flag that cannot be used."""
    extra = [f for f, v in (("--gripper-stiffness", args.gripper_stiffness),
                            ("--force-limit", args.force_limit)) if v is not None]  # fmt: skip
    if args.force_sigma is None:
        if extra:
            raise ValueError(f"{extra[0]} needs --force-sigma (the force's noise [N])")
        return None
    from mechppl.app.identify_reads import orientation_model
    from mechppl.models.force import DEFAULT_FORCE_LIMIT, DEFAULT_STIFFNESS, GripperForce

    try:
        k = DEFAULT_STIFFNESS if args.gripper_stiffness is None else args.gripper_stiffness
        cap = DEFAULT_FORCE_LIMIT if args.force_limit is None else args.force_limit
        force = GripperForce(k, cap, args.force_sigma)
        orientation_model(None, 0.01, filter=args.filter, learned=learned, force=force)
    except ValueError as err:
        raise ValueError(f"argument --force-sigma: {err}") from None
    return force
