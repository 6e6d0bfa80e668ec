"""Figures: a mechanism in the workspace, like the thesis's Figs. 3-1 and 5-4.

matplotlib is a hard dependency, imported lazily. Figures that are only written to files
(the demos', the studies') are made with :func:`new_figure`: a ``Figure`` on the Agg
canvas, outside pyplot, so they need no backend, never open a window and are not kept
alive by pyplot. :func:`new_axes` makes a pyplot figure (shown inline in Jupyter); pyplot
picks a non-interactive backend by itself where no display is available.
:func:`save_figure` writes atomically (:func:`mechppl.io.atomic_write`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mechppl.domain import ABSOLUTE_TARGETS, WORKSPACE_HALF_WIDTH
from mechppl.io import OutputPathError, atomic_write, check_output_file
from mechppl.models.base import Mechanism


def _plt():
    import matplotlib.pyplot as plt

    return plt


def new_axes(figsize=(5.0, 5.0)):
    """A fresh pyplot (fig, ax) pair."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=figsize)
    return fig, ax


def new_figure(figsize=(6.0, 4.5), *, layout: str | None = "constrained"):
    """A ``Figure`` outside pyplot, on the Agg canvas, with constrained layout by default
    (room is made for outside legends, colourbars and labels)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout=layout)
    FigureCanvasAgg(fig)
    return fig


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
        ax.plot(
            c[:, 0], c[:, 1], color=color, lw=3.0, solid_capstyle="round", label=f"{label}: catch"
        )
    ax.plot([0], [0], "o", mfc="k", mec="g", ms=8, mew=2, ls="none", label="start")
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


def unique_handles(ax):
    """The axes' legend (handles, labels), each label once (its first artist)."""
    handles, labels = ax.get_legend_handles_labels()
    seen = {}
    for h, lab in zip(handles, labels, strict=True):
        seen.setdefault(lab, h)
    return list(seen.values()), list(seen)


def outside_legend(ax, fontsize: int = 7, *, where: str = "right", ncol: int = 1):
    """A legend outside the axes (right of it, or below it), each label once, so it never
    hides the data. Returns the legend (``None`` when nothing is labelled)."""
    handles, labels = unique_handles(ax)
    if not handles:
        return None
    if where == "right":
        kw = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}
    elif where == "below":
        kw = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.14), "borderaxespad": 0.0}
    else:
        raise ValueError(f"where must be 'right' or 'below'; got {where!r}")
    return ax.legend(handles, labels, fontsize=fontsize, ncol=ncol, **kw)


def figure_format(path) -> str:
    """The image format of ``path`` from its suffix (``png`` when it has none)."""
    suffix = Path(path).suffix.lower().lstrip(".")
    return suffix or "png"


def _check_format(path) -> str:
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = figure_format(path)
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise OutputPathError(
            f"cannot save a figure as {str(path)!r}: unknown image format "
            f"{fmt!r} (use one of {', '.join(sorted(supported))})"
        )
    return fmt


def check_figure_path(path, what: str = "figure") -> Path:
    """Check, before any work, that a figure can be written to ``path``: a writable file
    path (:func:`mechppl.io.check_output_file`) with an image suffix matplotlib knows."""
    path = check_output_file(path, what)
    _check_format(path)
    return path


def save_figure(fig, path, *, dpi: int = 120, close: bool = True) -> Path:
    """Save ``fig`` to ``path`` atomically (creating folders) and return the path.

    The image goes to a temporary file beside ``path`` (format from ``path``'s suffix,
    ``png`` without one) and is renamed onto it only when complete, so a failure leaves no
    partial file and an existing file untouched. ``close``: close a pyplot figure after.
    """
    path = Path(path)
    fmt = _check_format(path)
    with atomic_write(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight")
    if close and getattr(fig.canvas, "manager", None) is not None:
        _plt().close(fig)
    return path
