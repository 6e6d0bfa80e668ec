"""The 3-D study's reporter (issue #23's must-show, ``study.reporter = "spatial-3d"``): what
a study over the spatial types (:mod:`mechppl.models.spatial`, ``docs/spatial.md``) reads
of each run beside the generic summary — the misclassified runs per true type, and the true
type's estimates against the truth: the axis direction's error [°] (the angle between the
lines, in [0°, 90°]: an axis and its opposite are one hinge), the radius's and the pivot's
errors [cm] (the hinges: revolute-3d).

Each run's final bank state is reduced inside the loop (:func:`final`, jitted with it) to
per type h (H types):

* ``axis_scatter`` (H, 3, 3): the scatter matrix Σᵢ wᵢ nᵢ nᵢᵀ of the particles' directions
  on S² (:func:`direction_params`: a hinge's axis, a drawer's line, a latch's plane
  normal; zeros for a type without one) — its leading eigenvector is
  the axial mean of :func:`~mechppl.inference.circular.axial_mean`, the estimate
  ``identify`` reports;
* ``radius_mean`` (H,): Σᵢ wᵢ rᵢ [m] (the hinges; else 0);
* ``pivot_mean`` (H, 3): Σᵢ wᵢ pivot(θᵢ) [m] (the hinges; else 0) — the pivot
  does not depend on which of ±n names the axis, so it is averaged as it is.

The weights wᵢ are the type's normalised particle weights. The summary (``summary.json``'s
``strategies[s]["spatial"]``) gives, per strategy, the median, mean, 90 % quantile and
maximum of each error over the runs whose true type has the quantity, and the misclassified
runs per true type; :func:`format_spatial` prints the table ``mechppl study`` ends with.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.models.spatial_latch import direction_params
from mechppl.studies.reporters import Reporter, StudyRun, _generic_summary, _generic_text

#: the fields :func:`final` keeps in every batch
FIELDS = ("axis_scatter", "radius_mean", "pivot_mean")


def _is_hinge(kind) -> bool:
    """A type whose radius and pivot the reporter reads: a parameter ``r`` and ``pivot``
    (revolute-3d; latch-1's arm radius is not a hinge's)."""
    return "r" in tuple(kind.param_names) and hasattr(kind, "pivot")


def _weights(tp):
    w = jnp.exp(tp.log_w - jax.scipy.special.logsumexp(tp.log_w))
    return w / jnp.sum(w)


def final(filt, state) -> dict:
    """Per type of a particle bank's final state: the axis scatter (H, 3, 3), the mean
    radius (H,) [m] and the mean pivot (H, 3) [m] (module docstring); float32."""
    from mechppl.inference.smc import ParticleBank
    from mechppl.models.sphere import axis_from_angles

    if not isinstance(filt, ParticleBank):
        raise TypeError(
            f"the spatial-3d reporter reads a particle bank's particles; got {type(filt).__name__}"
        )
    scat, rad, piv = [], [], []
    for kind, tp in zip(filt.types, state.types, strict=True):
        w = _weights(tp)
        th = tp.theta
        ij = direction_params(kind)
        if ij is not None:
            i, j = ij
            n = axis_from_angles(th[:, i], th[:, j])
            scat.append(jnp.einsum("m,mi,mj->ij", w, n, n))
        else:
            scat.append(jnp.zeros((3, 3)))
        if _is_hinge(kind):
            rad.append(jnp.sum(w * th[:, tuple(kind.param_names).index("r")]))
            piv.append(jnp.einsum("m,mi->i", w, jax.vmap(kind.pivot)(th)))
        else:
            rad.append(jnp.zeros(()))
            piv.append(jnp.zeros((3,)))
    return {
        "axis_scatter": jnp.stack(scat).astype(jnp.float32),
        "radius_mean": jnp.stack(rad).astype(jnp.float32),
        "pivot_mean": jnp.stack(piv).astype(jnp.float32),
    }


def axis_error_deg(scatter, axis) -> float:
    """The angle [°] in [0, 90] between the line of ``axis`` (3,) and the leading
    eigenvector of ``scatter`` (3, 3) (the axial mean)."""
    from mechppl.inference.circular import line_angle_deg

    vals, vecs = np.linalg.eigh(np.asarray(scatter, dtype=float))
    return line_angle_deg(vecs[:, int(np.argmax(vals))], axis)


def truth_geometry(mech) -> dict:
    """The true mechanism's direction (3,) where its type has one (a hinge's axis, a
    drawer's line, a latch's plane normal) and, for a hinge (a type with ``pivot`` and a
    parameter ``r``: revolute-3d), its radius [m] and pivot (3,) [m]."""
    kind, theta = mech.kind, np.asarray(mech.theta, dtype=float)
    out = {}
    ij = direction_params(kind)
    if ij is not None:
        from mechppl.inference.circular import axes_from_chart

        i, j = ij
        out["axis"] = axes_from_chart(theta[i], theta[j])
    if _is_hinge(kind):
        out["radius"] = float(theta[tuple(kind.param_names).index("r")])
        out["pivot"] = np.asarray(kind.pivot(jnp.asarray(theta)), dtype=float)
    return out


def _stats(v) -> dict | None:
    v = np.asarray(v, dtype=float)
    if v.size == 0:
        return None
    return {
        "runs": int(v.size),
        "median": float(np.median(v)),
        "mean": float(np.mean(v)),
        "q90": float(np.quantile(v, 0.9)),
        "max": float(np.max(v)),
    }


def spatial_errors(run: StudyRun) -> dict:
    """{strategy: {"axis_error_deg", "radius_error_cm", "pivot_error_cm": stats or None,
    "axis_error_deg_by_type": {true type: stats}, "misclassified": {true type: [wrong,
    runs]}}} over every run of the study (radius and pivot: the hinges)."""
    cfg, built = run.cfg, run.built
    N = cfg.run.trials
    names = list(built.hypothesis_names)
    fields = {f: run.stacked(f, runs=True) for f in FIELDS}
    types = list(run.ds["type"].values)
    # the type chosen: the final type posterior's arg-max (as the generic summary's errors)
    tpost = run.ds["type_posterior"].values  # (S, M, trials, T + 1, K)
    est = tpost[..., -1, :].argmax(-1)
    geo = [truth_geometry(m) for m in built.truths]
    out = {}
    for si, s in enumerate(cfg.strategies):
        ax, rad, piv, mis, ax_by = [], [], [], {}, {}
        chosen = est[si].reshape(-1)
        for r in range(len(built.truths) * N):
            m = built.truths[r // N]
            h = names.index(m.kind.name)
            g = geo[r // N]
            tname = m.kind.name
            wrong, total = mis.get(tname, [0, 0])
            mis[tname] = [wrong + int(types[int(chosen[r])] != tname), total + 1]
            scatter = fields["axis_scatter"][si, r, h]
            if "axis" in g and np.trace(scatter) > 0:  # 0: not recorded (an older batch)
                ax.append(axis_error_deg(scatter, g["axis"]))
                ax_by.setdefault(tname, []).append(ax[-1])
            if "radius" in g:
                rad.append(100 * abs(float(fields["radius_mean"][si, r, h]) - g["radius"]))
            if "pivot" in g:
                piv.append(100 * float(np.linalg.norm(fields["pivot_mean"][si, r, h] - g["pivot"])))
        out[s] = {
            "axis_error_deg": _stats(ax),
            "radius_error_cm": _stats(rad),
            "pivot_error_cm": _stats(piv),
            "axis_error_deg_by_type": {t: _stats(v) for t, v in ax_by.items()},
            "misclassified": mis,
        }
    return out


def _summary(run: StudyRun) -> dict:
    s = _generic_summary(run)
    for name, v in spatial_errors(run).items():
        s["strategies"][name]["spatial"] = v
    return s


def format_spatial(s: dict) -> str:
    """The generic lines, then per strategy: misclassified (%), ECE and the errors'
    medians and 90 % quantiles."""
    lines = [_generic_text(s), ""]
    lines += [
        "| strategy | misclassified | type ECE | axis error ° (median / q90) | "
        "radius error cm | pivot error cm |",
        "|---|---|---|---|---|---|",
    ]
    for name, v in s["strategies"].items():
        sp = v.get("spatial", {})

        def cell(k, sp=sp):
            st = sp.get(k)
            return "—" if st is None else f"{st['median']:.2f} / {st['q90']:.2f}"

        ece = v.get("type_ece")
        lines.append(
            f"| {name} | {v['type_errors']}/{v['runs']} ({v['type_errors_per_100']:.1f} %) | "
            f"{'—' if ece is None else f'{ece:.3f}'} | {cell('axis_error_deg')} | "
            f"{cell('radius_error_cm')} | {cell('pivot_error_cm')} |"
        )
    return "\n".join(lines)


#: ``study.reporter = "spatial-3d"`` (registered in :data:`mechppl.studies.reporters.REPORTERS`)
REPORTER = Reporter(summary=_summary, text=format_spatial, final=final, fields=FIELDS)
