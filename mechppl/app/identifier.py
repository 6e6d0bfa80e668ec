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

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.app.identifier_config import (  # noqa: F401  (re-exported: the configuration)
    _action_set_config,
    _action_set_from,
    filter_config,
    filter_from_config,
)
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


class Identifier:
    """Identify a mechanism online, one push at a time (module docstring).

    Args:
        filter: ``"particle"`` (default: the particle bank over the six types),
            ``"grid"``, ``"quadrature"`` — built by :func:`mechppl.app.identify.make_filter`
            with ``filter_options`` (``types``, ``n_particles``, ``noise``,
            ``hypotheses``, ``learned=True`` for noise learned over the σ_trans × σ_obs
            grid, :meth:`noise_posterior`; ``orientation_sigma_deg=σ_rot`` [°] for a 3-D
            bank that observes each push's orientation too; a kind added with
            ``register_filter`` works too) — a
            :class:`~mechppl.inference.spec.FilterSpec` (built), or a filter object
            (``ParticleBank``, ``GridFilter``, ``QuadratureFilter``; any ``BeliefFilter``
            works online, but only these save).
        strategy: a registered action-selection strategy (:data:`mechppl.actions.STRATEGIES`:
            ``"random"``, ``"entropy"``, ``"racing"``, or one added with
            ``register_strategy``).
        seed: the PRNG seed (0..2³²−1), or ``key``: a ``jax.random.PRNGKey`` /
            ``jax.random.key`` (threefry) — explicit randomness, nothing global.
        action_set: ``"relative"`` (default: 8 pushes of 0.12 m from the gripper) or
            ``"absolute"`` (the 3×3 grid of targets), or an ``ActionSet``; over the 3-D
            types ``"relative-3d"`` (the default there: 18 pushes of 0.12 m on a Fibonacci
            set of directions) or ``"absolute-3d"`` (the 3³ grid in the workspace box).
            Positions, targets and observations are then (3,), with an optional
            orientation quaternion per push (:meth:`update`).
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
        from mechppl.actions import check_action_dim, check_strategy
        from mechppl.app.identify import make_filter
        from mechppl.inference.spec import FilterSpec, build_filter

        if isinstance(filter, str):
            types = filter_options.get("types")
            if types and "dim" not in filter_options:  # 3-D types: a 3-D filter
                from mechppl.models import get_type

                filter_options["dim"] = getattr(get_type(tuple(types)[0]), "dim", 2)
            filt = make_filter(filter, **filter_options)
        else:
            if filter_options:
                raise ValueError(
                    f"options {', '.join(filter_options)} go with a filter name, not an object"
                )
            filt = build_filter(filter) if isinstance(filter, FilterSpec) else filter
        from mechppl.app.identify_reads import observed_force

        if observed_force(filt) is not None:
            raise ValueError(
                "the Identifier does not take the gripper's force yet: identify a log with "
                "force columns by `mechppl identify LOG --force-sigma S` (or identify(log, "
                "make_filter(force=...))), or build the filter without force"
            )
        self.filter = filt
        self.strategy = check_strategy(strategy)
        from mechppl.inference.base import filter_dim

        self.dim = filter_dim(filt)
        if action_set == "relative" and self.dim == 3:  # the default, in 3-D
            action_set = "relative-3d"
        self.action_set = check_action_dim(action_set, self.dim, "the identifier's filter")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"k must be a positive integer; got {k!r}")
        self.k, self.over = int(k), over
        key = key_data(seed, key)
        key, k0 = jax.random.split(key)
        self._key = np.asarray(key)
        self._state = filt.init(k0)
        self._position = np.zeros(self.dim)
        self._targets: list[np.ndarray] = []
        self._observations: list[np.ndarray] = []
        self._orientations: list[np.ndarray] | None = None  # set by the first update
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

    @property
    def orientations(self) -> np.ndarray | None:
        """The orientations (T, 4) given with the pushes (unit quaternions w, x, y, z), or
        ``None`` when the pushes came without: carried (``log()``, ``save``), not yet used
        by the filters (:func:`~mechppl.app.identify_reads.filter_observations`)."""
        return None if not self._orientations else np.array(self._orientations)

    def log(self):
        """The pushes so far as a :class:`~mechppl.logs.RobotLog` (``write_log`` it and
        ``mechppl identify`` re-runs them offline)."""
        from mechppl.logs import RobotLog

        if not self._targets:
            raise ValueError("no pushes yet: the log is empty")
        tg, ob = np.array(self._targets), np.array(self._observations)
        return RobotLog(tg, ob, None, "identifier", self.orientations)

    def propose_action(self, position=None) -> np.ndarray:
        """The next target (D,) [m] in the start frame, chosen by the strategy (D =
        :attr:`dim`: 2, or 3 over the 3-D types).

        Args:
            position: the gripper's position (D,) [m] (relative actions start there;
                clipped to the workspace square or box); default the last observation.

        Splits the identifier's key once.
        """
        import jax.numpy as jnp

        from mechppl.actions import candidate_targets, make_selector

        pos = self._position if position is None else check_point(position, "position", self.dim)
        if self._selector is None:  # one jitted selector per (filter, strategy, k, over)
            spec = (self.filter, self.strategy, self.k, self.over)
            if spec not in _SELECTORS:
                _SELECTORS[spec] = make_selector(*spec)
            self._selector = _SELECTORS[spec]
        targets, valid = candidate_targets(self.action_set, jnp.asarray(pos))
        a, _ = self._selector(self._next_key(), self._state, targets, valid)
        return np.asarray(targets[int(a)], dtype=float)

    def update(self, target, observation, orientation=None) -> None:
        """Take in one push: the commanded ``target`` (D,) [m] (in the workspace) and the
        handle position ``observation`` (D,) [m] observed after it; D = :attr:`dim`.

        ``orientation``: the gripper's orientation after the push, a unit quaternion
        (w, x, y, z), scalar first, within :data:`~mechppl.logs.QUAT_TOL` (ROS's
        ``geometry_msgs/Quaternion`` x, y, z, w reordered) — with every push or with none.
        It is checked and carried (:attr:`orientations`, :meth:`log`, :meth:`save`), and
        a filter that observes the orientation (``Identifier(...,
        orientation_sigma_deg=σ_rot)``, a 3-D particle bank) weighs it: such an
        identifier refuses a push without one.

        Splits the identifier's key once. Warns
        :class:`~mechppl.inference.NoHypothesisExplainsData` when no hypothesis explains
        this observation (the bank and the grid filter count them).

        Raises:
            ValueError: a malformed target or observation, a target outside the
                workspace, or no orientation for an identifier that observes it.
        """
        import jax.numpy as jnp

        from mechppl.app.identify_reads import filter_observations, observed_orientation
        from mechppl.domain import WORKSPACE_HALF_WIDTH, describe_workspace, in_workspace
        from mechppl.logs import WORKSPACE_SLACK, check_quaternion

        tg = check_point(target, "target", self.dim)
        ob = check_point(observation, "observation", self.dim)
        if not bool(in_workspace(tg, WORKSPACE_HALF_WIDTH + WORKSPACE_SLACK)):
            w = WORKSPACE_HALF_WIDTH
            box = f"[-{w}, {w}]²" if self.dim == 2 else f"box {describe_workspace(3)}"
            point = ", ".join(f"{v:.4g}" for v in tg)
            raise ValueError(f"target ({point}) m is outside the workspace {box} m")
        q = None if orientation is None else check_quaternion(orientation, "orientation")
        s = observed_orientation(self.filter)
        if s is not None and q is None:
            raise ValueError(
                f"this Identifier observes the gripper's orientation (sigma_rot = {s:g}°): "
                "give orientation= (a unit quaternion w, x, y, z) with every push"
            )
        if self.n_steps and (q is None) != (self._orientations is None):
            raise ValueError(
                "give the orientation with every push or with none (the first "
                f"{self.n_steps} push(es) came {'without' if q is not None else 'with'} one)"
            )
        dt = self._dtype()
        obs = filter_observations(self.filter, ob, q)  # (D + 4,) for a pose bank
        self._state = self.filter.update(
            self._next_key(), self._state, jnp.asarray(tg, dt), jnp.asarray(obs, dt)
        )
        self._position = ob
        self._targets.append(tg)
        self._observations.append(ob)
        if q is not None:
            self._orientations = [*(self._orientations or []), q]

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

    def noise_posterior(self) -> dict | None:
        """Learned noise (``Identifier(..., learned=True)``): the posterior over each noise
        parameter, ``{"sigma_trans": {value [m]: P}, "sigma_obs": {...}}``
        (:meth:`~mechppl.inference.noise_marginal.NoiseMarginal.level_posteriors`); ``None``
        for a filter with fixed noise."""
        from mechppl.inference.noise_marginal import NoiseMarginal

        if not isinstance(self.filter, NoiseMarginal):
            return None
        return self.filter.level_posteriors(self.filter.noise_posterior(self._state))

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
            targets: (N, D) or (D,) absolute targets [m] (D = :attr:`dim`).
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
        history = (self._targets, self._observations, self._orientations)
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
    state, key, pos, tg, ob, quat = saved_state(filt, meta, arrays)
    warn_if_other_version(meta, where, stacklevel=4)
    obj = cls.__new__(cls)
    obj.filter, obj.strategy, obj.action_set = filt, strategy, action_set
    obj.k, obj.over = meta["k"], meta["over"]
    obj._key = key.copy()
    obj._state = state
    obj._position = pos.astype(float)
    obj._targets, obj._observations = list(tg.astype(float)), list(ob.astype(float))
    obj._orientations = None if quat is None else list(quat.astype(float))
    obj.dim = int(pos.shape[0])
    obj._selector = None
    return obj


__all__ = ["Estimate", "Identifier", "Prediction", "Summary", "filter_config", "filter_from_config"]
