"""The thesis's chapter-3 studies with the grid filter (§3.5 and §3.6.3; SPEC §9).

* ``thesis-3.5``: Table 3.2 (six pairs, one per type), absolute actions, random vs
  entropy, ``trials`` × 6 true pairs × 10 actions.
* ``thesis-3.6``: Table 3.3 (ten pairs), relative actions, random / entropy / racing,
  ``trials`` × 10 true pairs × 10 actions (300 runs by default).

Per strategy the runs are one jitted ``vmap`` of the closed loop (:mod:`.loop`), compiled
ahead of time so compile and run times are reported apart. Outputs in ``out``:
``results.nc`` (xarray/netCDF: per run and step the action, target, observation, true
handle, posterior over pairs, log evidence, P(true pair), MAP pair and its probability,
step time), ``summary.json``, ``table.md`` (our numbers beside the thesis's) and one
figure per strategy of the mean posterior of every pair over steps per true pair (the
thesis's Figs. 3-4 to 3-10).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.actions import ABSOLUTE, RELATIVE, ActionSet
from mechppl.inference.grid import DEFAULT_MARGIN, DEFAULT_RESOLUTION, GridFilter
from mechppl.models.instances import TABLE_3_2, TABLE_3_3
from mechppl.studies.loop import WORLD_NOISE_CH3, make_closed_loop

#: Thesis §3.6.3, Tables 3.4–3.6 (per 100 runs per strategy).
THESIS_3_6 = {
    "random": {"p_true_after_5": 0.70, "p_true_after_10": 0.89, "seconds_per_step": 0.27,
               "errors": 4},
    "entropy": {"p_true_after_5": 0.84, "p_true_after_10": 0.97, "seconds_per_step": 5.64,
                "errors": 3},
    "racing": {"p_true_after_5": 0.87, "p_true_after_10": 0.99, "seconds_per_step": 0.27,
               "errors": 0},
}
#: Thesis §3.5.2: 119 of 120 trials correct (the one error: random, Latch 1 as fixed);
#: entropy needs between 1/2 and 2/3 of random's actions for the same confidence.
THESIS_3_5 = {"correct": 119, "trials": 120, "entropy_action_ratio": (0.5, 2 / 3)}


@dataclass(frozen=True)
class StudySpec:
    name: str
    pairs: tuple
    action_set: ActionSet
    strategies: tuple[str, ...]
    thesis: dict


STUDIES: dict[str, StudySpec] = {
    "thesis-3.5": StudySpec("thesis-3.5", TABLE_3_2, ABSOLUTE, ("random", "entropy"), THESIS_3_5),
    "thesis-3.6": StudySpec("thesis-3.6", TABLE_3_3, RELATIVE, ("random", "entropy", "racing"),
                            THESIS_3_6),
}


def get_study(name: str) -> StudySpec:
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    return STUDIES[name]


def run_study(name: str, *, seed: int = 0, trials: int = 10, steps: int = 10, k: int = 10,
              out: str | Path | None = None, progress: bool = True,
              resolution: float = DEFAULT_RESOLUTION, margin: float = DEFAULT_MARGIN,
              figures: bool = True, verbose: bool = True) -> dict:
    """Run a chapter-3 study and write its outputs.

    Args:
        name: ``"thesis-3.5"`` or ``"thesis-3.6"``.
        seed: PRNG seed (same seed, same results).
        trials: runs per true pair per strategy (thesis: 10).
        steps: actions per run (thesis: 10; at least 10 for the after-10 numbers).
        k: sampled observations per action for entropy selection.
        out: output folder (``None``: write nothing).
        progress: show a tqdm progress bar.
        resolution, margin: grid settings [m].

    Returns:
        The summary dict (also written to ``out/summary.json``).
    """
    spec = get_study(name)
    trials, steps, k = int(trials), int(steps), int(k)
    if trials < 1:
        raise ValueError(f"trials must be a positive integer; got {trials}")
    if steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps}")
    t_start = time.perf_counter()
    filt = GridFilter(spec.pairs, resolution=resolution, margin=margin)
    P = len(spec.pairs)
    runs = P * trials
    world_index = jnp.repeat(jnp.arange(P), trials)
    base = jax.random.PRNGKey(int(seed))
    records, timing = {}, {}
    from tqdm.auto import tqdm

    bar = tqdm(total=runs * len(spec.strategies), unit="run", desc=name, disable=not progress)
    for si, strategy in enumerate(spec.strategies):
        bar.set_postfix_str(f"{strategy}: compiling")
        loop = make_closed_loop(filt, spec.pairs, strategy=strategy, action_set=spec.action_set,
                                steps=steps, k=k, world_noise=WORLD_NOISE_CH3)
        keys = jax.random.split(jax.random.fold_in(base, si), runs)
        t0 = time.perf_counter()
        compiled = jax.jit(jax.vmap(loop)).lower(keys, world_index).compile()
        t1 = time.perf_counter()
        bar.set_postfix_str(f"{strategy}: running")
        rec = jax.block_until_ready(compiled(keys, world_index))
        t2 = time.perf_counter()
        bar.update(runs)
        records[strategy] = jax.tree_util.tree_map(np.asarray, rec)
        timing[strategy] = {"compile_seconds": t1 - t0, "run_seconds": t2 - t1,
                            "seconds_per_step": (t2 - t1) / (runs * steps)}
    bar.set_postfix_str("done")
    bar.close()
    total = time.perf_counter() - t_start
    summary = summarise(spec, filt, records, timing, trials=trials, steps=steps, k=k,
                        seed=seed, total_seconds=total)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        ds = to_dataset(spec, filt, records, timing, trials=trials)
        ds.to_netcdf(out / "results.nc", engine="h5netcdf")
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        (out / "table.md").write_text(format_table(summary) + "\n")
        if figures:
            plot_posteriors(ds, out)
        summary["files"] = sorted(p.name for p in out.iterdir())
    if verbose:
        print(format_table(summary))
    return summary


def _p_true(rec, P, trials):
    true = np.repeat(np.arange(P), trials)
    post = rec.posterior                                   # (R, T+1, H)
    return post[np.arange(post.shape[0]), :, true], true


def summarise(spec, filt, records, timing, *, trials, steps, k, seed, total_seconds) -> dict:
    """Per-strategy numbers (JSON-ready)."""
    P = len(spec.pairs)
    out = {"study": spec.name, "seed": int(seed), "trials": trials, "steps": steps, "k": k,
           "pairs": list(filt.hypothesis_names), "cells": int(filt.n_cells),
           "cells_per_pair": [int(v) for v in filt.sizes],
           "resolution_m": filt.resolution, "margin_m": filt.margin,
           "action_set": spec.action_set.mode, "total_seconds": total_seconds,
           "device": str(jax.devices()[0]), "strategies": {}}
    curves = {}
    for strategy, rec in records.items():
        pt, true = _p_true(rec, P, trials)
        final = rec.posterior[:, -1]
        wrong = final.argmax(-1) != true
        curves[strategy] = pt.mean(0)
        s5 = min(5, steps)
        s = {
            "runs": int(pt.shape[0]),
            "p_true_after_5": float(pt[:, s5].mean()),
            "p_true_after_10": float(pt[:, min(10, steps)].mean()),
            "p_top_after_5": float(rec.posterior[:, s5].max(-1).mean()),
            "p_top_after_10": float(rec.posterior[:, min(10, steps)].max(-1).mean()),
            "errors": int(wrong.sum()),
            "errors_per_100": float(100.0 * wrong.mean()),
            "misclassified": [
                {"true": filt.hypothesis_names[int(t)],
                 "chosen": filt.hypothesis_names[int(c)]}
                for t, c in zip(true[wrong], final.argmax(-1)[wrong], strict=True)
            ],
            "p_true_by_step": [float(v) for v in pt.mean(0)],
            "p_true_after_10_by_pair": {
                filt.hypothesis_names[i]: float(pt[true == i, min(10, steps)].mean())
                for i in range(P)
            },
            **timing[strategy],
        }
        out["strategies"][strategy] = s
    if "random" in curves:
        ref = curves["random"][-1]
        for strategy, c in curves.items():
            hit = np.nonzero(c >= ref)[0]
            n = int(hit[0]) if hit.size else None
            out["strategies"][strategy]["steps_to_random_final_confidence"] = n
            out["strategies"][strategy]["action_ratio_vs_random"] = (
                None if n is None else n / (len(c) - 1))
    out["thesis"] = {k2: (list(v) if isinstance(v, tuple) else v)
                     for k2, v in spec.thesis.items()}
    return out


def format_table(summary: dict) -> str:
    """Markdown table of our numbers beside the thesis's."""
    name = summary["study"]
    lines = [f"{name}: {summary['trials']} trials x {len(summary['pairs'])} true pairs x "
             f"{summary['steps']} actions, {summary['cells']} cells, seed {summary['seed']}, "
             f"{summary['total_seconds']:.1f} s end to end", ""]
    if name == "thesis-3.6":
        th = summary["thesis"]
        lines += ["| strategy | P(true) after 5 (thesis) | after 10 (thesis) | "
                  "s/step (thesis) | errors/100 (thesis) |",
                  "|---|---|---|---|---|"]
        for s, v in summary["strategies"].items():
            t = th[s]
            lines.append(
                f"| {s} | {v['p_true_after_5']:.2f} ({t['p_true_after_5']:.2f}) | "
                f"{v['p_true_after_10']:.2f} ({t['p_true_after_10']:.2f}) | "
                f"{v['seconds_per_step']:.2g} ({t['seconds_per_step']}) | "
                f"{v['errors_per_100']:.0f} ({t['errors']}) |")
    else:
        th = summary["thesis"]
        lines += ["| strategy | P(true) after 5 | after 10 | correct | s/step | "
                  "actions to random's final confidence |", "|---|---|---|---|---|---|"]
        for s, v in summary["strategies"].items():
            lines.append(
                f"| {s} | {v['p_true_after_5']:.2f} | {v['p_true_after_10']:.2f} | "
                f"{v['runs'] - v['errors']}/{v['runs']} | {v['seconds_per_step']:.2g} | "
                f"{v.get('steps_to_random_final_confidence')} |")
        lo, hi = th["entropy_action_ratio"]
        lines += ["", f"thesis: {th['correct']}/{th['trials']} correct over both strategies; "
                  f"entropy needs {lo:.2g}-{hi:.2g} of random's actions"]
    return "\n".join(lines)


def to_dataset(spec, filt, records, timing, *, trials):
    """All runs as an ``xarray.Dataset`` with dims (strategy, true_pair, trial, step, ...)."""
    import xarray as xr

    strategies = list(records)
    P, H = len(spec.pairs), filt.n_hypotheses
    names = list(filt.hypothesis_names)

    def stack(field, shape_tail):
        arr = np.stack([np.asarray(getattr(records[s], field)) for s in strategies])
        return arr.reshape((len(strategies), P, trials) + shape_tail)

    T = records[strategies[0]].action.shape[1]
    A = records[strategies[0]].valid.shape[2]
    post = stack("posterior", (T + 1, H))
    le = stack("log_evidence", (T + 1, H))
    idx = np.arange(P)[None, :, None, None]
    p_true = np.take_along_axis(post, np.broadcast_to(idx, post.shape[:4])[..., None],
                                axis=-1)[..., 0]
    step_time = np.array([timing[s]["seconds_per_step"] for s in strategies])
    ds = xr.Dataset(
        {
            "action": (("strategy", "true_pair", "trial", "step"), stack("action", (T,))),
            "target": (("strategy", "true_pair", "trial", "step", "xy"), stack("targets", (T, 2))),
            "valid": (("strategy", "true_pair", "trial", "step", "action_index"),
                      stack("valid", (T, A))),
            "observation": (("strategy", "true_pair", "trial", "step", "xy"),
                            stack("observations", (T, 2))),
            "true_handle": (("strategy", "true_pair", "trial", "step", "xy"),
                            stack("true_handles", (T, 2))),
            "posterior": (("strategy", "true_pair", "trial", "time", "hypothesis"), post),
            "log_evidence": (("strategy", "true_pair", "trial", "time", "hypothesis"), le),
            "p_true": (("strategy", "true_pair", "trial", "time"), p_true),
            "map_pair": (("strategy", "true_pair", "trial", "time"), post.argmax(-1)),
            "p_map": (("strategy", "true_pair", "trial", "time"), post.max(-1)),
            "step_time": (("strategy", "true_pair", "trial", "step"),
                          np.broadcast_to(step_time[:, None, None, None],
                                          (len(strategies), P, trials, T)).copy()),
        },
        coords={"strategy": strategies, "true_pair": names, "trial": np.arange(trials),
                "step": np.arange(1, T + 1), "time": np.arange(T + 1), "hypothesis": names,
                "xy": ["x", "y"], "action_index": np.arange(A)},
        attrs={"study": spec.name, "action_set": spec.action_set.mode,
               "cells": int(filt.n_cells), "resolution_m": filt.resolution,
               "margin_m": filt.margin,
               "step_time_note": "amortised: batched run time / (runs * steps) [s]",
               "time_note": "time 0 is the prior; time t is after t actions"},
    )
    return ds


def plot_posteriors(ds, out: Path):
    """One figure per strategy: mean posterior of every pair over steps, per true pair."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    names = list(ds.hypothesis.values)
    P = ds.sizes["true_pair"]
    ncol = 5 if P > 6 else 3
    nrow = int(np.ceil(P / ncol))
    cmap = plt.get_cmap("tab10")
    mean = ds.posterior.mean("trial").values                          # (S, P, T+1, H)
    for si, s in enumerate(ds.strategy.values):
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), sharey=True,
                                 squeeze=False)
        for p in range(P):
            ax = axes.flat[p]
            for h, n in enumerate(names):
                ax.plot(ds.time.values, mean[si, p, :, h], marker="o", ms=2.5, color=cmap(h % 10),
                        lw=2.0 if h == p else 1.0, label=n.split("/")[-1])
            ax.set_title(f"{names[p].split('/')[-1]} - {s}", fontsize=9)
            ax.set_ylim(-0.02, 1.02)
            ax.set_xlabel("step")
        for ax in axes.flat[P:]:
            ax.axis("off")
        axes.flat[0].set_ylabel("P(pair)")
        axes.flat[0].legend(fontsize=6, loc="upper left")
        fig.suptitle(f"{ds.attrs['study']}: mean posterior over pairs ({s})")
        fig.tight_layout()
        fig.savefig(out / f"posterior_{s}.png", dpi=110)
        plt.close(fig)
