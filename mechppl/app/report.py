"""The report of an identification (:class:`~mechppl.app.identify.Identification`): the
text ``mechppl identify`` prints (:func:`format_report`), its JSON (:func:`to_json`) and
its figure (:func:`identify_figure`), one colour per type (:func:`type_color`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from mechppl import __version__
from mechppl.analysis.pit_tests import misfit_p, pit_bias_p, pit_sign_p, pit_tail_p
from mechppl.app.verdict import ALPHA, IDENTIFIED_LEVEL, assess, check_note

#: What ``identify``'s report and JSON say when a log carries orientations that the
#: filter does not observe.
ORIENTATION_NOTE = (
    "orientation: {n} quaternions (obs_qw, obs_qx, obs_qy, obs_qz) in the log, not used "
    "(pass --orientation-sigma-deg)"
)
#: ... and when the filter observes them (the bank's Pose observation model).
ORIENTATION_USED_NOTE = (
    "orientation: {n} quaternions (obs_qw, obs_qx, obs_qy, obs_qz) used, sigma_rot = "
    "{sigma:g}° (the pose observation model; the check's orientation residual is the "
    "rotation vector about the predictive's mean)"
)


def _sigma_rot(filt) -> float | None:
    """σ_rot [°] of the orientation ``filt`` observes, or None
    (:func:`mechppl.inference.bank_pose.orientation_sigma`)."""
    from mechppl.inference.bank_pose import orientation_sigma  # lazy: JAX

    return orientation_sigma(filt)


def orientation_note(ident) -> str | None:
    """The report's line on the log's orientations: used (with σ_rot), not used, or
    ``None`` when the log has none."""
    if ident.log.orientations is None:
        return None
    s = _sigma_rot(ident.filt)
    n = ident.log.n_steps
    return ORIENTATION_NOTE.format(n=n) if s is None else ORIENTATION_USED_NOTE.format(n=n, sigma=s)


if TYPE_CHECKING:
    from mechppl.app.identify import Identification


def format_report(ident: Identification) -> str:
    """The human-readable report: the evidence table, estimates, checks and the verdict."""
    log = ident.log
    lines = [
        f"log: {log.source}, {log.n_steps} pushes" + (", 3-D" if log.dim == 3 else ""),
        f"filter: {describe_filter(ident.filt)}"
        + (f"; {ident.replicates} replicates" if ident.replicates > 1 else "")
        + f"; seed {ident.seed}",
        "",
        "posterior over types"
        + (f" ({100 * ident.level:g}% interval over replicates):" if ident.replicates > 1 else ":"),
        ident.table,
        *(refined_line(r) for r in getattr(ident, "refined", ())),
        "",
        "estimated parameters (leading types):",
    ]
    if log.orientations is not None:  # used by a pose bank, else carried (identify_reads)
        lines[1:1] = [orientation_note(ident)]
    for e in ident.estimates:
        lines.append(f"  {e.type} (p = {e.probability:.3g}): {e.map.describe()}")
        for pname, s in e.summary.items():
            lines.append("      " + param_line(pname, s))
    if ident.noise is not None:
        lines += ["", "noise learned from the log (marginalised in the posterior and checks):"]
        lines += noise_lines(ident.noise)
    if ident.checks:
        lines += ["", f"model-quality check (one-step-ahead predictive; at p < {ALPHA}):"]
        lines += [f"  {c}" for c in check_lines(ident)]
    if ident.n_unexplained:
        lines += ["", f"diagnosis: {ident.diagnosis}"]
    lines += ["", ident.verdict]
    return "\n".join(lines)


def refined_line(r) -> str:
    """The note of one refined type (:mod:`mechppl.app.identify_refine`)."""
    from mechppl.app.identify_refine import Exact

    f, bank = r.refined, f"the bank's {r.bank_log_z:.3f} ± {r.bank_se:.3f}"
    if isinstance(f, Exact):
        return (
            f"note: {r.type}'s log Z by the exact quadrature filter ({f.cells} sphere cells"
            + ("" if f.converged else "; it differs from the coarser lattice's: unreliable")
            + f"), in place of {bank}"
        )
    return (
        f"note: {r.type}'s log Z by importance sampling at its {len(f.modes)} mode(s) "
        f"({f.n_draws} draws, ESS {f.ess:.0f}, Pareto k {f.khat:.2f}"
        + (", above 0.7: unreliable" if f.unreliable else "")
        + f"), in place of {bank}; its estimate from those draws"
    )


def refined_json(ident) -> dict:
    """The JSON of the refined types: ``{type: {log_evidence, ...}}`` (the importance
    sampler's ESS, Pareto k, draws and modes; the quadrature route's cells)."""
    from mechppl.app.identify_refine import Exact

    out = {}
    for r in getattr(ident, "refined", ()):
        f = r.refined
        if isinstance(f, Exact):
            row = {"method": "quadrature", "log_evidence": _finite(f.log_z)}
            row |= {"cells": int(f.cells), "unreliable": not f.converged}
        else:
            row = {
                "method": "importance sampling",
                "log_evidence": _finite(f.log_z),
                "log_evidence_se": _finite(f.se),
                "ess": float(f.ess),
                "pareto_k": _finite(f.khat),
                "unreliable": bool(f.unreliable),
                "n_draws": int(f.n_draws),
                "n_modes": len(f.modes),
            }
        bank = {"bank_log_evidence": _finite(r.bank_log_z)}
        out[r.type] = row | bank | {"bank_log_evidence_se": _finite(r.bank_se)}
    return out


def param_line(pname: str, s: dict) -> str:
    """One parameter's summary line, with its unit (angles also in degrees) and, for a
    circular one, its period."""
    unit = s.get("unit") or ""
    line = (
        f"{pname + (f' [{unit}]' if unit else ''):<16} MAP {s['map']:+.4f}  posterior mean "
        f"{s['mean']:+.4f} ± {s['sd']:.4f}  94% HDI [{s['hdi_lo']:+.4f}, {s['hdi_hi']:+.4f}]"
    )
    if unit == "rad":
        d = np.degrees
        line += (
            f"  (= MAP {d(s['map']):+.1f}°, mean {d(s['mean']):+.1f}° ± {d(s['sd']):.1f}°, "
            f"HDI [{d(s['hdi_lo']):+.1f}°, {d(s['hdi_hi']):+.1f}°]"
        )
        per = s.get("period")
        line += f"; period {'π' if per and abs(per - math.pi) < 1e-9 else '2π'})"
    if not s["hdi_lo"] - 1e-12 <= s["mean"] <= s["hdi_hi"] + 1e-12:
        line += "  [mean outside the HDI: the weight sits on few distinct θ]"
    return line


def check_lines(ident: Identification) -> list[str]:
    """The model-quality check, one line per checked type (the report's and the figure's)."""
    return [f"{check_note(n, c)}  [{assess(c)}]" for n, c in ident.checks.items()]


def describe_filter(filt) -> str:
    """The filter in one line: its registered kind, hypotheses, sizes and noise."""
    from mechppl.inference.noise_marginal import NoiseMarginal
    from mechppl.inference.spec import kind_of

    if isinstance(filt, NoiseMarginal):
        one = describe_filter(filt.components[0]).rsplit("; ", 1)[0]
        return f"{one}; {learned_note(filt)}"
    kind = kind_of(filt)
    nz = filt.noise
    noise = f"sigma_trans {nz.sigma_trans:g} m, sigma_obs {nz.sigma_obs:g} m"
    if getattr(filt, "force", None) is not None:  # the gripper's force, observed too
        noise += f", {filt.force.describe()}"
    if kind == "particle":
        s = _sigma_rot(filt)
        return (
            f"particle bank over {', '.join(filt.hypothesis_names)}, "
            f"{filt.n_particles} particles per type, proposal {filt.proposal}, rejuvenation "
            f"{filt.rejuvenation or 'none'}; {noise}"
            + ("" if s is None else f", orientation sigma_rot {s:g}°")
        )
    if kind == "grid":
        return f"grid filter over {len(filt.hypothesis_names)} pairs; {noise}"
    return f"{kind} filter over {', '.join(filt.hypothesis_names)}; {noise}"


def learned_note(filt) -> str:
    """Learned noise's levels in a few words (a ``NoiseMarginal``)."""
    st = sorted({lv.sigma_trans for lv in filt.levels})
    so = sorted({lv.sigma_obs for lv in filt.levels})
    return (
        f"noise learned over {filt.n_components} levels: sigma_trans "
        f"{{{', '.join(f'{v:g}' for v in st)}}} m x sigma_obs "
        f"{{{', '.join(f'{v:g}' for v in so)}}} m"
    )


def noise_lines(noise: dict) -> list[str]:
    """The posterior over the learned noise levels: each margin and the most probable."""
    out = []
    for name in ("sigma_trans", "sigma_obs"):
        cells = ", ".join(f"{v:g}: {p:.2f}" for v, p in noise[name].items())
        out.append(f"  P({name} [m] | log): {cells}")
    st, so = noise["map"]
    out.append(
        f"  most probable level: sigma_trans {st:g} m, sigma_obs {so:g} m "
        f"(p = {float(noise['posterior'][noise['map_component']]):.2f}; the estimates above "
        "are read at it)"
    )
    return out


def _orientation_json(ident) -> dict:
    """``{"orientation_sigma_deg": σ_rot}`` for a filter that observes the orientation
    (the σ_rot used [°]), else ``{}`` (the position-only JSON is as before)."""
    s = _sigma_rot(ident.filt)
    return {} if s is None else {"orientation_sigma_deg": float(s)}


def _finite(v):
    v = float(v)
    return v if math.isfinite(v) else None


def to_json(ident: Identification) -> dict:
    """A JSON-ready dict of the result (``mechppl identify --json``); non-finite
    numbers (a dead type's −∞ log evidence) are ``null``."""
    out = {
        "mechppl_version": __version__,
        "log": {"source": ident.log.source, "n_steps": ident.log.n_steps}
        | ({"dim": 3} if ident.log.dim == 3 else {})
        | ({"orientation": orientation_note(ident)} if ident.log.orientations is not None else {}),
        "filter": {
            "kind": ident.filter,
            "description": describe_filter(ident.filt),
            "replicates": ident.replicates,
            "seed": ident.seed,
        }
        | _orientation_json(ident),
        "types": list(ident.types),
        "posterior": {
            t: {
                "p": _finite(ident.posterior[k]),
                "lo": _finite(ident.posterior_lo[k]),
                "hi": _finite(ident.posterior_hi[k]),
                "log_evidence": _finite(ident.log_evidence[k]),
                "log_evidence_se": _finite(ident.log_evidence_se[k]),
                "unreliable": bool(ident.unreliable[k]) if ident.unreliable is not None else False,
            }
            for k, t in enumerate(ident.types)
        },
        "level": ident.level,
        "identified_level": IDENTIFIED_LEVEL,
        "identified": bool(ident.identified),
        "unreliable": [
            t
            for k, t in enumerate(ident.types)
            if ident.unreliable is not None and ident.unreliable[k]
        ],
        "best": ident.estimates[0].type,
        "estimates": [
            {
                "type": e.type,
                "p": e.probability,
                "map": {
                    "label": e.map.name,
                    "theta": {k: float(v) for k, v in e.map.params.items()},
                },
                "summary": e.summary,
            }
            for e in ident.estimates
        ],
        "checks": {
            n: {
                "chi2": _finite(c.chi2),
                "dof": int(c.dof),
                "p_value": _finite(c.p_value),
                "pit_p_value": _finite(c.pit_p_value),
                "check_p": _finite(misfit_p(c)),  # the rule's p: its three PIT tests'
                "pit_tail_p": _finite(pit_tail_p(c)),
                "pit_bias_p": _finite(pit_bias_p(c)),
                "pit_sign_p": _finite(pit_sign_p(c)),
                "log_score": _finite(c.log_score),
                "flagged": bool(c.flagged),
                "reading": assess(c),
            }
            for n, c in ident.checks.items()
        },
        "refined": refined_json(ident),
        "n_unexplained": ident.n_unexplained,
        "diagnosis": ident.diagnosis,
        "explained": ident.explained,
        "verdict": ident.verdict,
        "seconds": ident.seconds,
    }
    if ident.noise is not None:  # learned noise only (the fixed-noise JSON is unchanged)
        nz = ident.noise
        out["noise"] = {
            "levels_m": [list(lv) for lv in nz["levels"]],
            "posterior": [float(p) for p in nz["posterior"]],
            "sigma_trans_m": {f"{v:g}": p for v, p in nz["sigma_trans"].items()},
            "sigma_obs_m": {f"{v:g}": p for v, p in nz["sigma_obs"].items()},
            "map_m": list(nz["map"]),
        }
    return out


#: one colour per type, the same in every panel of the figure
TYPE_COLORS = {
    "free": "tab:gray",
    "fixed": "tab:brown",
    "revolute": "tab:blue",
    "prismatic": "tab:orange",
    "latch-1": "tab:green",
    "latch-2": "tab:purple",
}
_SPARE_COLORS = ("tab:red", "tab:pink", "tab:olive", "tab:cyan")


def type_color(ident: Identification, name: str) -> str:
    """The colour of type ``name`` in every panel of :func:`identify_figure`."""
    if name in TYPE_COLORS:
        return TYPE_COLORS[name]
    others = [t for t in ident.types if t not in TYPE_COLORS]
    return _SPARE_COLORS[others.index(name) % len(_SPARE_COLORS)] if name in others else "k"


def _param_title(e) -> str:
    """The MAP's parameters with units (angles in rad and degrees)."""
    parts = []
    for (k, v), u in zip(e.map.params.items(), e.map.kind.param_units, strict=True):
        parts.append(
            f"{k} = {v:.3g} rad ({np.degrees(v):.1f}°)" if u == "rad" else f"{k} = {v:.3g} {u}"
        )
    return ", ".join(parts)


def identify_figure(ident: Identification):
    """The verdict and the model-quality check (the report's own sentences, on top); the
    observed path over the workspace; each leading type's predicted motion (its MAP
    hypothesis, noise-free, under the log's targets) with the observations, its pivot or
    axis, and its MAP parameters with units; and the pooled type posterior over the
    pushes with its interval band (``Identification.trace``, ``trace_lo/hi``). One colour
    per type in every panel (:func:`type_color`). The verdict and check Text artists have
    ``gid`` ``"verdict"`` and ``"check"``. Returns a pyplot-free ``Figure``."""
    # lazy: matplotlib is for the figure only (the CLI's parsers import this module)
    from mechppl.plotting import draw_mechanism, draw_workspace, new_figure, outside_legend

    est = ident.estimates
    n = 2 + len(est)
    checks = check_lines(ident)
    head = 0.55 + 0.16 * len(checks)  # inches for the verdict and the check
    fig = new_figure((4.2 * n, 4.8 + head))
    top, body = fig.subfigures(2, 1, height_ratios=[head, 4.8])
    top.text(
        0.01,
        0.95,
        ident.verdict,
        ha="left",
        va="top",
        fontsize=9,
        wrap=True,
        gid="verdict",
        weight="bold" if ident.identified else "normal",
    )
    if checks:
        top.text(
            0.01,
            0.95 - 0.4 / head,
            "model-quality check: " + "\n".join(checks),
            ha="left",
            va="top",
            fontsize=7.5,
            gid="check",
        )
    axes = body.subplots(1, n)
    tg, ob = ident.log.targets, ident.log.observations
    flat = ident.log.dim == 3  # a 3-D log: every panel is the top view (x, y)
    path = np.concatenate([np.zeros((1, ob.shape[1])), ob])
    ax = axes[0]
    draw_workspace(ax, targets=None)
    ax.plot(tg[:, 0], tg[:, 1], "s", mfc="none", mec="r", ms=5, ls="none", label="targets")
    ax.plot(path[:, 0], path[:, 1], "k.-", lw=0.8, ms=4, label="observed path")
    ax.plot([0], [0], "o", mfc="k", mec="g", ms=8, mew=2, ls="none", label="start")
    view = " (3-D, top view x-y)" if flat else ""
    ax.set_title(f"{ident.log.source}\n{ident.log.n_steps} pushes{view}", fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    outside_legend(ax, where="below", ncol=2)
    k_of = {t: k for k, t in enumerate(ident.types)}
    for j, e in enumerate(est):
        ax = axes[1 + j]
        col = type_color(ident, e.type)
        pred = np.concatenate([np.zeros((1, ob.shape[1])), e.predicted])
        if flat:  # the 3-D types have no planar locus to draw: the paths, seen from above
            draw_workspace(ax, targets=None)
            ax.plot(pred[:, 0], pred[:, 1], ".-", color=col, lw=1, ms=4, label=e.type)
            ax.plot(ob[:, 0], ob[:, 1], "x", color="k", ms=4, ls="none", label="observed")
        else:
            draw_mechanism(ax, e.map, trajectory=pred, observations=ob, color=col, label=e.type)
        ex = e.map.kind.explicit(np.asarray(e.map.theta))
        if "pivot" in ex:
            px, py = (float(v) for v in np.asarray(ex["pivot"])[:2])
            ax.plot(
                [px],
                [py],
                "P",
                color=col,
                mec="k",
                ms=11,
                ls="none",
                label=f"pivot ({px:.3f}, {py:.3f}) m",
            )
        if "angle" in ex and "point" in ex and not flat:
            a = float(ex["angle"])
            ax.annotate(
                "",
                xy=(0.25 * np.cos(a), 0.25 * np.sin(a)),
                xytext=(0, 0),
                arrowprops={"arrowstyle": "->", "color": col, "lw": 2},
            )
            ax.plot([], [], color=col, lw=2, label=f"axis {np.degrees(a):.1f}° (mod 180°)")
        k = k_of[e.type]
        ax.set_title(
            f"{e.type}: p = {ident.posterior[k]:.3g} [{ident.posterior_lo[k]:.3f}, "
            f"{ident.posterior_hi[k]:.3f}]"
            + (" [unreliable]" if _flag(ident, k) else "")
            + f"\nMAP: {_param_title(e)}",
            fontsize=8,
        )
        ax.set_xlabel("x [m]")
        outside_legend(ax, where="below", ncol=2)
    ax = axes[-1]
    steps = np.arange(ident.trace.shape[0])
    lo = ident.trace if ident.trace_lo is None else ident.trace_lo
    hi = ident.trace if ident.trace_hi is None else ident.trace_hi
    pct = f"{100 * ident.level:g}%"
    for k, t in enumerate(ident.types):
        col = type_color(ident, t)
        ax.plot(
            steps,
            ident.trace[:, k],
            "-o",
            ms=2,
            lw=1,
            color=col,
            label=t + (" [unreliable]" if _flag(ident, k) else ""),
        )
        if ident.replicates > 1:
            ax.fill_between(steps, lo[:, k], hi[:, k], color=col, alpha=0.15, lw=0)
    ax.axhline(IDENTIFIED_LEVEL, color="k", ls=":", lw=0.8)
    ax.set_xlabel("pushes")
    ax.set_ylabel("p(type | log)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(
        "type posterior over the log"
        + (
            f"\n(pooled over {ident.replicates} replicates, {pct} band)"
            if ident.replicates > 1
            else ""
        )
        + f"; dotted: {IDENTIFIED_LEVEL:g}",
        fontsize=8,
    )
    outside_legend(ax, where="below", ncol=3)
    return fig


def _flag(ident, k) -> bool:
    return ident.unreliable is not None and bool(ident.unreliable[k])


__all__ = [
    "ORIENTATION_NOTE",
    "ORIENTATION_USED_NOTE",
    "TYPE_COLORS",
    "check_lines",
    "describe_filter",
    "format_report",
    "identify_figure",
    "param_line",
    "to_json",
    "type_color",
]
