"""The saved configuration of an :class:`~mechppl.app.identifier.Identifier`'s filter and
action set: :func:`filter_config` writes a filter as JSON-ready data (through
:func:`~mechppl.inference.spec.spec_of`), :func:`filter_from_config` validates such data and
rebuilds the equal filter; a filter whose options the configuration cannot record (a custom
prior, controller or grid cells) is refused with ``ValueError``."""

from __future__ import annotations

import math
import warnings

import numpy as np

from mechppl.actions import ACTION_SETS, ActionSet, get_action_set
from mechppl.inference.smc import RELIABLE_MIN_ESS
from mechppl.inference.spec import FilterSpec, build_filter, kind_of, spec_of
from mechppl.models import Mechanism, Noise, get_type
from mechppl.models.observation import Disc, Gaussian


def _observation_config(obs, noise) -> dict:
    from mechppl.models.pose import Pose

    if isinstance(obs, Pose):  # the orientation's σ_rot [°] recorded only when observed
        cfg = _observation_config(obs.position, noise)
        return cfg | ({"orientation_sigma_deg": obs.sigma_deg} if obs.orientation else {})

    if isinstance(obs, Disc):
        return {"model": "disc", "radius": float(obs.radius)}
    return {"model": "gaussian", "sigma": float(noise.sigma_obs if obs is None else obs.sigma)}


def _observation_from(cfg):

    if not isinstance(cfg, dict) or cfg.get("model") not in ("gaussian", "disc"):
        raise ValueError(f"observation must be {{'model': 'gaussian'|'disc', ...}}; got {cfg!r}")
    if cfg["model"] == "disc":
        return Disc(_float(cfg.get("radius"), "observation.radius"))
    pos = Gaussian(_float(cfg.get("sigma"), "observation.sigma"))
    if "orientation_sigma_deg" not in cfg:
        return pos
    from mechppl.models.pose import Pose

    return Pose(pos, sigma_deg=_float(cfg["orientation_sigma_deg"], "orientation_sigma_deg"))


def _float(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{what} must be a number; got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite; got {v!r}")
    return v


def _noise_from(v, what="noise"):

    if not isinstance(v, list) or len(v) != 2:
        raise ValueError(f"{what} must be [sigma_trans, sigma_obs]; got {v!r}")
    return Noise(_float(v[0], f"{what}[0]"), _float(v[1], f"{what}[1]"))


#: the filter kinds a saved identifier records
SAVED_KINDS = ("particle", "grid", "quadrature")


def filter_config(filt) -> dict:
    """A JSON-ready description that :func:`filter_from_config` rebuilds ``filt`` from:
    the recordable part of its :class:`~mechppl.inference.spec.FilterSpec`.

    Raises:
        ValueError: the filter has options the description cannot record (a custom prior,
            controller, grid cells or θ grids, ...): rebuilding would give another filter.
    """

    from mechppl.inference.noise_marginal import NoiseMarginal

    if isinstance(filt, NoiseMarginal):  # learned noise: one component and the levels
        cfg = {
            "kind": "learned",
            "component": filter_config(filt.components[0]),
            "levels": [list(lv) for lv in filt.levels],
            "log_weights": list(filt.log_weights),
        }
        if filter_from_config(cfg) != filt:
            raise ValueError(
                "this learned-noise filter has options a saved identifier cannot record"
            )
        return cfg
    try:
        kind = kind_of(filt)
    except ValueError:
        kind = None
    if kind not in SAVED_KINDS:
        raise ValueError(
            f"an Identifier can save a ParticleBank, GridFilter or QuadratureFilter; got "
            f"{type(filt).__name__}"
        )
    s = spec_of(filt, verify=False)  # filter_from_config(cfg) == filt is checked below
    cfg = {"kind": kind}
    if kind == "particle":
        cfg |= {
            "types": [k.name for k in s.hypotheses],
            "n_particles": s.n_particles,
            "noise": list(s.noise),
            "resampling": s.resampling,
            "ess_threshold": s.ess_threshold,
            "type_prior": None if s.prior is None else list(s.prior),
            "observation": _observation_config(s.observation, s.noise),
            "dtype": s.dtype,
            "proposal": s.proposal,
            "rejuvenation": s.rejuvenation,
            "history": s.history,
            "reliable_ess": s.reliable_ess,
            "reliable_min_ess": s.reliable_min_ess,
        }
    elif kind == "grid":
        cfg |= {
            "hypotheses": [
                {
                    "type": m.kind.name,
                    "theta": [float(v) for v in np.asarray(m.theta)],
                    "label": m.label,
                }
                for m in s.hypotheses
            ],
            "noise": list(s.noise),
            "resolution": s.resolution,
            "margin": s.margin,
            "prior": list(s.prior),
            "transition": s.transition,
            "observation": _observation_config(s.observation, s.noise),
        }
    else:
        cfg |= {"types": [k.name for k in s.hypotheses], "noise": list(s.noise), "nodes": s.nodes}
    if filter_from_config(cfg) != filt:
        raise ValueError(
            f"this {type(filt).__name__} has options a saved identifier cannot record (a "
            "custom prior, controller, grid cells or θ grids, or a newer option): build it "
            "from plain options to save it"
        )
    return cfg


def filter_from_config(cfg: dict):
    """Rebuild a filter from :func:`filter_config`'s description (ValueError if malformed):
    ``build_filter`` of the :class:`~mechppl.inference.spec.FilterSpec` it records."""
    if not isinstance(cfg, dict):
        raise ValueError(f"the filter configuration must be an object; got {type(cfg).__name__}")
    kind = cfg.get("kind")
    if kind == "learned":
        return _learned_from_config(cfg)
    try:
        if kind == "particle":
            types = tuple(get_type(t) for t in _names(cfg.get("types")))
            n = cfg.get("n_particles")
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 10**7:
                raise ValueError(f"n_particles must be an integer in 1..1e7; got {n!r}")
            tp = cfg.get("type_prior")
            if tp is not None:
                if not isinstance(tp, list):
                    raise ValueError(f"type_prior must be a list or null; got {tp!r}")
                tp = tuple(_float(v, "type_prior") for v in tp)
            spec = FilterSpec(
                "particle",
                types,
                noise=_noise_from(cfg.get("noise")),
                n_particles=n,
                resampling=_str(cfg.get("resampling"), "resampling"),
                ess_threshold=_float(cfg.get("ess_threshold"), "ess_threshold"),
                prior=tp,
                observation=_observation_from(cfg.get("observation")),
                dtype=_str(cfg.get("dtype"), "dtype"),
                # absent in files written before these options were recorded
                proposal=_str(cfg.get("proposal", "bootstrap"), "proposal"),
                rejuvenation=_rejuvenation_from(cfg.get("rejuvenation")),
                history=_history_from(cfg.get("history", 16)),
                reliable_ess=_float(cfg.get("reliable_ess", 0.01), "reliable_ess"),
                reliable_min_ess=_float(
                    cfg.get("reliable_min_ess", RELIABLE_MIN_ESS), "reliable_min_ess"
                ),
            )
        elif kind == "grid":
            hyps = cfg.get("hypotheses")
            if not isinstance(hyps, list) or not hyps or len(hyps) > 1000:
                raise ValueError("hypotheses must be a non-empty list (at most 1000)")
            mechs = []
            for i, h in enumerate(hyps):
                if not isinstance(h, dict) or not isinstance(h.get("theta"), list):
                    raise ValueError(f"hypotheses[{i}] must be {{type, theta, label}}")
                theta = tuple(_float(v, f"hypotheses[{i}].theta") for v in h["theta"])
                label = h.get("label", "")
                mechs.append(
                    Mechanism(
                        get_type(_str(h.get("type"), "type")),
                        theta,
                        label=label if isinstance(label, str) else "",
                    )
                )
            prior = cfg.get("prior")
            if prior is not None:
                if not isinstance(prior, list):
                    raise ValueError(f"prior must be a list or null; got {prior!r}")
                prior = [_float(v, "prior") for v in prior]
            res = _float(cfg.get("resolution"), "resolution")
            margin = _float(cfg.get("margin"), "margin")
            if not (1e-3 <= res <= 1.0) or not (0.0 <= margin <= 1.0):
                raise ValueError(f"resolution {res} or margin {margin} out of range")
            spec = FilterSpec(
                "grid",
                tuple(mechs),
                noise=_noise_from(cfg.get("noise")),
                resolution=res,
                margin=margin,
                prior=prior,
                transition=_str(cfg.get("transition"), "transition"),
                observation=_observation_from(cfg.get("observation")),
            )
        elif kind == "quadrature":
            types = tuple(_names(cfg.get("types")))
            nodes = cfg.get("nodes")
            if isinstance(nodes, bool) or not isinstance(nodes, int) or not 1 <= nodes <= 4096:
                raise ValueError(f"nodes must be an integer in 1..4096; got {nodes!r}")
            spec = FilterSpec("quadrature", types, noise=_noise_from(cfg.get("noise")), nodes=nodes)
        else:
            raise ValueError(f"unknown filter kind {kind!r}; choose particle, grid or quadrature")
        with warnings.catch_warnings():  # the grid's resolution warning: given when first made
            if kind == "grid":
                warnings.simplefilter("ignore", UserWarning)
            return build_filter(spec)
    except (TypeError, KeyError, AttributeError) as err:
        raise ValueError(f"bad filter configuration: {err}") from None


def _names(types) -> list:
    if not isinstance(types, list) or not all(isinstance(t, str) for t in types):
        raise ValueError(f"types must be a list of names; got {types!r}")
    return types


def _rejuvenation_from(v):
    if v is None:
        return None
    return _str(v, "rejuvenation")


def _history_from(v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
        raise ValueError(f"history must be an integer in 1..100000; got {v!r}")
    return int(v)


def _str(v, what: str) -> str:
    if not isinstance(v, str):
        raise ValueError(f"{what} must be a string; got {v!r}")
    return v


def _action_set_config(action_set):

    for name, a in ACTION_SETS.items():
        if action_set.mode == a.mode and np.array_equal(action_set.vectors, a.vectors):
            return name
    return {"mode": action_set.mode, "vectors": np.asarray(action_set.vectors).tolist()}


def _action_set_from(v):

    if isinstance(v, str):
        return get_action_set(v)
    if isinstance(v, dict):
        rows = v.get("vectors")
        width = len(rows[0]) if isinstance(rows, list) and rows and isinstance(rows[0], list) else 0
        if width not in (2, 3) or not all(isinstance(r, list) and len(r) == width for r in rows):
            raise ValueError(
                "action_set.vectors must be a list of [x, y] pairs, or in 3-D of [x, y, z] "
                "triples (the workspace box)"
            )
        vec = np.asarray([[_float(x, "action_set.vectors") for x in r] for r in rows])
        return get_action_set(ActionSet(_str(v.get("mode"), "action_set.mode"), vec))
    raise ValueError(
        f"action_set must be a name (e.g. 'relative', 'relative-3d', 'absolute-3d') or "
        f"{{mode, vectors}}; got {v!r}"
    )


# ------------------------------------------------------------------ the object


def _learned_from_config(cfg: dict):
    """Learned noise (a ``NoiseMarginal``) from ``{"component", "levels", "log_weights"}``:
    the component's configuration rebuilt at each (σ_trans, σ_obs) level."""
    from mechppl.inference.noise_marginal import NoiseMarginal

    comp, levels, lw = cfg.get("component"), cfg.get("levels"), cfg.get("log_weights")
    if not isinstance(comp, dict) or comp.get("kind") == "learned":
        raise ValueError("a learned filter's component must be a filter configuration")
    if not isinstance(levels, list) or not levels or not isinstance(lw, list):
        raise ValueError(
            "a learned filter needs levels [[sigma_trans, sigma_obs], ...] and log_weights"
        )
    if len(lw) != len(levels):
        raise ValueError(f"need {len(levels)} log_weights; got {len(lw)}")
    comps = []
    for i, lv in enumerate(levels):
        nz = _noise_from(lv, f"levels[{i}]")
        c = dict(comp, noise=list(nz))
        if (
            isinstance(comp.get("observation"), dict)
            and comp["observation"].get("model") == "gaussian"
        ):
            c["observation"] = {"model": "gaussian", "sigma": nz.sigma_obs}
        comps.append(filter_from_config(c))
    st = len({lv[0] for lv in levels}) > 1
    labels = tuple(
        f"sigma_trans={a:g},sigma_obs={b:g}" if st else f"sigma_obs={b:g}" for a, b in levels
    )
    weights = tuple(_float(v, f"log_weights[{i}]") for i, v in enumerate(lw))
    return NoiseMarginal(tuple(comps), weights, labels)
