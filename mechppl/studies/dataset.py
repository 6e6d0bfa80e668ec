"""A study's one dataset and its generic summary (``docs/studies.md``).

:func:`to_dataset` turns a study's batches (each ``(M, trials of the batch, ...)``) into one
CF-1.10 ``xarray.Dataset``, the schema of every study's ``results.nc``; its CF attributes
are :data:`VARIABLE_ATTRS` (a reporter's own variables bring their own).
:func:`summarise` is the generic ``summary.json``. ArviZ reads the posteriors through
:func:`to_inference_data`.
"""

from __future__ import annotations

import jax
import numpy as np
import xarray as xr
from scipy.special import logsumexp

from mechppl.analysis.calibration import log_score, reliability
from mechppl.io import package_version
from mechppl.studies.build import BuiltStudy
from mechppl.studies.config import StudyConfig

VARIABLE_ATTRS = {
    "strategy": {"long_name": "action-selection strategy"},
    "true_mechanism": {"long_name": "true mechanism of the simulated world"},
    "true_type": {"long_name": "mechanism type of the true mechanism"},
    "true_hypothesis": {
        "long_name": "index (into hypothesis) of the hypothesis equal to the true mechanism, "
        "-1 if none",
        "units": "1",
    },
    "trial": {"long_name": "trial number per strategy and true mechanism", "units": "1"},
    "push": {
        "long_name": "action number (push t takes the belief from step t-1 to step t)",
        "units": "1",
    },
    "step": {"long_name": "number of actions taken (0 = prior)", "units": "1"},
    "hypothesis": {"long_name": "hypothesis of the filter (model-parameter pair or type)"},
    "hypothesis_type": {"long_name": "mechanism type of the hypothesis"},
    "type": {"long_name": "mechanism type among the hypotheses"},
    "xy": {"long_name": "workspace axis"},
    "action_index": {"long_name": "index of a candidate action", "units": "1"},
    "action": {"long_name": "index of the chosen candidate action", "units": "1"},
    "target": {"long_name": "commanded target of the gripper", "units": "m"},
    "valid": {
        "long_name": "candidate action keeps the target in the workspace (1) or not (0)",
        "units": "1",
    },
    "observation": {"long_name": "observed handle position", "units": "m"},
    "observed_orientation": {
        "long_name": "observed grasp orientation, unit quaternion (w, x, y, z), relative to "
        "the grasp's start",
        "units": "1",
    },
    "true_handle": {"long_name": "noise-free handle position of the true mechanism", "units": "m"},
    "posterior": {"long_name": "posterior probability of the hypothesis", "units": "1"},
    "log_evidence": {
        "long_name": "log evidence (natural log) of the hypothesis: log p(observations | "
        "hypothesis)",
        "units": "1",
    },
    "log_prior": {"long_name": "log prior probability of the hypothesis", "units": "1"},
    "type_posterior": {"long_name": "posterior probability of the type", "units": "1"},
    "log_type_evidence": {
        "long_name": "log evidence of the type: log p(observations | type), the prior "
        "over its hypotheses marginalised",
        "units": "1",
    },
    "p_true_type": {"long_name": "posterior probability of the true type", "units": "1"},
    "p_true": {
        "long_name": "posterior probability of the true hypothesis (NaN if the true "
        "mechanism is no hypothesis)",
        "units": "1",
    },
    "map_hypothesis": {
        "long_name": "index (into hypothesis) of the maximum a posteriori hypothesis",
        "units": "1",
    },
    "p_map": {
        "long_name": "posterior probability of the maximum a posteriori hypothesis",
        "units": "1",
    },
}


def _stack(cfg, results, field):
    """(S, M, trials, ...) of one field from the batch results."""
    per = []
    for si in range(len(cfg.strategies)):
        bs = sorted((b for b in results if b.strategy_index == si), key=lambda b: b.t0)
        per.append(np.concatenate([results[b][field] for b in bs], axis=1))
    return np.stack(per)


def _logsumexp(x, axis):
    with np.errstate(invalid="ignore", divide="ignore"):
        return logsumexp(x, axis=axis)


def to_dataset(cfg, built: BuiltStudy, results: dict, *, config_text: str, version: str):
    """All runs as a CF-1.10 ``xarray.Dataset``: dims (strategy, true_mechanism, trial)
    with ``step`` (0..T, 0 = prior) or ``push`` (1..T), plus hypothesis, type, xy,
    action_index. Deterministic: a resumed or Dask study gives an identical dataset (no
    wall times or dates in it; those are in ``summary.json``)."""

    post = _stack(cfg, results, "posterior").astype(np.float64)  # (S, M, N, T+1, H)
    le = _stack(cfg, results, "log_evidence").astype(np.float64)
    S, M, N, T1, H = post.shape
    with np.errstate(divide="ignore"):
        log_prior = np.log(post[0, 0, 0, 0])  # every run starts from the filter's prior
    htypes = list(built.hypothesis_types)
    types = list(dict.fromkeys(htypes))
    member = np.array([[ht == t for ht in htypes] for t in types])  # (K, H)
    joint = le + log_prior  # log p(o, h)
    lte = np.stack(
        [
            _logsumexp(np.where(member[k], joint, -np.inf), -1)
            - _logsumexp(np.where(member[k], log_prior, -np.inf), -1)
            for k in range(len(types))
        ],
        -1,
    )  # (S, M, N, T+1, K)
    tpost = post @ member.T.astype(post.dtype)
    true_types = [m.kind.name for m in built.truths]
    tidx = np.array([types.index(t) if t in types else -1 for t in true_types])
    p_true_type = np.where(
        (tidx >= 0)[None, :, None, None],
        np.take_along_axis(tpost, np.maximum(tidx, 0)[None, :, None, None, None], -1)[..., 0],
        0.0,
    )
    th = np.asarray(built.true_hypothesis)
    p_true = np.where(
        (th >= 0)[None, :, None, None],
        np.take_along_axis(post, np.maximum(th, 0)[None, :, None, None, None], -1)[..., 0],
        np.nan,
    )
    targets = _stack(cfg, results, "targets")  # (S, M, N, T, D), D = 2, or 3 in space
    obs = _stack(cfg, results, "observations")  # (S, M, N, T, D [+ 4]): + the grasp's quaternion
    run, push, step = ("strategy", "true_mechanism", "trial"), None, None
    push = (*run, "push")
    D = targets.shape[-1]
    extra = {}
    if obs.shape[-1] == D + 4:  # the orientation observed: its own variable
        extra["observed_orientation"] = ((*push, "wxyz"), obs[..., D:])
        obs = obs[..., :D]
    step = (*run, "step")
    ds = xr.Dataset(
        {
            "action": (push, _stack(cfg, results, "action").astype(np.int32)),
            "target": ((*push, "xy"), targets),
            "valid": ((*push, "action_index"), _stack(cfg, results, "valid").astype(np.int8)),
            "observation": ((*push, "xy"), obs),
            **extra,
            "true_handle": ((*push, "xy"), _stack(cfg, results, "true_handles")),
            "posterior": ((*step, "hypothesis"), post),
            "log_evidence": ((*step, "hypothesis"), le),
            "log_prior": (("hypothesis",), log_prior),
            "type_posterior": ((*step, "type"), tpost),
            "log_type_evidence": ((*step, "type"), lte),
            "p_true_type": (step, p_true_type),
            "p_true": (step, p_true),
            "map_hypothesis": (step, post.argmax(-1).astype(np.int32)),
            "p_map": (step, post.max(-1)),
        },
        coords={
            "strategy": list(cfg.strategies),
            "true_mechanism": list(built.truth_names),
            "true_type": ("true_mechanism", true_types),
            "true_hypothesis": ("true_mechanism", th.astype(np.int32)),
            "trial": np.arange(N),
            "push": np.arange(1, T1),
            "step": np.arange(T1),
            "hypothesis": list(built.hypothesis_names),
            "hypothesis_type": ("hypothesis", htypes),
            "type": types,
            "xy": ["x", "y", "z"][: targets.shape[-1]],
            **({"wxyz": ["w", "x", "y", "z"]} if extra else {}),
            "action_index": np.arange(ds_actions(results)),
        },
    )
    for name, attrs in VARIABLE_ATTRS.items():
        if name in ds:
            ds[name].attrs.update(attrs)
    f = cfg.filter
    ds.attrs.update(
        {
            "Conventions": "CF-1.10",
            "title": f"mechppl study {cfg.study.name}"
            + (f": {cfg.study.title}" if cfg.study.title else ""),
            "source": f"mechppl {version} (mechppl.studies.runner)",
            "references": "Interactive Bayesian Identification of Kinematic Mechanisms (MIT, 2015)",
            "comment": "step 0 is the prior; step t is after t actions (pushes 1..t)",
            "mechppl_version": version,
            "study": cfg.study.name,
            "config": config_text,
            "config_canonical": cfg.canonical(),
            "config_digest": cfg.digest(),
            "filter_kind": f.kind,
            "strategies": ", ".join(cfg.strategies),
            "action_set": cfg.actions.set,
            "seed": int(cfg.run.seed),
            "trials": int(cfg.run.trials),
            "steps": int(cfg.run.steps),
            "key_scheme": cfg.run.keys,
            "world_sigma_trans_m": float(built.world_noise.sigma_trans),
            "world_sigma_obs_m": float(built.world_noise.sigma_obs),
            "world_bias": float(cfg.world.bias),
            "world_kind": cfg.world.kind,
            "world_physics": cfg.world.physics or "none",
            "filter_sigma_trans_m": -1.0
            if built.filter_noise is None
            else float(built.filter_noise.sigma_trans),
            "filter_sigma_obs_m": -1.0
            if built.filter_noise is None
            else float(built.filter_noise.sigma_obs),
        }
    )
    return ds


def ds_actions(results: dict) -> int:
    """A (number of candidate actions) from any batch."""
    return next(iter(results.values()))["valid"].shape[-1]


def to_inference_data(ds):
    """The study's posteriors as ArviZ ``InferenceData``: group ``posterior`` with
    ``p_hypothesis`` (the posterior over hypotheses) and ``log_type_evidence``, the trials
    as draws of one chain (dims chain, draw, strategy, true_mechanism, step, ...), so
    ``arviz.summary(idata, kind="stats")`` gives their spread over trials. From a file:
    ``to_inference_data(xarray.open_dataset(OUT / "results.nc"))``."""
    import arviz as az  # lazy: arviz takes seconds to import and only this function needs it

    return az.InferenceData(posterior=_posterior_group(ds))


def _posterior_group(ds):

    def draws(v):
        return v.rename(trial="draw").expand_dims(chain=[0]).transpose("chain", "draw", ...)

    g = xr.Dataset(
        {
            "p_hypothesis": draws(ds.posterior),
            "log_type_evidence": draws(ds.log_type_evidence),
        }
    )
    g.attrs = {"mechppl_version": ds.attrs["mechppl_version"], "study": ds.attrs["study"]}
    return g


def log_bayes_factors(ds):
    """log K (natural log) of the true type against each rival type, per run and step:
    ``log p(o | true type) - log p(o | rival)`` from ``log_type_evidence``; dims
    (strategy, true_mechanism, trial, step, rival); NaN for the true type itself and
    where the true type is no hypothesis."""
    lte = ds.log_type_evidence  # (S, M, N, T+1, K)
    types = list(ds["type"].values)
    tidx = np.array([types.index(t) if t in types else -1 for t in ds.true_type.values])
    v = lte.values
    true = np.take_along_axis(v, np.maximum(tidx, 0)[None, :, None, None, None], -1)
    out = true - v
    out = np.where((tidx >= 0)[None, :, None, None, None], out, np.nan)
    mask = np.arange(len(types))[None, :] == tidx[:, None]  # (M, K)
    out = np.where(mask[None, :, None, None, :], np.nan, out)
    da = lte.copy(data=out).rename(type="rival")
    da.attrs = {
        "long_name": "log Bayes factor of the true type against the rival type",
        "units": "1",
    }
    return da


# --- summary and files --------------------------------------------------------------------


def _AT(T: int) -> list[tuple[str, int]]:
    """The summary's fixed steps: after 5 and 10 actions where the runs have them, and the
    final step."""
    return [(f"after_{t}", t) for t in (5, 10) if t <= T] + [("final", T)]


def summarise(ds, cfg: StudyConfig, built: BuiltStudy, results: dict) -> dict:
    """Per-strategy numbers (JSON-ready): P(true type) and, where every true mechanism is a
    hypothesis, P(true) after 5 and 10 actions (where ``steps`` reaches them), at the final
    step and by step; P(MAP); type errors at the
    end; the calibration of the type forecasts (ECE over steps 1..T, mean -log P(true
    type)); the batches' wall times."""

    T = cfg.run.steps
    types = list(ds["type"].values)
    tidx = np.array([types.index(t) if t in types else -1 for t in ds.true_type.values])
    has_true = bool(np.all(np.asarray(built.true_hypothesis) >= 0))
    out = {
        "study": cfg.study.name,
        "title": cfg.study.title,
        "config_digest": cfg.digest(),
        "mechppl_version": package_version(),
        "filter": cfg.filter.kind,
        "hypotheses": list(built.hypothesis_names),
        "true_mechanisms": list(built.truth_names),
        "trials": cfg.run.trials,
        "steps": T,
        "seed": cfg.run.seed,
        "key_scheme": cfg.run.keys,
        "world": cfg.world.kind
        + (f" ({cfg.world.physics} physics, MuJoCo)" if cfg.world.kind == "physics" else ""),
        "device": str(jax.devices()[0]),
        "strategies": {},
    }
    N, M = cfg.run.trials, len(built.truths)
    for si, s in enumerate(cfg.strategies):
        sel = ds.isel(strategy=si)
        ptt = sel.p_true_type.values.reshape(M * N, T + 1)
        tpost = sel.type_posterior.values.reshape(M * N, T + 1, len(types))
        truth = np.repeat(tidx, N)
        final_type = tpost[:, -1].argmax(-1)
        wrong = final_type != truth
        secs = [float(results[b]["seconds"]) for b in results if b.strategy_index == si]
        v = {"runs": int(M * N)}
        pmap = sel.p_map.values.reshape(-1, T + 1)
        for label, t in _AT(T):
            v[f"p_true_type_{label}"] = float(ptt[:, t].mean())
            v[f"p_map_{label}"] = float(pmap[:, t].mean())
        v.update(
            {
                "p_true_type_by_step": [float(x) for x in ptt.mean(0)],
                "p_map_by_step": [float(x) for x in pmap.mean(0)],
            }
        )
        v |= {
            "type_errors": int(wrong.sum()),
            "type_errors_per_100": float(100 * wrong.mean()),
            "misclassified": [
                {
                    "true": str(built.truth_names[r // N]),
                    "trial": int(r % N),
                    "chosen_type": types[int(final_type[r])],
                }
                for r in np.nonzero(wrong)[0][:50]
            ],
            "batch_seconds": float(sum(secs)),
        }
        if bool(np.all(tidx >= 0)):
            pooled = tpost[:, 1:].reshape(-1, len(types))
            pooled_truth = np.repeat(truth, T)
            nt = len(built.hypothesis_names)  # a type's probability sums its pairs'
            v["type_ece"] = reliability(pooled, pooled_truth, n_terms=nt).ece
            v["type_log_score"] = log_score(pooled, pooled_truth, n_terms=nt)
        if has_true:
            pt = sel.p_true.values.reshape(M * N, T + 1)
            final = sel.map_hypothesis.values.reshape(M * N, T + 1)[:, -1]
            true_h = np.repeat(np.asarray(built.true_hypothesis), N)
            for label, t in _AT(T):
                v[f"p_true_{label}"] = float(pt[:, t].mean())
            v["p_true_by_step"] = [float(x) for x in pt.mean(0)]
            v["errors"] = int((final != true_h).sum())
        out["strategies"][s] = v
    return out
