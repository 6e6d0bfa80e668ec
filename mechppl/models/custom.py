"""User-defined mechanism types without subclassing: kinematics as plain functions.

Two ways to add a type (``docs/custom_mechanisms.md``):

1. Subclass :class:`mechppl.models.base.MechanismType` (as the built-in types do).
2. Call :func:`custom_type` with pure-JAX functions — either a ``substep`` (one controller
   sub-step, from which the generic sub-stepped flow is built) or a black-box ``step``.

The result is hashable and behaves like a built-in type everywhere: the world, the
batched simulator, the NumPyro program and the filters.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import jax.numpy as jnp

from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    Marginal,
    MechanismType,
    check_anchored,
    check_prior_anchored,
    controller_flow,
)


@dataclass(frozen=True, eq=False)
class CustomType(MechanismType):
    """A mechanism type assembled from functions; see :func:`custom_type`."""

    name: str = field(default="custom", init=True)  # type: ignore[assignment]
    param_names: tuple[str, ...] = field(default=(), init=True)  # type: ignore[assignment]
    param_units: tuple[str, ...] = field(default=(), init=True)  # type: ignore[assignment]
    config_names: tuple[str, ...] = field(default=(), init=True)  # type: ignore[assignment]
    config_units: tuple[str, ...] = field(default=(), init=True)  # type: ignore[assignment]
    angular: tuple[bool, ...] = field(default=(), init=True)  # type: ignore[assignment]
    marginal: Marginal | None = field(default=None, repr=False)  # type: ignore[assignment]
    start_fn: Callable | None = None
    handle_fn: Callable | None = None
    step_fn: Callable | None = None
    substep_fn: Callable | None = None
    project_fn: Callable | None = None
    scale_fn: Callable | None = None
    prior_fn: Callable | None = None
    validate_fn: Callable | None = None

    def __hash__(self):
        return id(self)

    def start(self, theta):
        return self.start_fn(theta)

    def handle(self, theta, x):
        return self.handle_fn(theta, self.project(theta, x))

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        if self.step_fn is not None:
            return self.step_fn(theta, self.project(theta, x), target)
        return controller_flow(self, theta, x, target, controller)

    def substep(self, theta, x, target, delta):
        if self.substep_fn is None:
            raise NotImplementedError(f"{self.name} was given neither step nor substep")
        return self.substep_fn(theta, x, target, delta)

    def project(self, theta, x):
        x = super().project(theta, x)
        return self.project_fn(theta, x) if self.project_fn is not None else x

    def config_scale(self, theta, x):
        if self.scale_fn is not None:
            return self.scale_fn(theta, x)
        return jnp.ones((self.n_config,), dtype=jnp.result_type(x))

    def default_prior(self):
        return self.prior_fn() if self.prior_fn is not None else None

    def validate(self, theta):
        arr = super().validate(theta)
        if self.validate_fn is not None:
            self.validate_fn(arr)
        return arr


def custom_type(
    name: str,
    *,
    param_names=(),
    config_names=(),
    start: Callable,
    handle: Callable,
    step: Callable | None = None,
    substep: Callable | None = None,
    project: Callable | None = None,
    config_scale: Callable | None = None,
    prior: Callable | None = None,
    validate: Callable | None = None,
    param_units=None,
    config_units=None,
    angular=None,
    marginal: Marginal | None = None,
    example_theta=None,
) -> CustomType:
    """Build a mechanism type from pure-JAX single-state functions.

    Args:
        name: registry name.
        param_names, config_names: names of θ (n_params,) and x (n_config,).
        start: ``theta -> x0`` — must put the handle at the origin (anchoring).
        handle: ``(theta, x) -> (2,)`` forward kinematics [m].
        step: black-box ``(theta, x, target) -> x_next`` nominal transition, or
        substep: ``(theta, x, target, delta) -> x`` one controller sub-step (≤ delta m).
        project: ``(theta, x) -> x`` clamp to joint stops (optional).
        config_scale: ``(theta, x) -> (n_config,)`` metres per unit (default ones).
        prior: zero-argument callable returning a NumPyro distribution over θ.
        validate: ``theta -> None`` raising ``ValueError`` on bad parameters.
        angular: which configuration variables are angles.
        marginal: the type's closed forms (:class:`~mechppl.models.base.Marginal`) when its
            steps are independent given θ: the quadrature filter, NUTS, the bank's adapted
            proposal and exact MH.
        example_theta: a parameter vector checked (validated, then anchored) here.

    Anchoring (SPEC §3) is checked at creation whatever is given: a type without
    parameters at θ = (); ``example_theta`` if given; and, if ``prior`` is given,
    :data:`~mechppl.models.base.PRIOR_CHECK_SAMPLES` θ drawn from it with a fixed seed (the
    particle bank samples θ from the prior and never builds a ``Mechanism``). Every
    ``Mechanism`` of the type is checked again at its own θ.

    Raises:
        ValueError: neither or both of ``step``/``substep``; a start handle away from the
        origin (or ``start``/``handle`` returning the wrong shapes) at any θ checked.
    """
    if (step is None) == (substep is None):
        raise ValueError("give exactly one of `step` (black box) or `substep` (controller flow)")
    n_c = len(config_names)
    kind = CustomType(
        name=name,
        param_names=tuple(param_names),
        param_units=tuple(param_units or ("",) * len(param_names)),
        config_names=tuple(config_names),
        config_units=tuple(config_units or ("",) * n_c),
        angular=tuple(angular or (False,) * n_c),
        marginal=marginal,
        start_fn=start,
        handle_fn=handle,
        step_fn=step,
        substep_fn=substep,
        project_fn=project,
        scale_fn=config_scale,
        prior_fn=prior,
        validate_fn=validate,
    )
    if example_theta is not None:
        check_anchored(kind, kind.validate(example_theta))
    check_prior_anchored(kind)
    return kind
