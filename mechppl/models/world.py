"""A simulated "true" world: a mechanism with its own noise and an optional bias (SPEC §4).

The world runs the same mechanism code as the filters (thesis §3.2.5). Each action:

1. nominal next configuration from the controller;
2. optional transition bias — the world moves only a fraction ``bias`` of the way from
   the current configuration to the nominal one (§5.3.1; ``bias=1`` is unbiased);
3. transition noise (σ_trans in metres of handle travel, angles scaled and wrapped);
4. observation: a draw of the world's observation model about the handle
   (:mod:`mechppl.models.observation`): isotropic Gaussian noise σ_obs by default, or the
   disc of thesis Eq. 4.7.

A 3-D mechanism (:mod:`mechppl.models.spatial`, ``kind.dim`` 3) runs the same way on (3,)
targets and handles, observed with isotropic 3-D Gaussian noise (the disc is planar and
refused). With a :class:`~mechppl.models.pose.Pose` observation model that has
``sigma_deg``, either world also reports the grasp's orientation, R_obs = R_true Exp(ε).
Targets are checked against the workspace of their dimension
(the square, or the box of :func:`mechppl.domain.in_workspace`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.domain import check_targets
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, Mechanism
from mechppl.models.noise import Noise, check_noise, config_difference, perturb
from mechppl.models.observation import Disc, Gaussian, resolve_observation
from mechppl.models.pose import Pose


class WorldRun(NamedTuple):
    """What one run of the world produced.

    Attributes:
        targets: (T, D) commanded targets [m] (D = ``kind.dim``: 2, or 3 in space).
        observations: (T, D) noisy handle positions [m]; (T, D + 4) with the grasp's
            observed orientation (the unit quaternion (w, x, y, z) after the position).
        configs: (T+1, n_config) hidden configurations, starting at x₀.
        handles: (T+1, D) noiseless handle positions [m], starting at the origin.
    """

    targets: np.ndarray
    observations: np.ndarray
    configs: np.ndarray
    handles: np.ndarray


@dataclass(frozen=True)
class World:
    """The true mechanism the robot pushes.

    Args:
        mechanism: the true mechanism, planar or 3-D (:attr:`dim`).
        noise: the world's own noise (default: thesis ch. 3, observation noise 0.01 m).
        bias: fraction of the nominal move actually made, in [0, 1].
        controller: the compliant controller.
        observation: the world's observation model (:mod:`mechppl.models.observation`);
            ``None`` (default) is ``Gaussian(noise.sigma_obs)``. A ``Gaussian`` must be
            isotropic with σ equal to ``noise.sigma_obs`` (two different σ are ambiguous:
            ``ValueError``); a ``Disc`` does not use ``noise.sigma_obs`` and is planar (a
            3-D mechanism is observed by the isotropic Gaussian only). A
            :class:`~mechppl.models.pose.Pose` with ``sigma_deg`` also observes the grasp's
            orientation: R_obs = R_true Exp(ε), R_true = ``kind.orientation(θ, x)``, and an
            observation is (D + 4,), the position then the unit quaternion (w, x, y, z); a
            ``Pose`` without it is its position model.
    """

    mechanism: Mechanism
    noise: Noise = Noise(0.0, 0.01)
    bias: float = 1.0
    controller: Controller = DEFAULT_CONTROLLER
    observation: Gaussian | Disc | None = None

    def __post_init__(self):
        object.__setattr__(self, "noise", check_noise(Noise(*self.noise)))
        pose = self.observation if isinstance(self.observation, Pose) else None
        pos = pose.position if pose is not None else self.observation
        pos = resolve_observation(pos, self.noise.sigma_obs, "the world")
        if pose is not None and pose.orientation:
            object.__setattr__(self, "observation", Pose(pos, pose.sigma_deg))
        else:
            object.__setattr__(self, "observation", pos)
        if self.dim != 2 and not isinstance(_position(self.observation), Gaussian):
            raise ValueError(
                f"the kinematic world observes a {self.dim}-D mechanism "
                f"({self.mechanism.kind.name!r}) with an isotropic Gaussian only; "
                f"{self.observation!r} is planar (leave observation=None for "
                f"Gaussian(noise.sigma_obs))"
            )
        b = float(self.bias)
        if not np.isfinite(b) or not 0.0 <= b <= 1.0:
            raise ValueError(f"bias must be a fraction in [0, 1]; got {self.bias!r}")
        object.__setattr__(self, "bias", b)

    @property
    def dim(self) -> int:
        """The size D of the world's targets, handles and observations (``kind.dim``)."""
        return int(getattr(getattr(self.mechanism, "kind", None), "dim", 2))

    def start(self):
        """x₀, (n_config,)."""
        return self.mechanism.start()

    def step(self, key, x, target):
        """One action from configuration ``x``: returns ``(x_next, observation)``.

        Args:
            key: PRNG key.
            x: the current configuration, shape (n_config,) (e.g. ``start()``).
            target: the absolute target (D,) [m], D = :attr:`dim` (not checked against the
                workspace: ``run`` does that).

        Returns:
            ``(x_next (n_config,), observation (D,) [m])``.

        Raises:
            ValueError: ``x`` or ``target`` of the wrong shape (always) or, when concrete
            (not under ``jit``/``vmap``), containing NaN/inf — naming the argument and the
            expected shape.
        """
        kind = self.mechanism.kind
        x = _check_array(
            x, (kind.n_config,), "x", f"the {kind.name} configuration {kind.config_names}"
        )
        what = f"an absolute target ({'x, y' if self.dim == 2 else 'x, y, z'}) [m]"
        target = _check_array(target, (self.dim,), "target", what, dtype=float)
        return _world_step(
            kind,
            self.controller,
            key,
            self.mechanism.theta_array,
            x,
            target,
            self.noise.sigma_trans,
            self.observation,
            self.bias,
        )

    def run(self, key, targets, *, check_workspace: bool = True) -> WorldRun:
        """Run an action sequence of absolute targets (T, D) from x₀ with PRNG ``key``."""
        tg = check_targets(targets, workspace=check_workspace, dim=self.dim)
        xs, obs = _world_run(
            self.mechanism.kind,
            self.controller,
            key,
            self.mechanism.theta_array,
            jnp.asarray(tg),
            self.noise.sigma_trans,
            self.observation,
            self.bias,
        )
        x0 = self.start()
        configs = np.concatenate([np.asarray(x0)[None], np.asarray(xs)], axis=0)
        from mechppl.models.simulate import handles

        h = np.asarray(handles(self.mechanism.kind, self.mechanism.theta_array, configs))
        return WorldRun(tg, np.asarray(obs), configs, h)


def _position(observation):
    """The position part of an observation model (a :class:`Pose`'s, or the model)."""
    return observation.position if isinstance(observation, Pose) else observation


def _check_array(v, shape: tuple, name: str, what: str, dtype=None) -> jax.Array:
    """``v`` as a JAX array of ``shape`` (``dtype`` if given); finite when concrete (tracers
    pass the value check unchecked, so ``jit``/``vmap`` keep working)."""
    got = tuple(np.shape(v)) if not isinstance(v, jax.core.Tracer) else tuple(v.shape)
    if got != shape:
        raise ValueError(f"{name} must have shape {shape} ({what}); got {got}")
    if not isinstance(v, jax.core.Tracer):
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or infinite values: {arr}")
    return jnp.asarray(v, dtype=dtype)


def world_transition(kind, controller, key, theta, x, target, s_trans, observation, bias=1.0):
    """One action of the world, pure and traceable: ``(x_next (n_config,), obs (D,))``.

    ``World.step``/``World.run`` are this function jitted; studies that pick the true
    mechanism inside ``jit`` call it directly.

    Args:
        kind, controller: the mechanism type and the controller (static under ``jit``).
        key: PRNG key (split into the transition's and the observation's).
        theta: (n_params,) parameters; x: (n_config,) current configuration.
        target: (D,) absolute target [m], D = ``kind.dim``.
        s_trans: σ_trans [m of handle travel] (may be traced).
        observation: the observation model (:class:`~mechppl.models.observation.Gaussian`
            or :class:`~mechppl.models.observation.Disc`; static under ``jit``); the
            observation is ``observation.sample(k_obs, handle)``.
        bias: fraction of the nominal move made, in [0, 1] (may be traced).
    """
    if not isinstance(observation, Gaussian | Disc | Pose):
        raise ValueError(
            "world_transition's observation must be an observation model, Gaussian(sigma) or "
            f"Disc(radius) from mechppl.models.observation, or a Pose; got {observation!r}"
        )
    k1, k2 = jax.random.split(key)
    nominal = kind.step(theta, x, target, controller)
    if kind.n_config:
        moved = kind.project(theta, x + bias * config_difference(kind, nominal, x))
    else:
        moved = nominal
    x_next = perturb(kind, k1, theta, moved, s_trans)
    h = kind.handle(theta, x_next)
    if isinstance(observation, Pose) and observation.orientation:
        # R_obs = R_true Exp(ε): the grasp's orientation, observed (D + 4,)
        return x_next, observation.sample(k2, h, kind.orientation(theta, x_next))
    obs = observation.sample(k2, h)
    return x_next, obs


_world_step = jax.jit(world_transition, static_argnums=(0, 1, 7))


def _run_impl(kind, controller, key, theta, targets, s_trans, observation, bias):
    keys = jax.random.split(key, targets.shape[0])

    def body(x, inp):
        k, t = inp
        x_next, o = world_transition(kind, controller, k, theta, x, t, s_trans, observation, bias)
        return x_next, (x_next, o)

    _, (xs, obs) = jax.lax.scan(body, kind.start(theta), (keys, targets))
    return xs, obs


_world_run = jax.jit(_run_impl, static_argnums=(0, 1, 6))
