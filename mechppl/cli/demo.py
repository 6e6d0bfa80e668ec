"""``mechppl demo`` (:mod:`mechppl.cli`)."""

from __future__ import annotations

import sys

from mechppl.cli.common import STEPS, _add_no_cache, _add_seed, _add_world, _check_figure, _int_in
from mechppl.domain import STRATEGY_NAMES


def _strategy_choices() -> tuple[str, ...]:
    """The strategies ``--strategy`` accepts: the registry when :mod:`mechppl.actions` is
    loaded (a strategy can only be registered through it, e.g. before calling
    :func:`mechppl.cli.main` from Python), else the built-in names (so ``--help`` imports
    no JAX)."""
    actions = sys.modules.get("mechppl.actions")
    return tuple(actions.STRATEGIES) if actions is not None else STRATEGY_NAMES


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


def add_demo_parser(sub) -> None:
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
    p.add_argument(
        "--strategy",
        choices=_strategy_choices(),
        default=None,
        help="action selection (default racing: with the grid filter, and with --filter "
        "particle, where racing on the adapted, rejuvenated bank won mechppl study thesis-5.4)",
    )
    p.add_argument(
        "--out", default="demo.png", metavar="FILE", help="figure file (default demo.png)"
    )
    _add_world(p)
    _add_no_cache(p)
    p.set_defaults(prepare=_prepare_demo)
