"""Compile time of mechppl's entry points: trace, lower, XLA compile, first run, steady run.

Run:  python benchmarks/bench_compile.py [--only NAME,...] [--baseline-tree PATH]
      [--append-results] [--list]

Every probe runs in its own fresh Python process, twice:

* **cold** — a new process with an empty persistent compilation cache (the folder
  ``jax_compilation_cache_dir`` points at is new; ``XDG_CACHE_HOME`` too, so a cache a
  later mechppl keeps under the user's cache folder starts empty as well). The run
  fills the cache, so the cold figures include writing it;
* **warm** — a second new process on the folder the first filled
  (``jax_persistent_cache_min_compile_time_secs = 0``,
  ``jax_persistent_cache_min_entry_size_bytes = -1``: every executable is cached).

Where the probe can reach the jitted function, it is timed by stage
(:mod:`jax.stages`): ``fn.trace(*args)`` (Python tracing to a jaxpr, inner jits
included), ``.lower()`` (jaxpr to StableHLO), ``.compile()`` (XLA, or a cache load when
warm), the compiled executable's first call and its steady call (median of a few, for
scale). Probes that go through a command or the ``Identifier`` report wall times instead.
Every process runs with ``jax_log_compiles``: ``compiles`` counts its "Finished XLA
compilation" events (an executable built or loaded from the cache; ``hits`` the cache
hits among them), ``XLA s`` sums their seconds, ``setup s`` is the time spent building
the filter and its state before the timed call (its own small compiles included) and
``load`` the 1-minute load average when the process started.

Probes (``--list``): the grid filter over thesis Table 3.3's pairs with the thesis-ch3
noise (one ``update``; ``run_filter`` over 10 steps); the thesis-ch5 particle bank, 10⁴
particles per type (one update of the six-type bank and of a bank of each type alone);
the closed loop of the thesis-3.6 study (its grid filter and ten true worlds, 10 steps,
k = 10, vmapped over one run per world) per strategy and with the four strategies in one
``lax.switch``; one update of learned noise (the noise marginal over 9 σ_obs grid
filters) and of the fixed-noise grid filter, both under one outer ``jit``;
``python -m mechppl identify`` on a 24-push log; the online ``Identifier`` (particle bank
and grid: build, first ``propose_action``, first ``update``, then per push); the compiles
of two small studies (``mechppl study thesis-3.6 --trials 1 --steps 2 --k 1`` and
``thesis-5.4 --trials 1 --steps 2 --k 1 --particles 100``) with the functions compiled
more than once.

``--baseline-tree PATH`` runs every probe also with ``PYTHONPATH=PATH`` (another
checkout, e.g. a worktree of today's main) in the same run, interleaved probe by probe,
and prints both columns and the ratio this/baseline. ``--append-results`` appends the
tables (date, machine, load average, jax version) to ``benchmarks/RESULTS.md``;
``--json FILE`` writes every figure of every process.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "RESULTS.md"
MARK = "BENCH_COMPILE_RESULT "

#: probe name -> one line of what it measures
PROBES = {
    "grid-update": "GridFilter(Table 3.3, thesis-ch3): one update",
    "grid-run10": "run_filter of the grid filter, 10 steps (one lax.scan)",
    "bank-all": "ParticleBank, six types x 1e4 (thesis-ch5, bootstrap): one update",
    "bank-free": "ParticleBank, free alone x 1e4: one update",
    "bank-fixed": "ParticleBank, fixed alone x 1e4: one update",
    "bank-revolute": "ParticleBank, revolute alone x 1e4: one update",
    "bank-prismatic": "ParticleBank, prismatic alone x 1e4: one update",
    "bank-latch-1": "ParticleBank, latch-1 alone x 1e4: one update",
    "bank-latch-2": "ParticleBank, latch-2 alone x 1e4: one update",
    "loop-random": "closed loop, thesis-3.6 grid, random: vmap over 10 runs x 10 steps",
    "loop-entropy": "closed loop, thesis-3.6 grid, entropy (k=10)",
    "loop-racing": "closed loop, thesis-3.6 grid, racing",
    "loop-infogain": "closed loop, thesis-3.6 grid, infogain (k=10)",
    "loop-switch": "closed loop, the four strategies in one lax.switch (as a study)",
    "noise-fixed": "grid filter, fixed thesis-ch3 noise: one update under jit",
    "noise-learned": "learned noise (9 sigma_obs grid filters): one update under jit",
    "identify-cli": "python -m mechppl identify on a 24-push latch-2 log (--no-plot)",
    "identifier-particle": "Identifier() (bank, six types x 2000): 24 pushes",
    "identifier-grid": "Identifier(filter='grid'): 24 pushes",
    "study-3.6": "mechppl study thesis-3.6 --trials 1 --steps 2 --k 1",
    "study-5.4": "mechppl study thesis-5.4 --trials 1 --steps 2 --k 1 --particles 100",
}

BANK_TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")
STRATEGIES = ("random", "entropy", "racing", "infogain")


# =========================================================================== child side
class _CompileLog:
    """Counts JAX's compile log records (``jax_log_compiles``) by function name."""

    _PATTERNS = {
        "trace": re.compile(r"Finished tracing (?:\+ transforming )?(\S+) .*?in ([\d.e-]+) sec"),
        "lower": re.compile(r"Finished jaxpr to MLIR module conversion (\S+) in ([\d.e-]+) sec"),
        "xla": re.compile(r"Finished XLA compilation of (\S+) in ([\d.e-]+) sec"),
        "hit": re.compile(r"Persistent compilation cache hit for '([^']+)'"),
    }

    def __init__(self):
        self.events: list[tuple[str, str, float]] = []

    def feed(self, line: str) -> None:
        for kind, pat in self._PATTERNS.items():
            m = pat.search(line)
            if m:
                secs = float(m.group(2)) if kind != "hit" else 0.0
                self.events.append((kind, m.group(1), secs))
                return

    def mark(self) -> int:
        return len(self.events)

    def summary(self, since: int = 0) -> dict:
        ev = self.events[since:]
        xla = [e for e in ev if e[0] == "xla"]
        names: dict[str, int] = {}
        secs: dict[str, float] = {}
        for _, name, t in xla:
            names[name] = names.get(name, 0) + 1
            secs[name] = secs.get(name, 0.0) + t
        return {
            "compiles": len(xla),
            "hits": sum(1 for e in ev if e[0] == "hit"),
            "xla_s": sum(e[2] for e in xla),
            "repeated": {k: v for k, v in sorted(names.items(), key=lambda kv: -kv[1]) if v > 1},
            "top": {k: round(v, 2) for k, v in sorted(secs.items(), key=lambda kv: -kv[1])[:3]},
        }


def _install_log() -> _CompileLog:
    import logging

    import jax

    log = _CompileLog()

    class Handler(logging.Handler):
        def emit(self, record):
            try:
                log.feed(record.getMessage())
            except Exception:  # noqa: BLE001 - a log line we cannot parse is no error
                pass

    h = Handler(level=logging.DEBUG)
    lg = logging.getLogger("jax")
    lg.addHandler(h)
    lg.propagate = False  # keep the child's stderr free of one line per compile
    jax.config.update("jax_log_compiles", True)
    return log


def _block(x):
    import jax

    return jax.block_until_ready(x)


def _stages(fn, args, dyn, reps: int = 5) -> dict:
    """Trace/lower/compile/first/steady seconds of ``fn`` (a ``jax.jit``) on ``args``;
    ``dyn`` the arguments the compiled executable takes (the static ones left out). The
    steady time is the median of at least ``reps`` calls, more (up to 50) until 0.5 s."""
    t0 = time.perf_counter()
    traced = fn.trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    _block(compiled(*dyn))
    t4 = time.perf_counter()
    ts: list[float] = []
    while len(ts) < reps or (sum(ts) < 0.5 and len(ts) < 50):
        s = time.perf_counter()
        _block(compiled(*dyn))
        ts.append(time.perf_counter() - s)
    return {
        "trace_s": t1 - t0,
        "lower_s": t2 - t1,
        "compile_s": t3 - t2,
        "first_s": t4 - t3,
        "steady_ms": 1e3 * statistics.median(ts),
    }


def _grid_filter():
    from mechppl.inference import GridFilter
    from mechppl.models import TABLE_3_3, get_noise

    return GridFilter(TABLE_3_3, noise=get_noise("thesis-ch3").filter)


def _point(x, y):
    import jax.numpy as jnp

    return jnp.array([x, y], jnp.float32)


def _probe_grid_update(_):
    import jax

    from mechppl.inference.grid import _JITTED

    filt = _grid_filter()
    key = jax.random.PRNGKey(0)
    state = filt.init(key)
    tg, ob = _point(0.12, 0.0), _point(0.11, 0.01)
    args = (key, state, tg, ob)
    return lambda: _stages(_JITTED["update"], (filt, *args), args)


def _probe_grid_run10(_):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mechppl.inference.run import _run

    filt = _grid_filter()
    key = jax.random.PRNGKey(0)
    ang = np.linspace(0.0, 2 * np.pi, 10, endpoint=False)
    tg = jnp.asarray(np.stack([0.12 * np.cos(ang), 0.12 * np.sin(ang)], 1), jnp.float32)
    ob = tg * 0.9
    args = (key, tg, ob)
    return lambda: _stages(_run, (filt, *args), args)


def _probe_bank(types):
    def probe(_):
        import jax

        from mechppl.inference import ParticleBank
        from mechppl.inference.bank_core import _update
        from mechppl.models import get_noise, get_type

        bank = ParticleBank(
            types=tuple(get_type(t) for t in types),
            n_particles=10_000,
            noise=get_noise("thesis-ch5").filter,
        )
        key = jax.random.PRNGKey(0)
        state = _block(bank.init(key))
        args = (key, state, _point(0.12, 0.0), _point(0.11, 0.01))
        return lambda: _stages(_update, (bank, *args), args, reps=3)

    return probe


def _study_36():
    from mechppl.studies.build import build_study
    from mechppl.studies.config import bundled_configs, load_config

    cfg, _ = load_config(bundled_configs()["thesis-3.6"])
    return cfg, build_study(cfg)


def _probe_loop(strategy):
    def probe(_):
        import jax
        import jax.numpy as jnp

        from mechppl.simulation.loop import make_closed_loop

        cfg, built = _study_36()
        m = len(built.worlds)
        loop = make_closed_loop(
            built.filt,
            built.worlds,
            strategy=strategy,
            action_set=cfg.actions.set,
            steps=10,
            k=cfg.actions.k,
            over=cfg.actions.over,
        )
        keys = jax.random.split(jax.random.PRNGKey(0), m)
        idx = jnp.arange(m)
        if isinstance(strategy, str):
            fn, args = jax.jit(jax.vmap(loop)), (keys, idx)
        else:
            fn = jax.jit(jax.vmap(loop, in_axes=(0, 0, None)))
            args = (keys, idx, jnp.int32(0))
        return lambda: _stages(fn, args, args, reps=3)

    return probe


def _probe_noise(learned):
    def probe(_):
        import jax

        from mechppl.inference.spec import FilterSpec, LearnedNoise, build_filter
        from mechppl.models import TABLE_3_3, get_noise

        if learned:
            spec = FilterSpec("grid", TABLE_3_3, learned=LearnedNoise())
        else:
            spec = FilterSpec("grid", TABLE_3_3, noise=get_noise("thesis-ch3").filter)
        filt = build_filter(spec)
        key = jax.random.PRNGKey(0)
        state = filt.init(key)
        args = (key, state, _point(0.12, 0.0), _point(0.11, 0.01))
        fn = jax.jit(lambda k, s, t, o: filt.update(k, s, t, o))
        return lambda: _stages(fn, args, args)

    return probe


def _probe_identifier(kind):
    def probe(_):
        def go():
            import jax
            import numpy as np

            import mechppl as mp
            from mechppl.models import World, get_instance, get_noise

            noise = "thesis-ch5" if kind == "particle" else "thesis-ch3"
            world = World(get_instance("table-3.3/latch-2-1"), noise=get_noise(noise).world)
            t0 = time.perf_counter()
            ident = mp.Identifier(filter=kind, strategy="racing", seed=0)
            t1 = time.perf_counter()
            x, key = world.start(), jax.random.PRNGKey(2)
            push = []
            first = {}
            for i in range(24):
                s = time.perf_counter()
                target = ident.propose_action()
                s2 = time.perf_counter()
                key, k = jax.random.split(key)
                x, obs = world.step(k, x, target)
                obs = np.asarray(obs)
                s3 = time.perf_counter()
                ident.update(target, obs)
                np.asarray(ident.filter.posterior(ident.state))
                s4 = time.perf_counter()
                if i == 0:
                    first = {"propose_first_s": s2 - s, "update_first_s": s4 - s3}
                else:
                    push.append((s2 - s) + (s4 - s3))
            return {
                "build_s": t1 - t0,
                **first,
                "push_ms": 1e3 * statistics.median(push),
                "push_max_ms": 1e3 * max(push),
            }

        return go

    return probe


CHILD = {
    "grid-update": _probe_grid_update,
    "grid-run10": _probe_grid_run10,
    **{f"bank-{t}": _probe_bank((t,)) for t in BANK_TYPES},
    "bank-all": _probe_bank(BANK_TYPES),
    **{f"loop-{s}": _probe_loop(s) for s in STRATEGIES},
    "loop-switch": _probe_loop(STRATEGIES),
    "noise-fixed": _probe_noise(False),
    "noise-learned": _probe_noise(True),
    "identifier-particle": _probe_identifier("particle"),
    "identifier-grid": _probe_identifier("grid"),
}


def child_main(name: str, cache: str) -> int:
    t_start = time.perf_counter()
    import jax

    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    log = _install_log()
    import mechppl  # noqa: F401 - import time is not setup time

    t_import = time.perf_counter()
    timed = CHILD[name](None)
    t_setup = time.perf_counter()
    mark = log.mark()
    res = timed()
    res.update(log.summary(mark))
    res["setup_s"] = t_setup - t_import
    res["import_s"] = t_import - t_start
    total = log.summary(0)
    res["setup_compiles"] = total["compiles"] - res["compiles"]
    res["setup_xla_s"] = total["xla_s"] - res["xla_s"]
    print(MARK + json.dumps(res), flush=True)
    return 0


# =========================================================================== parent side
def _env(tree: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["MPLBACKEND"] = "Agg"
    env["XDG_CACHE_HOME"] = str(cache / "xdg")
    env["JAX_COMPILATION_CACHE_DIR"] = str(cache / "jax")
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    env["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "-1"
    env["JAX_LOG_COMPILES"] = "1"
    return env


def _cache_entries(cache: Path) -> int:
    return sum(1 for p in (cache / "jax").rglob("*") if p.is_file()) if cache.exists() else 0


def _run(cmd, env, cwd, timeout) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    return r, time.perf_counter() - t0


def _fail(what, r) -> dict:
    tail = (r.stderr or "")[-1500:]
    print(f"  !! {what} failed (exit {r.returncode}):\n{tail}", file=sys.stderr)
    return {"error": f"exit {r.returncode}"}


def _log_summary(text: str) -> dict:
    log = _CompileLog()
    for line in text.splitlines():
        log.feed(line)
    return log.summary()


def _make_log(tree: Path, work: Path, env: dict) -> Path:
    path = work / "latch24.csv"
    if not path.exists():
        cmd = [sys.executable, "-m", "mechppl", "simulate", "table-3.3/latch-2-1"]
        cmd += ["--targets", "eval24", "--noise", "thesis-ch5", "--seed", "0", "--log", str(path)]
        # no cache: the probe's cold cache must not hold the programs simulate compiled
        # (they would count as hits of the cold identify, as if compiled twice in it)
        sim_env = {k: v for k, v in env.items() if k != "JAX_COMPILATION_CACHE_DIR"}
        sim_env.update(JAX_LOG_COMPILES="0", MECHPPL_NO_CACHE="1")
        r, _ = _run(cmd, sim_env, work, 600)
        if r.returncode != 0:
            raise RuntimeError(f"mechppl simulate failed: {r.stderr[-1500:]}")
    return path


def run_probe(name: str, tree: Path, cache: Path, work: Path, timeout: int) -> dict:
    """One process of probe ``name`` with the library at ``tree`` and the cache at ``cache``."""
    env = _env(tree, cache)
    load = os.getloadavg()[0]
    if name in CHILD:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", name]
        r, wall = _run(cmd + ["--cache", str(cache / "jax")], env, work, timeout)
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith(MARK)]
        if r.returncode != 0 or not lines:
            return _fail(name, r)
        res = json.loads(lines[-1][len(MARK) :])
    else:
        out = Path(tempfile.mkdtemp(prefix="out-", dir=work))
        if name == "identify-cli":
            log = _make_log(tree, work, env)
            cmd = [sys.executable, "-m", "mechppl", "identify", str(log), "--no-plot", "--quiet"]
        else:
            study = {"study-3.6": "thesis-3.6", "study-5.4": "thesis-5.4"}[name]
            cmd = [sys.executable, "-m", "mechppl", "study", study, "--trials", "1"]
            cmd += ["--steps", "2", "--k", "1", "--out", str(out / "s"), "--quiet"]
            if name == "study-5.4":
                cmd += ["--particles", "100"]
        r, wall = _run(cmd, env, work, timeout)
        shutil.rmtree(out, ignore_errors=True)
        if r.returncode != 0:
            return _fail(name, r)
        res = _log_summary(r.stderr)
    res["wall_s"] = wall
    res["load"] = load
    res["cache_entries"] = _cache_entries(cache)
    return res


#: (column, key, format) of the table; a probe shows the columns it has
COLUMNS = [
    ("setup s", "setup_s", "{:.2f}"),
    ("trace s", "trace_s", "{:.2f}"),
    ("lower s", "lower_s", "{:.2f}"),
    ("compile s", "compile_s", "{:.2f}"),
    ("first run s", "first_s", "{:.3f}"),
    ("steady ms", "steady_ms", "{:.2f}"),
    ("build s", "build_s", "{:.2f}"),
    ("1st propose s", "propose_first_s", "{:.2f}"),
    ("1st update s", "update_first_s", "{:.2f}"),
    ("per push ms", "push_ms", "{:.1f}"),
    ("compiles (hits)", "compiles", "{}"),
    ("XLA s", "xla_s", "{:.2f}"),
    ("process s", "wall_s", "{:.1f}"),
    ("load", "load", "{:.1f}"),
]


def _cell(res: dict | None, key: str, fmt: str) -> str:
    if res is None or "error" in res:
        return (res or {}).get("error", "—") if key == "wall_s" else "—"
    v = res.get(key)
    if v is None:
        return ""
    s = fmt.format(v)
    if key == "compiles":
        s += f" ({res.get('hits', 0)})"
    return s


def _ratio(a, b, key) -> str:
    if key == "load" or not a or not b or "error" in a or "error" in b:
        return ""
    va, vb = a.get(key), b.get(key)
    if va is None or vb is None or vb == 0:
        return ""
    return f" ({va / vb:.2f}×)"


def _table(results: dict, baseline: bool) -> str:
    keys = [
        c for c in COLUMNS if any(c[1] in (r or {}) for rr in results.values() for r in rr.values())
    ]
    head = "| probe | cache | " + " | ".join(c[0] for c in keys) + " |"
    rows = [head, "|" + "---|" * (len(keys) + 2)]
    for name, rr in results.items():
        for mode in ("cold", "warm"):
            if ("this", mode) not in rr:
                continue
            this, base = rr.get(("this", mode)), rr.get(("base", mode))
            cells = []
            for _, key, fmt in keys:
                c = _cell(this, key, fmt)
                if baseline:
                    c = f"{_cell(base, key, fmt)} → {c}{_ratio(this, base, key)}" if c else ""
                cells.append(c)
            rows.append(f"| {name} | {mode} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def table(results: dict, baseline: bool) -> str:
    """Markdown tables, one per kind of probe (by stage, the ``Identifier``, a command):
    one row per (probe, cold/warm); with a baseline, each cell is
    ``baseline → this (this/baseline×)``."""
    groups: dict[str, dict] = {"stages": {}, "identifier": {}, "command": {}}
    for name, rr in results.items():
        kind = "identifier" if name.startswith("identifier") else "stages"
        groups["command" if name not in CHILD else kind][name] = rr
    return "\n\n".join(_table(g, baseline) for g in groups.values() if g)


def repeated(results: dict) -> list[str]:
    """Lines naming the functions a cold process compiled more than once, and the three
    it spent the most XLA seconds on."""
    out = []
    for name, rr in results.items():
        for (tree, mode), res in rr.items():
            if mode == "cold" and res and res.get("repeated"):
                rep = ", ".join(f"{k} ×{v}" for k, v in list(res["repeated"].items())[:6])
                top = ", ".join(f"{k} {v:.1f} s" for k, v in res.get("top", {}).items())
                out.append(
                    f"- {name} ({tree}): compiled more than once: {rep}; the costliest: {top}"
                )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", help="comma-separated probe names (default: all; --list)")
    ap.add_argument("--list", action="store_true", help="list the probes and exit")
    ap.add_argument("--baseline-tree", type=Path, help="a checkout to measure beside this one")
    ap.add_argument("--append-results", action="store_true", help="append to RESULTS.md")
    ap.add_argument("--no-warm", action="store_true", help="cold processes only")
    ap.add_argument("--json", type=Path, help="also write every probe's figures to this file")
    ap.add_argument("--timeout", type=int, default=900, help="seconds per process")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--cache", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child_main(args.child, args.cache)
    if args.list:
        for k, v in PROBES.items():
            print(f"{k:<20} {v}")
        return 0
    names = list(PROBES) if not args.only else [s.strip() for s in args.only.split(",") if s]
    unknown = [n for n in names if n not in PROBES]
    if unknown:
        ap.error(f"unknown probe(s) {', '.join(unknown)}; --list shows them")
    if args.baseline_tree is not None and not (args.baseline_tree / "mechppl").is_dir():
        ap.error(f"--baseline-tree {str(args.baseline_tree)!r} holds no mechppl/ package")
    trees = [("this", ROOT)]
    if args.baseline_tree is not None:
        trees.insert(0, ("base", args.baseline_tree.resolve()))
    modes = ("cold",) if args.no_warm else ("cold", "warm")
    import jax

    started = datetime.datetime.now(datetime.UTC)
    load0 = os.getloadavg()
    print(
        f"{platform.machine()}, {os.cpu_count()} CPU cores, jax {jax.__version__}, "
        f"python {sys.version.split()[0]}; load average {load0[0]:.2f} {load0[1]:.2f} "
        f"{load0[2]:.2f}; trees: " + ", ".join(f"{t}={p}" for t, p in trees),
        flush=True,
    )
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench-compile-") as tmp:
        work = Path(tmp)
        for name in names:
            results[name] = {}
            for tree, path in trees:
                cache = work / f"cache-{tree}-{name}"
                for mode in modes:
                    res = run_probe(name, path, cache, work, args.timeout)
                    results[name][(tree, mode)] = res
                    brief = ", ".join(
                        f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                        for k, v in res.items()
                        if k not in ("repeated", "top")
                    )
                    print(f"  {name} [{tree} {mode}] {brief}", flush=True)
    load1 = os.getloadavg()
    ended = datetime.datetime.now(datetime.UTC)
    if args.json is not None:
        raw = {n: {f"{t} {m}": r for (t, m), r in rr.items()} for n, rr in results.items()}
        args.json.write_text(json.dumps(raw, indent=1) + "\n")
    text = table(results, args.baseline_tree is not None)
    rep = repeated(results)
    print()
    print(text)
    if rep:
        print("\n" + "\n".join(rep))
    print(f"\nload average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if args.append_results:
        cmd = "python benchmarks/bench_compile.py" + (" " + " ".join(argv) if argv else "")
        if argv is None:
            cmd = "python benchmarks/bench_compile.py " + " ".join(sys.argv[1:])
        with RESULTS.open("a") as f:
            f.write(
                f"\n### bench_compile run, {started:%Y-%m-%d %H:%M}–{ended:%H:%M} UTC\n\n"
                f"`{cmd.strip()}` — {platform.machine()}, {os.cpu_count()} CPU cores, "
                f"jax {jax.__version__}; load average (1/5/15 min) {load0[0]:.2f} "
                f"{load0[1]:.2f} {load0[2]:.2f} at the start, {load1[0]:.2f} {load1[1]:.2f} "
                f"{load1[2]:.2f} at the end.\n\n{text}\n"
                + ("\n" + "\n".join(rep) + "\n" if rep else "")
            )
        print(f"appended to {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
