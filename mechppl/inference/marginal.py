"""Per-step likelihoods with the configuration integrated out, and the locally optimal
proposal, through each type's :class:`~mechppl.models.base.Marginal` (SPEC §5).

For a type whose steps are independent given θ, ℓ_t(θ) = log p(o_t | θ, a_t) is the
configuration integral

    ℓ_t(θ) = log ∫ N(x; step(θ, x₀, a_t), σ_x²) p(o_t | h(θ, x)) dx,

p the filter's observation model, and the locally optimal ("adapted") proposal
x_t ~ p(x | θ, x_{t−1}, a_t, o_t) comes from the same integrand. Both serve the particle
bank (``ParticleBank(proposal="adapted")`` and ``rejuvenation="mh"``,
:mod:`mechppl.inference.smc`); the type supplies them (``kind.marginal.log_lik``,
``kind.marginal.adapted``; the four simple types' are in :mod:`mechppl.models.closed_form`)
and the observation model the Gaussian convolution they integrate with
(:func:`~mechppl.models.observation.has_convolution`): a closed form exists for a type
*and* an observation model, one rule that the bank's MH move, its adapted proposal and
the quadrature filter all ask. Units: metres and radians; log-likelihoods in nats. All
functions are pure JAX on one θ.
"""

from __future__ import annotations

import warnings

import jax

from mechppl._moved import deprecated
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, MechanismType
from mechppl.models.closed_form import REVOLUTE_NODES
from mechppl.models.observation import Gaussian, has_convolution


def has_marginal(kind: MechanismType, observation=None) -> bool:
    """Whether ``kind`` supplies its closed-form ℓ_t(θ) (:func:`step_log_lik`) — and,
    given an ``observation`` model, whether that model has the Gaussian convolution the
    closed form integrates with (:func:`~mechppl.models.observation.has_convolution`)."""
    if observation is not None and not has_convolution(observation):
        return False
    return kind.marginal is not None and kind.marginal.log_lik is not None


def has_adapted(kind: MechanismType, observation=None) -> bool:
    """Whether ``kind`` has the adapted proposal (:func:`adapted_move`) under
    ``observation`` (as in :func:`has_marginal`), whose increments are then exact or
    unbiased: its ℓ_t(θ), and a draw of x unless it has none."""
    return has_marginal(kind, observation) and (
        kind.n_config == 0 or kind.marginal.adapted is not None
    )


_GAUSSIAN_TREE = jax.tree_util.tree_structure(Gaussian(1.0))


def _observation_model(observation):
    """The observation model a closed form takes; a bare σ_obs [m] (the old signature) is
    ``Gaussian(σ_obs)`` with a ``DeprecationWarning`` (a traced σ too)."""
    if has_convolution(observation):
        return observation
    if hasattr(observation, "__float__"):
        warnings.warn(
            "passing sigma_obs to a closed form is deprecated: pass the observation model "
            "(Gaussian(sigma_obs))",
            DeprecationWarning,
            stacklevel=3,
        )
        if isinstance(observation, jax.core.Tracer):  # σ as a pytree leaf, unvalidated
            return jax.tree_util.tree_unflatten(_GAUSSIAN_TREE, [observation])
        return Gaussian(observation)
    raise ValueError(
        f"no closed form under the observation model {observation!r}: it has no Gaussian "
        "convolution (log_prob_convolved; mechppl.models.observation.has_convolution)"
    )


def step_log_lik(
    kind: MechanismType,
    theta,
    target,
    obs,
    sigma_trans,
    observation,
    controller: Controller = DEFAULT_CONTROLLER,
):
    """ℓ_t(θ) = log p(o_t | θ, a_t) with the configuration integrated out, () [nats].

    Args:
        kind: a type with a closed form (:func:`has_marginal`).
        theta: (n_params,); target, obs: (2,) [m]; sigma_trans: [m].
        observation: the observation model, one with the Gaussian convolution (an
            isotropic :class:`~mechppl.models.observation.Gaussian`).

    Raises:
        ValueError: a type without a closed-form ``marginal.log_lik``, or an observation
        model without the convolution (the disc).
    """
    if not has_marginal(kind):
        raise ValueError(
            f"no closed-form per-step likelihood for {kind.name!r}: the type gives no "
            "marginal.log_lik (mechppl.models.base.Marginal)"
        )
    observation = _observation_model(observation)
    return kind.marginal.log_lik(kind, theta, target, obs, sigma_trans, observation, controller)


def adapted_move(kind: MechanismType, key, theta, nominal, obs, sigma_trans, observation):
    """Draw x_t from the locally optimal proposal and return its log incremental weight.

    The weight is p(x_t | nominal) p(o_t | θ, x_t) / q(x_t): exactly
    log p(o_t | θ, nominal) for free and prismatic (Gaussian posterior), an unbiased
    one-draw estimate of it for revolute (piecewise-constant proposal on the
    :func:`step_log_lik` nodes).

    Args:
        kind: a type with ``marginal.adapted``; key: PRNG key; theta: (n_params,);
        nominal: (n_config,) the nominal next configuration; obs: (2,) [m];
        sigma_trans: [m]; observation: as in :func:`step_log_lik`.

    Returns:
        ``(x (n_config,), log_weight ())``.
    """
    if kind.marginal is None or kind.marginal.adapted is None:
        raise ValueError(
            f"no adapted proposal for {kind.name!r}: the type gives no marginal.adapted "
            "(mechppl.models.base.Marginal)"
        )
    observation = _observation_model(observation)
    return kind.marginal.adapted(kind, key, theta, nominal, obs, sigma_trans, observation)


__getattr__ = deprecated(  # the name list the types' Marginal members replace
    __name__,
    {
        "MARGINAL_TYPES": (
            lambda: ("free", "fixed", "prismatic", "revolute"),
            "MARGINAL_TYPES is deprecated: a type has a closed form when has_marginal(kind)",
        )
    },
)


__all__ = ["REVOLUTE_NODES", "adapted_move", "has_adapted", "has_marginal", "step_log_lik"]
