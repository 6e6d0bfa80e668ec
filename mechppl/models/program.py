"""Each mechanism as a NumPyro program over an action sequence (SPEC §5).

The program samples θ from the type's prior, starts at the anchored x₀(θ), and for each
action samples the next configuration around the nominal transition and the observation
around the handle (observed when data are given)::

    θ ~ prior
    x_0 = x₀(θ)
    x_t ~ N(step(θ, x_{t-1}, a_{t-1}), diag(σ_trans / scale(θ, ·))²)   t = 1..T
    o_t ~ p(· | h(θ, x_t))      (default N(h, σ_obs² I); or the disc of Eq. 4.7)

The observation density is the observation model's NumPyro distribution
(:mod:`mechppl.models.observation`), the same object the world and the filters use.

Sites: ``"theta"`` (n_params,), ``"x"`` (T, n_config), ``"obs"`` (T, 2). Fixed has no
``"x"`` site, free no ``"theta"``. The filters compute the evidence of exactly this program.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.contrib.control_flow import scan

from mechppl.domain import check_targets
from mechppl.models.base import DEFAULT_CONTROLLER, Controller, MechanismType
from mechppl.models.noise import Noise, check_noise, transition_scale
from mechppl.models.observation import Disc, Gaussian, resolve_observation
from mechppl.models.pose import Pose
from mechppl.models.registry import get_type


def mechanism_program(
    kind: MechanismType | str,
    targets,
    noise: Noise,
    obs=None,
    *,
    prior=None,
    controller: Controller = DEFAULT_CONTROLLER,
    observation: Gaussian | Disc | None = None,
):
    """NumPyro model of one mechanism type over absolute targets (T, 2).

    Args:
        kind: mechanism type or its name.
        targets: (T, 2) absolute action targets [m].
        noise: the filter's :class:`Noise` (σ_trans > 0, σ_obs > 0).
        obs: optional (T, 2) observations to condition on.
        prior: optional NumPyro distribution over θ replacing the type's default.
        controller: the compliant controller.
        observation: the observation model (:mod:`mechppl.models.observation`); ``None``
            is ``Gaussian(noise.sigma_obs)``. A ``Gaussian`` must have σ = σ_obs
            (``ValueError`` otherwise); a ``Disc`` does not use σ_obs. A
            :class:`~mechppl.models.pose.Pose` observing the orientation (its position
            model's σ = σ_obs) makes ``"obs"`` (T, D + 4): the position, then the grasp's
            unit quaternion (:class:`~mechppl.models.pose.PoseDistribution`).
    """
    kind = get_type(kind)
    noise = check_noise(Noise(*noise), positive=True)
    pose = observation if isinstance(observation, Pose) and observation.orientation else None
    if pose is not None:  # the grasp's orientation observed: its position part checked
        resolve_observation(pose.position, noise.sigma_obs, "the program")
        observation = pose
    else:
        observation = resolve_observation(observation, noise.sigma_obs, "the program")
    targets = jnp.asarray(targets)
    if obs is not None:
        obs = jnp.asarray(obs)
        want = targets.shape[:-1] + (targets.shape[-1] + (4 if pose is not None else 0),)
        if obs.shape != want:
            raise ValueError(
                f"obs must have shape {want} (the targets' {targets.shape}"
                + (", then the quaternion w, x, y, z" if pose is not None else "")
                + f"); got {obs.shape}"
            )
    if kind.n_params:
        theta = numpyro.sample("theta", prior if prior is not None else kind.default_prior())
    else:
        theta = jnp.zeros((0,))
    x0 = kind.start(theta)

    def transition(x, inp):
        target, o = inp if obs is not None else (inp, None)
        nominal = kind.step(theta, x, target, controller)
        if kind.n_config:
            scale = transition_scale(kind, theta, nominal, noise.sigma_trans)
            x = numpyro.sample("x", dist.Normal(nominal, scale).to_event(1))
        else:
            x = nominal
        h = kind.handle(theta, x)
        if pose is not None:
            d = pose.distribution(h, kind.orientation(theta, x))
        else:
            d = observation.distribution(h)
        numpyro.sample("obs", d, obs=o)
        return x, None

    scan(transition, x0, (targets, obs) if obs is not None else targets)


def simulate_dataset(
    key,
    kind,
    targets,
    noise: Noise,
    num_samples: int = 1,
    *,
    prior=None,
    controller: Controller = DEFAULT_CONTROLLER,
    observation: Gaussian | Disc | None = None,
) -> dict[str, np.ndarray]:
    """Draw ``num_samples`` datasets from the program with ``numpyro.infer.Predictive``
    (``observation`` as in :func:`mechanism_program`).

    Returns:
        dict of site name -> array with a leading (num_samples,) axis.
    """
    from numpyro.infer import Predictive

    tg = check_targets(targets)
    pred = Predictive(mechanism_program, num_samples=int(num_samples))
    out = pred(
        key,
        get_type(kind),
        jnp.asarray(tg),
        Noise(*noise),
        prior=prior,
        controller=controller,
        observation=observation,
    )
    return {k: np.asarray(v) for k, v in out.items()}
