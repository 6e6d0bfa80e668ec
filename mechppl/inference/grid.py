"""Exact grid inference: the discrete Bayes filter of thesis §3.1/§3.4 (SPEC §5).

A *hypothesis space* is a list of model-parameter pairs (:class:`~mechppl.models.Mechanism`),
several per type allowed. Each pair carries a grid of configuration cells (a canonical
configuration per cell) whose handle lies in the workspace plus a margin. The belief is
kept **per pair**: a normalised log-belief over the pair's cells plus the pair's running
log evidence ``log p(o_1:t | pair, a_0:t-1)``. The joint belief over (pair, cell) is
``prior(pair) · exp(log_evidence(pair)) · belief(cell | pair)``, normalised.

Prediction (SPEC §5.2): from each source cell's canonical configuration take the nominal
next configuration (the compliant controller), map it to its handle ĥ_i, and spread the
cell's mass over the cells *of the same pair* with weights ``N(h_j; ĥ_i, σ_trans² I)``
evaluated between handles (observation space), **normalised per source cell**, so mass is
conserved inside each pair. Because types and parameters never change, the transition
is block-diagonal by pair: the cost is Σ_b n_b², computed per type group as a batched
``(G, n, n)`` log-sum-exp (pairs of a type are padded to the group's largest grid).

Update: add the observation model's ``log p(o | h_j)`` (:mod:`mechppl.models.observation`:
``log N(o; h_j, σ_obs² I)`` by default, or the disc of thesis Eq. 4.7, ``log 1/(π r²)``
inside the closed disc ‖o − h_j‖ ≤ r and −inf outside); the log-sum-exp over a pair's
cells is that step's log normaliser, accumulated into the pair's log evidence. Everything
stays in log space. Under the disc model an observation outside every cell's disc of a pair
has zero likelihood under that pair: its log evidence becomes −inf (the pair is ruled out
and stays so; its cell belief keeps the prediction, no 0/0), as in the particle bank.
An observation whose likelihood would underflow in linear float arithmetic under every
cell of every pair is counted in ``GridState.n_underflow`` (the log-space update is still
exact); one that gives a non-finite log-likelihood under a pair (|o| ~ 1e19 m in float32,
Gaussian model) leaves that pair's belief at its prediction and its evidence unchanged, and
is counted in ``GridState.n_impossible``, so the posterior always stays a valid
distribution (if every pair is ruled out, :meth:`GridFilter.log_posterior` returns the
prior).

Normalisation (docs/hardening.md, "Numerics"): every ``x − logsumexp(x)`` is computed as
``(x − max x) − log Σ exp(x − max x)`` (:func:`log_normalise`). The textbook form adds
log Σ exp(x − max) ≤ log n back onto ``max x`` first, and at |x| ~ 1e9 (an observation
1e4 m away) log 2 is below float32 resolution, so tied entries each came out as log 1 and
the posterior summed to 2, 3, ... . Subtracting the maximum first keeps the ties at 0 and
the correction at small magnitude: the posterior and every per-pair cell belief sum to one
to float precision whatever the observation.

Unexplained observations (docs/hardening.md): a step whose best log-likelihood, over every pair and
every cell the pair's *prediction* gives non-negligible mass (≥ ``UNEXPLAINED_TAIL / n``
for a group of n cells per pair, so the neglected cells hold at most that tail in total),
is below the observation model's ``unexplained_floor()`` (Gaussian:
:func:`~mechppl.inference.base.unexplained_log_lik`; disc: one nat below the in-disc
density, so "no predicted cell's disc holds o") is counted in
``GridState.n_unexplained``. The predicted cells, not all cells, are the right set: the free
type's grid tiles the whole workspace, so "some cell is near o" holds for almost every
observation and would only catch data outside the grid; "some *predicted* cell is near o"
asks whether any hypothesis, in a state it considers possible after this action, explains
o, and under the filter's own model it fires with probability at most 2·tail per step.
:meth:`GridFilter.explains_data` and :meth:`GridFilter.diagnosis` read the count out, and
the user-facing concrete paths (:meth:`GridFilter.update` outside ``jit``,
:func:`mechppl.inference.run_filter`) warn with
:class:`~mechppl.inference.base.NoHypothesisExplainsData`.

Functional core: :class:`GridState` is an immutable NamedTuple; :meth:`GridFilter.update`
is a pure function (jitted as :meth:`GridFilter.step`); a run is the one run function
:func:`mechppl.inference.run_filter` (a ``lax.scan``), many runs a ``jax.vmap`` of it
(then :meth:`GridFilter.warn_if_unexplained` on the batched states). ``GridFilter``
implements :class:`mechppl.inference.base.BeliefFilter` with hypotheses = pairs.

Default resolution: ``resolution = 0.03`` m of handle travel between neighbouring cells
and ``margin = 0.03`` m around the workspace, which gives 311 cells for Table 3.2 and 448
for Table 3.3 (the thesis had 292 and 456); see ``docs/grid.md``.

**Layout.** This module holds the public class; the state :class:`GridState` and the pure
step (prediction, update, predictive, :func:`log_normalise`, :func:`dense_transition`) are
in :mod:`mechppl.inference.grid_core`, the configuration cells (:func:`candidate_configs`,
:func:`build_cells`) in :mod:`mechppl.inference.grid_cells` (the per-type rules in
:mod:`mechppl.inference.grid_rules`) and the checks of options and inputs in
:mod:`mechppl.inference.grid_checks` — every one re-exported from here.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.inference.base import (
    Predictive,
    diagnose_unexplained,
    jitted_methods,
    warn_if_newly_unexplained,
    warn_if_unexplained,
)
from mechppl.inference.grid_cells import (  # noqa: F401  (re-exported: the cells)
    DEFAULT_MARGIN,
    DEFAULT_RESOLUTION,
    _Group,
    _group_cells,
    _handles,
    _pair_cells,
    build_cells,
    candidate_configs,
)
from mechppl.inference.grid_checks import (  # noqa: F401  (re-exported: the checks)
    DEFAULT_NOISE,
    MIN_SIGMA,
    SIGMA_TRANS_MIN_FRACTION,
    TRANSITIONS,
    _check_point,
    _check_prior,
    _check_sigma,
)
from mechppl.inference.grid_core import (  # noqa: F401  (re-exported: the state and step)
    _LOG_TINY,
    _NEG_INF,
    GridState,
    _loglik_impl,
    _nominal_handles_impl,
    _nominal_handles_jit,
    _predict_group_impl,
    _predict_impl,
    _predictive_impl,
    _update_impl,
    dense_transition,
    log_normalise,
)
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism, check_planar
from mechppl.models.noise import Noise
from mechppl.models.observation import Disc, Gaussian, resolve_observation
from mechppl.models.pose import Pose, position_only


class GridFilter:
    """The discrete Bayes filter over model-parameter pairs (implements ``BeliefFilter``).

    Args:
        hypotheses: the model-parameter pairs (non-empty sequence of ``Mechanism``).
        noise: the filter's ``Noise(sigma_trans, sigma_obs)`` [m] (thesis ch. 3 default).
            Each must be finite and at least :data:`MIN_SIGMA` (0.1 mm), else
            ``ValueError`` naming the parameter; a ``sigma_trans`` below
            :data:`SIGMA_TRANS_MIN_FRACTION` (0.1) x ``resolution`` is accepted with a
            ``UserWarning`` (the transition degenerates to nearest-cell rounding — a coarse
            but valid model, so it is not refused).
        resolution: grid spacing [m of handle travel].
        margin: keep cells whose handle is within the workspace widened by this [m].
        prior: prior probability per pair (H,), default uniform (thesis).
        cells: optional ``{index or name: configs (n, n_config)}`` overriding grids; the
            first row must be the start configuration.
        controller: the compliant controller used for nominal transitions.
        observation: the observation model (:mod:`mechppl.models.observation`); ``None``
            (default) is ``Gaussian(noise.sigma_obs)``. A ``Gaussian`` must be isotropic
            with σ equal to ``noise.sigma_obs`` (two different σ are ambiguous:
            ``ValueError``); a ``Disc(radius)`` (thesis Eq. 4.7) does not use
            ``noise.sigma_obs`` (which is still validated) and needs a radius of at least
            :data:`MIN_SIGMA`. ``Pose(position, force=GripperForce(...))`` also observes the
            gripper's force at rest (#24 item 2): observations (4,), the position then the
            force [N], its density at each cell's handle and the step's target added to
            the cell's log-likelihood (:attr:`force`, :attr:`obs_dim`).
        transition: ``"normalised"`` (default; each source cell's outgoing weights sum to
            one, SPEC §5) or ``"unnormalised-ablation"`` — the thesis's BELIEFUPDATE kernel
            taken literally (weights ∝ exp(−d²/2σ_trans²), never normalised, thesis §3.4),
            which multiplies each pair's evidence by a data-independent factor. An
            ablation for ``docs/grid.md``'s measurement, not a model to use.

    Attributes:
        hypothesis_names / hypothesis_types: per pair, length H.
        sizes: number of cells of each pair (H,).
    """

    def __init__(
        self,
        hypotheses: Sequence[Mechanism],
        *,
        noise: Noise = DEFAULT_NOISE,
        resolution: float = DEFAULT_RESOLUTION,
        margin: float = DEFAULT_MARGIN,
        prior=None,
        cells: dict | None = None,
        controller: Controller = DEFAULT_CONTROLLER,
        observation: Gaussian | Disc | None = None,
        transition: str = "normalised",
    ):
        if transition not in TRANSITIONS:
            raise ValueError(
                f"unknown transition {transition!r}; choose one of {', '.join(TRANSITIONS)}"
            )
        self.transition = transition
        hyps = tuple(hypotheses)
        if not hyps:
            raise ValueError("the hypothesis space is empty; give at least one mechanism")
        for i, m in enumerate(hyps):
            if not isinstance(m, Mechanism):
                raise ValueError(f"hypothesis {i} is not a Mechanism: {m!r}")
            check_planar(m.kind, "the grid filter")
        st, so = _check_sigma(noise[0], "sigma_trans"), _check_sigma(noise[1], "sigma_obs")
        self.hypotheses = hyps
        self.noise = Noise(st, so)
        #: the observed gripper force (a GripperForce) or None
        self.force = getattr(observation, "force", None)
        if self.force is not None:  # a Pose with force: the position model, then the force
            if observation.orientation:
                position_only(Pose(observation.position, observation.sigma_deg), "the grid filter")
            observation = observation.position
        self.observation = resolve_observation(observation, so, "the grid filter")
        if isinstance(self.observation, Disc) and self.observation.radius < MIN_SIGMA:
            raise ValueError(
                f"the disc radius = {self.observation.radius:.3g} m is below the grid filter's "
                f"floor of {MIN_SIGMA:g} m (MIN_SIGMA, as for sigma_obs): give the radius in "
                "metres"
            )
        self._floor = self.observation.unexplained_floor()  # a Python float: safe in traces
        if self.force is not None:
            self._floor += self.force.unexplained_floor(2)
        self.resolution = float(resolution)
        self.margin = float(margin)
        self.controller = controller
        self.hypothesis_names = tuple(m.name for m in hyps)
        self.hypothesis_types = tuple(m.kind.name for m in hyps)
        if len(set(self.hypothesis_names)) != len(hyps):
            # make names unique so results can be indexed by them
            self.hypothesis_names = tuple(f"{n}#{i}" for i, n in enumerate(self.hypothesis_names))
        H = len(hyps)
        p = _check_prior(prior, H)
        with np.errstate(divide="ignore"):
            self.log_prior = jnp.asarray(np.log(p))
        per, built = _pair_cells(hyps, cells, self.resolution, self.margin)
        self.sizes = np.array([c.shape[0] for c in per])
        if built and st < SIGMA_TRANS_MIN_FRACTION * self.resolution:
            warnings.warn(
                f"sigma_trans = {st:.3g} m is below {SIGMA_TRANS_MIN_FRACTION:g} x the grid "
                f"resolution ({self.resolution:.3g} m): the transition sends each cell's mass "
                "to the cell nearest its nominal next handle, and motion shorter than half a "
                "cell is rounded away; use a finer resolution or a larger sigma_trans",
                UserWarning,
                stacklevel=2,
            )
        self.groups = _group_cells(hyps, per)
        order = np.concatenate([np.array(g.pairs) for g in self.groups])
        self._inv = np.argsort(order)  # concat(group values)[_inv] -> hypothesis order
        self.type_names = tuple(dict.fromkeys(self.hypothesis_types))
        self._type_index = np.array([self.type_names.index(t) for t in self.hypothesis_types])
        self._key = self._content_key()
        self._hash = hash(self._key)

    # ------------------------------------------------------------------ identity
    def _content_key(self) -> tuple:
        """What determines every computation: types, θ, cells, prior, noise, observation
        model, controller.

        Two filters with equal keys compute the same thing, so they compare and hash equal
        and share the module-level jitted functions (:data:`_JITTED`): building a second
        ``GridFilter(TABLE_3_3)`` does not recompile.
        """

        def digest(a):
            a = np.ascontiguousarray(a)
            return (a.dtype.str, a.shape, hashlib.sha1(a.tobytes()).hexdigest())

        groups = tuple(
            (g.kind, g.pairs, digest(g.theta), digest(g.configs), digest(g.mask))
            for g in self.groups
        )
        return (
            groups,
            digest(np.asarray(self.log_prior)),
            tuple(self.noise),
            self.observation if self.force is None else (self.observation, self.force),
            self.controller,
            self.transition,
        )

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other) -> bool:
        return isinstance(other, GridFilter) and (
            other is self or (self._hash == other._hash and self._key == other._key)
        )

    # ------------------------------------------------------------------ sizes
    @property
    def n_hypotheses(self) -> int:
        return len(self.hypotheses)

    @property
    def n_cells(self) -> int:
        """Total number of grid cells Σ_b n_b."""
        return int(self.sizes.sum())

    @property
    def transition_cost(self) -> int:
        """Σ_b n_b² (the block-diagonal prediction's work; the thesis's was (Σ n_b)²)."""
        return int(np.sum(self.sizes.astype(np.int64) ** 2))

    def cells(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Canonical configurations (n, c) and handles (n, 2) of pair ``i``."""
        for g in self.groups:
            if i in g.pairs:
                r = g.pairs.index(i)
                n = int(self.sizes[i])
                return g.configs[r, :n], g.handles[r, :n]
        raise ValueError(f"no hypothesis {i}")

    def __repr__(self):
        return (
            f"GridFilter({self.n_hypotheses} pairs, {self.n_cells} cells, "
            f"resolution={self.resolution} m, margin={self.margin} m, noise={self.noise}"
            + (
                ""
                if isinstance(self.observation, Gaussian)
                else f", observation={self.observation}"
            )
            + ")"
        )

    # ------------------------------------------------------------------ core
    def init(self, key=None) -> GridState:
        """Prior belief: each pair's mass on its start cell (handle at the origin)."""
        lb = tuple(
            jnp.asarray(
                np.where(np.arange(g.mask.shape[1])[None, :] == 0, 0.0, -np.inf)
                * np.ones(g.mask.shape)
            )
            for g in self.groups
        )
        z = jnp.zeros((), jnp.int32)
        return GridState(lb, jnp.zeros((self.n_hypotheses,)), z, z, z, z)

    def _nominal_handles(self, g: _Group, target):
        """Handles (G, n, 2) of every cell's nominal next configuration toward ``target``
        (:func:`~mechppl.inference.grid_core._nominal_handles_impl`)."""
        return _nominal_handles_impl(self, g, target)

    def _predict_group(self, g: _Group, lb, target):
        """Block-diagonal prediction of one type group: (G, n) -> (G, n), Σ_b n_b² work."""
        return _predict_group_impl(self, g, lb, target)

    def predict(self, state: GridState, target) -> tuple:
        """Predicted per-pair log beliefs after commanding ``target`` (2,) (no observation):
        a tuple over type groups of (G_g, n_g) arrays."""
        return _JITTED["predict"](self, state, _check_point(target, "target"))

    def _predict(self, state: GridState, target) -> tuple:
        return _predict_impl(self, state, target)

    def predictive(self, key, state: GridState, targets):
        """The exact one-step predictive for each of ``targets`` (A, 2) [m], a
        :class:`~mechppl.inference.base.Predictive` over every cell (P = Σ_g G_g n_g;
        ``key`` unused)."""
        return _JITTED["predictive"](self, key, state, jnp.asarray(targets, float))

    def _predictive(self, key, state: GridState, targets) -> Predictive:
        return _predictive_impl(self, key, state, targets)

    @property
    def obs_dim(self) -> int:
        """The width of one observation: 2, or 4 with the force observed."""
        return 2 if self.force is None else 4

    def _loglik(self, g: _Group, obs, target=None):
        """log p(obs | cell handle[, target]) (G, n) under the observation model."""
        return _loglik_impl(self, g, obs, target)

    def update(self, key, state: GridState, target, obs) -> GridState:
        """One filter step: predict with ``target`` (2,) [m], update with ``obs`` (2,) [m].

        Pure, jitted and traceable (``key`` is unused: the grid filter is exact). Raises
        ``ValueError`` for wrong shapes and, on concrete inputs, NaN/inf values. Called on
        concrete values (outside ``jit``/``vmap``), it warns
        :class:`~mechppl.inference.base.NoHypothesisExplainsData` when this observation is
        one no hypothesis explains (``n_unexplained`` went up).
        """
        new = _JITTED["update"](
            self,
            key,
            state,
            _check_point(target, "target"),
            _check_point(obs, "observation", self.obs_dim),
        )
        warn_if_newly_unexplained(self, state, new, obs, stacklevel=2)
        return new

    def _update(self, key, state: GridState, target, obs) -> GridState:
        return _update_impl(self, key, state, target, obs)

    @property
    def unexplained_floor(self) -> float:
        """Per-step log-likelihood floor [nats], the observation model's
        ``unexplained_floor()`` (Gaussian: ``unexplained_log_lik(σ_obs)``; disc:
        ``−log(π r²) − 1``); a step whose best predicted-cell log-likelihood is below it
        counts as unexplained."""
        return self._floor

    # --------------------------------------------------------- diagnosis
    def explains_data(self, state: GridState) -> bool:
        """Whether every observation so far is explained by some hypothesis, i.e.
        ``state.n_unexplained == 0`` (a concrete state; Python bool)."""
        return int(state.n_unexplained) == 0

    def diagnosis(self, state: GridState) -> str:
        """A one-line human reading of ``n_unexplained`` (concrete state or batch; the
        wording of :func:`mechppl.inference.base.diagnose_unexplained`)."""
        return diagnose_unexplained(state.n_unexplained, state.t, self.observation)

    def warn_if_unexplained(self, state: GridState, *, stacklevel: int = 2) -> bool:
        """Warn ``NoHypothesisExplainsData`` with :meth:`diagnosis` if a concrete ``state``
        (or batch of states) has unexplained observations; return whether it warned.
        Traced states are left alone (returns False)."""
        return warn_if_unexplained(self, state, stacklevel=stacklevel + 1)

    # --------------------------------------------------------- read-outs
    def log_evidence(self, state: GridState) -> jax.Array:
        """Running log p(o_1:t | pair, a_0:t-1), (H,) [nats]."""
        return state.log_evidence

    def log_posterior(self, state: GridState) -> jax.Array:
        """log P(pair | o_1:t), (H,); ``logsumexp`` of it is 0 to float precision.

        Normalised by :func:`log_normalise` (max first), so pairs whose float32 evidence ties
        at |log evidence| ~ 1e9 share the mass instead of each getting probability 1.
        If no pair has a finite joint log probability (evidence overflowed to
        −inf everywhere) the prior is returned: the data then decide nothing.
        """
        lj = self.log_prior + state.log_evidence
        lj = jnp.where(jnp.isfinite(jnp.max(lj)), lj, self.log_prior)
        return log_normalise(lj)[0]

    def posterior(self, state: GridState) -> jax.Array:
        """P(pair | o_1:t), (H,), entries in [0, 1] summing to one (to float precision)."""
        return jnp.exp(self.log_posterior(state))

    def type_log_evidence(self, state: GridState) -> jax.Array:
        """log p(o_1:t | type) with the prior over a type's pairs, (n_types,) in
        ``type_names`` order."""
        out = []
        for ti in range(len(self.type_names)):
            sel = self._type_index == ti
            tot = logsumexp(self.log_prior[sel])
            # a type whose pairs all have prior 0: weight its pairs uniformly (no -inf - -inf)
            lp = jnp.where(jnp.isfinite(tot), self.log_prior[sel] - tot, -jnp.log(jnp.sum(sel)))
            out.append(logsumexp(lp + state.log_evidence[sel]))
        return jnp.stack(out)

    def type_posterior(self, state: GridState) -> jax.Array:
        """P(type | o_1:t), (n_types,) in ``type_names`` order."""
        p = self.posterior(state)
        return jax.ops.segment_sum(
            p, jnp.asarray(self._type_index), num_segments=len(self.type_names)
        )

    def log_marginal_likelihood(self, state: GridState) -> jax.Array:
        """log p(o_1:t | a_0:t-1) of the whole hypothesis space, ()."""
        return logsumexp(self.log_prior + state.log_evidence)

    def state_entropy(self, state: GridState) -> jax.Array:
        """Entropy [nats] of the full joint belief over (pair, cell) (thesis's H(s))."""
        return _JITTED["state_entropy"](self, state)

    def _state_entropy(self, state: GridState) -> jax.Array:
        lpp = self.log_posterior(state)
        lpair = jnp.concatenate([lpp[jnp.asarray(g.pairs)] for g in self.groups])
        h = 0.0
        off = 0
        for g, lb in zip(self.groups, state.log_belief, strict=True):
            G = len(g.pairs)
            lj = lpair[off : off + G][:, None] + lb
            pj = jnp.exp(lj)
            h = h - jnp.sum(jnp.where(pj > 0, pj * lj, 0.0))
            off += G
        return h

    def map_cells(self, state: GridState):
        """Per pair, the most probable cell's configuration (padded to 2 dims) and handle.

        Returns:
            configs (H, 2) (unused dims 0) and handles (H, 2) [m].
        """
        return _JITTED["map_cells"](self, state)

    def _map_cells(self, state: GridState):
        cs, hs = [], []
        for g, lb in zip(self.groups, state.log_belief, strict=True):
            j = jnp.argmax(lb, axis=-1)  # (G,)
            c = jnp.take_along_axis(jnp.asarray(g.configs), j[:, None, None], axis=1)[:, 0]
            c = jnp.pad(c, ((0, 0), (0, 2 - c.shape[1])))
            h = jnp.take_along_axis(jnp.asarray(g.handles), j[:, None, None], axis=1)[:, 0]
            cs.append(c)
            hs.append(h)
        return jnp.concatenate(cs)[self._inv], jnp.concatenate(hs)[self._inv]

    def expected_handle(self, state: GridState) -> jax.Array:
        """Posterior mean handle position (2,) [m] over pairs and cells."""
        return _JITTED["expected_handle"](self, state)

    def _expected_handle(self, state: GridState) -> jax.Array:
        lpp = self.log_posterior(state)
        tot = jnp.zeros((2,))
        for g, lb in zip(self.groups, state.log_belief, strict=True):
            w = jnp.exp(lpp[jnp.asarray(g.pairs)][:, None] + lb)
            tot = tot + jnp.sum(w[..., None] * jnp.asarray(g.handles), axis=(0, 1))
        return tot

    def nominal_observations(self, state: GridState, target) -> jax.Array:
        """Noise-free next handle (H, 2) of each pair's most probable cell moved toward
        ``target`` (2,) — what SELECTACTIONRACING compares."""
        return _JITTED["nominal_observations"](self, state, _check_point(target, "target"))

    def _nominal_observations(self, state: GridState, target) -> jax.Array:
        out = []
        for g, lb in zip(self.groups, state.log_belief, strict=True):
            j = jnp.argmax(lb, axis=-1)
            c = jnp.take_along_axis(jnp.asarray(g.configs), j[:, None, None], axis=1)[:, 0]
            kind, ctrl = g.kind, self.controller
            h = jax.vmap(
                lambda th, x, kind=kind, ctrl=ctrl: kind.handle(th, kind.step(th, x, target, ctrl))
            )(jnp.asarray(g.theta), c)
            out.append(h)
        return jnp.concatenate(out)[self._inv]

    def sample_observation(self, key, state: GridState, target) -> jax.Array:
        """One draw (2,) from the discretised model's predictive: pair ~ posterior,
        cell ~ predicted belief of that pair (which includes the transition spread),
        o ~ the observation model about handle(cell)."""
        return _JITTED["sample_observation"](self, key, state, _check_point(target, "target"))

    def _sample_observation(self, key, state: GridState, target) -> jax.Array:
        k1, k2 = jax.random.split(key)
        pred = self._predict(state, target)
        lpp = self.log_posterior(state)
        logits = jnp.concatenate(
            [
                (lpp[jnp.asarray(g.pairs)][:, None] + lp).ravel()
                for g, lp in zip(self.groups, pred, strict=True)
            ]
        )
        handles = jnp.concatenate([jnp.asarray(g.handles).reshape(-1, 2) for g in self.groups])
        j = jax.random.categorical(k1, logits)
        if self.force is not None:
            return Pose(self.observation, force=self.force).sample(k2, handles[j], target=target)
        return self.observation.sample(k2, handles[j])


#: One jitted function per read-out, with the filter as a static (hashable) argument: a
#: filter equal to one already compiled for reuses its executables (see
#: ``GridFilter._content_key``), the jit strategy of the particle bank.
_JITTED = jitted_methods(
    "grid",
    (
        "update",
        "predict",
        "predictive",
        "nominal_observations",
        "sample_observation",
        "map_cells",
        "expected_handle",
        "state_entropy",
    ),
)
