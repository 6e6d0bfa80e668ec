"""The generic figures of a study (:mod:`mechppl.studies.runner`), each a pyplot-free
``Figure`` of the one dataset (:mod:`mechppl.studies.dataset`): ``strategies.png``,
``evidence.png`` and ``posterior_<strategy>.png``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from mechppl.plotting import new_figure, outside_legend, save_figure
from mechppl.studies.dataset import log_bayes_factors

#: figures of posterior per true mechanism only up to this many true mechanisms
POSTERIOR_FIGURE_MAX = 24


def _mean_se(x, axis=0):
    x = np.asarray(x, float)
    n = np.sum(np.isfinite(x), axis=axis)
    m = np.nanmean(x, axis=axis)
    sd = np.nanstd(x, axis=axis, ddof=1) if x.shape[axis] > 1 else np.zeros_like(m)
    return m, np.where(n > 1, sd / np.sqrt(np.maximum(n, 1)), 0.0)


def strategies_figure(ds):
    """P(true type) (solid) and, where defined, P(true) (dashed), mean ± standard error
    over runs per step, one colour per strategy. A pyplot-free Figure."""
    fig = new_figure((8.5, 4.2))
    ax = fig.subplots()
    steps = ds.step.values
    for i, s in enumerate(ds.strategy.values):
        sel = ds.sel(strategy=s)
        for var, ls in (("p_true_type", "-"), ("p_true", "--")):
            x = sel[var].values.reshape(-1, len(steps))
            if not np.isfinite(x).any():
                continue
            m, se = _mean_se(x)
            ax.plot(steps, m, ls=ls, marker="o", ms=3, color=f"C{i}")
            ax.fill_between(steps, m - se, m + se, color=f"C{i}", alpha=0.15, lw=0)
        ax.plot([], [], color=f"C{i}", lw=4, label=str(s))
    ax.plot([], [], color="k", ls="-", label="P(true type)")
    if np.isfinite(ds.p_true.values).any():
        ax.plot([], [], color="k", ls="--", label="P(true hypothesis)")
    runs = ds.sizes["true_mechanism"] * ds.sizes["trial"]
    ax.set(xlabel="actions taken (0 = prior)", ylabel="posterior probability", ylim=(-0.02, 1.02))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"{ds.attrs['study']}: mean ± s.e. over {runs} runs per strategy", fontsize=10)
    outside_legend(ax, fontsize=8)
    return fig


def evidence_figure(ds):
    """The log Bayes factor of the true type against each rival over steps, mean ± s.e.
    over runs (true mechanisms and trials), one panel per strategy, one line per rival.
    A pyplot-free Figure."""
    lbf = log_bayes_factors(ds)
    S = ds.sizes["strategy"]
    fig = new_figure((3.6 * S + 2.0, 3.8))
    axes = fig.subplots(1, S, squeeze=False, sharey=True)[0]
    steps = ds.step.values
    for ax, s in zip(axes, ds.strategy.values, strict=True):
        x = lbf.sel(strategy=s).values  # (M, N, T+1, K)
        for k, rival in enumerate(lbf.rival.values):
            v = x[..., k].reshape(-1, len(steps))
            if not np.isfinite(v).any():
                continue
            m, se = _mean_se(v)
            ax.errorbar(
                steps, m, yerr=se, marker="o", ms=3, capsize=2, color=f"C{k}", label=str(rival)
            )
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_title(str(s), fontsize=9)
        ax.set_xlabel("actions taken")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].set_ylabel("log K(true type : rival) [nats]")
    leg = outside_legend(axes[-1], fontsize=8)
    if leg is not None:
        leg.set_title("rival type", prop={"size": 8})
    fig.suptitle(
        f"{ds.attrs['study']}: evidence for the true type, mean ± s.e. over runs", fontsize=10
    )
    return fig


def _short(name: str) -> str:
    return str(name).split("/")[-1]


def posterior_figure(ds, strategy: str):
    """Mean posterior of every pair over steps, one panel per true pair (thesis Figs. 3-4
    to 3-10), for one strategy; one legend outside the panels. A pyplot-free Figure."""
    names = list(ds.hypothesis.values)
    P = ds.sizes["true_mechanism"]
    ncol = 5 if P > 6 else 3
    nrow = int(np.ceil(P / ncol))
    si = list(ds.strategy.values).index(strategy)
    mean = ds.posterior.mean("trial").values[si]  # (P, T+1, H)
    fig = new_figure((3.0 * ncol + 1.6, 2.5 * nrow + 0.6))
    axes = fig.subplots(nrow, ncol, sharey=True, squeeze=False)
    steps = ds.step.values
    for p in range(P):
        ax = axes.flat[p]
        for h, n in enumerate(names):
            ax.plot(
                steps,
                mean[p, :, h],
                marker="o",
                ms=2.5,
                color=f"C{h % 10}",
                lw=2.0 if h == p else 1.0,
                ls="-" if h < 10 else "--",
                label=_short(n),
            )
        ax.set_title(f"true: {_short(ds.true_mechanism.values[p])}", fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if p // ncol == nrow - 1 or p + ncol >= P:
            ax.set_xlabel("actions taken")
        if p % ncol == 0:
            ax.set_ylabel("mean P(pair)")
    for ax in axes.flat[P:]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside right upper", fontsize=7, title="pair", title_fontsize=8
    )
    fig.suptitle(
        f"{ds.attrs['study']}: mean posterior over pairs, {strategy} actions "
        f"({ds.sizes['trial']} trial(s) per true pair)",
        fontsize=10,
    )
    return fig


def write_figures(out, ds) -> list[str]:
    """The generic figures in ``out``; returns the names written."""
    out = Path(out)
    written = [save_figure(strategies_figure(ds), out / "strategies.png", dpi=110).name]
    if len(ds["type"]) > 1:
        written.append(save_figure(evidence_figure(ds), out / "evidence.png", dpi=110).name)
    if ds.sizes["true_mechanism"] <= POSTERIOR_FIGURE_MAX:
        written += write_posterior_figures(out, ds)
    return written


def write_posterior_figures(out, ds) -> list[str]:
    """``posterior_<strategy>.png`` per strategy in ``out`` (:func:`posterior_figure`)."""
    return [
        save_figure(posterior_figure(ds, str(s)), Path(out) / f"posterior_{s}.png", dpi=110).name
        for s in ds.strategy.values
    ]
