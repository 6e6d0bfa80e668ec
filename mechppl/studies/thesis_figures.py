"""Figures of the chapter-3 studies (:mod:`mechppl.studies.thesis`): ``strategies.png``
and ``reliability.png`` (``posterior_<strategy>.png`` is the generic
:func:`mechppl.studies.figures.posterior_figure`)."""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import MaxNLocator

from mechppl.analysis.calibration import Reliability, reliability_figure
from mechppl.plotting import new_figure, outside_legend
from mechppl.studies.figures import _short


def _mean_se(x):
    """Mean and standard error over the leading axis."""
    n = x.shape[0]
    se = x.std(0, ddof=1) / np.sqrt(n) if n > 1 else np.zeros(x.shape[1:])
    return x.mean(0), se


def strategies_figure(ds):
    """The strategies side by side: P(true pair) (solid) and P(MAP pair) (dashed), mean ±
    standard error over all runs, per step in one axes (top), and per strategy the mean
    posterior mass on the true pair per true pair and step (bottom, one shared colour
    scale). A pyplot-free Figure."""
    strategies = [str(s) for s in ds.strategy.values]
    S, P = len(strategies), ds.sizes["true_mechanism"]
    steps = ds.step.values
    fig = new_figure((max(9.0, 3.3 * S + 2.5), 4.0 + 0.3 * P))
    # two subfigures, each laid out on its own: the top legend and the bottom colourbar
    # do not share a margin
    top, bottom = fig.subfigures(2, 1, height_ratios=(1.0, max(1.0, 0.12 * P)))
    ax = top.subplots()
    axd = dict(zip(strategies, bottom.subplots(1, S, squeeze=False)[0], strict=True))
    quantities = (("p_true", "-", "o", "P(true pair)"), ("p_map", "--", "s", "P(MAP pair)"))
    for i, s in enumerate(strategies):
        sel = ds.sel(strategy=s)
        for var, ls, marker, _ in quantities:
            x = sel[var].values.reshape(-1, len(steps))  # (runs, T+1)
            m, se = _mean_se(x)
            ax.plot(steps, m, ls=ls, marker=marker, ms=3, color=f"C{i}")
            ax.fill_between(steps, m - se, m + se, color=f"C{i}", alpha=0.15, lw=0)
    # legend: colour = strategy, line style = quantity
    for i, s in enumerate(strategies):
        ax.plot([], [], color=f"C{i}", lw=4, label=s)
    for _, ls, marker, what in quantities:
        ax.plot([], [], color="k", ls=ls, marker=marker, ms=3, label=what)
    ax.set(xlabel="actions taken (0 = prior)", ylabel="posterior probability", ylim=(-0.02, 1.02))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    runs = ds.sizes["true_mechanism"] * ds.sizes["trial"]
    ax.set_title(f"{ds.attrs['study']}: mean ± s.e. over {runs} runs per strategy", fontsize=10)
    outside_legend(ax, fontsize=8)
    mean_pt = ds.p_true.mean("trial")
    pairs = [_short(n) for n in ds.true_mechanism.values]
    im = None
    for i, s in enumerate(strategies):
        a = axd[s]
        im = a.imshow(
            mean_pt.sel(strategy=s).values,
            vmin=0,
            vmax=1,
            cmap="viridis",
            aspect="auto",
            interpolation="nearest",
            extent=(steps[0] - 0.5, steps[-1] + 0.5, P - 0.5, -0.5),
        )
        a.set_yticks(np.arange(P), pairs if i == 0 else [""] * P, fontsize=7)
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
        a.set_xlabel("actions taken")
        a.set_title(f"{s}: P(true pair) per true pair", fontsize=9)
    axd[strategies[0]].set_ylabel("true pair")
    bottom.colorbar(im, ax=[axd[s] for s in strategies], label="mean P(true pair)", shrink=0.9)
    return fig


def reliability_study_figure(summary: dict):
    """``reliability.png``: the pooled reliability diagram of every strategy."""
    tables = {}
    for s, v in summary["strategies"].items():
        r = v["calibration"]["reliability"]
        nan = float("nan")
        tables[s] = Reliability(
            np.asarray(r["edges"]),
            np.array([nan if x is None else x for x in r["forecast"]]),
            np.array([nan if x is None else x for x in r["frequency"]]),
            np.asarray(r["count"]),
            v["ece"],
        )
    nz = summary.get("noise", {}).get("name", "thesis-ch3")
    return reliability_figure(
        tables,
        title=f"{summary['study']} (noise {nz}): P(pair) as a forecast of the true pair, "
        f"steps 1..{summary['steps']}",
    )
