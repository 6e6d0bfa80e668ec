"""The one filter interface shared by the grid filter and the particle bank.

Action selection (:mod:`mechppl.actions`), the studies, the demo and the actuation metric
work with any object satisfying :class:`BeliefFilter`. A filter object is an immutable,
hashable description (so it can be a static ``jit`` argument); its *state* is a small
NamedTuple pytree. Every method below is a pure JAX function of the state, so it can be
``jit``-ted, ``vmap``-ped over actions and sampled observations, and ``scan``-ned over time.

A *hypothesis* is what the filter reports a posterior over: a model-parameter pair for the
grid filter (thesis §3), a model type for the particle bank (thesis §5) and the quadrature
filter (:mod:`mechppl.inference.quadrature`).

A whole recorded run of any filter is the one run function
:func:`mechppl.inference.run_filter` (one ``lax.scan`` of :meth:`BeliefFilter.update`,
returning the final state and a :class:`~mechppl.inference.run.FilterTrace`); many runs
are a ``jax.vmap`` of it. Filter-specific per-step extras (the particle bank's ESS and
resampling flags) come from the filter's own trace producer (:meth:`ParticleBank.run`).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import jax
import jax.numpy as jnp

# the unexplained-data floor belongs to the observation model; re-exported here, where the
# filters and their tests have always found it
from mechppl.models.observation import (  # noqa: F401
    UNEXPLAINED_TAIL,
    Disc,
    Gaussian,
    unexplained_log_lik,
)

State = Any  # a NamedTuple pytree


@runtime_checkable
class BeliefFilter(Protocol):
    #: one label per hypothesis, e.g. "table-3.3/revolute-1" or "revolute"; length H
    hypothesis_names: tuple[str, ...]
    #: the mechanism type name of each hypothesis; length H
    hypothesis_types: tuple[str, ...]

    def init(self, key: jax.Array) -> State:
        """Prior belief; every hypothesis starts with its handle at the origin."""
        ...

    def update(self, key: jax.Array, state: State, target: jax.Array, obs: jax.Array) -> State:
        """Belief after commanding absolute ``target`` (2,) and observing ``obs`` (2,).

        Updates the running log evidence of every hypothesis in log space.
        """
        ...

    def log_evidence(self, state: State) -> jax.Array:
        """Running log p(o_1:t | hypothesis, a_0:t-1), shape (H,)."""
        ...

    def posterior(self, state: State) -> jax.Array:
        """Posterior probability of each hypothesis (H,), summing to one."""
        ...

    def sample_observation(self, key: jax.Array, state: State, target: jax.Array) -> jax.Array:
        """One draw (2,) from the belief's predictive: s ~ b, x' ~ transition, o ~ obs."""
        ...

    def nominal_observations(self, state: State, target: jax.Array) -> jax.Array:
        """Noise-free handle (H, 2) of each hypothesis's most probable state moved toward
        ``target`` — what statistical racing compares (SELECTACTIONRACING)."""
        ...


# ------------------------------------------------------------- optional capabilities
# Typed sub-protocols of BeliefFilter: a caller that needs one checks it once with
# ``isinstance`` (runtime_checkable: the members are present), not by probing names.


@runtime_checkable
class HasPredictive(BeliefFilter, Protocol):
    """A filter with a one-step :class:`Predictive` (the infogain strategy; the entropy
    strategy's predictive route) and the observation model its points are read with."""

    observation: Gaussian | Disc

    def predictive(self, key: jax.Array, state: State, targets: jax.Array) -> Predictive:
        """The predictive of the next observation for each of ``targets`` (A, 2) [m]."""
        ...


@runtime_checkable
class HasStateEntropy(BeliefFilter, Protocol):
    def state_entropy(self, state: State) -> jax.Array:
        """Entropy [nats] of the joint belief over (hypothesis, state), ()."""
        ...


@runtime_checkable
class HasLogMarginal(BeliefFilter, Protocol):
    def log_marginal_likelihood(self, state: State) -> jax.Array:
        """log p(o_1:t) of the whole hypothesis space under the filter's own prior, ()."""
        ...


@runtime_checkable
class HasTypePrior(BeliefFilter, Protocol):
    def log_type_prior(self) -> jax.Array:
        """log p(hypothesis), (H,)."""
        ...


@runtime_checkable
class HasMapHypothesis(BeliefFilter, Protocol):
    """A filter that names its own most probable single hypothesis of a type (the built-in
    filters are read by :func:`mechppl.inference.readout.map_hypothesis` instead)."""

    def map_hypothesis(self, state: State, type_name: str) -> Any:
        """The MAP ``Mechanism`` of type ``type_name`` under ``state``."""
        ...


@runtime_checkable
class CountsUnexplained(BeliefFilter, Protocol):
    """A filter whose state counts ``n_unexplained``, the observations no hypothesis
    explains (:func:`diagnose_unexplained`)."""

    def explains_data(self, state: State) -> bool:
        """Whether every observation so far is explained (concrete state)."""
        ...

    def diagnosis(self, state: State) -> str:
        """The one-line reading of the count (:func:`diagnose_unexplained`)."""
        ...

    def warn_if_unexplained(self, state: State, *, stacklevel: int = 2) -> bool:
        """Warn :class:`NoHypothesisExplainsData` when the count is positive."""
        ...


def entropy(p, axis=-1):
    """Shannon entropy in nats of probabilities ``p`` along ``axis`` (0 log 0 = 0)."""
    p = jnp.asarray(p)
    return -jnp.sum(jnp.where(p > 0, p * jnp.log(jnp.where(p > 0, p, 1.0)), 0.0), axis=axis)


class NoHypothesisExplainsData(UserWarning):
    """Warned when an observation lies far outside what every hypothesis allows."""


def diagnose_unexplained(n_unexplained, t, observation: Gaussian | Disc) -> str:
    """The one-line reading of a filter's ``n_unexplained`` (concrete; scalar or batched).

    Every filter's ``diagnosis(state)`` is this, so the grid filter and the particle bank
    answer in the same words, e.g. ``"no hypothesis explains the data: 2 of 7 observations
    lie beyond what the noise model allows (sigma_obs = 0.1 m, tail 1e-06); ..."`` for a
    :class:`~mechppl.models.observation.Gaussian` and ``"... allows (disc radius 0.03 m)"``
    for a :class:`~mechppl.models.observation.Disc`.

    Args:
        n_unexplained: the state's count, () or batched (R,).
        t: the state's number of updates, of the same shape.
        observation: the filter's observation model (its ``floor_note()`` names it).
    """
    import numpy as np

    n, t = np.asarray(n_unexplained), np.asarray(t)
    tail = f"({observation.floor_note()})"
    advice = (
        "; the posterior only ranks wrong models (check units, the noise setting, or add a "
        "mechanism type)"
    )
    if n.ndim:
        k = int(np.sum(n > 0))
        if k == 0:
            return (
                f"every observation is explained in all {n.size} runs: 0 of {int(t.sum())} "
                f"observations lie beyond what the noise model allows {tail}"
            )
        return (
            f"no hypothesis explains the data in {k} of {n.size} runs: {int(n.sum())} of "
            f"{int(t.sum())} observations lie beyond what the noise model allows {tail}" + advice
        )
    if int(n) == 0:
        return (
            f"every observation is explained: 0 of {int(t)} observations lie beyond what "
            f"the noise model allows {tail}"
        )
    return (
        f"no hypothesis explains the data: {int(n)} of {int(t)} observations lie beyond what "
        f"the noise model allows {tail}" + advice
    )


def filter_dim(filt) -> int:
    """The size D of a filter's targets and observations: its ``dim`` (the particle bank:
    2, or 3 over :mod:`mechppl.models.spatial`'s types), a noise marginal's components',
    else 2 (the grid and quadrature filters, and a filter that does not say, are planar)."""
    dim = getattr(filt, "dim", None)
    if dim is None and getattr(filt, "components", None):
        return filter_dim(filt.components[0])
    return 2 if dim is None else int(dim)


def is_concrete(a) -> bool:
    """Whether ``a`` holds a value (not a tracer inside ``jit``/``vmap``/``scan``)."""
    return not isinstance(a, jax.core.Tracer)


def warn_if_unexplained(filt, state, *, stacklevel: int = 2) -> bool:
    """Warn :class:`NoHypothesisExplainsData` with ``filt.diagnosis(state)`` when a concrete
    ``state`` (or batch of states) has unexplained observations; return whether it warned.
    Traced states are left alone (returns False): under ``jit`` the count stays in the
    state."""
    import warnings

    import numpy as np

    n = state.n_unexplained
    if not is_concrete(n) or not np.any(np.asarray(n) > 0):
        return False
    warnings.warn(filt.diagnosis(state), NoHypothesisExplainsData, stacklevel=stacklevel + 1)
    return True


def warn_if_newly_unexplained(filt, old, new, obs, *, stacklevel: int = 2) -> None:
    """After one concrete ``update``: warn when this observation ``obs`` (D,) is one no
    hypothesis explains (``n_unexplained`` went up from ``old`` to ``new``)."""
    import warnings

    import numpy as np

    a, b = old.n_unexplained, new.n_unexplained
    if not (is_concrete(a) and is_concrete(b)) or np.ndim(a) or int(b) <= int(a):
        return
    o = np.asarray(obs, dtype=float)
    warnings.warn(
        f"{filt.diagnosis(new)}; the latest is observation {int(new.t)} at "
        f"({', '.join(f'{v:.4g}' for v in o.reshape(-1))}) m",
        NoHypothesisExplainsData,
        stacklevel=stacklevel + 1,
    )


class Predictive(NamedTuple):
    """A belief's one-step predictive of the next observation, for every candidate action,
    as a weighted mixture of observation kernels (what action selection on any belief
    needs; thesis §3.3, SPEC §6).

    The predictive of o after action a is Σ_p exp(log_w[a, p]) · obs(o | handles[a, p]),
    each point p belonging to hypothesis ``hypothesis[p]``. Grid filter: the points are the
    cells, exact. Particle bank: each type's particles subsampled and moved once under
    every action (with transition noise), then reused for every sampled observation.

    Attributes:
        handles: (A, P, D) predicted handle positions [m].
        log_w: (A, P) log joint probability of (hypothesis, point) after the action
            (logsumexp over P is 0 for every a; −inf marks padding).
        hypothesis: (P,) int32 hypothesis index (into ``filt.hypothesis_names``).
        orientations: ``None`` (positions observed), or (A, P, 3, 3) the predicted grasp
            rotations of a filter that observes the orientation (a particle bank with
            ``orientation_sigma_deg``): the kernel is then ``filt.pose``'s, position and
            orientation (:func:`mechppl.actions.predictive_kernel`).
    """

    handles: jax.Array
    log_w: jax.Array
    hypothesis: jax.Array
    orientations: jax.Array | None = None


def jitted_methods(prefix: str, names) -> dict:
    """One module-level jitted function per method name, the filter a static argument.

    ``jitted_methods("grid", ("update",))["update"](filt, *args)`` runs
    ``filt._update(*args)`` under ``jax.jit`` with ``filt`` static, so a filter that
    compares and hashes equal to one already compiled for reuses its executables: the jit
    strategy the filters share (module-level functions, the filter a static argument).
    """

    def method(name: str):
        def f(filt, *args):
            return getattr(filt, "_" + name)(*args)

        f.__name__ = f"{prefix}_{name}"
        return f

    return {name: jax.jit(method(name), static_argnums=0) for name in names}
