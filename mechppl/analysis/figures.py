"""Figures of chapter 4: the panels of Figs. 4-3 to 4-6 and posterior maps (matplotlib).

:func:`model_panels` draws, for two static models and one observation under the disc
model, (a, b) the prior over each configuration space with the pulled-back region that
gives o non-zero likelihood, and (c, d) the prior's push-forward onto the observation
plane with the observation and its disc. :func:`posterior_map` evaluates P(M | o) of one
model over a grid of observations (closed forms, vectorised); :func:`posterior_map_figure`
draws it.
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
    lev = np.stack([log_marginal_likelihood_batch(m, observation, obs)
                    + np.log(m.prior_probability) for m in models])
    with np.errstate(invalid="ignore"):
        post = np.exp(lev[names.index(model)] - logsumexp(lev, axis=0))
    return post.reshape(gx.shape)


def posterior_map_figure(models, observation, model: str, *, extent=1.5, n=151, ax=None,
                         title=None):
    """Image of :func:`posterior_map` over [−extent, extent]² with the 0.5 contour."""
    import matplotlib.pyplot as plt

    xs = np.linspace(-extent, extent, n)
    p = posterior_map(models, observation, xs, xs, model)
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4.2))
    im = ax.imshow(p, origin="lower", extent=(-extent, extent, -extent, extent), vmin=0, vmax=1,
                   cmap="coolwarm")
    ax.contour(xs, xs, p, levels=[0.5], colors="k", linewidths=1)
    ax.figure.colorbar(im, ax=ax, label=f"P({model} | o)")
    ax.set(xlabel="o_x [m]", ylabel="o_y [m]", title=title or f"P({model} | o), "
           f"{observation.name} observation")
    return ax.figure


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
        ax.set(xlim=(lo[0] - 0.2, hi[0] + 0.2), ylim=(lo[1] - 0.2, hi[1] + 0.2), aspect="equal",
               xlabel="θ₁ [m]", ylabel="θ₂ [m]")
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
        ax.set(xlim=(lo[0] - 0.2, hi[0] + 0.2), ylim=(-0.1, max(1.0, dens * 1.3)),
               xlabel="θ [m]", ylabel="p(θ | M)")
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
    ax.set(xlim=(-1.2, 1.2), ylim=(-1.2, 1.2), aspect="equal", xlabel="x [m]", ylabel="y [m]",
           title=f"{m.name} — O-space")


def model_panels(models, obs, rho: float = 0.5, *, suptitle=None):
    """The 2 × 2 panels of Figs. 4-3 to 4-6 for two affine models and observation ``obs``."""
    import matplotlib.pyplot as plt

    o = check_observation(obs)
    rho = observation_model("disc", rho=rho).rho
    if len(models) != 2 or not all(m.affine for m in models):
        raise ValueError("model_panels draws exactly two affine static models")
    fig, axes = plt.subplots(2, 2, figsize=(9, 8.5))
    for j, m in enumerate(models):
        _config_panel(axes[0, j], m, o, rho)
        _obs_panel(axes[1, j], m, o, rho)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


def occam_figure(obs, rho: float = 0.5):
    """Fig. 4-3 (o near y = 0) / Fig. 4-4 (o far from it): free vs prismatic."""
    from mechppl.analysis.occam import occam_models

    return model_panels(occam_models(), obs, rho, suptitle=f"Occam's razor, o = {tuple(obs)}")


def projection_figure(obs, rho: float = 0.5):
    """Fig. 4-5 (o near the origin) / Fig. 4-6 (o far): free vs scaled free."""
    from mechppl.analysis.projection import projection_models

    return model_panels(projection_models(), obs, rho, suptitle=f"Projection, o = {tuple(obs)}")


__all__ = ["Disc", "model_panels", "occam_figure", "posterior_map", "posterior_map_figure",
           "projection_figure"]
