"""The thesis's chapter-3 studies with the grid filter (§3.5 and §3.6.3; SPEC §9).

* ``thesis-3.5``: Table 3.2 (six pairs, one per type), absolute actions, random vs
  entropy, ``trials`` × 6 true pairs × 10 actions.
* ``thesis-3.6``: Table 3.3 (ten pairs), relative actions, random / entropy / racing,
  ``trials`` × 10 true pairs × 10 actions (300 runs by default).

All strategies share one jitted ``vmap`` of the closed loop (:mod:`.loop`; the strategy is
a ``lax.switch`` branch), compiled once ahead of time so compile and run times are
reported apart. Outputs in ``out``, each
written atomically (:mod:`mechppl.io`: a failure leaves no partial file):

* ``results.nc``: netCDF (CF-1.10; every variable and coordinate has ``long_name``, the
  numeric ones ``units``; the run's settings in the global attributes). Per run
  (strategy × true_pair × trial) and push (1..T) the action, target, workspace mask,
  observation and true handle; per step (0..T, the number of actions taken, 0 = the
  prior) the posterior over pairs, log evidence, P(true pair), MAP pair and its
  probability.
* ``summary.json``, ``table.md`` (our numbers beside the thesis's).
* ``posterior_<strategy>.png``: per strategy the mean posterior of every pair over steps
  per true pair (the thesis's Figs. 3-4 to 3-10).
* ``strategies.png``: the strategies side by side: P(true pair) and P(MAP pair), mean ±
  standard error over runs per step, in one axes, and per strategy the mean posterior
  mass on the true pair per true pair and step.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.actions import ABSOLUTE, RELATIVE, ActionSet
from mechppl.inference.grid import DEFAULT_MARGIN, DEFAULT_RESOLUTION, GridFilter
from mechppl.io import check_output_dir, owns_out_folder, package_version, write_netcdf, write_text
from mechppl.models.instances import TABLE_3_2, TABLE_3_3
from mechppl.models.noise import Noise, get_noise
from mechppl.simulation.loop import make_closed_loop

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


#: the noise option that makes the filter's σ_obs one more unknown (inference.noise_marginal)
LEARNED = "learned"


@dataclass(frozen=True)
class StudyNoise:
    """The noise of a study: the filter's (``None`` when learned) and the world's.

    Attributes:
        name: the preset or ``"learned"``, with ``+overrides`` when options changed it.
        filter: the filter's ``Noise`` [m], or ``None`` for learned noise.
        world: the simulated world's ``Noise`` [m].
        learned_sigma_obs: the σ_obs grid [m] of learned noise (empty otherwise).
        learned_sigma_trans: the components' σ_trans [m] of learned noise.
    """

    name: str
    filter: Noise | None
    world: Noise
    learned_sigma_obs: tuple = ()
    learned_sigma_trans: float = 0.0

    def describe(self) -> dict:
        """JSON-ready description."""
        if self.filter is None:
            f = {
                "learned_sigma_obs_m": list(self.learned_sigma_obs),
                "sigma_trans_m": self.learned_sigma_trans,
            }
        else:
            f = {"sigma_trans_m": self.filter.sigma_trans, "sigma_obs_m": self.filter.sigma_obs}
        return {
            "name": self.name,
            "filter": f,
            "world": {
                "sigma_trans_m": self.world.sigma_trans,
                "sigma_obs_m": self.world.sigma_obs,
            },
        }


def study_noise(
    noise: str = "thesis-ch3",
    *,
    sigma_obs: float | None = None,
    sigma_trans: float | None = None,
    world_sigma_obs: float | None = None,
    world_sigma_trans: float | None = None,
) -> StudyNoise:
    """Resolve a study's noise from a preset name (or ``"learned"``) and overrides [m]."""
    from mechppl.inference.noise_marginal import DEFAULT_SIGMA_OBS

    overrides = {
        "sigma_obs": sigma_obs,
        "sigma_trans": sigma_trans,
        "world_sigma_obs": world_sigma_obs,
        "world_sigma_trans": world_sigma_trans,
    }
    for k2, v in overrides.items():
        if v is not None and not (math.isfinite(float(v)) and float(v) >= 0):
            raise ValueError(f"{k2} must be a finite non-negative noise [m]; got {v!r}")
    for k2 in ("sigma_obs", "sigma_trans"):
        if overrides[k2] is not None and float(overrides[k2]) <= 0:
            raise ValueError(f"the filter's {k2} must be positive; got {overrides[k2]!r}")
    learned = noise == LEARNED
    if learned and sigma_obs is not None:
        raise ValueError("noise 'learned' learns sigma_obs: do not also fix it with sigma_obs")
    preset = get_noise("thesis-ch3" if learned else str(noise))
    world = Noise(
        preset.world.sigma_trans if world_sigma_trans is None else float(world_sigma_trans),
        preset.world.sigma_obs if world_sigma_obs is None else float(world_sigma_obs),
    )
    st = preset.filter.sigma_trans if sigma_trans is None else float(sigma_trans)
    changed = [k2 for k2, v in overrides.items() if v is not None]
    name = (LEARNED if learned else preset.name) + "".join(f"+{k2}" for k2 in changed)
    if learned:
        return StudyNoise(name, None, world, tuple(DEFAULT_SIGMA_OBS), st)
    so = preset.filter.sigma_obs if sigma_obs is None else float(sigma_obs)
    return StudyNoise(name, Noise(st, so), world)


def make_study_filter(
    spec: StudySpec, noise: StudyNoise, *, resolution, margin, transition="normalised"
):
    """The study's grid filter, or for learned noise the exact marginal over σ_obs of one
    grid filter per noise level (:func:`mechppl.inference.noise_marginal.learned_noise`)."""
    if noise.filter is not None:
        return GridFilter(
            spec.pairs,
            noise=noise.filter,
            resolution=resolution,
            margin=margin,
            transition=transition,
        )
    from mechppl.inference.noise_marginal import learned_noise

    return learned_noise(
        lambda n: GridFilter(
            spec.pairs, noise=n, resolution=resolution, margin=margin, transition=transition
        ),
        sigma_obs=noise.learned_sigma_obs,
        sigma_trans=noise.learned_sigma_trans,
    )


def grid_of(filt) -> GridFilter:
    """The grid filter behind a study filter (the first component of a noise marginal)."""
    comps = getattr(filt, "components", None)
    return comps[0] if comps is not None else filt


def get_study(name: str) -> StudySpec:
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    return STUDIES[name]


@owns_out_folder
def run_study(
    name: str,
    *,
    seed: int = 0,
    trials: int = 10,
    steps: int = 10,
    k: int = 10,
    out: str | Path | None = None,
    progress: bool = True,
    resolution: float = DEFAULT_RESOLUTION,
    margin: float = DEFAULT_MARGIN,
    figures: bool = True,
    verbose: bool = True,
    noise: str = "thesis-ch3",
    sigma_obs: float | None = None,
    sigma_trans: float | None = None,
    world_sigma_obs: float | None = None,
    world_sigma_trans: float | None = None,
    transition: str = "normalised",
    strategies=None,
) -> dict:
    """Run a chapter-3 study and write its outputs.

    Args:
        name: ``"thesis-3.5"`` or ``"thesis-3.6"``.
        seed: PRNG seed (same seed, same results).
        trials: runs per true pair per strategy (thesis: 10).
        steps: actions per run (thesis: 10; at least 10 for the after-10 numbers).
        k: sampled observations per action for entropy selection.
        out: output folder (``None``: write nothing).
        progress: show a tqdm progress bar.
        resolution, margin: grid settings [m].
        noise: a noise preset of the filter and the world
            (:data:`mechppl.models.noise.NOISE_PRESETS`: ``"thesis-ch3"``, the default;
            ``"thesis-ch3-effective"``, σ_obs = 0.055 m, which reproduces Table 3.4 within
            0.04 and is *not* the thesis's stated value; …) or ``"learned"``: the filter's
            σ_obs is one more unknown, marginalised exactly over a grid
            (:mod:`mechppl.inference.noise_marginal`), in the thesis's ch. 3 world.
        sigma_obs, sigma_trans: override the filter's noise [m] (``sigma_obs`` not with
            ``"learned"``; ``sigma_trans`` there sets every component's).
        world_sigma_obs, world_sigma_trans: override the simulated world's noise [m].
        transition: the grid's kernel, ``"normalised"`` or the labelled ablation
            ``"unnormalised-ablation"`` (:class:`~mechppl.inference.grid.GridFilter`).
        strategies: a subset of the study's strategies (default: all). Each strategy keeps
            its own keys, so a subset gives exactly those strategies' runs of the full study.

    Returns:
        The summary dict (also written to ``out/summary.json``).
    """
    spec = get_study(name)
    if strategies is not None:
        chosen = tuple(
            str(x) for x in ([strategies] if isinstance(strategies, str) else strategies)
        )
        unknown = [x for x in chosen if x not in spec.strategies]
        if not chosen or unknown:
            raise ValueError(
                f"strategies must be a non-empty subset of {', '.join(spec.strategies)}; "
                f"got {', '.join(chosen) or 'none'}"
            )
        key_index = {x: spec.strategies.index(x) for x in chosen}
        spec = dataclasses.replace(
            spec, strategies=tuple(x for x in spec.strategies if x in chosen)
        )
    else:
        key_index = {x: i for i, x in enumerate(spec.strategies)}
    trials, steps, k = int(trials), int(steps), int(k)
    if trials < 1:
        raise ValueError(f"trials must be a positive integer; got {trials}")
    if steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps}")
    if out is not None:
        out = check_output_dir(out, "study output folder")
    created = datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat()
    t_start = time.perf_counter()
    setting = study_noise(
        noise,
        sigma_obs=sigma_obs,
        sigma_trans=sigma_trans,
        world_sigma_obs=world_sigma_obs,
        world_sigma_trans=world_sigma_trans,
    )
    filt = make_study_filter(
        spec, setting, resolution=resolution, margin=margin, transition=transition
    )
    P = len(spec.pairs)
    runs = P * trials
    world_index = jnp.repeat(jnp.arange(P), trials)
    base = jax.random.PRNGKey(int(seed))
    records, timing = {}, {}
    from tqdm.auto import tqdm

    bar = tqdm(total=runs * len(spec.strategies), unit="run", desc=name, disable=not progress)
    # one compile for every strategy: the selection is a lax.switch on an unbatched index
    bar.set_postfix_str("compiling")
    loop = make_closed_loop(
        filt,
        spec.pairs,
        strategy=tuple(spec.strategies),
        action_set=spec.action_set,
        steps=steps,
        k=k,
        world_noise=setting.world,
    )
    key_sets = [
        # a strategy's keys follow its index in the full study, whatever subset runs
        jax.random.split(jax.random.fold_in(base, key_index[st]), runs)
        for st in spec.strategies
    ]
    t0 = time.perf_counter()
    compiled = (
        jax.jit(jax.vmap(loop, in_axes=(0, 0, None)))
        .lower(key_sets[0], world_index, jnp.int32(0))
        .compile()
    )
    compile_seconds = time.perf_counter() - t0
    for si, strategy in enumerate(spec.strategies):
        bar.set_postfix_str(f"{strategy}: running")
        t1 = time.perf_counter()
        rec = jax.block_until_ready(compiled(key_sets[si], world_index, jnp.int32(si)))
        t2 = time.perf_counter()
        bar.update(runs)
        records[strategy] = jax.tree_util.tree_map(np.asarray, rec)
        timing[strategy] = {
            # the one shared compile, reported beside every strategy
            "compile_seconds": compile_seconds,
            "run_seconds": t2 - t1,
            "seconds_per_step": (t2 - t1) / (runs * steps),
        }
    bar.set_postfix_str("done")
    bar.close()
    total = time.perf_counter() - t_start
    summary = summarise(
        spec,
        filt,
        records,
        timing,
        trials=trials,
        steps=steps,
        k=k,
        seed=seed,
        total_seconds=total,
        noise=setting,
    )
    summary["mechppl_version"] = package_version()
    summary["created"] = created
    if out is not None:
        ds = to_dataset(
            spec,
            filt,
            records,
            timing,
            trials=trials,
            seed=seed,
            k=k,
            created=created,
            noise=setting,
        )
        summary["files"] = write_outputs(out, ds, summary, figures=figures)
    if verbose:
        print(format_table(summary))
    return summary


#: The prepare phase's check of ``run_study``'s ``out`` (:func:`mechppl.io.check_folder_free`
#: with the run's settings): a folder running a study, or holding another run, is refused.
check_run_out = run_study.check_out


def _p_true(rec, P, trials):
    true = np.repeat(np.arange(P), trials)
    post = rec.posterior  # (R, T+1, H)
    return post[np.arange(post.shape[0]), :, true], true


def calibration(rec, P: int, trials: int, *, n_bins: int = 10) -> dict:
    """Calibration of one strategy's runs: every posterior entry of
    steps 1..T as a forecast of "this pair is the true one"
    (:mod:`mechppl.analysis.calibration`).

    Returns ``ece`` (pooled over steps 1..T), ``ece_after_5``/``ece_after_10`` (one step:
    independent runs), ``ece_consistency_q99`` (the 99 % quantile of the ECE a calibrated
    forecaster with the same step-5 forecasts would show), ``log_score`` (mean −log P(true)
    over steps 1..T [nats]) and ``log_score_by_step`` (steps 0..T), and the pooled
    reliability table (``reliability``: forecast, frequency, count per bin).
    """
    from mechppl.analysis.calibration import consistency_ece, log_score, reliability

    post = np.asarray(rec.posterior, float)  # (R, T+1, H)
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
    for strategy, rec in records.items():
        pt, true = _p_true(rec, P, trials)
        post = np.asarray(rec.posterior)
        ptype = np.einsum("rth,rh->rt", post, same_type[true].astype(post.dtype))
        final = post[:, -1]
        wrong = final.argmax(-1) != true
        curves[strategy] = pt.mean(0)
        s5, s10 = min(5, steps), min(10, steps)
        cal = calibration(rec, P, trials)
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


_RUN = ("strategy", "true_pair", "trial")

#: CF attributes of every variable and coordinate of ``results.nc``
VARIABLE_ATTRS = {
    "strategy": {"long_name": "action-selection strategy"},
    "true_pair": {"long_name": "true model-parameter pair of the simulated world"},
    "trial": {"long_name": "trial number per strategy and true pair", "units": "1"},
    "push": {
        "long_name": "action number (push t takes the belief from step t-1 to step t)",
        "units": "1",
    },
    "step": {"long_name": "number of actions taken (0 = prior)", "units": "1"},
    "hypothesis": {"long_name": "model-parameter pair of the filter"},
    "xy": {"long_name": "workspace axis"},
    "action_index": {"long_name": "index of a candidate action", "units": "1"},
    "action": {"long_name": "index of the chosen candidate action", "units": "1"},
    "target": {"long_name": "commanded target of the gripper", "units": "m"},
    "valid": {
        "long_name": "candidate action keeps the target in the workspace (1) or not (0)",
        "units": "1",
    },
    "observation": {"long_name": "observed handle position", "units": "m"},
    "true_handle": {"long_name": "noise-free handle position of the true mechanism", "units": "m"},
    "posterior": {"long_name": "posterior probability of the pair", "units": "1"},
    "log_evidence": {
        "long_name": "log evidence (natural log) of the pair: log P(pair) p(observations | pair)",
        "units": "1",
    },
    "p_true": {"long_name": "posterior probability of the true pair", "units": "1"},
    "map_pair": {
        "long_name": "index (into hypothesis) of the maximum a posteriori pair",
        "units": "1",
    },
    "p_map": {"long_name": "posterior probability of the maximum a posteriori pair", "units": "1"},
    "step_time": {
        "long_name": "wall time per action, amortised over the batched runs",
        "units": "s",
    },
}


def to_dataset(spec, filt, records, timing, *, trials, seed=None, k=None, created=None, noise=None):
    """All runs as a CF-1.10 ``xarray.Dataset``: dims (strategy, true_pair, trial) and
    ``push`` (1..T) or ``step`` (0..T, 0 = prior), plus hypothesis, xy, action_index.

    Every variable and coordinate carries ``long_name`` (numeric ones ``units``); the
    global attributes hold the run's settings (study, seed, trials, steps, k, noise, grid,
    strategies), the mechppl version and the creation date (``created``, ISO 8601 UTC;
    default now).
    """
    import xarray as xr

    strategies = list(records)
    P, H = len(spec.pairs), len(filt.hypothesis_names)
    names = list(filt.hypothesis_names)

    def stack(field, shape_tail):
        arr = np.stack([np.asarray(getattr(records[s], field)) for s in strategies])
        return arr.reshape((len(strategies), P, trials) + shape_tail)

    T = records[strategies[0]].action.shape[1]
    A = records[strategies[0]].valid.shape[2]
    post = stack("posterior", (T + 1, H))
    le = stack("log_evidence", (T + 1, H))
    idx = np.arange(P)[None, :, None, None]
    p_true = np.take_along_axis(post, np.broadcast_to(idx, post.shape[:4])[..., None], axis=-1)[
        ..., 0
    ]
    step_time = np.array([timing[s]["seconds_per_step"] for s in strategies])
    push, step = (*_RUN, "push"), (*_RUN, "step")
    ds = xr.Dataset(
        {
            "action": (push, stack("action", (T,))),
            "target": ((*push, "xy"), stack("targets", (T, 2))),
            "valid": ((*push, "action_index"), stack("valid", (T, A))),
            "observation": ((*push, "xy"), stack("observations", (T, 2))),
            "true_handle": ((*push, "xy"), stack("true_handles", (T, 2))),
            "posterior": ((*step, "hypothesis"), post),
            "log_evidence": ((*step, "hypothesis"), le),
            "p_true": (step, p_true),
            "map_pair": (step, post.argmax(-1)),
            "p_map": (step, post.max(-1)),
            "step_time": (
                push,
                np.broadcast_to(
                    step_time[:, None, None, None], (len(strategies), P, trials, T)
                ).copy(),
            ),
        },
        coords={
            "strategy": strategies,
            "true_pair": names,
            "trial": np.arange(trials),
            "push": np.arange(1, T + 1),
            "step": np.arange(T + 1),
            "hypothesis": names,
            "xy": ["x", "y"],
            "action_index": np.arange(A),
        },
    )
    for name, attrs in VARIABLE_ATTRS.items():
        ds[name].attrs.update(attrs)
    version = package_version()
    if created is None:
        created = datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat()
    noise = noise or study_noise()
    world, grid = noise.world, grid_of(filt)
    fs = noise.filter

    settings = {
        "study": spec.name,
        "seed": -1 if seed is None else int(seed),
        "trials": int(trials),
        "steps": int(T),
        "k": -1 if k is None else int(k),
        "strategies": ", ".join(strategies),
        "action_set": spec.action_set.mode,
        "pairs": int(P),
        "cells": int(grid.n_cells),
        "resolution_m": grid.resolution,
        "margin_m": grid.margin,
        "noise_setting": noise.name,
        "world_sigma_trans_m": float(world.sigma_trans),
        "world_sigma_obs_m": float(world.sigma_obs),
        "filter_sigma_trans_m": float(noise.learned_sigma_trans if fs is None else fs.sigma_trans),
        # learned noise: -1 here, the grid in filter_learned_sigma_obs_m
        "filter_sigma_obs_m": -1.0 if fs is None else float(fs.sigma_obs),
        "filter_learned_sigma_obs_m": ", ".join(f"{v:g}" for v in noise.learned_sigma_obs),
    }
    ds.attrs.update(
        {
            "Conventions": "CF-1.10",
            "title": f"mechppl study {spec.name}: grid-filter identification of the thesis's "
            "mechanisms",
            "source": f"mechppl {version} (mechppl.studies.thesis.run_study)",
            "references": "Interactive Bayesian Identification of Kinematic Mechanisms "
            "(MIT, 2015), " + ("section 3.6.3" if spec.name == "thesis-3.6" else "section 3.5"),
            "history": f"{created} mechppl {version}: run_study({spec.name!r}, seed={seed}, "
            f"trials={trials}, steps={T}, k={k})",
            "date_created": created,
            "mechppl_version": version,
            **settings,
            "noise": f"{noise.name}: world sigma_trans {world.sigma_trans} m, sigma_obs "
            f"{world.sigma_obs} m; filter "
            + (
                f"sigma_trans {fs.sigma_trans} m, sigma_obs {fs.sigma_obs} m"
                if fs is not None
                else f"sigma_trans {noise.learned_sigma_trans} m, sigma_obs learned over "
                f"{len(noise.learned_sigma_obs)} values"
            ),
            "step_time_note": "amortised: batched run time / (runs * steps) [s]",
            "step_note": "step 0 is the prior; step t is after t actions (pushes 1..t)",
        }
    )
    return ds


def write_outputs(out, ds, summary: dict, *, figures: bool = True) -> list[str]:
    """Write ``results.nc``, ``summary.json``, ``table.md`` and (``figures``) the figures
    into ``out``, each atomically; returns the names written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_netcdf(ds, out / "results.nc")
    written = ["results.nc"]
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    write_text(out / "table.md", format_table(summary) + "\n")
    written += ["summary.json", "table.md"]
    if figures:
        written += [p.name for p in plot_posteriors(ds, out)]
        written.append(plot_strategies(ds, out).name)
        written.append(plot_reliability(summary, out).name)
    return sorted(written)


def _short(name: str) -> str:
    return str(name).split("/")[-1]


def posterior_figure(ds, strategy: str):
    """Mean posterior of every pair over steps, one panel per true pair (thesis Figs. 3-4
    to 3-10), for one strategy; one legend outside the panels. A pyplot-free Figure."""
    from matplotlib.ticker import MaxNLocator

    from mechppl.plotting import new_figure

    names = list(ds.hypothesis.values)
    P = ds.sizes["true_pair"]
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
        ax.set_title(f"true: {_short(ds.true_pair.values[p])}", fontsize=9)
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


def plot_posteriors(ds, out: Path) -> list[Path]:
    """One figure per strategy, ``posterior_<strategy>.png`` in ``out``; returns paths."""
    from mechppl.plotting import save_figure

    return [
        save_figure(posterior_figure(ds, str(s)), Path(out) / f"posterior_{s}.png", dpi=110)
        for s in ds.strategy.values
    ]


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
    from matplotlib.ticker import MaxNLocator

    from mechppl.plotting import new_figure, outside_legend

    strategies = [str(s) for s in ds.strategy.values]
    S, P = len(strategies), ds.sizes["true_pair"]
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
    runs = ds.sizes["true_pair"] * ds.sizes["trial"]
    ax.set_title(f"{ds.attrs['study']}: mean ± s.e. over {runs} runs per strategy", fontsize=10)
    outside_legend(ax, fontsize=8)
    mean_pt = ds.p_true.mean("trial")
    pairs = [_short(n) for n in ds.true_pair.values]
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


def plot_strategies(ds, out: Path) -> Path:
    """``strategies.png`` in ``out`` (:func:`strategies_figure`); returns the path."""
    from mechppl.plotting import save_figure

    return save_figure(strategies_figure(ds), Path(out) / "strategies.png", dpi=110)


def reliability_study_figure(summary: dict):
    """``reliability.png``: the pooled reliability diagram of every strategy."""
    from mechppl.analysis.calibration import Reliability, reliability_figure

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


def plot_reliability(summary: dict, out: Path) -> Path:
    """``reliability.png`` in ``out`` (:func:`reliability_study_figure`); returns the path."""
    from mechppl.plotting import save_figure

    return save_figure(reliability_study_figure(summary), Path(out) / "reliability.png", dpi=110)
