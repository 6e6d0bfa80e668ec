"""Action selection (thesis §3.3, §3.4, §3.6.2, §6.3; SPEC §6): random, entropy, racing,
infogain.

Written only against the :class:`mechppl.inference.base.BeliefFilter` protocol, so the grid
filter and the particle bank share it. Every selector is a pure JAX function
``(filt, key, state, targets (A, D), valid (A,)) -> (index (), scores (A,))`` with the
filter, the strategy and k static; scores are vectorised over actions (and over the k
sampled observations) with ``vmap`` — no Python loop over either.

**Strategies are a registry**, :data:`STRATEGIES` (name -> score function). A score
function is pure JAX::

    score_fn(filt, key, state, targets (A, D), **options) -> scores (A,)   # higher = better

where ``options`` are the selector's static ``k`` (samples per action) and ``over``
(``"hypothesis"`` / ``"state"``), passed by keyword only to a function whose signature
names them (or takes ``**kwargs``). The selector turns scores into a choice with
:func:`choose` (valid actions only, ties broken at random), so a score function never sees
``valid``. Add one with :func:`register_strategy`; :func:`select_action`,
:func:`make_selector`, the closed loop of :mod:`mechppl.simulation.loop` and the CLI's
``--strategy`` then accept its name. The name is a static argument, so a function already
jitted with it (or a selector already made) keeps the score function it was traced with
after ``register_strategy(..., overwrite=True)``.

* **random**: uniform over the valid actions.
* **entropy** (SELECTACTION): for each action draw k observations from the belief's
  predictive (``filt.sample_observation``), update, and score the action by minus the mean
  entropy of the posterior over hypotheses (``over="hypothesis"``, the default: the
  model-parameter marginal) or of the full state (``over="state"``, the thesis's H(s); the
  filter must provide ``state_entropy(state)``). The same k keys are used for every action
  (common random numbers), which lowers the variance of the comparison.
  On a filter with ``selection_uses_predictive`` (the particle bank) the hypothesis
  entropy is computed from the belief's one-step predictive (``filt.predictive``: each
  particle moved once per action, reused for all k observations) instead of k full updates
  per action.
* **infogain**: the expected information gain about the mechanism type, I(type; o | a),
  by nested Monte Carlo on ``filt.predictive`` (:func:`infogain_scores`; the thesis's
  future work, §6.3) — grid filter and particle bank.
* **racing** (SELECTACTIONRACING): the two most probable hypotheses, each at its most
  probable state; score each action by the distance between their nominal observations
  (``filt.nominal_observations``) and take the farthest.

Ties (e.g. racing between two hypotheses that predict the same for every action) are
broken uniformly at random among the actions within ``1e-6`` of the best score.

Action sets: absolute targets (Fig. 3-2a) or relative displacements from the gripper's
current position (Fig. 3-2b). An action whose target leaves the workspace is never chosen
(``valid`` is False for it). For relative actions the robot knows its gripper only through
its observations: the position used is the **last observation** (the origin before the
first action), clipped to the workspace square (see ``docs/grid.md``).

In 3-D (issue #23 item 3) the targets are (A, 3): ``"absolute-3d"`` (the 27-point grid)
and ``"relative-3d"`` (18 pushes of 0.12 m on a Fibonacci set of directions), with the
workspace the box of :func:`mechppl.domain.in_workspace`. :attr:`ActionSet.dim` says which;
the strategies are the same code, working through the filter's predictive on (D,) targets.
:func:`check_action_dim` refuses an action set whose ``dim`` is not the filter's.
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import (
    ABSOLUTE_TARGETS,
    ABSOLUTE_TARGETS_3D,
    RELATIVE_DISPLACEMENTS,
    RELATIVE_DISPLACEMENTS_3D,
    WORKSPACE_HALF_WIDTH,
    in_workspace,
    workspace_bounds,
)
from mechppl.inference.base import HasPredictive, HasStateEntropy, entropy

#: The strategy registry: name -> score function (module docstring); the built-ins are
#: ``"random"``, ``"entropy"`` and ``"racing"``. Add entries with :func:`register_strategy`.
STRATEGIES: dict[str, Callable] = {}
#: The options a selector passes to a score function that names them.
STRATEGY_OPTIONS: tuple[str, ...] = ("k", "over")
ENTROPY_OVER: tuple[str, ...] = ("hypothesis", "state")
_TIE_TOL = 1e-6


class ActionSet(NamedTuple):
    """A discrete action set.

    Attributes:
        mode: ``"absolute"`` (vectors are targets) or ``"relative"`` (vectors are
            displacements from the gripper's position).
        vectors: (A, D) [m], D = :attr:`dim` (2 in the plane, 3 in space).
    """

    mode: str
    vectors: np.ndarray

    @property
    def size(self) -> int:
        return int(np.shape(self.vectors)[0])

    @property
    def dim(self) -> int:
        """The size D of a target: 2 (planar) or 3."""
        return int(np.shape(self.vectors)[1])


ABSOLUTE = ActionSet("absolute", np.asarray(ABSOLUTE_TARGETS))
RELATIVE = ActionSet("relative", np.asarray(RELATIVE_DISPLACEMENTS))
ABSOLUTE_3D = ActionSet("absolute", np.asarray(ABSOLUTE_TARGETS_3D))
RELATIVE_3D = ActionSet("relative", np.asarray(RELATIVE_DISPLACEMENTS_3D))
#: The named action sets; the ``-3d`` ones have (A, 3) targets.
ACTION_SETS: dict[str, ActionSet] = {
    "absolute": ABSOLUTE,
    "relative": RELATIVE,
    "absolute-3d": ABSOLUTE_3D,
    "relative-3d": RELATIVE_3D,
}
ACTION_MODES: tuple[str, ...] = ("absolute", "relative")


def get_action_set(name) -> ActionSet:
    """A name of :data:`ACTION_SETS` or an ``ActionSet`` (vectors (A, 2) or (A, 3));
    ValueError otherwise."""
    if isinstance(name, ActionSet):
        if name.mode not in ACTION_MODES:
            raise ValueError(f"action-set mode must be 'absolute' or 'relative'; got {name.mode!r}")
        v = np.asarray(name.vectors, dtype=float)
        if v.ndim != 2 or v.shape[1] not in (2, 3) or v.shape[0] == 0 or not np.all(np.isfinite(v)):
            raise ValueError(
                f"action vectors must be a finite (A, 2) or (A, 3) array; got shape {v.shape}"
            )
        if name.mode == "absolute" and not np.all(in_workspace(v)):
            raise ValueError("absolute action targets must lie in the workspace")
        return ActionSet(name.mode, v)
    if not isinstance(name, str) or name not in ACTION_SETS:
        raise ValueError(
            f"unknown action set {name!r}; choose one of {', '.join(map(repr, ACTION_SETS))}"
        )
    return ACTION_SETS[name]


def action_set_name(action_set) -> str:
    """How an error message names an action set: its name, or ``"an ActionSet (mode, A x D)"``."""
    if isinstance(action_set, str):
        return repr(action_set)
    a = get_action_set(action_set)
    for name, known in ACTION_SETS.items():
        if known.mode == a.mode and np.array_equal(np.asarray(known.vectors), a.vectors):
            return repr(name)
    return f"an ActionSet ({a.mode}, {a.size} x {a.dim})"


def check_action_dim(action_set, dim: int, what: str) -> ActionSet:
    """The action set, if its targets have the size ``dim`` of ``what`` (the filter, say).

    Raises:
        ValueError: another size, naming the action set, its dimension, ``what`` and the
        action set of the right dimension.
    """
    a = get_action_set(action_set)
    if a.dim != int(dim):
        other = f"{a.mode}-3d" if int(dim) == 3 else a.mode
        raise ValueError(
            f"the action set {action_set_name(action_set)} has {a.dim}-D targets but {what} "
            f"is {int(dim)}-D; use the action set {other!r}"
        )
    return a


def check_strategy(strategy: str) -> str:
    """``strategy`` if it names a registered strategy.

    Raises:
        ValueError: an unknown name, listing the known ones (and the closest, if any).
    """
    if not isinstance(strategy, str) or strategy not in STRATEGIES:
        close = (
            difflib.get_close_matches(strategy, list(STRATEGIES), n=3)
            if isinstance(strategy, str)
            else []
        )
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        raise ValueError(f"unknown strategy {strategy!r}{hint} (known: {', '.join(STRATEGIES)})")
    return strategy


def get_strategy(strategy: str) -> Callable:
    """The score function registered under ``strategy`` (ValueError as :func:`check_strategy`)."""
    return STRATEGIES[check_strategy(strategy)]


def register_strategy(name: str, score_fn: Callable | None = None, *, overwrite: bool = False):
    """Register an action-selection strategy: ``STRATEGIES[name] = score_fn``.

    Args:
        name: the strategy's name (what ``select_action(..., strategy=name)`` takes).
        score_fn: ``score_fn(filt, key, state, targets (A, D), **options) -> scores (A,)``,
            pure JAX, higher is better (module docstring). Omitted: returns a decorator.
        overwrite: replace an existing entry (the built-ins included).

    Returns:
        ``score_fn`` (or the decorator).

    Raises:
        ValueError: an empty name, a taken name without ``overwrite``, or a ``score_fn``
        that cannot be called as ``(filt, key, state, targets)``.
    """
    if score_fn is None:
        return lambda fn: register_strategy(name, fn, overwrite=overwrite)
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"a strategy needs a non-empty name; got {name!r}")
    if not callable(score_fn):
        raise ValueError(
            f"strategy {name!r}: the score function must be callable; got {score_fn!r}"
        )
    try:
        inspect.signature(score_fn).bind(None, None, None, None, **_options_for(score_fn, 1, ""))
    except TypeError:
        raise ValueError(
            f"strategy {name!r}: the score function must accept (filt, key, state, targets) "
            "and, as keywords, only the options it names (k, over)"
        ) from None
    except ValueError:  # no signature available: accept
        pass
    if name in STRATEGIES and not overwrite:
        raise ValueError(
            f"a strategy named {name!r} is already registered; pass overwrite=True to replace it"
        )
    STRATEGIES[name] = score_fn
    return score_fn


def _options_for(score_fn: Callable, k: int, over: str) -> dict:
    """The selector options (``k``, ``over``) that ``score_fn``'s signature accepts."""
    try:
        params = inspect.signature(score_fn).parameters
    except ValueError:
        return {}
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return {"k": k, "over": over}
    positional = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    first4 = [n for n, p in params.items() if p.kind in positional][
        :4
    ]  # (filt, key, state, targets)
    return {n: v for n, v in (("k", k), ("over", over)) if n in params and n not in first4}


def candidate_targets(action_set: ActionSet | str, position):
    """Absolute targets of every action and which are allowed.

    Args:
        action_set: the action set, or its name (:data:`ACTION_SETS`).
        position: the robot's estimate of its gripper position (D,) [m] (relative actions
            only; clipped to the workspace square, or in 3-D to the box).

    Returns:
        ``(targets (A, D), valid (A,) bool)``; targets outside the workspace are invalid.
    """
    action_set = get_action_set(action_set)
    vec = jnp.asarray(action_set.vectors, dtype=jnp.result_type(float))
    if action_set.mode == "absolute":
        targets = vec
    elif action_set.dim == 2:
        p = jnp.clip(
            jnp.asarray(position, dtype=vec.dtype), -WORKSPACE_HALF_WIDTH, WORKSPACE_HALF_WIDTH
        )
        targets = p[None, :] + vec
    else:
        lo, hi = workspace_bounds(action_set.dim)
        p = jnp.clip(jnp.asarray(position, dtype=vec.dtype), lo, hi)
        targets = p[None, :] + vec
    return targets, in_workspace(targets)


def choose(key, scores, valid):
    """Index of the best valid score, ties (within 1e-6) broken uniformly at random.

    Only valid actions are ever chosen. A NaN score counts as the worst score (the action
    stays a candidate only if every valid score is NaN or −inf; then the choice is uniform
    over the valid actions). If **no** action is valid the result is ``-1`` — traceable, so
    it cannot raise; :func:`select_action` raises on concrete inputs before getting here,
    and a caller under ``jit`` should check ``index >= 0``.

    Args:
        key: PRNG key; scores: (A,) higher is better; valid: (A,) bool.

    Returns:
        () int32 index in [0, A), or -1.
    """
    valid = jnp.asarray(valid, dtype=bool)
    s = jnp.where(valid & ~jnp.isnan(scores), scores, -jnp.inf)
    best = jnp.max(s)
    tol = jnp.where(jnp.isfinite(best), _TIE_TOL * jnp.maximum(1.0, jnp.abs(best)), 0.0)
    cand = valid & (s >= best - tol)
    idx = jax.random.categorical(key, jnp.where(cand, 0.0, -jnp.inf))
    return jnp.where(jnp.any(cand), idx, -1).astype(jnp.int32)


def check_action_inputs(targets, valid):
    """Validate the candidate actions of one decision; return them as arrays.

    Shapes are always checked; values only when concrete (not under ``jit``/``vmap``), so
    tracing keeps working (as ``mechppl.inference.grid._check_point`` does). Under tracing,
    rows of ``targets`` with NaN/inf are instead masked out of ``valid``.

    Args:
        targets: (A, D) absolute targets [m], D = 2 or 3; valid: (A,) bool.

    Returns:
        ``(targets (A, D) float, valid (A,) bool)`` with non-finite rows marked invalid.

    Raises:
        ValueError: wrong shapes; on concrete inputs, a NaN/inf target or no valid action.
    """
    t_shape, v_shape = tuple(jnp.shape(targets)), tuple(jnp.shape(valid))
    if len(t_shape) != 2 or t_shape[1] not in (2, 3) or t_shape[0] == 0:
        raise ValueError(f"targets must have shape (A, 2) or (A, 3) with A >= 1; got {t_shape}")
    if v_shape != t_shape[:1]:
        raise ValueError(
            f"valid must have shape (A,) = ({t_shape[0]},) like targets; got {v_shape}"
        )
    targets = jnp.asarray(targets, dtype=jnp.result_type(float))
    valid = jnp.asarray(valid, dtype=bool)
    finite = jnp.all(jnp.isfinite(targets), axis=-1)
    if not isinstance(targets, jax.core.Tracer):
        bad = np.flatnonzero(~np.asarray(finite))
        if bad.size:
            raise ValueError(f"targets contain NaN or infinite values in rows {bad.tolist()}")
    valid = valid & finite
    if not isinstance(valid, jax.core.Tracer) and not bool(np.any(np.asarray(valid))):
        raise ValueError(
            f"no valid action among the {t_shape[0]} candidates (every target leaves the "
            "workspace or is masked out); nothing can be chosen"
        )
    return targets, valid


# ----------------------------------------------------------------------- scores
def random_scores(filt, key, state, targets):
    """All-equal scores: ``choose`` then picks uniformly among valid actions. (A,)."""
    return jnp.zeros(targets.shape[:1])


def entropy_scores(filt, key, state, targets, k: int = 10, over: str = "hypothesis"):
    """Minus the expected posterior entropy per action, (A,), from k sampled observations.

    Vectorised: ``vmap`` over actions of a ``vmap`` over the k samples. Because the
    prediction does not depend on the sampled observation, it is computed once per action.
    """
    if over not in ENTROPY_OVER:
        raise ValueError(f"entropy over must be one of {ENTROPY_OVER}; got {over!r}")
    if int(k) < 1:
        raise ValueError(f"k (samples per action) must be a positive integer; got {k!r}")
    if over == "state":
        if not isinstance(filt, HasStateEntropy):
            raise ValueError(f"{type(filt).__name__} has no state_entropy(); use over='hypothesis'")

        def ent(s):
            return filt.state_entropy(s)
    else:

        def ent(s):
            return entropy(filt.posterior(s))

    if over == "hypothesis" and getattr(filt, "selection_uses_predictive", False):
        # a filter whose full update is costly (the particle bank): move each particle
        # once per action and reuse the moved particles for every sampled observation
        return _predictive_entropy_scores(filt, key, state, targets, k)
    keys = jax.random.split(key, int(k))

    def one_sample(target, kk):
        k1, k2 = jax.random.split(kk)
        o = filt.sample_observation(k1, state, target)
        return ent(filt.update(k2, state, target, o))

    def one_action(target):
        return jnp.mean(jax.vmap(lambda kk: one_sample(target, kk))(keys))

    return -jax.vmap(one_action)(targets)


def _type_index(filt) -> tuple[np.ndarray, int]:
    """(H,) type index of every hypothesis and the number of types (static, from names)."""
    types = tuple(filt.hypothesis_types)
    names = tuple(dict.fromkeys(types))
    return np.array([names.index(t) for t in types], dtype=np.int32), len(names)


def _group_logsumexp(lj, onehot):
    """Per-group logsumexp of lj (..., P) with a (P, G) bool membership -> (..., G)."""
    return jax.scipy.special.logsumexp(jnp.where(onehot, lj[..., :, None], -jnp.inf), axis=-2)


def predictive_kernel(filt, pred):
    """``(sample(key, handles, rots, i), log_prob(o, handles, rots))`` of a Predictive's
    points for one action: point i's draw, every point's log density of o (P,). Positions
    only (``pred.orientations`` None): ``filt.observation``'s, as before; the orientation
    observed: ``filt.pose``'s (``rots`` (P, 3, 3)), so entropy and infogain value it."""
    if pred.orientations is None:
        model = filt.observation

        def sample(key, handles, rots, i):
            return model.sample(key, handles[i])

        def log_prob(o, handles, rots):
            return model.log_prob(o, handles)

        return sample, log_prob
    model = filt.pose

    def sample_pose(key, handles, rots, i):
        return model.sample(key, handles[i], rots[i])

    def log_prob_pose(o, handles, rots):
        return model.log_prob(o, handles, rots)

    return sample_pose, log_prob_pose


def _predictive_entropy_scores(filt, key, state, targets, k):
    """Entropy strategy on a :class:`~mechppl.inference.base.Predictive`: minus the mean
    entropy of p(hypothesis | o) over k observations drawn from each action's predictive."""
    k_pred, k_obs = jax.random.split(key)
    pred = filt.predictive(k_pred, state, targets)
    n_h = len(filt.hypothesis_names)
    onehot = pred.hypothesis[:, None] == jnp.arange(n_h)[None, :]
    sample, log_prob = predictive_kernel(filt, pred)
    keys = jax.random.split(k_obs, int(k))

    def one_action(handles, log_w, rots):
        def one_sample(kk):
            k1, k2 = jax.random.split(kk)
            i = jax.random.categorical(k1, log_w)
            o = sample(k2, handles, rots, i)
            lj = log_w + log_prob(o, handles, rots)
            per = _group_logsumexp(lj, onehot)
            return entropy(jax.nn.softmax(per))

        return jnp.mean(jax.vmap(one_sample)(keys))

    return -jax.vmap(one_action)(pred.handles, pred.log_w, pred.orientations)


def infogain_scores(filt, key, state, targets, k: int = 10):
    """Expected information gain about the mechanism *type*, I(type; o | a) [nats], (A,).

    Nested Monte Carlo (SPEC §6 "beyond the thesis"; thesis §6.3) on the belief's one-step
    :class:`~mechppl.inference.base.Predictive` (``filt.predictive``): for every type m,
    k observations o_mj are drawn from that type's predictive p(o | m, a) (stratified by
    type), and

        I(type; o | a) ≈ Σ_m p(m) (1/k) Σ_j [log p(o_mj | m, a) − log p(o_mj | a)],

    with p(o | m, a) the inner sum over all of m's points (the bank's ``n_predictive``
    particles of the type, moved once under a, or every grid cell; the inner sum includes
    the point that drew o, a bias of order 1/points on the bank, none on the grid) — so the
    prediction is computed once per action
    and reused for all k·(number of types) sampled observations. The same keys serve every
    action (common random numbers). Since I = H(type) − E_o H(type | o) and H(type) does
    not depend on a, this ranks actions as the entropy strategy over the type marginal
    does; it is the lower-variance estimator (stratified, exact inner sums on the grid).

    Requires ``filt.predictive`` (grid filter, particle bank) and a ``filt.observation``.
    """
    if int(k) < 1:
        raise ValueError(f"k (samples per action and type) must be a positive integer; got {k!r}")
    if not isinstance(filt, HasPredictive):
        raise ValueError(
            f"{type(filt).__name__} has no predictive(); the infogain strategy needs one "
            "(GridFilter and ParticleBank have it)"
        )
    k_pred, k_obs = jax.random.split(key)
    pred = filt.predictive(k_pred, state, targets)
    type_of, n_t = _type_index(filt)
    ptype = jnp.asarray(type_of)[pred.hypothesis]  # (P,)
    onehot = ptype[:, None] == jnp.arange(n_t)[None, :]  # (P, T)
    sample, log_prob = predictive_kernel(filt, pred)
    keys = jax.random.split(k_obs, (n_t, int(k)))

    def one_action(handles, log_w, rots):
        log_pm = _group_logsumexp(log_w, onehot)  # (T,) log p(m)

        def one_type(m, kk_m):
            lw_m = jnp.where(ptype == m, log_w, -jnp.inf)

            def one_sample(kk):
                k1, k2 = jax.random.split(kk)
                i = jax.random.categorical(k1, lw_m)
                o = sample(k2, handles, rots, i)
                lj = log_w + log_prob(o, handles, rots)  # (P,) log p(o, point)
                log_po = jax.scipy.special.logsumexp(lj)
                log_pom = _group_logsumexp(lj, onehot)[m] - log_pm[m]
                return log_pom - log_po

            alive = jnp.isfinite(log_pm[m])
            terms = jax.vmap(one_sample)(kk_m)
            return jnp.where(
                alive, jnp.exp(log_pm[m]) * jnp.mean(jnp.where(alive, terms, 0.0)), 0.0
            )

        return jnp.sum(jax.vmap(one_type)(jnp.arange(n_t), keys))

    return jax.vmap(one_action)(pred.handles, pred.log_w, pred.orientations)


def racing_scores(filt, key, state, targets):
    """Distance [m] between the nominal observations of the two most probable hypotheses
    (each at its most probable state) for every action, (A,)."""
    p = filt.posterior(state)
    _, top = jax.lax.top_k(p, 2) if p.shape[0] >= 2 else (None, jnp.zeros((2,), jnp.int32))

    def one(target):
        nom = filt.nominal_observations(state, target)
        return jnp.linalg.norm(nom[top[0]] - nom[top[1]])

    return jax.vmap(one)(targets)


def select_action(
    filt,
    key,
    state,
    targets,
    valid,
    strategy: str = "racing",
    k: int = 10,
    over: str = "hypothesis",
):
    """Choose an action. Pure; ``filt``, ``strategy``, ``k``, ``over`` are static.

    Args:
        filt: any ``BeliefFilter``.
        key: PRNG key.
        state: the filter's state.
        targets: (A, D) absolute targets [m] (D the filter's: 2, or 3 in space); valid:
            (A,) bool (workspace rule).
        strategy: a name in :data:`STRATEGIES`: ``"random"``, ``"entropy"``, ``"racing"``
            or one added with :func:`register_strategy`.
        k: sampled observations per action (entropy; passed to any score function that
            takes ``k``).
        over: ``"hypothesis"`` or ``"state"`` (entropy; likewise).

    Returns:
        ``(index () int, scores (A,))`` — higher score is better. A target row with
        NaN/inf is never chosen; under ``jit`` the index is -1 if no action is valid.

    Raises:
        ValueError: an unknown strategy, wrong shapes (of the inputs or of the scores), or
        — on concrete inputs — NaN/inf targets or no valid action
        (:func:`check_action_inputs`).
    """
    return _select(filt, key, state, targets, valid, get_strategy(strategy), k, over)


def _select(filt, key, state, targets, valid, score_fn, k, over):
    targets, valid = check_action_inputs(targets, valid)
    k_score, k_choose = jax.random.split(key)
    scores = score_fn(filt, k_score, state, targets, **_options_for(score_fn, k, over))
    scores = jnp.asarray(scores)
    if scores.shape != targets.shape[:1]:
        raise ValueError(
            f"a strategy's score function must return one score per action, shape "
            f"({targets.shape[0]},); got {scores.shape}"
        )
    return choose(k_choose, scores, valid), scores


def make_selector(filt, strategy: str = "racing", k: int = 10, over: str = "hypothesis"):
    """A jitted ``(key, state, targets, valid) -> (index, scores)`` for one filter.

    The strategy's score function is looked up once, here: re-registering the name later
    does not change this selector.

    The inputs are checked (:func:`check_action_inputs`) before the jitted call, so
    concrete NaN targets or an all-invalid mask raise ``ValueError`` here too.
    """
    score_fn = get_strategy(strategy)
    if over not in ENTROPY_OVER:
        raise ValueError(f"entropy over must be one of {ENTROPY_OVER}; got {over!r}")

    @jax.jit
    def jitted(key, state, targets, valid):
        return _select(filt, key, state, targets, valid, score_fn, k, over)

    def selector(key, state, targets, valid):
        targets, valid = check_action_inputs(targets, valid)
        return jitted(key, state, targets, valid)

    return selector


register_strategy("random", random_scores)
register_strategy("entropy", entropy_scores)
register_strategy("racing", racing_scores)
register_strategy("infogain", infogain_scores)
