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

**Saved state** (:meth:`~Identifier.save` / :meth:`~Identifier.load`): no pickle, one
``.npz`` file (:mod:`mechppl.app.identifier_store`); a filter whose options the
configuration cannot record (a custom prior, controller or grid cells) is refused by
``save``; a loaded identifier continues bit-identically (tested).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.app.identifier_readout import (
    Estimate,
    Prediction,
    Summary,
    estimate_of,
    predict_next,
    summarise,
)
from mechppl.app.identifier_store import (  # noqa: F401  (MAX_SAVED_BYTES: re-exported)
    FORMAT,
    FORMAT_VERSION,
    MAX_SAVED_BYTES,
    errors_in_one_line,
    key_data,
    read_saved,
    saved_state,
    warn_if_other_version,
    write_saved,
)
from mechppl.cache import enable_compilation_cache
from mechppl.domain import check_point

_FOLD_PREDICT = 0x70726564  # "pred": predict()'s key is fold_in(key, this)
_FOLD_CHECK = 0x63686B21  # "chk!": summary(check=True)'s key is fold_in(key, this)
#: selectors made so far, shared by identifiers of equal filters (and by load())
_SELECTORS: dict = {}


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
        cache: enable JAX's on-disk compilation cache for this process before anything
            compiles (default True; :func:`mechppl.cache.enable_compilation_cache`: the
            folder ``$MECHPPL_CACHE_DIR`` or ``~/.cache/mechppl/jax``, off with
            ``MECHPPL_NO_CACHE=1``), so a new process compiles the same filter and
            strategy from disk; a folder that cannot be written is a
            ``CompilationCacheWarning`` and the identifier runs uncached. False leaves JAX's
            configuration as it is.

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
        cache: bool = True,
        **filter_options,
    ):
        import jax

        if cache:
            enable_compilation_cache()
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
        key = key_data(seed, key)
        key, k0 = jax.random.split(key)
        self._key = np.asarray(key)
        self._state = filt.init(k0)
        self._position = np.zeros(2)
        self._targets: list[np.ndarray] = []
        self._observations: list[np.ndarray] = []
        self._selector = None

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

    def propose_action(self, position=None) -> np.ndarray:
        """The next target (2,) [m] in the start frame, chosen by the strategy.

        Args:
            position: the gripper's position (2,) [m] (relative actions start there;
                clipped to the workspace); default the last observation.

        Splits the identifier's key once.
        """
        import jax.numpy as jnp

        from mechppl.actions import candidate_targets, make_selector

        pos = self._position if position is None else check_point(position, "position")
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

        tg = check_point(target, "target")
        ob = check_point(observation, "observation")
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
        return estimate_of(self.filter, self._state, self.posterior())

    def summary(self, level: float = 0.9, *, check: bool = False) -> Summary:
        """The posterior over types with its interval and unreliable flags, the leading
        type's parameters, and the verdict by ``mechppl identify``'s rule: "identified"
        only when the interval's lower bound clears
        :data:`~mechppl.app.identify.IDENTIFIED_LEVEL`, the model-quality check passes and no
        evidence is flagged unreliable; else "leading: … — not yet identified: …".

        Args:
            level: the posterior interval's probability.
            check: run the model-quality check of the leading type on the pushes so far
                (:func:`mechppl.analysis.model_quality.model_check`; one more jitted scan,
                on a key folded from the identifier's, so it changes nothing that
                follows). Without it the verdict is never "identified".
        """
        key = jax.random.fold_in(jnp.asarray(self._key), _FOLD_CHECK)
        log = self.log() if check and self.n_steps else None
        return summarise(
            self.filter, self._state, level, self.diagnosis(), self.n_steps, check, key, log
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
        key = jax.random.fold_in(jnp.asarray(self._key), _FOLD_PREDICT)
        return predict_next(self.filter, num_samples, key, self._state, targets)

    def save(self, path) -> Path:
        """Write the identifier to ``path`` (an ``.npz``; atomically). See the module
        docstring for the layout; :meth:`load` reads it back.

        Raises:
            ValueError: a filter whose configuration cannot be recorded, or an output path
                that cannot be written.
        """
        from mechppl.io import check_output_file

        path = check_output_file(path, "identifier file")
        config = {
            "filter": filter_config(self.filter),
            "strategy": self.strategy,
            "action_set": _action_set_config(self.action_set),
            "k": self.k,
            "over": self.over,
        }
        history = (self._targets, self._observations)
        return write_saved(path, config, self._state, self._key, self._position, *history)

    @classmethod
    def load(cls, path, *, cache: bool = True) -> Identifier:
        """Read an identifier written by :meth:`save`; it continues bit-identically.
        ``cache``: as the constructor's (the on-disk compilation cache, default on).

        Warns (``UserWarning``) when the file was written by another mechppl version
        (the numbers may then differ in the last bits).

        Raises:
            ValueError: one line for anything malformed: not a file, not a zip, a missing
                or bad member, a filter configuration that does not rebuild, arrays whose
                shapes or dtypes do not fit the filter, or non-finite values.
        """
        if cache:
            enable_compilation_cache()
        where = f"identifier file {str(path)!r}"
        with errors_in_one_line(where):
            return _load(cls, Path(path), where)


def _load(cls, path: Path, where: str) -> Identifier:
    from mechppl.actions import check_strategy

    meta, arrays = read_saved(path)
    filt = filter_from_config(meta.get("filter"))
    strategy = check_strategy(meta.get("strategy"))
    action_set = _action_set_from(meta.get("action_set"))
    state, key, pos, tg, ob = saved_state(filt, meta, arrays)
    warn_if_other_version(meta, where, stacklevel=4)
    obj = cls.__new__(cls)
    obj.filter, obj.strategy, obj.action_set = filt, strategy, action_set
    obj.k, obj.over = meta["k"], meta["over"]
    obj._key = key.copy()
    obj._state = state
    obj._position = pos.astype(float)
    obj._targets, obj._observations = list(tg.astype(float)), list(ob.astype(float))
    obj._selector = None
    return obj


__all__ = ["Estimate", "Identifier", "Prediction", "Summary", "filter_config", "filter_from_config"]
