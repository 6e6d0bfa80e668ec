"""The ``mechppl`` command line.

Subcommands: ``simulate`` and ``instances`` (here), plus those contributed by feature
modules ``mechppl/cli_<name>.py`` exposing ``add_parser(subparsers)`` (``demo``, ``study``).
A mistake in the input is a one-line ``mechppl: error: ...`` and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

import numpy as np

#: feature modules that add subcommands, imported if present
_PLUGINS = ("mechppl.cli_demo", "mechppl.cli_study")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"mechppl: error: {message}\n")


def _simulate(args) -> int:
    import jax

    from mechppl.domain import parse_targets
    from mechppl.models import World, get_instance, get_noise

    mech = get_instance(args.instance)
    targets = parse_targets(args.targets)
    setting = get_noise(args.noise)
    world = World(mech, noise=setting.world)
    run = world.run(jax.random.PRNGKey(args.seed), targets)
    rows = run.observations
    print(f"{mech.describe()}")
    print(f"noise: {setting.name} (world sigma_trans={setting.world.sigma_trans} m, "
          f"sigma_obs={setting.world.sigma_obs} m), seed {args.seed}")
    noisy = setting.world.sigma_obs > 0 or setting.world.sigma_trans > 0
    head = f"{'step':>4}  {'target x':>9} {'target y':>9}  {'handle x':>9} {'handle y':>9}"
    print(head + (f"  {'true x':>9} {'true y':>9}" if noisy else ""))
    for t, (tg, h, hh) in enumerate(zip(targets, rows, run.handles[1:], strict=True), start=1):
        line = f"{t:>4}  {tg[0]:>9.4f} {tg[1]:>9.4f}  {h[0]:>9.4f} {h[1]:>9.4f}"
        print(line + (f"  {hh[0]:>9.4f} {hh[1]:>9.4f}" if noisy else ""))
    if args.json:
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
        with open(args.json, "w") as fh:
            json.dump(payload, fh, indent=2)
        print(f"wrote {args.json}")
    if args.plot:
        from mechppl.plotting import draw_mechanism, new_axes, outside_legend, save_figure

        fig, ax = new_axes((7.0, 5.0))
        draw_mechanism(ax, mech, trajectory=run.handles, observations=rows, targets=targets)
        outside_legend(ax)
        print(f"wrote {save_figure(fig, args.plot)}")
    return 0


def _instances(args) -> int:
    from mechppl.models import INSTANCES

    for name, m in INSTANCES.items():
        print(f"{name:<24} {m.describe()}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mechppl", description="mechppl: Bayesian identification and "
                     "comparison of kinematic mechanisms (see README.md).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("simulate", help="run targets on a thesis instance and print positions")
    p.add_argument("instance", help="e.g. table-3.2/latch-2 (see `mechppl instances`)")
    p.add_argument("--targets", required=True,
                   help='"x,y;x,y;..." in metres, or "eval24" (the 24 targets of SPEC §7)')
    p.add_argument("--noise", default="none",
                   help="the world's noise: none (default) | thesis-ch3 | thesis-ch5")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="FILE", help="write positions as JSON")
    p.add_argument("--plot", metavar="FILE", help="draw the mechanism and trajectory")
    p.set_defaults(func=_simulate)

    p = sub.add_parser("instances", help="list the thesis instances (Tables 3.2, 3.3)")
    p.set_defaults(func=_instances)

    for mod in _PLUGINS:
        try:
            module = importlib.import_module(mod)
        except ModuleNotFoundError as err:
            if err.name != mod:
                raise
            continue
        module.add_parser(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ValueError as err:
        print(f"mechppl: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
