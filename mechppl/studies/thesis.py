"""The thesis's chapter-3 studies with the grid filter (§3.5 and §3.6.3; SPEC §9):
``mechppl study thesis-3.5|thesis-3.6``.

* ``thesis-3.5``: Table 3.2 (six pairs, one per type), absolute actions, random vs
  entropy, ``trials`` × 6 true pairs × 10 actions.
* ``thesis-3.6``: Table 3.3 (ten pairs), relative actions, random / entropy / racing,
  ``trials`` × 10 true pairs × 10 actions (300 runs by default).

Each is its bundled config (``configs/thesis-3.5.toml``, ``thesis-3.6.toml``) with the
options as overrides (:func:`thesis_config`), run by the one study engine
(:mod:`mechppl.studies.runner`: batches, resuming, the one ``results.nc``), with this
module's reporter (``study.reporter = "thesis-3"``): ``summary.json`` with the thesis's
metrics, ``table.md`` (our numbers beside the thesis's), ``posterior_<strategy>.png``
(the thesis's Figs. 3-4 to 3-10), ``strategies.png`` and ``reliability.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from mechppl.actions import ABSOLUTE, RELATIVE, ActionSet
from mechppl.analysis.calibration import (
    consistency_ece,
    log_score,
    reliability,
)
from mechppl.inference.grid import DEFAULT_MARGIN, DEFAULT_RESOLUTION
from mechppl.io import package_version, write_text
from mechppl.models.instances import INSTANCES, TABLE_3_2, TABLE_3_3
from mechppl.models.noise import ResolvedNoise, resolve_noise
from mechppl.plotting import save_figure
from mechppl.studies.figures import posterior_figure, write_posterior_figures  # noqa: F401
from mechppl.studies.overrides import config_with
from mechppl.studies.reporters import Reporter, StudyRun
from mechppl.studies.runner import check_study_folder, run_config_study
from mechppl.studies.thesis_figures import reliability_study_figure, strategies_figure

#: Thesis §3.6.3, Tables 3.4–3.6 (per 100 runs per strategy).
THESIS_3_6 = {
    "random": {
        "p_true_after_5": 0.70,
        "p_true_after_10": 0.89,
        "seconds_per_step": 0.27,
        "errors": 4,
    },
    "entropy": {
        "p_true_after_5": 0.84,
        "p_true_after_10": 0.97,
        "seconds_per_step": 5.64,
        "errors": 3,
    },
    "racing": {
        "p_true_after_5": 0.87,
        "p_true_after_10": 0.99,
        "seconds_per_step": 0.27,
        "errors": 0,
    },
}
#: Thesis §3.5.2: 119 of 120 trials correct (the one error: random, Latch 1 as fixed);
#: entropy needs between 1/2 and 2/3 of random's actions for the same confidence.
THESIS_3_5 = {"correct": 119, "trials": 120, "entropy_action_ratio": (0.5, 2 / 3)}


@dataclass(frozen=True)
class StudySpec:
    name: str
    pairs: tuple
    action_set: ActionSet
    strategies: tuple[str, ...]
    thesis: dict


STUDIES: dict[str, StudySpec] = {
    "thesis-3.5": StudySpec("thesis-3.5", TABLE_3_2, ABSOLUTE, ("random", "entropy"), THESIS_3_5),
    "thesis-3.6": StudySpec(
        "thesis-3.6", TABLE_3_3, RELATIVE, ("random", "entropy", "racing"), THESIS_3_6
    ),
}


#: a study's noise: the filter's (``None`` when learned) and the world's
StudyNoise = ResolvedNoise


#: a study's noise from a preset name (or ``"learned"``) and overrides [m]
study_noise = resolve_noise


def get_study(name: str) -> StudySpec:
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    return STUDIES[name]


def grid_of(filt):
    """The grid filter behind a study filter (the first component of a noise marginal)."""
    comps = getattr(filt, "components", None)
    return comps[0] if comps is not None else filt


def thesis_config(
    name: str,
    *,
    seed: int = 0,
    trials: int = 10,
    steps: int = 10,
    k: int = 10,
    resolution: float = DEFAULT_RESOLUTION,
    margin: float = DEFAULT_MARGIN,
    noise: str = "thesis-ch3",
    sigma_obs: float | None = None,
    sigma_trans: float | None = None,
    world_sigma_obs: float | None = None,
    world_sigma_trans: float | None = None,
    transition: str = "normalised",
    strategies=None,
):
    """(config, TOML text) of a chapter-3 study: the bundled ``NAME.toml`` with the options
    of :func:`run_study` as overrides, one batch per strategy (every run of a strategy in
    one ``vmap``), keys ``"thesis"`` and each strategy's key id its position in the full
    study (so a subset gives exactly those strategies' runs of the full study)."""
    spec = get_study(name)
    chosen = spec.strategies
    if strategies is not None:
        given = tuple(str(x) for x in ([strategies] if isinstance(strategies, str) else strategies))
        if not given or any(x not in spec.strategies for x in given):
            raise ValueError(
                f"strategies must be a non-empty subset of {', '.join(spec.strategies)}; "
                f"got {', '.join(given) or 'none'}"
            )
        chosen = tuple(x for x in spec.strategies if x in given)
    for what, v in (("trials", trials), ("steps", steps), ("k", k)):
        if int(v) < 1:
            raise ValueError(f"{what} must be a positive integer; got {v}")
    setting = study_noise(  # refuses a bad combination before any work
        noise,
        sigma_obs=sigma_obs,
        sigma_trans=sigma_trans,
        world_sigma_obs=world_sigma_obs,
        world_sigma_trans=world_sigma_trans,
    )
    names = {id(m): n for n, m in INSTANCES.items()}
    pairs = [names[id(m)] for m in spec.pairs]
    changes = {
        "strategies": list(chosen),
        "study": {"reporter": "thesis-3"},
        "hypotheses": {"instances": pairs},
        "truth": {"instances": pairs},
        "filter": {
            "noise": noise,
            "sigma_obs": sigma_obs,
            "sigma_trans": sigma_trans,
            "resolution": float(resolution),
            "margin": float(margin),
            "transition": transition,
        },
        "actions": {"k": int(k)},
        "world": {
            "noise": "thesis-ch3" if setting.filter is None else noise,
            "sigma_obs": world_sigma_obs,
            "sigma_trans": world_sigma_trans,
        },
        "run": {
            "trials": int(trials),
            "steps": int(steps),
            "seed": int(seed),
            "batch_trials": int(trials),
            "strategy_keys": None
            if chosen == spec.strategies
            else [spec.strategies.index(x) for x in chosen],
        },
    }
    return config_with(f"{name}.toml", changes, comment=f"mechppl study {name} (thesis_config)")


def run_study(
    name: str,
    *,
    out: str | Path | None = None,
    progress: bool = True,
    figures: bool = True,
    verbose: bool = True,
    **options,
) -> dict:
    """Run (or resume) a chapter-3 study and write its outputs; returns the summary.

    Args:
        name: ``"thesis-3.5"`` or ``"thesis-3.6"``.
        out: output folder (``None``: write nothing); a folder of the same settings resumes.
        progress: a progress bar over batches; figures: write the figures; verbose: print
            ``table.md``.
        options: :func:`thesis_config`'s: ``seed`` (same seed, same results), ``trials``
            (runs per true pair per strategy; thesis 10), ``steps`` (actions per run; at
            least 10 for the after-10 numbers), ``k`` (sampled observations per action,
            entropy), ``resolution``/``margin`` (grid [m]), ``noise`` (a preset of
            :data:`mechppl.models.noise.NOISE_PRESETS` — ``"thesis-ch3"``, the default;
            ``"thesis-ch3-effective"``, σ_obs = 0.055 m, which reproduces Table 3.4 within
            0.04 and is *not* the thesis's stated value — or ``"learned"``: σ_obs
            marginalised exactly over a grid, :mod:`mechppl.inference.noise_marginal`),
            ``sigma_obs``/``sigma_trans`` (the filter's [m]; ``sigma_obs`` not with
            ``"learned"``), ``world_sigma_obs``/``world_sigma_trans`` (the world's [m]),
            ``transition`` (``"normalised"`` or the ablation ``"unnormalised-ablation"``),
            ``strategies`` (a subset; each keeps its keys).
    """
    cfg, text = thesis_config(name, **options)
    summary = run_config_study(cfg, out, config_text=text, progress=progress, figures=figures)
    if verbose:
        print(format_table(summary))
    return summary


def check_run_out(name: str, *, out=None, **options) -> None:
    """The prepare phase's check of ``run_study``'s ``out``: new, empty, or a folder of the
    same settings (:func:`mechppl.studies.runner.check_study_folder`)."""
    if out is not None:
        check_study_folder(out, thesis_config(name, **options)[0])


def _p_true(post, P, trials):
    true = np.repeat(np.arange(P), trials)
    return post[np.arange(post.shape[0]), :, true], true


def calibration(post, P: int, trials: int, *, n_bins: int = 10) -> dict:
    """Calibration of one strategy's runs: every posterior entry of
    steps 1..T as a forecast of "this pair is the true one"
    (:mod:`mechppl.analysis.calibration`).

    Returns ``ece`` (pooled over steps 1..T), ``ece_after_5``/``ece_after_10`` (one step:
    independent runs), ``ece_consistency_q99`` (the 99 % quantile of the ECE a calibrated
    forecaster with the same step-5 forecasts would show), ``log_score`` (mean −log P(true)
    over steps 1..T [nats]) and ``log_score_by_step`` (steps 0..T), and the pooled
    reliability table (``reliability``: forecast, frequency, count per bin).
    """
    post = np.asarray(post, float)  # (R, T+1, H)
    true = np.repeat(np.arange(P), trials)
    T = post.shape[1] - 1
    pooled = post[:, 1:].reshape(-1, post.shape[-1])
    truth = np.repeat(true, T)
    rel = reliability(pooled, truth, n_bins=n_bins)
    s5, s10 = min(5, T), min(10, T)
    null5 = consistency_ece(post[:, s5], n_bins=n_bins, n_resamples=200, seed=0)
    return {
        "ece": rel.ece,
        "ece_after_5": reliability(post[:, s5], true, n_bins=n_bins).ece,
        "ece_after_10": reliability(post[:, s10], true, n_bins=n_bins).ece,
        "ece_consistency_q99_after_5": float(np.quantile(null5, 0.99)),
        "log_score": log_score(pooled, truth),
        "log_score_by_step": [log_score(post[:, t], true) for t in range(T + 1)],
        "reliability": {
            "edges": [float(v) for v in rel.edges],
            "forecast": [None if np.isnan(v) else float(v) for v in rel.forecast],
            "frequency": [None if np.isnan(v) else float(v) for v in rel.frequency],
            "count": [int(v) for v in rel.count],
        },
    }


def summarise(
    spec, filt, records, timing, *, trials, steps, k, seed, total_seconds, noise=None
) -> dict:
    """Per-strategy numbers (JSON-ready).

    P(true) is the mean posterior of the true pair; P(MAP) the mean probability of the most
    probable pair — the thesis's Table 3.4 metric ("the probability of the most likely
    model-parameter pair", §3.6.3), equal to P(true) only in runs where the true pair is
    the MAP; P(true type) the mean posterior mass on the true pair's type.
    """
    P = len(spec.pairs)
    grid = grid_of(filt)
    out = {
        "study": spec.name,
        "seed": int(seed),
        "trials": trials,
        "steps": steps,
        "k": k,
        "pairs": list(filt.hypothesis_names),
        "cells": int(grid.n_cells),
        "cells_per_pair": [int(v) for v in grid.sizes],
        "resolution_m": grid.resolution,
        "margin_m": grid.margin,
        "action_set": spec.action_set.mode,
        "transition": grid.transition,
        "noise": (noise or study_noise()).describe(),
        "total_seconds": total_seconds,
        "device": str(jax.devices()[0]),
        "strategies": {},
    }
    types = np.asarray(filt.hypothesis_types)
    same_type = types[:, None] == types[None, :]  # (H, H)
    curves = {}
    for strategy, post in records.items():
        pt, true = _p_true(post, P, trials)
        ptype = np.einsum("rth,rh->rt", post, same_type[true].astype(post.dtype))
        final = post[:, -1]
        wrong = final.argmax(-1) != true
        curves[strategy] = pt.mean(0)
        s5, s10 = min(5, steps), min(10, steps)
        cal = calibration(post, P, trials)
        s = {
            "runs": int(pt.shape[0]),
            "p_true_after_5": float(pt[:, s5].mean()),
            "p_true_after_10": float(pt[:, s10].mean()),
            "p_map_after_5": float(post[:, s5].max(-1).mean()),
            "p_map_after_10": float(post[:, s10].max(-1).mean()),
            "p_true_type_after_5": float(ptype[:, s5].mean()),
            "p_true_type_after_10": float(ptype[:, s10].mean()),
            "ece": cal["ece"],
            "log_score": cal["log_score"],
            "errors": int(wrong.sum()),
            "errors_per_100": float(100.0 * wrong.mean()),
            "misclassified": [
                {"true": filt.hypothesis_names[int(t)], "chosen": filt.hypothesis_names[int(c)]}
                for t, c in zip(true[wrong], final.argmax(-1)[wrong], strict=True)
            ],
            "p_true_by_step": [float(v) for v in pt.mean(0)],
            "p_map_by_step": [float(v) for v in post.max(-1).mean(0)],
            "p_true_after_10_by_pair": {
                filt.hypothesis_names[i]: float(pt[true == i, s10].mean()) for i in range(P)
            },
            "calibration": cal,
            **timing[strategy],
        }
        out["strategies"][strategy] = s
    if "random" in curves:
        ref = curves["random"][-1]
        for strategy, c in curves.items():
            hit = np.nonzero(c >= ref)[0]
            n = int(hit[0]) if hit.size else None
            out["strategies"][strategy]["steps_to_random_final_confidence"] = n
            out["strategies"][strategy]["action_ratio_vs_random"] = (
                None if n is None else n / (len(c) - 1)
            )
    out["thesis"] = {k2: (list(v) if isinstance(v, tuple) else v) for k2, v in spec.thesis.items()}
    return out


def format_table(summary: dict) -> str:
    """Markdown table of our numbers beside the thesis's.

    The thesis's Table 3.4 reports P(MAP) ("the probability of the most likely
    model-parameter pair"); P(true) and P(true type) stand beside it, and the calibration
    (ECE over steps 1..T, mean −log P(true)).
    """
    name = summary["study"]
    nz = summary.get("noise", {})
    lines = [
        f"{name}: {summary['trials']} trials x {len(summary['pairs'])} true pairs x "
        f"{summary['steps']} actions, {summary['cells']} cells, seed {summary['seed']}, "
        f"noise {nz.get('name', 'thesis-ch3')}, {summary['total_seconds']:.1f} s end to end",
        "",
    ]
    if name == "thesis-3.6":
        th = summary["thesis"]
        lines += [
            "| strategy | P(MAP) after 5 (thesis) | after 10 (thesis) | P(true) after 5 | "
            "after 10 | P(true type) after 5 | after 10 | ECE | -log P(true) | s/step (thesis) "
            "| errors/100 (thesis) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s, v in summary["strategies"].items():
            t = th[s]
            lines.append(
                f"| {s} | {v['p_map_after_5']:.2f} ({t['p_true_after_5']:.2f}) | "
                f"{v['p_map_after_10']:.2f} ({t['p_true_after_10']:.2f}) | "
                f"{v['p_true_after_5']:.2f} | {v['p_true_after_10']:.2f} | "
                f"{v['p_true_type_after_5']:.2f} | {v['p_true_type_after_10']:.2f} | "
                f"{v['ece']:.3f} | {v['log_score']:.3f} | "
                f"{v['seconds_per_step']:.2g} ({t['seconds_per_step']}) | "
                f"{v['errors_per_100']:.0f} ({t['errors']}) |"
            )
        lines += [
            "",
            "thesis: Table 3.4 (the probability of the most likely pair, i.e. P(MAP)), "
            "Tables 3.5-3.6; ECE pooled over steps 1..T and all pairs",
        ]
    else:
        th = summary["thesis"]
        lines += [
            "| strategy | P(true) after 5 | after 10 | P(MAP) after 5 | after 10 | ECE | "
            "-log P(true) | correct | s/step | actions to random's final confidence |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for s, v in summary["strategies"].items():
            lines.append(
                f"| {s} | {v['p_true_after_5']:.2f} | {v['p_true_after_10']:.2f} | "
                f"{v['p_map_after_5']:.2f} | {v['p_map_after_10']:.2f} | {v['ece']:.3f} | "
                f"{v['log_score']:.3f} | "
                f"{v['runs'] - v['errors']}/{v['runs']} | {v['seconds_per_step']:.2g} | "
                f"{v.get('steps_to_random_final_confidence')} |"
            )
        lo, hi = th["entropy_action_ratio"]
        lines += [
            "",
            f"thesis: {th['correct']}/{th['trials']} correct over both strategies; "
            f"entropy needs {lo:.2g}-{hi:.2g} of random's actions",
        ]
    return "\n".join(lines)


def _summary(run: StudyRun) -> dict:
    cfg = run.cfg
    spec = get_study(cfg.study.name)
    runs, steps = len(spec.pairs) * cfg.run.trials, cfg.run.steps
    post = run.stacked("posterior", runs=True)  # (S, R, T+1, H), float32 as recorded
    records, timing = {}, {}
    for si, s in enumerate(cfg.strategies):
        records[s] = post[si]
        comp, secs = run.seconds(si)
        timing[s] = {
            "compile_seconds": comp,
            "run_seconds": secs,
            "seconds_per_step": secs / (runs * steps),
        }
    f, w = cfg.filter, cfg.world
    noise = study_noise(
        f.noise,
        sigma_obs=f.sigma_obs,
        sigma_trans=f.sigma_trans,
        world_sigma_obs=w.sigma_obs,
        world_sigma_trans=w.sigma_trans,
    )
    summary = summarise(
        spec,
        run.built.filt,
        records,
        timing,
        trials=cfg.run.trials,
        steps=steps,
        k=cfg.actions.k,
        seed=cfg.run.seed,
        total_seconds=run.session["run_seconds_this_session"],
        noise=noise,
    )
    summary["mechppl_version"] = package_version()
    summary["created"] = run.session["created"]
    return summary


def _write(out, run: StudyRun, summary: dict, figures: bool) -> list[str]:
    """``table.md`` and (``figures``) the posterior, strategies and reliability figures."""
    out = Path(out)
    write_text(out / "table.md", format_table(summary) + "\n")
    written = ["table.md"]
    if figures:
        written += write_posterior_figures(out, run.ds)
        written.append(save_figure(strategies_figure(run.ds), out / "strategies.png", dpi=110).name)
        rel = save_figure(reliability_study_figure(summary), out / "reliability.png", dpi=110)
        written.append(rel.name)
    return written


#: the chapter-3 studies' reporter (``study.reporter = "thesis-3"``)
REPORTER = Reporter(summary=_summary, write=_write, text=format_table)
