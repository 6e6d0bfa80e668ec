"""Benchmark of the exact grid filter and action selection (SPEC §5, §6; thesis Table 3.5).

All in one run, on Table 3.3's ten pairs:

* the thesis-sized space (default resolution, 448 cells vs the thesis's 456) and a grid
  with ~10x as many cells (resolution 0.008 m, 4734 cells);
* time per jitted filter step (predict + update) and per action-selection step for
  random, entropy (k = 10 samples, 8 relative actions) and racing;
* the baseline measured in the same run: a dense O(n^2) NumPy implementation of the
  thesis's BELIEFUPDATE (every cell to every cell, nominal next handles given);
* the thesis's Table 3.5 (seconds per step: random 0.27, entropy 5.64, racing 0.27).

Run: ``python benchmarks/bench_grid.py [--repeat N] [--append-results]``
"""

import argparse
import datetime
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.actions import RELATIVE, candidate_targets, make_selector
from mechppl.inference.grid import DEFAULT_RESOLUTION, GridFilter
from mechppl.models import TABLE_3_3

#: resolution giving ~10x the default's cells on Table 3.3 (4734 vs 448)
FINE_RESOLUTION = 0.008

THESIS_TABLE_3_5 = {"random": 0.27, "entropy": 5.64, "racing": 0.27}


def timeit(fn, *args, repeat=20):
    jax.block_until_ready(fn(*args))  # compile / warm
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def dense_numpy_update(b, nominal, handles, obs, s_trans, s_obs):
    """The thesis's BELIEFUPDATE, dense: b' = b @ N(h_j; ĥ_i, s_trans) then × N(o; h_j)."""
    d2 = np.sum((nominal[:, None, :] - handles[None, :, :]) ** 2, axis=-1)  # (n, n)
    bp = b @ np.exp(-0.5 * d2 / s_trans**2)
    bp *= np.exp(-0.5 * np.sum((handles - obs) ** 2, -1) / s_obs**2)
    return bp / bp.sum()


def bench_space(resolution, repeat):
    filt = GridFilter(TABLE_3_3, resolution=resolution)
    key = jax.random.PRNGKey(0)
    s = filt.init(key)
    for t, o in [((0.12, 0.0), (0.10, 0.01)), ((0.0, 0.12), (0.09, 0.1))]:
        s = filt.update(key, s, jnp.array(t), jnp.array(o))
    tg, ob = jnp.array([0.0, -0.02]), jnp.array([0.02, 0.0])
    row = {"cells": filt.n_cells, "cost": filt.transition_cost, "resolution": resolution}
    row["filter_step"] = timeit(filt.update, key, s, tg, ob, repeat=repeat)
    targets, valid = candidate_targets(RELATIVE, jnp.array([0.09, 0.1]))
    for strat in ("random", "entropy", "racing"):
        sel = make_selector(filt, strat, k=10)
        row[strat] = timeit(sel, key, s, targets, valid, repeat=max(3, repeat // 4))
    # dense NumPy baseline (nominal next handles precomputed, as SIMTRANS is shared)
    n = filt.n_cells
    handles = np.concatenate([filt.cells(i)[1] for i in range(filt.n_hypotheses)])
    nominal = np.concatenate(
        [np.asarray(h).reshape(-1, 2)[: filt.sizes[i]] for i, h in _nominal_per_pair(filt, tg)]
    )
    b = np.full(n, 1.0 / n)
    reps = max(2, repeat // 4) if n > 2000 else repeat
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        dense_numpy_update(b, nominal, handles, np.asarray(ob), *filt.noise)
        ts.append(time.perf_counter() - t0)
    row["dense_numpy_step"] = float(np.median(ts))
    return row


def _nominal_per_pair(filt, target):
    out = []
    for g in filt.groups:
        nh = np.asarray(jax.jit(lambda t, g=g: filt._nominal_handles(g, t))(target))
        for r, i in enumerate(g.pairs):
            out.append((i, nh[r, : filt.sizes[i]]))
    return sorted(out, key=lambda p: p[0])


def build_and_first_update():
    """Seconds to build GridFilter(TABLE_3_3) and run its first update (to a result)."""
    t0 = time.perf_counter()
    f = GridFilter(TABLE_3_3)
    s = f.update(None, f.init(), jnp.array([0.12, 0.0]), jnp.array([0.1, 0.01]))
    jax.block_until_ready(s)
    return time.perf_counter() - t0


def bench_recompile():
    """A second, equal GridFilter against the first (cold, compiling) in the same run: the
    cold figure is what *every* new instance cost while filters hashed by identity."""
    jax.clear_caches()
    cold = build_and_first_update()
    warm = build_and_first_update()
    return cold, warm


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument(
        "--append-results",
        action="store_true",
        help="append the table to benchmarks/RESULTS.md under '## bench_grid'",
    )
    a = ap.parse_args()
    cold, warm = bench_recompile()
    rows = [bench_space(DEFAULT_RESOLUTION, a.repeat), bench_space(FINE_RESOLUTION, a.repeat)]
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"machine: {platform.processor() or platform.machine()}, "
        f"{len(jax.devices())} JAX device(s) {jax.devices()[0].platform}, "
        f"jax {jax.__version__}; {when}",
        "",
        "| space | cells (Σ n_b²) | filter step | dense NumPy BELIEFUPDATE | random select "
        "| entropy select (k=10, 8 actions) | racing select |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, r in zip(("thesis-sized", "10x cells"), rows, strict=True):
        lines.append(
            f"| {label} (res {r['resolution']:.4f} m) | {r['cells']} ({r['cost']}) | "
            f"{r['filter_step'] * 1e3:.3f} ms | {r['dense_numpy_step'] * 1e3:.2f} ms | "
            f"{r['random'] * 1e3:.3f} ms | {r['entropy'] * 1e3:.2f} ms | "
            f"{r['racing'] * 1e3:.3f} ms |"
        )
    lines += [
        "",
        "thesis Table 3.5 (whole step incl. selection, 456 states): random "
        f"{THESIS_TABLE_3_5['random']} s, entropy {THESIS_TABLE_3_5['entropy']} s, racing "
        f"{THESIS_TABLE_3_5['racing']} s.",
        "targets: filter step <= 1 ms and entropy selection <= 20 ms on the thesis-sized space.",
        "",
        f"build + first update of GridFilter(TABLE_3_3): first (compiles) {cold:.3f} s, a second "
        f"equal filter {warm:.3f} s (filters compare by content and share compiled functions; "
        "before, every new filter paid the first figure).",
    ]
    text = "\n".join(lines)
    print(text)
    if a.append_results:
        path = Path(__file__).with_name("RESULTS.md")
        old = path.read_text() if path.exists() else "# Benchmark results\n"
        head = "## bench_grid"
        if head in old:  # replace only our section
            pre, rest = old.split(head, 1)
            nxt = rest.find("\n## ")
            post = rest[nxt:] if nxt >= 0 else "\n"
            old = pre.rstrip() + "\n\n" + "@@BENCH@@" + post
        else:
            old = old.rstrip() + "\n\n@@BENCH@@\n"
        body = (
            f"{head}\n\n`python benchmarks/bench_grid.py --append-results` (2-core shared "
            f"CPU container).\n\n{text}\n"
        )
        path.write_text(old.replace("@@BENCH@@", body))


if __name__ == "__main__":
    main()
