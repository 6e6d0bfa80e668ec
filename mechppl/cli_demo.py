"""``mechppl demo [--instance NAME] [--seed N] [--steps N] [--filter grid|particle]
[--out FILE]``."""

from __future__ import annotations


def add_parser(subparsers):
    p = subparsers.add_parser(
        "demo", help="identify a simulated mechanism step by step (grid filter + racing)",
        description="Simulate a true mechanism (a random Table 3.3 instance unless --instance), "
                    "identify it with the grid filter and statistical racing, print each step "
                    "and save a figure.")
    p.add_argument("--instance", default=None,
                   help="true mechanism, e.g. table-3.3/latch-2-1 (default: random)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--steps", type=int, default=10, help="number of actions (default 10)")
    p.add_argument("--filter", choices=("grid", "particle"), default="grid",
                   help="belief filter (default grid)")
    p.add_argument("--strategy", choices=("racing", "entropy", "random"), default="racing",
                   help="action selection for the grid filter (default racing)")
    p.add_argument("--out", default="demo.png", help="figure file (default demo.png)")
    p.set_defaults(func=_main)
    return p


def _main(args) -> int:
    from mechppl.demo import run_demo

    kw = {} if args.filter == "particle" else {"strategy": args.strategy}
    run_demo(instance=args.instance, seed=args.seed, steps=args.steps, filter=args.filter,
             out=args.out, **kw)
    return 0
