"""Evidence audit: every type × filter configuration × dtype × size of the particle bank
against exact or stated-ESS references, on held-out data (``docs/smc.md``, "Evidence
audit").

Configurations: bootstrap, adapted, adapted + MH, bootstrap + MH (``rejuvenation="mh"``:
exact MH on θ for prismatic and revolute, Liu–West jitter for the latches). Types: free,
fixed, revolute, prismatic, latch-1, latch-2, all in one bank. References: for the
closed-form types the NumPy/SciPy quadrature oracles of ``tests/inference/smc_oracles.py``
(closed forms, a periodic trapezoid in φ, the wrapped-transition Fourier series on a
two-level (r, α₀) grid — written independently of the package); for the latches an
importance sampler with a defensive kernel-density proposal (80 % KDE, 20 % prior; the
first round's KDE on the float64 bootstrap bank's θ cloud at the largest size run, two
more rounds each refitted on the previous round's weighted draws; one fresh fixed-θ
filter likelihood per draw; ``tests/inference/latch_oracle.py``), unbiased for any
proposal, its ESS stated. ``--refs-only`` computes them from the saved clouds (cached in
``<json>.refs.json``).

Held-out data (not the tests'): a small revolute r = 0.07 m (σ_trans/r = 1.4 at the
chapter-5 noise: the wrapped transition matters), a prismatic φ = 1.1, and
table-3.3/latch-2-2, 6 pushes, world noise (0.025, 0.01), filter noise thesis-ch5
(0.10, 0.01), world seed 41, bank keys from 1000.

A row is *outside* when |log Ẑ − ref| > 4 √(se² + se_ref²) + 0.005 (se: replicate spread;
0.005 nats of rounding); the
script prints the fraction of rows outside and not flagged (``ParticleBank.unreliable``,
any replicate) and the fraction flagged among rows inside.

    python examples/evidence_audit.py --sizes 1000,10000,100000 --reps 4 \\
        [--big 1000000 [--big-worlds revolute] [--big-reps 2] \\
         [--big-configs bootstrap,adapted] [--big-types simple|latches|all]] \\
        [--key-base 1000] [--json docs/figures/evidence_audit.json [--resume] \\
         [--refs-only | --rescore]]

``--big`` adds a bank of ``--big-types`` (default the closed-form four) at that size, for
``--big-configs`` (default bootstrap and adapted), both dtypes, on the worlds
``--big-worlds`` names (prefixes; default all) with ``--big-reps`` replicates.
``--key-base`` moves the bank keys (the references stay: the data are the same), for a
re-run on fresh bank randomness; ``--rescore`` recomputes every saved row's flag with the
current rule. Prints a markdown table for docs/smc.md and the summary of flags against
errors.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from mechppl.inference import ParticleBank  # noqa: E402
from mechppl.inference.evidence import pooled_log_evidence  # noqa: E402
from mechppl.models import Noise, World, get_instance  # noqa: E402
from mechppl.models.base import Mechanism  # noqa: E402
from mechppl.models.registry import PRISMATIC, REVOLUTE  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "inference"))
import smc_oracles  # noqa: E402
from latch_oracle import defensive_kde_is  # noqa: E402

TARGETS = np.array([(0.1, 0.05), (-0.05, 0.1), (-0.1, -0.05), (0.05, -0.1), (0.08, 0.08)])
TARGETS = np.concatenate([TARGETS, [(-0.08, 0.0)]])
FILTER = Noise(0.10, 0.01)
WORLD = Noise(0.025, 0.01)
TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
SIMPLE = TYPES[:4]
LATCHES = TYPES[4:]
#: a row's bank, by its number of types
BANKS = {len(TYPES): TYPES, len(SIMPLE): SIMPLE, len(LATCHES): LATCHES}
#: rounding allowance [nats] beside 4 se (float32 at |log Z| ~ 200 rounds at ~2e-3)
TOL = 0.005
CONFIGS = {
    "bootstrap": ("bootstrap", None),
    "adapted": ("adapted", None),
    "adapted+mh": ("adapted", "mh"),
    "bootstrap+mh": ("bootstrap", "mh"),
}


def worlds():
    return {
        "revolute r=0.07": Mechanism(REVOLUTE, (0.07, 2.4)),
        "prismatic phi=1.1": Mechanism(PRISMATIC, (1.1,)),
        "latch-2-2": get_instance("table-3.3/latch-2-2"),
    }


def run_bank(bank, key, obs, reps):
    """R runs of ``bank.run`` (one compile): final states stacked as lists."""
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in jax.random.split(key, reps):
            st, _ = bank.run(k, TARGETS, obs)
            out.append(st)
    return out


def summarise(bank, states):
    lz = np.array([np.asarray(bank.log_evidence(s), float) for s in states])  # (R, H)
    flags = np.array([bank.unreliable(s) for s in states])
    min_ess = np.array([[float(tp.min_ess) for tp in s.types] for s in states])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        acc = np.nanmean(np.array([bank.acceptance(s) for s in states]), 0)
    prop = np.array([[int(tp.n_proposed) for tp in s.types] for s in states])
    jit = np.array([mv == "jitter" for mv in bank.rejuvenation_moves]) & (prop > 0).any(0)
    pooled, se = pooled_log_evidence(lz)
    return pooled, se, flags, min_ess, acc, jit


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1000,10000")
    ap.add_argument("--reps", type=int, default=4)
    ap.add_argument("--big", type=int, default=0)
    ap.add_argument(
        "--big-worlds",
        default="",
        help="comma list of world-name prefixes for --big (default: all)",
    )
    ap.add_argument("--big-reps", type=int, default=0, help="replicates at --big (default --reps)")
    ap.add_argument(
        "--big-configs", default="bootstrap,adapted", help="configurations at --big (comma list)"
    )
    ap.add_argument(
        "--big-types",
        default="simple",
        choices=("simple", "latches", "all"),
        help="types at --big: the closed-form four (default), the two latches, or all six",
    )
    ap.add_argument(
        "--key-base",
        type=int,
        default=1000,
        help="bank keys key-base + world index (1000: the run in docs/smc.md; "
        "another base re-runs the audit on fresh bank randomness, the references kept)",
    )
    ap.add_argument("--dtypes", default="float32,float64")
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--is-draws", type=int, default=2048)
    ap.add_argument("--json", default=None)
    ap.add_argument("--resume", action="store_true", help="skip what --json already has")
    ap.add_argument(
        "--refs-only",
        action="store_true",
        help="run no bank: compute (and cache) the latch references from the saved clouds",
    )
    ap.add_argument(
        "--rescore",
        action="store_true",
        help="run no bank: recompute each saved row's flag with the current "
        "ParticleBank.flags_from rule (from its per-replicate min ESS and whether it was "
        "jittered: exact, as the flag depends on nothing else)",
    )
    args = ap.parse_args(argv)
    sizes = [int(v) for v in args.sizes.split(",") if v]
    t_start = time.perf_counter()
    data = {}
    for w, (name, mech) in enumerate(worlds().items()):
        run = World(mech, noise=WORLD).run(jax.random.PRNGKey(41 + w), TARGETS)
        data[name] = np.asarray(run.observations, float)
    refs = {}
    for name, obs in data.items():
        for t in SIMPLE:
            f = getattr(smc_oracles, f"{t}_log_z")
            refs[name, t] = (float(f(TARGETS, obs, *FILTER)), 0.0, "quadrature", None)
    rows, clouds = [], {}
    out = Path(args.json) if args.json else None
    if out is not None and args.resume and out.exists():  # keep what a killed run saved
        rows = json.loads(out.read_text())["rows"]
        cz = out.with_suffix(".clouds.npz")
        if cz.exists():
            z = np.load(cz)
            for k in {k.rsplit("|", 1)[0] for k in z.files}:
                clouds[tuple(k.split("|"))] = (z[k + "|theta"], z[k + "|w"])
    done = {(r["config"], r["dtype"], r["n"], r["bank_types"]) for r in rows}
    plan = [
        (c, d, n, TYPES)
        for n in sizes
        for d in args.dtypes.split(",")
        for c in args.configs.split(",")
    ]
    big_types = {"simple": SIMPLE, "latches": LATCHES, "all": TYPES}[args.big_types]
    if args.big:
        plan += [
            (c, d, args.big, big_types)
            for d in args.dtypes.split(",")
            for c in args.big_configs.split(",")
        ]
    # the float64 bootstrap bank first at each size: its θ cloud is the latches' proposal
    plan.sort(
        key=lambda p: (p[2], len(p[3]) < len(TYPES), (p[0], p[1]) != ("bootstrap", "float64"))
    )
    for cfg, dtype, n, types in plan:
        if (cfg, dtype, n, len(types)) in done or args.refs_only or args.rescore:
            continue
        prop, rj = CONFIGS[cfg]
        bank = ParticleBank(
            types=types,
            n_particles=n,
            noise=FILTER,
            dtype=dtype,
            proposal=prop,
            rejuvenation=rj,
            history=len(TARGETS),
        )
        t0 = time.perf_counter()
        big = n == args.big and types == big_types
        pre = [v for v in args.big_worlds.split(",") if v]
        reps = (args.big_reps or args.reps) if big else args.reps
        for w, (name, obs) in enumerate(data.items()):
            if big and pre and not any(name.startswith(v) for v in pre):
                continue
            states = run_bank(bank, jax.random.PRNGKey(args.key_base + w), obs, reps)
            pooled, se, flags, min_ess, acc, jit = summarise(bank, states)
            if cfg == "bootstrap" and dtype == "float64" and types == TYPES:  # largest so far
                for h, t in enumerate(types):
                    if t.startswith("latch"):
                        tp = states[0].types[h]
                        clouds[name, t] = (
                            np.asarray(tp.theta, float),
                            np.exp(np.asarray(tp.log_w, float)),
                        )
            for h, t in enumerate(types):
                rows.append(
                    {
                        "world": name,
                        "type": t,
                        "config": cfg,
                        "dtype": dtype,
                        "n": n,
                        "bank_types": len(types),
                        "reps": reps,
                        "log_z": float(pooled[h]),
                        "se": float(se[h]),
                        "flagged": bool(flags[:, h].any()),
                        "min_ess": min_ess[:, h].tolist(),
                        "move": bank.rejuvenation_moves[h],
                        "acceptance": float(acc[h]),
                        "jittered": bool(jit[h]),
                    }
                )
        print(f"{cfg} {dtype} n={n}: {time.perf_counter() - t0:.0f} s", flush=True)
        if out is not None:
            out.write_text(json.dumps({"rows": rows, "argv": sys.argv[1:]}, indent=1))
            arrs = {}
            for (a, b), (th, wt) in clouds.items():
                arrs[f"{a}|{b}|theta"], arrs[f"{a}|{b}|w"] = th, wt
            if arrs:
                np.savez(out.with_suffix(".clouds.npz"), **arrs)
    # the latch references, cached beside --json (they are the slow part of a resumed run)
    rc = out.with_suffix(".refs.json") if out is not None else None
    cached = json.loads(rc.read_text()) if rc is not None and rc.exists() else {}
    for (name, t), (th, w) in sorted(clouds.items()):
        t0 = time.perf_counter()
        k = f"{name}|{t}"
        if k in cached and cached[k]["m"] == args.is_draws:
            r = cached[k]
        else:
            r = defensive_kde_is(t, TARGETS, data[name], FILTER, th, w, seed=77, m=args.is_draws)
            cached[k] = r
            if rc is not None:
                rc.write_text(json.dumps(cached, indent=1))
        refs[name, t] = (r["log_z"], r["log_z_se"], "defensive-KDE IS", r["ess"])
        print(f"reference {name} {t}: {r} ({time.perf_counter() - t0:.0f} s)", flush=True)
    for k, r in cached.items():  # references of clouds this run did not keep (--rescore)
        name, t = k.split("|")
        if (name, t) not in refs and r["m"] == args.is_draws:
            refs[name, t] = (r["log_z"], r["log_z_se"], "defensive-KDE IS", r["ess"])
    if args.rescore:
        for row in rows:
            row["flagged"] = rescored_flag(row)
    for row in rows:
        ref = refs.get((row["world"], row["type"]))
        if ref is None:
            row["ref"] = None
            continue
        row["ref"], row["ref_se"], row["ref_method"], row["ref_ess"] = ref
        tot = math.hypot(row["se"], row["ref_se"])
        err = row["log_z"] - row["ref"]
        row["error"] = err if np.isfinite(row["log_z"]) else -np.inf
        row["outside"] = bool(not abs(err) <= 4 * tot + TOL)
    print(table(rows))
    print()
    print(summary_table(rows))
    print(f"total {time.perf_counter() - t_start:.0f} s")
    if args.json and not args.refs_only:  # (refs-only may run beside a bank run)
        Path(args.json).write_text(json.dumps({"rows": rows, "argv": sys.argv[1:]}, indent=1))


def rescored_flag(row) -> bool:
    """``row``'s flag under the current rule: the bank's floor for its type and
    configuration against each replicate's smallest reweighting ESS, or jittered; a dead
    type (log Ẑ = −∞) is not flagged, as in ``ParticleBank.unreliable``."""
    types = BANKS[row["bank_types"]]
    prop, rj = CONFIGS[row["config"]]
    bank = ParticleBank(
        types=types,
        n_particles=row["n"],
        noise=FILTER,
        dtype=row["dtype"],
        proposal=prop,
        rejuvenation=rj,
        history=len(TARGETS),
    )
    h = types.index(row["type"])
    if not np.isfinite(row["log_z"]):
        return False
    ess = np.full((len(row["min_ess"]), len(types)), np.inf)
    ess[:, h] = row["min_ess"]
    moved = np.zeros_like(ess, bool)
    moved[:, h] = row["jittered"]
    return bool(bank.flags_from(ess, moved)[:, h].any())


def table(rows):
    rows = [r for r in rows if r.get("ref") is not None]
    out = [
        "| world | type | config | dtype | n | log Ẑ − ref | ± se | ref (method, ESS) | flag |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ess = "" if r["ref_ess"] is None else f", ESS {r['ref_ess']:.0f}"
        mark = ("**out**" if r["outside"] else "") + (" U" if r["flagged"] else "")
        out.append(
            f"| {r['world']} | {r['type']} | {r['config']} | {r['dtype']} | {r['n']:.0e} | "
            f"{r['error']:+.3f} | {r['se']:.3f} | {r['ref']:.3f} ({r['ref_method']}{ess}) | "
            f"{mark} |"
        )
    n = len(rows)
    bad = sum(r["outside"] and not r["flagged"] for r in rows)
    inside = [r for r in rows if not r["outside"]]
    false = sum(r["flagged"] for r in inside)
    jit_only = sum(r["flagged"] and r["jittered"] for r in inside)
    out.append("")
    out.append(
        f"flagged among the inside by the jitter move (latches under mh): {jit_only}; "
        f"by the ESS alone: {false - jit_only} ({(false - jit_only) / max(len(inside), 1):.1%})"
    )
    out.append(
        f"rows {n}; outside 4 se and not flagged: {bad} ({bad / max(n, 1):.1%}); "
        f"flagged among the {len(inside)} inside: {false} ({false / max(len(inside), 1):.1%}); "
        f"outside and flagged: {sum(r['outside'] and r['flagged'] for r in rows)}"
    )
    return "\n".join(out)


def summary_table(rows):
    """Per configuration × dtype × size: rows, outside and not flagged, flagged while
    inside (of the inside rows), outside and flagged; then every row outside 4 se."""
    rows = [r for r in rows if r.get("ref") is not None]
    keys = sorted(
        {(r["config"], r["dtype"], r["n"]) for r in rows}, key=lambda k: (k[2], k[1], k[0])
    )
    out = [
        "| config | dtype | n | rows | outside, not flagged | flagged, inside (ESS / jitter) "
        "| outside, flagged |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        sel = [r for r in rows if (r["config"], r["dtype"], r["n"]) == k]
        ins = [r for r in sel if not r["outside"]]
        fj = sum(r["flagged"] and r["jittered"] for r in ins)
        fe = sum(r["flagged"] and not r["jittered"] for r in ins)
        bad = sum(r["outside"] and not r["flagged"] for r in sel)
        of = sum(r["outside"] and r["flagged"] for r in sel)
        out.append(
            f"| {k[0]} | {k[1]} | {k[2]:.0e} | {len(sel)} | {bad} | {fe} / {fj} of {len(ins)} "
            f"| {of} |"
        )
    ins = [r for r in rows if not r["outside"]]
    fj = sum(r["flagged"] and r["jittered"] for r in ins)
    fe = sum(r["flagged"] and not r["jittered"] for r in ins)
    bad = sum(r["outside"] and not r["flagged"] for r in rows)
    out += [
        "",
        f"All: {len(rows)} rows; outside 4 se and not flagged {bad} "
        f"({bad / max(len(rows), 1):.1%}); flagged while inside {fe + fj} of {len(ins)} "
        f"({(fe + fj) / max(len(ins), 1):.1%}: {fe} by the ESS rule, {fj} jittered); "
        f"flagged while inside, jittered rows aside: {fe} of {len(ins) - fj} "
        f"({fe / max(len(ins) - fj, 1):.1%})",
    ]
    out += ["", "Rows outside 4 se:", ""]
    out += ["| world | type | config | dtype | n | log Ẑ − ref ± se | min ESS | flagged |"]
    out += ["|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["outside"]:
            out.append(
                f"| {r['world']} | {r['type']} | {r['config']} | {r['dtype']} | {r['n']:.0e} "
                f"| {r['error']:+.2f} ± {r['se']:.2f} | {min(r['min_ess']):.0f} "
                f"| {'yes' if r['flagged'] else '**no**'} |"
            )
    return "\n".join(out)


if __name__ == "__main__":
    main()
