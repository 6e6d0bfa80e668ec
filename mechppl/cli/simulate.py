"""``mechppl simulate`` and ``mechppl instances`` (:mod:`mechppl.cli`)."""

from __future__ import annotations

import json
from pathlib import Path

from mechppl.cli.common import (
    FIGURE_FORMATS,
    _add_no_cache,
    _add_seed,
    _add_world,
    _check_figure,
    _check_file,
    _distinct,
)

#: Bound of the targets of one run.
TARGETS_MAX = 1000

_TARGETS_HELP = (
    f'"x,y;x,y;..." in metres (at most {TARGETS_MAX} targets, each in the '
    "workspace [-0.15, 0.15]^2; write --targets=-0.1,0 when the first number is "
    'negative), or "eval24" (the 24 actuation targets of thesis §5.4.1, Fig. 5-3); in '
    '3-D "x,y,z;..." in the box [-0.15, 0.15]^2 x [-0.15, 0.15] ("eval24": at z = 0)'
)


def _prepare_simulate(args):
    from mechppl.domain import parse_targets
    from mechppl.models import get_instance, get_noise
    from mechppl.models.instances import describe_instance
    from mechppl.models.instances_3d import (
        describe_spatial,
        get_spatial_instance,
        is_spatial_instance,
        lift,
    )

    spatial = is_spatial_instance(args.instance)
    if spatial and args.dim == 2:
        raise ValueError(f"argument --dim: {args.instance} is a 3-D instance; drop --dim 2")
    mech = get_spatial_instance(args.instance) if spatial else get_instance(args.instance)
    if args.dim == 3 and not spatial:  # the planar instance in the horizontal plane
        mech = lift(mech)
    dim = mech.kind.dim
    if dim == 3 and args.plot is not None:
        raise ValueError("argument --plot: the figure is planar; a 3-D run writes --log, --json")
    described = describe_spatial(mech) if dim == 3 else describe_instance(args.instance)
    setting = get_noise(args.noise)
    force = _force_of(args, setting.world.sigma_obs)
    targets = parse_targets(args.targets, dim)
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

            world = PhysicsWorld(mech, noise=setting.world, physics=args.physics, observation=force)
            say(world.describe())
        else:
            world = World(mech, noise=setting.world)
        run = world.run(jax.random.PRNGKey(args.seed), targets)
        rows = run.observations[:, :dim]  # the force columns [N] last (--force-sigma)
        forces = run.observations[:, dim:] if force is not None else None
        say(
            f"{args.instance}: {described}"
            + (" (lifted to 3-D)" if dim == 3 and not spatial else "")
        )
        say(
            f"noise: {setting.name} (world sigma_trans={setting.world.sigma_trans} m, "
            f"sigma_obs={setting.world.sigma_obs} m), seed {args.seed}"
        )
        noisy = setting.world.sigma_obs > 0 or setting.world.sigma_trans > 0
        axes = "xyz"[:dim]

        def cols(*vs):  # "  v_x v_y[ v_z]" per group, 9 wide
            return "".join("  " + " ".join(f"{c:>9.4f}" for c in v[:dim]) for v in vs)

        names = ["  " + " ".join(f"{f'{w} {a}':>9}" for a in axes) for w in ("target", "handle")]
        true_names = "  " + " ".join(f"{f'true {a}':>9}" for a in axes)
        say(f"{'step':>4}" + "".join(names) + (true_names if noisy else ""))
        for t, (tg, h, hh) in enumerate(zip(targets, rows, run.handles[1:], strict=True), start=1):
            say(f"{t:>4}" + cols(tg, h) + (cols(hh) if noisy else ""))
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
            } | ({"dim": 3} if dim == 3 else {})
            if forces is not None:
                payload["forces"] = np.asarray(forces).tolist()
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

            log = RobotLog(np.asarray(targets, float), np.asarray(rows, float), forces=forces)
            say(f"wrote {write_log(outs['--log'], log, comments=[simulate_command(args)])}")
        return 0

    return work


def _force_of(args, sigma_obs: float):
    """The physics world's observation with the force (``--force-sigma``): a ``Pose`` of
    the world's position noise and a ``GripperForce`` of the physics preset's gripper, or
    None; ValueError naming the flag."""
    if getattr(args, "force_sigma", None) is None:
        return None
    if args.world != "physics":
        raise ValueError("argument --force-sigma: the force is reported by --world physics")
    from mechppl.models.force import GripperForce
    from mechppl.models.observation import Gaussian
    from mechppl.models.pose import Pose
    from mechppl.physics.mjcf import get_physics

    p = get_physics(args.physics)
    try:
        gf = GripperForce(p.gripper_stiffness, p.gripper_force_limit, args.force_sigma)
    except ValueError as err:
        raise ValueError(f"argument --force-sigma: {err}") from None
    return Pose(Gaussian(sigma_obs), force=gf)


def simulate_command(args) -> str:
    """The ``mechppl simulate`` command line that makes the same log again (shell-quoted)."""
    import shlex

    parts = ["mechppl", "simulate", args.instance, f"--targets={args.targets}"]
    parts += ["--noise", args.noise, "--seed", str(args.seed)]
    if getattr(args, "dim", None) == 3 and not args.instance.startswith("3d/"):
        parts += ["--dim", "3"]
    if args.world != "kinematic":
        parts += ["--world", args.world, "--physics", args.physics]
    if getattr(args, "force_sigma", None) is not None:
        parts += ["--force-sigma", repr(args.force_sigma)]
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


# --- the parsers ------------------------------------------------------------------------


def add_simulate_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run targets on a thesis instance and print positions",
        description="Push a thesis instance toward each target with the compliant controller "
        "and print the observed (and, with noise, true) handle positions.",
    )
    p.add_argument(
        "instance",
        help="e.g. table-3.2/latch-2 (see `mechppl instances`), or a 3-D instance: "
        "3d/lid, 3d/oven-door, 3d/drawer, 3d/sloped-drawer",
    )
    p.add_argument(
        "--dim",
        type=int,
        choices=(2, 3),
        default=None,
        help="3: run a planar instance as its 3-D type in the horizontal plane (targets "
        '"x,y,z;..."; docs/logs.md); default the instance\'s own (3 for 3d/...)',
    )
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
    p.add_argument(
        "--force-sigma",
        type=float,
        default=None,
        metavar="N",
        help="also record the gripper's force at rest [N] with this noise sigma_F (--world "
        "physics; the log's force_x, force_y[, force_z] columns, the JSON's forces)",
    )
    _add_no_cache(p)
    p.set_defaults(prepare=_prepare_simulate)


def add_instances_parser(sub) -> None:
    p = sub.add_parser(
        "instances",
        help="list the thesis instances (Tables 3.2, 3.3)",
        description="List the thesis's instances with their anchored "
        "parameters and the thesis's explicit ones.",
    )
    p.set_defaults(prepare=_prepare_instances)
