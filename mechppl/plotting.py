"""Figures: a mechanism in the workspace, like the thesis's Figs. 3-1 and 5-4.

matplotlib is imported lazily and the non-interactive ``Agg`` backend is used when no
display is available, so these functions work in scripts, CI and Jupyter alike.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mechppl.domain import ABSOLUTE_TARGETS, WORKSPACE_HALF_WIDTH
from mechppl.models.base import Mechanism


def _plt():
    import matplotlib

    if not os.environ.get("DISPLAY") and "inline" not in matplotlib.get_backend().lower():
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def new_axes(figsize=(5.0, 5.0)):
    """A fresh (fig, ax) pair."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=figsize)
    return fig, ax


def draw_workspace(ax, *, targets=ABSOLUTE_TARGETS, margin: float = 0.07):
    """The dashed workspace square and (optionally) the absolute targets."""
    w = WORKSPACE_HALF_WIDTH
    ax.plot([-w, w, w, -w, -w], [-w, -w, w, w, -w], "k--", lw=1, label="workspace")
    if targets is not None:
        t = np.asarray(targets)
        ax.plot(t[:, 0], t[:, 1], "o", mfc="k", mec="r", ms=5, ls="none", label="targets")
    ax.set_xlim(-w - margin, w + margin)
    ax.set_ylim(-w - margin, w + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_mechanism(
    ax,
    mechanism: Mechanism,
    *,
    trajectory=None,
    observations=None,
    targets=None,
    color: str = "tab:blue",
    label: str | None = None,
    workspace: bool = True,
):
    """Draw a mechanism's reachable locus, its catch (latches) and an optional path.

    Args:
        ax: matplotlib axes.
        mechanism: the mechanism to draw.
        trajectory: (T+1, 2) handle positions [m] to draw as a line with markers.
        observations: (T, 2) observed positions [m], drawn as crosses.
        targets: (T, 2) commanded targets [m], drawn as small squares.
        color: colour of the locus and trajectory.
        label: legend label (default: the mechanism's name).
        workspace: also draw the workspace square.
    """
    kind, theta = mechanism.kind, np.asarray(mechanism.theta)
    label = label or mechanism.name
    if workspace:
        draw_workspace(ax, targets=None)
    locus = np.asarray(kind.locus(theta))
    if kind.name == "free":
        ax.fill(locus[:, 0], locus[:, 1], color=color, alpha=0.08, label=f"{label}: locus")
    elif kind.name == "fixed":
        ax.plot([0], [0], "s", color=color, ms=9, label=f"{label}: fixed")
    elif kind.name == "latch-1":
        n = len(locus) // 2
        ax.plot(*locus[:n].T, color=color, lw=0.8, alpha=0.6)
        ax.plot(*locus[n:].T, color=color, lw=0.8, alpha=0.6, label=f"{label}: locus")
    else:
        ax.plot(locus[:, 0], locus[:, 1], color=color, lw=1.2, alpha=0.7, label=f"{label}: locus")
    if hasattr(kind, "catch_polyline"):
        c = kind.catch_polyline(theta)
        ax.plot(c[:, 0], c[:, 1], color="k", lw=2.5, solid_capstyle="round", label="catch")
    ax.plot([0], [0], "o", mfc="k", mec="g", ms=8, mew=2, ls="none")
    if targets is not None:
        t = np.asarray(targets)
        ax.plot(t[:, 0], t[:, 1], "s", mfc="none", mec="r", ms=6, ls="none", label="targets")
    if trajectory is not None:
        tr = np.asarray(trajectory)
        ax.plot(tr[:, 0], tr[:, 1], "-o", color=color, ms=3, lw=1.5, label=f"{label}: handle")
    if observations is not None:
        o = np.asarray(observations)
        ax.plot(o[:, 0], o[:, 1], "x", color="m", ms=6, ls="none", label="observations")
    params = ", ".join(f"{k}={v:.3g}" for k, v in mechanism.params.items())
    ax.set_title(f"{mechanism.name}\n{params}" if params else mechanism.name, fontsize=9)
    return ax


def outside_legend(ax, fontsize: int = 7):
    """A legend to the right of the axes, so it never hides the workspace."""
    return ax.legend(fontsize=fontsize, loc="center left", bbox_to_anchor=(1.02, 0.5))


def save_figure(fig, path) -> Path:
    """Save ``fig`` to ``path`` (creating folders), close it, and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    _plt().close(fig)
    return path
