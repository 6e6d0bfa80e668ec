"""The online identifier: a thin object over the pure filters, for a robot's control loop
(``examples/robot_loop.py``, ``docs/ros2.md``).

::

    ident = mechppl.Identifier(filter="particle", strategy="racing", seed=0)
    while not done:
        target = ident.propose_action(gripper_position)   # (2,) [m], start frame
        observation = robot.push_to(target)               # the handle after the push
        ident.update(target, observation)
    ident.posterior()            # {"revolute": 0.97, ...}
    ident.estimate()             # the MAP type, its MAP hypothesis (a Mechanism), ...
    ident.predict(targets)       # where the handle will go for each candidate target
    ident.save("ident.npz"); mechppl.Identifier.load("ident.npz")

Everything random comes from one explicit PRNG key (``seed=`` or ``key=``):
:meth:`~Identifier.propose_action` and :meth:`~Identifier.update` each split it once;
:meth:`~Identifier.predict` draws from a key *folded* from it without advancing it, so
predicting changes nothing that follows. The work is the pure functions of the filters
(``filt.init``, ``filt.update``, ``filt.posterior``, ...) and of :mod:`mechppl.actions`
(``candidate_targets``, ``make_selector`` — any registered strategy), all jitted; the
object only holds the state, the key, the gripper estimate and the history.

**Saved state** (:meth:`~Identifier.save` / :meth:`~Identifier.load`): no pickle. One
``.npz`` file (a zip of ``.npy`` arrays, read with ``allow_pickle=False``) holding the
filter state's leaves, the key, the gripper position and the history, plus a member
``meta.json``: the format and its version, the package version, the filter's
configuration (what rebuilds it; a filter whose options the configuration cannot record
— a custom prior, controller or grid cells — is refused by ``save``), the strategy and the
action set. Loading checks every member (names, shapes, dtypes against the rebuilt
filter's state, values finite where they must be) and raises one ``ValueError`` for
anything malformed; a loaded identifier continues bit-identically (tested).
"""

from __future__ import annotations

import io
import json
import math
import warnings
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

#: What ``meta.json`` says this file is, and the layout's version.
FORMAT = "mechppl.Identifier"
FORMAT_VERSION = 1
#: Largest saved identifier read (uncompressed bytes of all members).
MAX_SAVED_BYTES = 2 * 2**30
_FOLD_PREDICT = 0x70726564  # "pred": predict()'s key is fold_in(key, this)
_FOLD_CHECK = 0x63686B21  # "chk!": summary(check=True)'s key is fold_in(key, this)
#: selectors made so far, shared by identifiers of equal filters (and by load())
_SELECTORS: dict = {}


class Estimate(NamedTuple):
    """:meth:`Identifier.estimate`'s answer.

    Attributes:
        type: the most probable mechanism type; probability: its posterior.
        mechanism: its most probable hypothesis (a :class:`~mechppl.models.Mechanism`):
            the MAP particle within the type (bank), the MAP pair (grid), the MAP θ cell
            (quadrature).
        mean: the weighted posterior mean of θ within the type (bank only, else ``None``).
    """

    type: str
    probability: float
    mechanism: object
    mean: object | None


class Summary(NamedTuple):
    """:meth:`Identifier.summary`'s answer: what a user reads, by the rule of
    ``mechppl identify`` (:func:`mechppl.app.identify.verdict_of`).

    Attributes:
        posterior, lo, hi: ``{type: value}`` the type posterior and its ``level`` interval
            (the bank: one run's Lee–Whiteley error bars propagated, widened to hold the
            estimate; the exact filters: lo = hi = posterior).
        unreliable: ``{type: bool}`` the bank's unreliable-evidence flags (all False for
            the exact filters).
        level: the interval's probability.
        parameters: the leading type's parameters (the bank), each ``{"map", "mean",
            "sd", "hdi_lo", "hdi_hi", "unit", "period"}`` on its circle in the MAP's branch
            (:func:`mechppl.inference.circular.summarise`); ``{}`` otherwise.
        checks: ``{type: ModelCheck}`` (``check=True``: the leading type's; else empty).
        explained, identified, verdict: as :class:`mechppl.app.identify.Identification`.
        text: the lines a user reads (the table with ``[unreliable]`` marks, the
            parameters, the verdict).
    """

    posterior: dict
    lo: dict
    hi: dict
    unreliable: dict
    level: float
    parameters: dict
    checks: dict
    explained: bool
    identified: bool
    verdict: str
    text: str


class Prediction(NamedTuple):
    """:meth:`Identifier.predict`'s answer for N targets.

    Attributes:
        mean: (N, 2) mean of the next observation under the belief's predictive [m].
        cov: (N, 2, 2) its covariance [m²].
        nominal: (N, H, 2) each hypothesis's noise-free prediction (its most probable
            state moved toward the target; what statistical racing compares) [m].
        hypotheses: (H,) the hypotheses' names.
    """

    mean: np.ndarray
    cov: np.ndarray
    nominal: np.ndarray
    hypotheses: tuple


# ------------------------------------------------------------ filter configurations
def _observation_config(obs, noise) -> dict:
    from mechppl.models.observation import Disc

    if isinstance(obs, Disc):
        return {"model": "disc", "radius": float(obs.radius)}
    return {"model": "gaussian", "sigma": float(noise.sigma_obs if obs is None else obs.sigma)}


def _observation_from(cfg):
    from mechppl.models.observation import Disc, Gaussian

    if not isinstance(cfg, dict) or cfg.get("model") not in ("gaussian", "disc"):
        raise ValueError(f"observation must be {{'model': 'gaussian'|'disc', ...}}; got {cfg!r}")
    if cfg["model"] == "disc":
        return Disc(_float(cfg.get("radius"), "observation.radius"))
    return Gaussian(_float(cfg.get("sigma"), "observation.sigma"))


def _float(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{what} must be a number; got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite; got {v!r}")
    return v


def _noise_from(v, what="noise"):
    from mechppl.models import Noise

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
    from mechppl.inference.spec import kind_of, spec_of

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
    from mechppl.inference.smc import RELIABLE_MIN_ESS
    from mechppl.inference.spec import FilterSpec, build_filter
    from mechppl.models import Mechanism, get_type

    if not isinstance(cfg, dict):
        raise ValueError(f"the filter configuration must be an object; got {type(cfg).__name__}")
    kind = cfg.get("kind")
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
    from mechppl.actions import ACTION_SETS

    for name, a in ACTION_SETS.items():
        if action_set.mode == a.mode and np.array_equal(action_set.vectors, a.vectors):
            return name
    return {"mode": action_set.mode, "vectors": np.asarray(action_set.vectors).tolist()}


def _action_set_from(v):
    from mechppl.actions import ActionSet, get_action_set

    if isinstance(v, str):
        return get_action_set(v)
    if isinstance(v, dict):
        rows = v.get("vectors")
        if not isinstance(rows, list) or not all(isinstance(r, list) and len(r) == 2 for r in rows):
            raise ValueError("action_set.vectors must be a list of [x, y] pairs")
        vec = np.asarray([[_float(x, "action_set.vectors") for x in r] for r in rows])
        return get_action_set(ActionSet(_str(v.get("mode"), "action_set.mode"), vec))
    raise ValueError(f"action_set must be a name or {{mode, vectors}}; got {v!r}")


# ------------------------------------------------------------------ the object
def _point(v, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be two numbers (x, y) [m]; got {v!r}") from None
    if a.shape != (2,):
        raise ValueError(f"{what} must have shape (2,) (x, y) [m]; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contains NaN or infinite values: {a}")
    return a


def _as_key(seed, key):
    import jax

    if key is None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer in 0..2**32-1; got {seed!r}")
        if not 0 <= int(seed) < 2**32:
            raise ValueError(f"seed must be an integer in 0..2**32-1; got {seed!r}")
        return np.asarray(jax.random.PRNGKey(int(seed)))
    if isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        impl = str(jax.random.key_impl(key))
        if "threefry" not in impl:
            raise ValueError(f"key must be a threefry key; got impl {impl}")
        key = jax.random.key_data(key)
    k = np.asarray(key)
    if k.shape != (2,) or k.dtype != np.uint32:
        raise ValueError(
            f"key must be jax.random.PRNGKey(seed) (uint32, shape (2,)) or jax.random.key(seed); "
            f"got {k.dtype} {k.shape}"
        )
    return k.copy()


class Identifier:
    """Identify a mechanism online, one push at a time (module docstring).

    Args:
        filter: ``"particle"`` (default: the particle bank over the six types),
            ``"grid"``, ``"quadrature"`` — built by :func:`mechppl.app.identify.make_filter`
            with ``filter_options`` (``types``, ``n_particles``, ``noise``,
            ``hypotheses``; a kind added with ``register_filter`` works too) — a
            :class:`~mechppl.inference.spec.FilterSpec` (built), or a filter object
            (``ParticleBank``, ``GridFilter``, ``QuadratureFilter``; any ``BeliefFilter``
            works online, but only these save).
        strategy: a registered action-selection strategy (:data:`mechppl.actions.STRATEGIES`:
            ``"random"``, ``"entropy"``, ``"racing"``, or one added with
            ``register_strategy``).
        seed: the PRNG seed (0..2³²−1), or ``key``: a ``jax.random.PRNGKey`` /
            ``jax.random.key`` (threefry) — explicit randomness, nothing global.
        action_set: ``"relative"`` (default: 8 pushes of 0.12 m from the gripper) or
            ``"absolute"`` (the 3×3 grid of targets), or an ``ActionSet``.
        k, over: the entropy strategy's options (:func:`mechppl.actions.select_action`).
        filter_options: passed to ``make_filter`` when ``filter`` is a name.

    Raises:
        ValueError: unknown filter, strategy, action set, or a bad seed/key.
    """

    def __init__(
        self,
        filter="particle",
        strategy: str = "racing",
        *,
        seed: int = 0,
        key=None,
        action_set="relative",
        k: int = 10,
        over: str = "hypothesis",
        **filter_options,
    ):
        import jax

        from mechppl.actions import check_strategy, get_action_set
        from mechppl.app.identify import make_filter
        from mechppl.inference.spec import FilterSpec, build_filter

        if isinstance(filter, str):
            filt = make_filter(filter, **filter_options)
        else:
            if filter_options:
                raise ValueError(
                    f"options {', '.join(filter_options)} go with a filter name, not an object"
                )
            filt = build_filter(filter) if isinstance(filter, FilterSpec) else filter
        self.filter = filt
        self.strategy = check_strategy(strategy)
        self.action_set = get_action_set(action_set)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be a positive integer; got {k!r}")
        self.k, self.over = int(k), over
        key = _as_key(seed, key)
        key, k0 = jax.random.split(key)
        self._key = np.asarray(key)
        self._state = filt.init(k0)
        self._position = np.zeros(2)
        self._targets: list[np.ndarray] = []
        self._observations: list[np.ndarray] = []
        self._selector = None

    # ---------------------------------------------------------------- plumbing
    def _next_key(self):
        import jax

        key, sub = jax.random.split(self._key)
        self._key = np.asarray(key)
        return sub

    def _dtype(self):
        import jax.numpy as jnp

        return jnp.dtype(getattr(self.filter, "dtype", None) or jnp.result_type(float))

    @property
    def state(self):
        """The filter's current state (a pytree; read-only by convention)."""
        return self._state

    @property
    def key(self) -> np.ndarray:
        """The current PRNG key data (uint32 (2,))."""
        return self._key.copy()

    @property
    def position(self) -> np.ndarray:
        """The gripper estimate [m]: the last observation (the origin before the first)."""
        return self._position.copy()

    @property
    def n_steps(self) -> int:
        return len(self._targets)

    def log(self):
        """The pushes so far as a :class:`~mechppl.logs.RobotLog` (``write_log`` it and
        ``mechppl identify`` re-runs them offline)."""
        from mechppl.logs import RobotLog

        if not self._targets:
            raise ValueError("no pushes yet: the log is empty")
        return RobotLog(np.array(self._targets), np.array(self._observations), None, "identifier")

    # ---------------------------------------------------------------- the loop
    def propose_action(self, position=None) -> np.ndarray:
        """The next target (2,) [m] in the start frame, chosen by the strategy.

        Args:
            position: the gripper's position (2,) [m] (relative actions start there;
                clipped to the workspace); default the last observation.

        Splits the identifier's key once.
        """
        import jax.numpy as jnp

        from mechppl.actions import candidate_targets, make_selector

        pos = self._position if position is None else _point(position, "position")
        if self._selector is None:  # one jitted selector per (filter, strategy, k, over)
            spec = (self.filter, self.strategy, self.k, self.over)
            if spec not in _SELECTORS:
                _SELECTORS[spec] = make_selector(*spec)
            self._selector = _SELECTORS[spec]
        targets, valid = candidate_targets(self.action_set, jnp.asarray(pos))
        a, _ = self._selector(self._next_key(), self._state, targets, valid)
        return np.asarray(targets[int(a)], dtype=float)

    def update(self, target, observation) -> None:
        """Take in one push: the commanded ``target`` (2,) [m] (in the workspace) and the
        handle position ``observation`` (2,) [m] observed after it.

        Splits the identifier's key once. Warns
        :class:`~mechppl.inference.NoHypothesisExplainsData` when no hypothesis explains
        this observation (the bank and the grid filter count them).

        Raises:
            ValueError: a malformed target or observation, or a target outside the
                workspace.
        """
        import jax.numpy as jnp

        from mechppl.domain import WORKSPACE_HALF_WIDTH, in_workspace
        from mechppl.logs import WORKSPACE_SLACK

        tg = _point(target, "target")
        ob = _point(observation, "observation")
        if not bool(in_workspace(tg, WORKSPACE_HALF_WIDTH + WORKSPACE_SLACK)):
            w = WORKSPACE_HALF_WIDTH
            raise ValueError(
                f"target ({tg[0]:.4g}, {tg[1]:.4g}) m is outside the workspace [-{w}, {w}]² m"
            )
        dt = self._dtype()
        self._state = self.filter.update(
            self._next_key(), self._state, jnp.asarray(tg, dt), jnp.asarray(ob, dt)
        )
        self._position = ob
        self._targets.append(tg)
        self._observations.append(ob)

    # ---------------------------------------------------------------- read-outs
    def hypothesis_posterior(self) -> dict:
        """Posterior over the filter's hypotheses, ``{name: probability}``."""
        p = np.asarray(self.filter.posterior(self._state), dtype=float)
        return dict(zip(self.filter.hypothesis_names, p.tolist(), strict=True))

    def posterior(self) -> dict:
        """Posterior over mechanism types, ``{type: probability}`` (a type's pairs summed
        for the grid filter)."""
        from mechppl.app.identify import type_names, type_posterior

        p = type_posterior(self.filter, np.asarray(self.filter.posterior(self._state)))
        return dict(zip(type_names(self.filter), p.tolist(), strict=True))

    def explains_data(self) -> bool:
        """Whether every observation so far is explained by some hypothesis (True for a
        filter that does not count; see ``diagnosis``)."""
        from mechppl.inference.base import CountsUnexplained

        counts = isinstance(self.filter, CountsUnexplained)
        return bool(self.filter.explains_data(self._state)) if counts else True

    def diagnosis(self) -> str:
        """The filter's one-line reading of the unexplained-data count ("" if none)."""
        from mechppl.inference.base import CountsUnexplained

        counts = isinstance(self.filter, CountsUnexplained)
        return self.filter.diagnosis(self._state) if counts else ""

    def estimate(self) -> Estimate:
        """The most probable type and its most probable hypothesis (see :class:`Estimate`)."""
        from mechppl.inference import GridFilter, ParticleBank, QuadratureFilter
        from mechppl.models import Mechanism

        post = self.posterior()
        best = max(post, key=post.get)
        filt, s = self.filter, self._state
        mean = None
        if isinstance(filt, ParticleBank):
            h = filt.hypothesis_names.index(best)
            tp = s.types[h]
            i = int(np.argmax(np.asarray(tp.log_w)))
            mech = Mechanism(
                filt.types[h],
                tuple(np.asarray(tp.theta[i], dtype=float)),
                label=f"MAP particle ({best})",
            )
            try:
                mean = filt.posterior_mean(s, best)
            except ValueError:  # a mean outside the type's valid θ (e.g. a latch's catch)
                mean = None
        elif isinstance(filt, GridFilter):
            p = np.asarray(filt.posterior(s), dtype=float)
            cand = [h for h, t in enumerate(filt.hypothesis_types) if t == best]
            mech = filt.hypotheses[max(cand, key=lambda h: p[h])]
        elif isinstance(filt, QuadratureFilter):
            i = filt.hypothesis_names.index(best)
            j = int(np.argmax(np.asarray(s.log_w[i])))
            mech = Mechanism(
                filt.kinds[i],
                tuple(np.asarray(filt.grids[i].theta[j], float)),
                label=f"MAP cell ({best})",
            )
        else:
            mech = None
        return Estimate(best, float(post[best]), mech, mean)

    def summary(self, level: float = 0.9, *, check: bool = False) -> Summary:
        """The posterior over types with its interval and unreliable flags, the leading
        type's parameters, and the verdict by ``mechppl identify``'s rule: "identified"
        only when the interval's lower bound clears
        :data:`~mechppl.app.identify.IDENTIFIED_LEVEL`, the model-quality check passes and no
        evidence is flagged unreliable; else "leading: … — not yet identified: …".

        Args:
            level: the posterior interval's probability.
            check: run the model-quality check of the leading type on the pushes so far
                (:func:`mechppl.app.identify.model_check`; one more jitted scan, on a key folded
                from the identifier's, so it changes nothing that follows). Without it the
                verdict is never "identified".
        """
        import jax
        import jax.numpy as jnp

        from mechppl.app.identify import (
            LEADING_MIN,
            _param_line,
            model_check,
            type_names,
            type_posterior,
            verdict_of,
        )
        from mechppl.inference import ParticleBank

        if not 0 < float(level) < 1:
            raise ValueError(f"level must be in (0, 1); got {level!r}")
        filt, st = self.filter, self._state
        names = type_names(filt)
        params = {}
        if isinstance(filt, ParticleBank):
            from mechppl.inference.evidence import (
                evidence_table,
                single_run_evidence,
                weighted_summary,
            )

            est = single_run_evidence(filt, st, level=float(level), warn=False)
            post, lo, hi = (
                np.asarray(a, float) for a in (est.posterior, est.posterior_lo, est.posterior_hi)
            )
            flags = np.asarray(est.unreliable, bool)
            table = evidence_table(est)
        else:
            post = type_posterior(filt, np.asarray(filt.posterior(st)))
            lo, hi, flags = post.copy(), post.copy(), np.zeros(len(names), bool)
            table = "\n".join(f"{t:<12} p = {post[k]:.4f} (exact)" for k, t in enumerate(names))
        order = [int(k) for k in np.argsort(-post, kind="stable")]
        best = names[order[0]]
        if isinstance(filt, ParticleBank) and post[order[0]] >= LEADING_MIN:
            df = weighted_summary(filt, st)
            h = filt.hypothesis_names.index(best)
            units = dict(zip(filt.types[h].param_names, filt.types[h].param_units, strict=True))
            for idx, row in df[df["type"] == best].iterrows():
                pn = idx.split(".", 1)[1]
                cols = list(df.columns)
                params[pn] = {
                    "map": float(row["map"]),
                    "mean": float(row["mean"]),
                    "sd": float(row["sd"]),
                    "hdi_lo": float(row[cols[4]]),
                    "hdi_hi": float(row[cols[5]]),
                    "unit": units[pn],
                    "period": None if not np.isfinite(row["period"]) else float(row["period"]),
                }
        checks = {}
        if check and self.n_steps:
            key = jax.random.fold_in(jnp.asarray(self._key), _FOLD_CHECK)
            log = self.log()
            checks[best] = model_check(filt, best, key, log.targets, log.observations)
        n_unexp = getattr(st, "n_unexplained", None)
        n_unexp = 0 if n_unexp is None else int(np.max(np.asarray(n_unexp)))
        explained, identified, verdict = verdict_of(
            names,
            post,
            lo,
            hi,
            order,
            checks,
            n_unexp,
            self.diagnosis(),
            unreliable=flags,
            level=float(level),
            n_steps=self.n_steps,
        )
        if not check and not identified and explained:
            verdict += " (Identifier.summary(check=True) runs it)"
        lines = [table, ""]
        if params:
            lines.append(f"{best} parameters:")
            lines += ["  " + _param_line(pn, v) for pn, v in params.items()]
            lines.append("")
        lines.append(verdict)
        d = lambda a: dict(zip(names, np.asarray(a).tolist(), strict=True))  # noqa: E731
        return Summary(
            d(post),
            d(lo),
            d(hi),
            d(flags),
            float(level),
            params,
            checks,
            explained,
            identified,
            verdict,
            "\n".join(lines),
        )

    def predict(self, targets, num_samples: int = 256) -> Prediction:
        """Where the handle goes next for each candidate target, from the current belief.

        Each target is one push from the *current* state (targets are alternatives, not a
        sequence). The mean and covariance come from ``num_samples`` draws of the belief's
        predictive (``filt.sample_observation``) on a key folded from the identifier's key:
        predicting does not advance the key, so it changes nothing that follows.

        Args:
            targets: (N, 2) or (2,) absolute targets [m].
            num_samples: predictive draws per target (≥ 2).
        """
        import jax
        import jax.numpy as jnp

        tg = np.asarray(targets, dtype=float) if not isinstance(targets, str) else None
        if tg is None or tg.ndim not in (1, 2) or tg.shape[-1] != 2 or tg.size == 0:
            raise ValueError(f"targets must have shape (N, 2) or (2,) [m]; got {targets!r}")
        tg = tg.reshape(-1, 2)
        if not np.all(np.isfinite(tg)):
            raise ValueError("targets contain NaN or infinite values")
        s = int(num_samples)
        if s < 2:
            raise ValueError(f"num_samples must be at least 2; got {num_samples!r}")
        key = jax.random.fold_in(jnp.asarray(self._key), _FOLD_PREDICT)
        mean, cov, nominal = _predict(
            self.filter, s, key, self._state, jnp.asarray(tg, self._dtype())
        )
        return Prediction(
            np.asarray(mean, float),
            np.asarray(cov, float),
            np.asarray(nominal, float),
            tuple(self.filter.hypothesis_names),
        )

    # ---------------------------------------------------------------- save / load
    def save(self, path) -> Path:
        """Write the identifier to ``path`` (an ``.npz``; atomically). See the module
        docstring for the layout; :meth:`load` reads it back.

        Raises:
            ValueError: a filter whose configuration cannot be recorded, or an output path
                that cannot be written.
        """
        import jax

        from mechppl import __version__
        from mechppl.io import atomic_write, check_output_file

        path = check_output_file(path, "identifier file")
        cfg = filter_config(self.filter)
        leaves = [np.asarray(a) for a in jax.tree_util.tree_leaves(self._state)]
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "mechppl_version": __version__,
            "filter": cfg,
            "strategy": self.strategy,
            "action_set": _action_set_config(self.action_set),
            "k": self.k,
            "over": self.over,
            "n_steps": self.n_steps,
            "state_leaves": [{"shape": list(a.shape), "dtype": a.dtype.str} for a in leaves],
        }
        arrays = {f"state_{i}": a for i, a in enumerate(leaves)}
        arrays["key"] = self._key
        arrays["position"] = self._position
        arrays["targets"] = np.array(self._targets, dtype=float).reshape(-1, 2)
        arrays["observations"] = np.array(self._observations, dtype=float).reshape(-1, 2)
        meta["digest"] = _state_digest(cfg, self.n_steps, arrays)
        with atomic_write(path, suffix=".npz") as tmp:
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
                z.writestr("meta.json", json.dumps(meta, indent=1))
                for name, a in arrays.items():
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, np.asarray(a, order="C"), allow_pickle=False)
                    z.writestr(f"{name}.npy", buf.getvalue())
        return path

    @classmethod
    def load(cls, path) -> Identifier:
        """Read an identifier written by :meth:`save`; it continues bit-identically.

        Warns (``UserWarning``) when the file was written by another mechppl version
        (the numbers may then differ in the last bits).

        Raises:
            ValueError: one line for anything malformed: not a file, not a zip, a missing
                or bad member, a filter configuration that does not rebuild, arrays whose
                shapes or dtypes do not fit the filter, or non-finite values.
        """
        where = f"identifier file {str(path)!r}"
        try:
            return _load(cls, Path(path), where)
        except ValueError as err:
            msg = " ".join(str(err).split())
            if msg.startswith(where):
                raise ValueError(msg) from None
            raise ValueError(f"{where}: {msg}") from None


def _predict_impl(filt, num_samples, key, state, targets):
    import jax
    import jax.numpy as jnp

    def one(k, target):
        draws = jax.vmap(lambda kk: filt.sample_observation(kk, state, target))(
            jax.random.split(k, num_samples)
        )
        mu = jnp.mean(draws, 0)
        d = draws - mu
        return mu, d.T @ d / (num_samples - 1), filt.nominal_observations(state, target)

    keys = jax.random.split(key, targets.shape[0])
    return jax.vmap(one)(keys, targets)


_PREDICT = None


def _predict(filt, num_samples, key, state, targets):
    global _PREDICT
    if _PREDICT is None:
        import jax

        _PREDICT = jax.jit(_predict_impl, static_argnums=(0, 1))
    return _PREDICT(filt, num_samples, key, state, targets)


def _read_members(path: Path):
    """``(meta dict, {name: array})`` from the zip, every failure a ValueError."""
    if not path.exists():
        raise ValueError("no such file")
    if not path.is_file():
        raise ValueError("not a file")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
            if sum(i.file_size for i in infos) > MAX_SAVED_BYTES:
                raise ValueError(f"larger than {MAX_SAVED_BYTES} bytes unpacked")
            names = [i.filename for i in infos]
            if "meta.json" not in names:
                raise ValueError("no meta.json member: not a saved mechppl Identifier")
            meta_raw = z.read("meta.json")
            arrays = {}
            for n in names:
                if n == "meta.json":
                    continue
                if not n.endswith(".npy") or n.count("/"):
                    raise ValueError(f"unexpected member {n!r}")
                arrays[n[:-4]] = np.lib.format.read_array(io.BytesIO(z.read(n)), allow_pickle=False)
    except ValueError:
        raise
    except zipfile.BadZipFile:
        raise ValueError("not a saved identifier (not a zip/.npz file)") from None
    except Exception as err:  # a corrupt member: zlib, EOF, bad .npy header, ...
        raise ValueError(f"a corrupt member ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(meta_raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ValueError("meta.json is not valid JSON") from None
    if not isinstance(meta, dict):
        raise ValueError("meta.json must be a JSON object")
    return meta, arrays


def _load(cls, path: Path, where: str) -> Identifier:
    import jax

    from mechppl import __version__
    from mechppl.actions import check_strategy

    meta, arrays = _read_members(path)
    if meta.get("format") != FORMAT:
        raise ValueError(f"meta.json format is {meta.get('format')!r}, not {FORMAT!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"format_version {meta.get('format_version')!r}; this mechppl reads {FORMAT_VERSION}"
        )
    version = meta.get("mechppl_version")
    if not isinstance(version, str):
        raise ValueError("meta.json has no mechppl_version")
    filt = filter_from_config(meta.get("filter"))
    strategy = check_strategy(meta.get("strategy"))
    action_set = _action_set_from(meta.get("action_set"))
    k, over = meta.get("k"), meta.get("over")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be a positive integer; got {k!r}")
    from mechppl.actions import ENTROPY_OVER

    if over not in ENTROPY_OVER:
        raise ValueError(f"over must be one of {ENTROPY_OVER}; got {over!r}")
    n_steps = meta.get("n_steps")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative integer; got {n_steps!r}")
    # the state's structure from the rebuilt filter (shapes only: nothing is computed)
    template = jax.eval_shape(filt.init, jax.ShapeDtypeStruct((2,), np.uint32))
    tleaves, treedef = jax.tree_util.tree_flatten(template)
    expected = {f"state_{i}" for i in range(len(tleaves))} | {
        "key",
        "position",
        "targets",
        "observations",
    }
    if set(arrays) != expected:
        missing, extra = sorted(expected - set(arrays)), sorted(set(arrays) - expected)
        raise ValueError(
            "the arrays do not fit the filter"
            + (f"; missing {', '.join(missing[:4])}" if missing else "")
            + (f"; unexpected {', '.join(extra[:4])}" if extra else "")
        )
    leaves = []
    for i, t in enumerate(tleaves):
        a = arrays[f"state_{i}"]
        if a.shape != t.shape or a.dtype != t.dtype:
            raise ValueError(
                f"state_{i} is {a.dtype} {a.shape}; the filter's state needs {t.dtype} {t.shape}"
            )
        if a.dtype.kind == "f" and (np.isnan(a).any() or np.isposinf(a).any()):
            raise ValueError(f"state_{i} contains NaN or +inf")
        if a.dtype.kind in "iu" and a.size and a.min() < 0:
            raise ValueError(f"state_{i} has negative counts or indices")
        leaves.append(a)
    key = arrays["key"]
    if key.shape != (2,) or key.dtype != np.uint32:
        raise ValueError(f"key must be uint32 (2,); got {key.dtype} {key.shape}")
    pos = arrays["position"]
    tg, ob = arrays["targets"], arrays["observations"]
    for name, a, shape in (
        ("position", pos, (2,)),
        ("targets", tg, (n_steps, 2)),
        ("observations", ob, (n_steps, 2)),
    ):
        if a.shape != shape or a.dtype.kind != "f":
            raise ValueError(f"{name} must be float {shape}; got {a.dtype} {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or infinite values")
    _check_state_values(filt, template, leaves)
    state = jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(a) for a in leaves])
    t = getattr(state, "t", None)
    if t is not None and int(t) != n_steps:
        raise ValueError(f"the state has seen {int(t)} pushes but the history {n_steps}")
    _check_posterior(filt, state)
    if meta.get("digest") != _state_digest(meta.get("filter"), n_steps, arrays):
        raise ValueError(
            "the state does not match meta.json's filter (its digest differs: another "
            "sigma, prior or hypothesis set than the state was computed with, or an edited "
            "array); save it again from the identifier that made it"
        )
    if version != __version__:
        warnings.warn(
            f"{where} was written by mechppl {version}; this is {__version__} (the numbers may "
            "differ in the last bits)",
            UserWarning,
            stacklevel=3,
        )
    obj = cls.__new__(cls)
    obj.filter, obj.strategy, obj.action_set = filt, strategy, action_set
    obj.k, obj.over = k, over
    obj._key = key.copy()
    obj._state = state
    obj._position = pos.astype(float)
    obj._targets = [r for r in tg.astype(float)]
    obj._observations = [r for r in ob.astype(float)]
    obj._selector = None
    return obj


#: θ, configurations and histories in a saved state are positions [m] or angles [rad]:
#: at most this in magnitude (docs/logs.md's 10 m bound; an angle is within ±π).
MAX_ABS_STATE = 10.0
#: leaves bounded as positions / parameters
_BOUNDED = ("theta", "x", "targets_hist", "obs_hist")


def _state_digest(filter_cfg, n_steps, arrays) -> str:
    """sha256 of the filter's configuration, the step count and every array (names,
    dtypes, shapes, bytes): ties a saved state to the filter (σ, prior, hypotheses) that
    computed it, so a meta.json edited or swapped after saving is refused by ``load``."""
    import hashlib

    h = hashlib.sha256()
    h.update(json.dumps([filter_cfg, n_steps], sort_keys=True, allow_nan=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _leaf_name(path) -> str:
    last = path[-1]
    return str(getattr(last, "name", getattr(last, "key", getattr(last, "idx", last))))


def _check_state_values(filt, template, leaves) -> None:
    """Every leaf as data: normalised log weights (bank particles, grid cells) ≤ 0 up to the
    float slack; no type with every log weight −∞ and no −∞ log evidence of the bank
    (possible only where the observation model can give zero, the disc); θ,
    configurations and histories within ±:data:`MAX_ABS_STATE`; an ESS in [0, n]."""
    import jax

    from mechppl.inference import GridFilter, ParticleBank
    from mechppl.models.observation import Disc
    from mechppl.numerics import distribution_tolerance

    can_be_zero = isinstance(getattr(filt, "observation", None), Disc)
    normalised = {ParticleBank: ("log_w",), GridFilter: ("log_belief",)}.get(type(filt), ())
    paths = [p for p, _ in jax.tree_util.tree_flatten_with_path(template)[0]]
    for i, (path, a) in enumerate(zip(paths, leaves, strict=True)):
        if a.dtype.kind != "f" or a.size == 0:
            continue
        name, where = _leaf_name(path), f"state_{i} ({jax.tree_util.keystr(path)})"
        if name in normalised:
            tol = math.log1p(distribution_tolerance(a.shape[-1] if a.ndim else 1, a.dtype))
            if np.any(a > tol):
                raise ValueError(f"{where}: a normalised log weight above 0 ({float(a.max()):.6g})")
        if name == "log_w" and not can_be_zero and np.all(np.isneginf(a)):
            raise ValueError(f"{where}: every log weight is -inf")
        if isinstance(filt, ParticleBank) and name == "log_z" and not can_be_zero:
            if np.any(np.isneginf(a)):
                raise ValueError(
                    f"{where}: log evidence -inf (a Gaussian observation model never gives "
                    "zero likelihood)"
                )
        if name == "log_evidence" and np.all(np.isneginf(a)):
            raise ValueError(f"{where}: every log evidence is -inf")
        if name in _BOUNDED and not np.all(np.abs(a) <= MAX_ABS_STATE):
            raise ValueError(
                f"{where}: {float(np.abs(a).max()):.6g} is beyond ±{MAX_ABS_STATE:g} (m or rad)"
            )
        if name in ("ess", "min_ess"):
            n = getattr(filt, "n_particles", None)
            if np.any(a < 0) or (n is not None and np.any(a > n * (1 + 1e-3))):
                raise ValueError(f"{where}: an effective sample size outside [0, {n}]")


def _check_posterior(filt, state) -> None:
    """The state's posterior is a distribution (:func:`mechppl.numerics.distribution_tolerance`)."""
    from mechppl.numerics import distribution_tolerance

    p = np.asarray(filt.posterior(state))
    tol = distribution_tolerance(p.size, p.dtype)
    if not np.all(np.isfinite(p)) or np.any(p < -tol) or abs(float(p.sum()) - 1.0) > tol:
        raise ValueError(f"the state's posterior is not a distribution ({p.tolist()})")


__all__ = ["Estimate", "Identifier", "Prediction", "Summary", "filter_config", "filter_from_config"]
