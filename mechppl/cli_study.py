"""``mechppl study thesis-3.5|thesis-3.6 [--seed N] [--trials N] [--out DIR]``."""

from __future__ import annotations


def add_parser(subparsers):
    from mechppl.studies.thesis import STUDIES

    p = subparsers.add_parser(
        "study", help="reproduce a chapter-3 study of the thesis (grid filter)",
        description="Run the thesis's §3.5 (Table 3.2, absolute actions, random vs entropy) "
                    "or §3.6.3 (Table 3.3, relative actions, random/entropy/racing) study and "
                    "write results.nc, summary.json, table.md and figures to --out.")
    p.add_argument("name", choices=sorted(STUDIES), help="which study")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--trials", type=int, default=10, help="runs per true pair per strategy (10)")
    p.add_argument("--steps", type=int, default=10, help="actions per run (10)")
    p.add_argument("--k", type=int, default=10, help="samples per action for entropy (10)")
    p.add_argument("--out", default=None, help="output folder (default study-<name>)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_main)
    return p


def _main(args) -> int:
    from mechppl.studies.thesis import run_study

    out = args.out if args.out is not None else f"study-{args.name}"
    run_study(args.name, seed=args.seed, trials=args.trials, steps=args.steps, k=args.k,
              out=out, progress=not args.no_progress)
    print(f"wrote {out}/results.nc, summary.json, table.md, posterior_*.png")
    return 0
