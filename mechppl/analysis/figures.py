"""Figures of chapter 4: the panels of Figs. 4-3 to 4-6 and posterior maps (matplotlib).

:func:`model_panels` draws, for two static models and one observation under the disc
model, (a, b) the prior over each configuration space with the pulled-back region that
gives o non-zero likelihood, and (c, d) the prior's push-forward onto the observation
plane with the observation and its disc. :func:`posterior_map` evaluates P(M | o) of one
model over a grid of observations (closed forms, vectorised); :func:`posterior_map_figure`
draws it and :func:`posterior_maps_figure` draws several side by side.
:func:`hinge_figure` draws the bimodal door-hinge posterior of §4.1.

Figures made here use matplotlib's constrained layout, so colourbars, their labels, titles
and legends get room of their own instead of running into the next panel.
"""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from mechppl.analysis.static import (
    Disc,
    StaticModel,
    check_observation,
    log_marginal_likelihood_batch,
    observation_model,
)


def posterior_map(models, observation, xs, ys, model: str) -> np.ndarray:
    """P(``model`` | o) for o on the grid ``xs`` × ``ys`` -> (len(ys), len(xs)); NaN where
    o has zero likelihood under every model (disc)."""
    names = [m.name for m in models]
    if model not in names:
        raise ValueError(f"unknown model {model!r} (known: {', '.join(names)})")
    gx, gy = np.meshgrid(np.asarray(xs, float), np.asarray(ys, float))
    obs = np.stack([gx.ravel(), gy.ravel()], 1)
    lev = np.stack(
        [
            log_marginal_likelihood_batch(m, observation, obs) + np.log(m.prior_probability)
            for m in models
        ]
    )
    with np.errstate(invalid="ignore"):
        post = np.exp(lev[names.index(model)] - logsumexp(lev, axis=0))
    return post.reshape(gx.shape)


def _map_title(models, observation) -> str:
    return f"{' vs '.join(m.name for m in models)}\n{observation.name} observation"


def posterior_map_figure(
    models, observation, model: str, *, extent=1.5, n=151, ax=None, title=None
):
    """Image of :func:`posterior_map` over [−extent, extent]² with the 0.5 contour.

    The title names the models compared and the observation model (two maps of the same
    model under different comparisons get different titles). With ``ax`` given, give its
    figure ``layout="constrained"`` (as :func:`posterior_maps_figure` does) so the
    colourbar label keeps clear of the next panel.
    """
    import matplotlib.pyplot as plt

    xs = np.linspace(-extent, extent, n)
    p = posterior_map(models, observation, xs, xs, model)
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4.2), layout="constrained")
    im = ax.imshow(
        p,
        origin="lower",
        extent=(-extent, extent, -extent, extent),
        vmin=0,
        vmax=1,
        cmap="coolwarm",
    )
    if np.nanmin(p) < 0.5 < np.nanmax(p):
        ax.contour(xs, xs, p, levels=[0.5], colors="k", linewidths=1)
    ax.figure.colorbar(im, ax=ax, label=f"P({model} | o)")
    ax.set(xlabel="o_x [m]", ylabel="o_y [m]")
    ax.set_title(title or _map_title(models, observation), fontsize=10)
    return ax.figure


def posterior_maps_figure(cases, model: str = "free", *, extent=1.5, n=151, width=4.6):
    """:func:`posterior_map_figure` panels side by side, one per ``(models, observation)``
    in ``cases``, each with its colourbar, in a constrained-layout pyplot figure."""
    import matplotlib.pyplot as plt

    cases = list(cases)
    if not cases:
        raise ValueError("no (models, observation) cases to draw")
    fig, axes = plt.subplots(
        1, len(cases), figsize=(width * len(cases), 4.0), layout="constrained", squeeze=False
    )
    for ax, (models, observation) in zip(axes[0], cases, strict=True):
        posterior_map_figure(models, observation, model, extent=extent, n=n, ax=ax)
    return fig


def _config_panel(ax, m: StaticModel, obs, rho):
    lo, hi = np.asarray(m.lower), np.asarray(m.upper)
    dens = 1.0 / m.volume
    if m.dim == 2:
        ax.add_patch(_rect(lo, hi, dens))
        a = np.asarray(m.matrix)
        ai = np.linalg.inv(a)
        t = np.linspace(0, 2 * np.pi, 200)
        circ = (obs - np.asarray(m.offset))[:, None] + rho * np.stack([np.cos(t), np.sin(t)])
        pull = ai @ circ  # the disc pulled back to configuration space (an ellipse)
        ax.plot(pull[0], pull[1], "k", lw=1.5)
        ax.set(
            xlim=(lo[0] - 0.2, hi[0] + 0.2),
            ylim=(lo[1] - 0.2, hi[1] + 0.2),
            aspect="equal",
            xlabel="θ₁ [m]",
            ylabel="θ₂ [m]",
        )
    else:
        from mechppl.analysis.static import chord_length

        ax.fill_between([lo[0], hi[0]], 0, dens, color=_cmap(dens), alpha=0.9)
        v = np.asarray(m.matrix)[:, 0]
        y = obs - np.asarray(m.offset)
        t0 = y @ v / (v @ v)
        d2 = y @ y - (v @ v) * t0**2
        h = np.sqrt(max(rho**2 - d2, 0) / (v @ v))
        length = chord_length(obs, rho, v, m.offset, lo[0], hi[0])[0]
        if length > 0:
            ax.plot([max(lo[0], t0 - h), min(hi[0], t0 + h)], [0, 0], "k", lw=5)
        ax.set(
            xlim=(lo[0] - 0.2, hi[0] + 0.2),
            ylim=(-0.1, max(1.0, dens * 1.3)),
            xlabel="θ [m]",
            ylabel="p(θ | M)",
        )
    ax.set_title(f"{m.name} — C-space")


def _cmap(v, vmax=1.0):
    import matplotlib.pyplot as plt

    return plt.get_cmap("coolwarm")(min(v / vmax, 1.0))


def _rect(lo, hi, dens, vmax=1.0):
    import matplotlib.patches as mp

    return mp.Rectangle(lo, *(hi - lo), color=_cmap(dens, vmax), alpha=0.9)


def _obs_panel(ax, m: StaticModel, obs, rho):
    lo, hi = np.asarray(m.lower), np.asarray(m.upper)
    a = np.asarray(m.matrix)
    if m.dim == 2:
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        img = corners @ a.T + np.asarray(m.offset)
        dens = 1.0 / (m.volume * abs(np.linalg.det(a)))  # push-forward density
        import matplotlib.patches as mp

        ax.add_patch(mp.Polygon(img, color=_cmap(dens, 1.0), alpha=0.9))
    else:
        ends = np.array([lo, hi]) @ a.T + np.asarray(m.offset)
        ax.plot(ends[:, 0], ends[:, 1], color=_cmap(1.0), lw=4)
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(obs[0] + rho * np.cos(t), obs[1] + rho * np.sin(t), "k", lw=1.5)
    ax.plot(*obs, "o", color="m", ms=6)
    ax.set(
        xlim=(-1.2, 1.2),
        ylim=(-1.2, 1.2),
        aspect="equal",
        xlabel="x [m]",
        ylabel="y [m]",
        title=f"{m.name} — O-space",
    )


def model_panels(models, obs, rho: float = 0.5, *, suptitle=None):
    """The 2 × 2 panels of Figs. 4-3 to 4-6 for two affine models and observation ``obs``."""
    import matplotlib.pyplot as plt

    o = check_observation(obs)
    rho = observation_model("disc", rho=rho).radius
    if len(models) != 2 or not all(m.affine for m in models):
        raise ValueError("model_panels draws exactly two affine static models")
    fig, axes = plt.subplots(2, 2, figsize=(9, 8.5), layout="constrained")
    for j, m in enumerate(models):
        _config_panel(axes[0, j], m, o, rho)
        _obs_panel(axes[1, j], m, o, rho)
    if suptitle:
        fig.suptitle(suptitle)
    return fig


def occam_figure(obs, rho: float = 0.5):
    """Fig. 4-3 (o near y = 0) / Fig. 4-4 (o far from it): free vs prismatic."""
    from mechppl.analysis.occam import occam_models

    return model_panels(occam_models(), obs, rho, suptitle=f"Occam's razor, o = {tuple(obs)}")


def projection_figure(obs, rho: float = 0.5):
    """Fig. 4-5 (o near the origin) / Fig. 4-6 (o far): free vs scaled free."""
    from mechppl.analysis.projection import projection_models

    return model_panels(projection_models(), obs, rho, suptitle=f"Projection, o = {tuple(obs)}")


def hinge_figure(result):
    """The door hinge of thesis §4.1 (:func:`mechppl.analysis.hinge_example`): the
    posterior density over α₀ with each mode's mass labelled inside the axes (left), and
    the hinge positions coloured by it with the two modes' door arcs, the action and the
    observation (right; legend outside the axes)."""
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4), layout="constrained")
    ax1.plot(result.alpha0, result.density, color="C0")
    top = float(np.max(result.density))
    ax1.set_ylim(0, 1.18 * top)
    lo, hi = float(result.alpha0.min()), float(result.alpha0.max())
    ax1.set_xlim(lo, hi)
    for i, (a0, _, m) in enumerate(result.modes):
        ax1.axvline(a0, color="C3", ls="--", lw=1, label="modes" if i == 0 else None)
        left = a0 < 0.5 * (lo + hi)  # label on the side with room, so it stays inside
        ax1.annotate(
            f"mass {m:.2f}",
            (a0, 1.08 * top),
            xytext=(4 if left else -4, 0),
            textcoords="offset points",
            ha="left" if left else "right",
            va="center",
            fontsize=9,
            annotation_clip=True,
        )
    ax1.set(xlabel="hinge angle α₀ [rad]", ylabel="posterior density [1/rad]")
    ax1.set_title("hinge posterior after one forward move", fontsize=10)
    sc = ax2.scatter(
        result.pivots[:, 0], result.pivots[:, 1], c=result.density, s=6, cmap="viridis"
    )
    fig.colorbar(sc, ax=ax2, label="posterior density [1/rad]")
    for i, (a0, piv, _) in enumerate(result.modes):
        s = np.linspace(-0.6, 0.6, 100) / result.radius
        ang = a0 + s
        ax2.plot(
            piv[0] + result.radius * np.cos(ang),
            piv[1] + result.radius * np.sin(ang),
            color="C3",
            lw=1,
            label="door arc of a mode" if i == 0 else None,
        )
        ax2.plot(*piv, "x", color="C3", ms=9, label="hinge of a mode" if i == 0 else None)
    ax2.annotate("", xy=result.target, xytext=(0, 0), arrowprops={"arrowstyle": "->"})
    ax2.plot(0, 0, "o", mfc="none", mec="g", ms=8, ls="none", label="start")
    ax2.plot(*result.obs, "o", mfc="none", mec="m", ms=8, ls="none", label="observation")
    ax2.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")
    ax2.set_title("hinge positions", fontsize=10)
    ax2.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.14), ncol=2, borderaxespad=0.0)
    return fig


__all__ = [
    "Disc",
    "hinge_figure",
    "model_panels",
    "occam_figure",
    "posterior_map",
    "posterior_map_figure",
    "posterior_maps_figure",
    "projection_figure",
]
