"""Figures of the chapter-5 study (:mod:`mechppl.studies.chapter5`).

* ``posterior.png`` — mean posterior of the true type over steps, one panel per true type,
  one line per strategy (with ±1 se bands over runs);
* ``actuation.png`` — the actuation-error distribution per true type and strategy
  (box plots, cm; the thesis's mean as a marker for random);
* ``overlay_typical.png`` / ``overlay_worst.png`` — Figs. 5-4/5-5 style overlays of the
  estimate and the truth along EVAL24, for the best strategy's median-error revolute run
  and its worst run overall;
* ``reliability.png`` — reliability of the leading type's probability, per strategy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mechppl.models.base import Mechanism
from mechppl.plotting import new_figure, outside_legend, save_figure


def estimate_of(bank, h: int, theta) -> Mechanism:
    """Type ``h``'s estimate as a ``Mechanism``: its first ``n_params`` entries of ``theta``."""
    kind = bank.types[h]
    return Mechanism(
        kind, tuple(float(v) for v in theta[: kind.n_params]), label=f"estimate ({kind.name})"
    )


def posterior_figure(bank, truths, results, world_index):
    names = list(bank.hypothesis_names)
    n = len(truths)
    cols = 3
    rows = int(np.ceil(n / cols))
    fig = new_figure((4.0 * cols, 3.0 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols, sharey=True)).ravel()
    for w, (ax, truth) in enumerate(zip(axes, truths, strict=False)):
        h = names.index(truth.kind.name)
        sel = world_index == w
        for i, (strategy, res) in enumerate(results.items()):
            p = res["posterior"][sel, :, h]
            m = p.mean(0)
            se = p.std(0, ddof=1) / np.sqrt(max(p.shape[0], 1)) if p.shape[0] > 1 else 0 * m
            t = np.arange(p.shape[1])
            ax.plot(t, m, "-o", ms=3, color=f"C{i}", label=strategy)
            ax.fill_between(t, m - se, m + se, color=f"C{i}", alpha=0.2, lw=0)
        ax.set_title(f"true: {truth.kind.name}", fontsize=10)
        ax.set_xlabel("actions")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("p(true type | o)")
    for ax in axes[n:]:
        ax.set_visible(False)
    outside_legend(axes[min(n, cols) - 1])
    fig.suptitle("thesis-5.4: posterior of the true type (mean ± se over runs)", fontsize=11)
    return fig


def actuation_figure(bank, truths, results, world_index, thesis_all):
    n = len(truths)
    fig = new_figure((2.6 * n + 1.5, 4.0))
    axes = np.atleast_1d(fig.subplots(1, n, sharey=False))
    strategies = list(results)
    for w, (ax, truth) in enumerate(zip(axes, truths, strict=True)):
        sel = world_index == w
        data = [results[s]["actuation_error_cm"][sel] for s in strategies]
        ax.boxplot(data, showfliers=True, widths=0.6)
        ax.set_xticks(np.arange(1, len(strategies) + 1), strategies, rotation=45, fontsize=8)
        t = thesis_all.get(truth.kind.name)
        if t is not None:
            ax.axhline(t["mean"], color="tab:red", ls="--", lw=0.8, label="thesis mean (random)")
        ax.set_title(f"true: {truth.kind.name}", fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    axes[0].set_ylabel("actuation error [cm]")
    fig.suptitle("thesis-5.4: actuation error (all runs)", fontsize=11)
    return fig


def _best_strategy(summary) -> str:
    s = summary["strategies"]
    return min(
        s, key=lambda k: (s[k]["misclassified_total"], s[k]["actuation_error_cm_all"]["mean"])
    )


def overlay_runs(bank, truths, results, world_index, summary):
    """(strategy, typical run index, worst run index) for the overlays."""
    best = _best_strategy(summary)
    err = results[best]["actuation_error_cm"]
    names = [m.kind.name for m in truths]
    w_rev = names.index("revolute") if "revolute" in names else 0
    idx = np.flatnonzero(world_index == w_rev)
    typical = int(idx[np.argsort(err[idx])[len(idx) // 2]])
    worst = int(np.argmax(err))
    return best, typical, worst


def write_figures(out, bank, truths, results, world_index, summary) -> list[str]:
    """Write every figure into ``out``; returns their names."""
    from mechppl.analysis.calibration import Reliability, reliability_figure
    from mechppl.metric import plot_actuation

    out = Path(out)
    written = []
    save_figure(posterior_figure(bank, truths, results, world_index), out / "posterior.png")
    written.append("posterior.png")
    save_figure(
        actuation_figure(
            bank, truths, results, world_index, summary["thesis"]["actuation_error_cm_all"]
        ),
        out / "actuation.png",
    )
    written.append("actuation.png")
    best, typical, worst = overlay_runs(bank, truths, results, world_index, summary)
    res = results[best]
    for name, r in (("overlay_typical.png", typical), ("overlay_worst.png", worst)):
        h = int(res["estimated_type"][r])
        est = estimate_of(bank, h, res["map_theta"][r, h])
        fig = plot_actuation(est, truths[int(world_index[r])])
        fig.suptitle(
            f"{best}, run {r}: actuation error {res['actuation_error_cm'][r]:.1f} cm", fontsize=10
        )
        save_figure(fig, out / name)
        written.append(name)
    tables = {}
    for strategy, s in summary["strategies"].items():
        rel = s["reliability"]
        tables[strategy] = Reliability(
            np.asarray(rel["edges"]),
            np.asarray([np.nan if v is None else v for v in rel["forecast"]]),
            np.asarray([np.nan if v is None else v for v in rel["frequency"]]),
            np.asarray(rel["count"]),
            s["ece"],
        )
    fig = reliability_figure(tables, title="thesis-5.4: leading type's probability, every step")
    save_figure(fig, out / "reliability.png")
    written.append("reliability.png")
    return written


__all__ = ["actuation_figure", "overlay_runs", "posterior_figure", "write_figures"]
