"""The actuation metric of thesis §5.4.1 (Fig. 5-3), the confusion matrix, and a figure like
the thesis's Figs. 5-4 / 5-5.

Actuation error: reset the estimate's configuration so its handle is at the origin
(x₀ = ``kind.start(θ)``, type and parameters unchanged), run the same 24 absolute targets
(:data:`mechppl.domain.EVAL24`) noise-free on the estimate and on the true mechanism, and
average the Euclidean distances between their handle positions after each action [m].
It takes :class:`~mechppl.models.Mechanism` objects, so it scores an estimate from either
filter (the particle bank's MAP particle or posterior mean, the grid filter's MAP pair).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import EVAL24, check_targets
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism, MechanismType


class Actuation(NamedTuple):
    """Noise-free handle paths of an estimate and the truth along a target sequence.

    Attributes:
        targets: (T, 2) targets [m].
        estimate: (T, 2) handle of the estimate after each action [m].
        truth: (T, 2) handle of the true mechanism after each action [m].
        distances: (T,) distances between them [m].
        error: mean distance [m] (the score of thesis §5.4.1).
    """

    targets: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray
    distances: np.ndarray
    error: float


@functools.partial(jax.jit, static_argnums=(0, 1))
def _noise_free_path(kind: MechanismType, controller: Controller, theta, targets):
    def body(x, tg):
        x = kind.step(theta, x, tg, controller)
        return x, kind.handle(theta, x)

    _, hs = jax.lax.scan(body, kind.start(theta), targets)
    return hs


def noise_free_handles(
    mechanism: Mechanism, targets=EVAL24, controller: Controller = DEFAULT_CONTROLLER
) -> np.ndarray:
    """Handle positions (T, D) [m] after each target (T, D), from the anchored start, no
    noise; D is the type's ``dim`` (2 in the plane, 3 for the 3-D types)."""
    tg = check_targets(targets, workspace=False, dim=getattr(mechanism.kind, "dim", 2))
    return np.asarray(
        _noise_free_path(
            mechanism.kind,
            controller,
            mechanism.theta_array,
            jnp.asarray(tg, mechanism.theta_array.dtype),
        )
    )


def actuation(
    estimate: Mechanism,
    truth: Mechanism,
    targets=EVAL24,
    controller: Controller = DEFAULT_CONTROLLER,
) -> Actuation:
    """Both handle paths and their distances along ``targets`` (default EVAL24)."""
    for name, m in (("estimate", estimate), ("truth", truth)):
        if not isinstance(m, Mechanism):
            raise ValueError(f"{name} must be a mechppl Mechanism; got {type(m).__name__}")
    tg = check_targets(targets, workspace=False)
    he = noise_free_handles(estimate, tg, controller)
    ht = noise_free_handles(truth, tg, controller)
    d = np.linalg.norm(he - ht, axis=1)
    return Actuation(tg, he, ht, d, float(d.mean()))


def actuation_error(
    estimate: Mechanism,
    truth: Mechanism,
    targets=EVAL24,
    controller: Controller = DEFAULT_CONTROLLER,
) -> float:
    """Mean handle distance [m] between estimate and truth along ``targets`` (thesis §5.4.1)."""
    return actuation(estimate, truth, targets, controller).error


def confusion_matrix(
    true_types: Sequence[str], estimated_types: Sequence[str], labels: Sequence[str] | None = None
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Counts (K, K): row = true type, column = estimated type.

    Args:
        true_types, estimated_types: equal-length sequences of type names.
        labels: row/column order (default: order of first appearance, truth first).

    Returns:
        (matrix of int counts, labels).
    """
    t, e = list(true_types), list(estimated_types)
    if len(t) != len(e):
        raise ValueError(f"got {len(t)} true types but {len(e)} estimates; they must match")
    if labels is None:
        labels = tuple(dict.fromkeys(t + e))
    labels = tuple(labels)
    idx = {k: i for i, k in enumerate(labels)}
    unknown = sorted({k for k in t + e if k not in idx})
    if unknown:
        raise ValueError(f"type(s) {unknown} are not among labels {list(labels)}")
    m = np.zeros((len(labels), len(labels)), dtype=int)
    for a, b in zip(t, e, strict=True):
        m[idx[a], idx[b]] += 1
    return m, labels


class ActuationSummary(NamedTuple):
    """Per-true-type actuation error [m] as in thesis §5.4.2's table.

    Attributes:
        labels: (K,) true types.
        n_runs, n_correct: (K,) runs and correctly classified runs.
        mean_correct, sd_correct: (K,) over correctly classified runs (NaN if none).
        mean_all, sd_all: (K,) over all runs.
    """

    labels: tuple[str, ...]
    n_runs: np.ndarray
    n_correct: np.ndarray
    mean_correct: np.ndarray
    sd_correct: np.ndarray
    mean_all: np.ndarray
    sd_all: np.ndarray

    def table(self, unit: str = "cm") -> str:
        f = {"cm": 100.0, "m": 1.0, "mm": 1000.0}[unit]
        rows = [
            f"{'true type':<12} {'runs':>5} {'correct':>8} "
            f"{'error correct [' + unit + ']':>22} {'error all [' + unit + ']':>18}"
        ]
        for i, k in enumerate(self.labels):
            rows.append(
                f"{k:<12} {self.n_runs[i]:>5d} {self.n_correct[i]:>8d} "
                f"{f * self.mean_correct[i]:>13.2f} ({f * self.sd_correct[i]:.2f}) "
                f"{f * self.mean_all[i]:>11.2f} ({f * self.sd_all[i]:.2f})"
            )
        return "\n".join(rows)


def summarize_actuation(
    true_types: Sequence[str], estimated_types: Sequence[str], errors: Sequence[float]
) -> ActuationSummary:
    """Mean (SD) actuation error per true type, correct runs only and all runs."""
    t, e, err = list(true_types), list(estimated_types), np.asarray(errors, dtype=float)
    if not (len(t) == len(e) == err.shape[0]):
        raise ValueError("true_types, estimated_types and errors must have equal lengths")
    labels = tuple(dict.fromkeys(t))
    out = {k: [] for k in ("n", "c", "mc", "sc", "ma", "sa")}
    for k in labels:
        sel = np.array([a == k for a in t])
        ok = sel & np.array([a == b for a, b in zip(t, e, strict=True)])
        out["n"].append(int(sel.sum()))
        out["c"].append(int(ok.sum()))
        out["mc"].append(err[ok].mean() if ok.any() else np.nan)
        out["sc"].append(err[ok].std() if ok.any() else np.nan)
        out["ma"].append(err[sel].mean())
        out["sa"].append(err[sel].std())
    return ActuationSummary(
        labels, *(np.asarray(out[k]) for k in ("n", "c", "mc", "sc", "ma", "sa"))
    )


def plot_actuation(
    estimate: Mechanism,
    truth: Mechanism,
    *,
    ax=None,
    targets=EVAL24,
    controller: Controller = DEFAULT_CONTROLLER,
    path=None,
):
    """A figure like the thesis's Figs. 5-4 / 5-5: both mechanisms' loci, their handle
    positions after each target (coloured by action index), and dashed links between them;
    the legend outside the axes, each label once.

    Args:
        ax: axes to draw into (default: a new pyplot figure).
        path: also save the figure there (atomically, :func:`mechppl.plotting.save_figure`).

    Returns:
        the matplotlib Figure.
    """
    import matplotlib.pyplot as plt

    from mechppl.plotting import check_figure_path, draw_mechanism, outside_legend, save_figure

    if path is not None:
        check_figure_path(path)
    act = actuation(estimate, truth, targets, controller)
    if ax is None:
        fig, ax = plt.subplots(figsize=(7.5, 5.5), layout="constrained")
    else:
        fig = ax.figure
    draw_mechanism(ax, truth, color="tab:green", label="true")
    draw_mechanism(ax, estimate, color="tab:red", workspace=False, label="estimate")
    colors = plt.get_cmap("cool")(np.linspace(0, 1, len(act.targets)))
    for i in range(len(act.targets)):
        ax.plot(
            [act.truth[i, 0], act.estimate[i, 0]],
            [act.truth[i, 1], act.estimate[i, 1]],
            "--",
            color="tab:blue",
            lw=0.8,
            label="after the same target" if i == 0 else None,
        )
    ax.scatter(
        act.truth[:, 0],
        act.truth[:, 1],
        c=colors,
        marker="o",
        s=28,
        edgecolors="tab:green",
        label=f"true: {truth.name}",
    )
    ax.scatter(
        act.estimate[:, 0],
        act.estimate[:, 1],
        c=colors,
        marker="s",
        s=28,
        edgecolors="tab:red",
        label=f"estimate: {estimate.name}",
    )
    ax.set_xlim(-0.2, 0.2)
    ax.set_ylim(-0.2, 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"actuation error {100 * act.error:.2f} cm", fontsize=10)
    outside_legend(ax)
    if path is not None:
        save_figure(fig, path, close=False)
    return fig


__all__ = [
    "Actuation",
    "ActuationSummary",
    "actuation",
    "actuation_error",
    "confusion_matrix",
    "noise_free_handles",
    "plot_actuation",
    "summarize_actuation",
]
