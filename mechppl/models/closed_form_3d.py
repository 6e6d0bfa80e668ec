"""The closed forms of the 3-D revolute and prismatic (``docs/spatial.md``, slice 3): the
planar ones of :mod:`mechppl.models.closed_form`, read in the mechanism's own frame.

Under the isotropic 3-D Gaussian (``Gaussian(σ)``) the density of o − h depends on its norm
alone, so it factorises over any orthonormal frame. In the frame R(t, a) = (e₁, e₂, n) of
:func:`mechppl.models.sphere.frame` (the chart's, the one the types' kinematics use):

* **revolute-3d**, θ = (t, a, r, α₀): the handle moves in the plane ⟂ n through the
  pivot, which contains the origin (n·p = 0). The in-plane coordinates (e₁·o, e₂·o) see the
  planar revolute with θ = (r, α₀) (the pivot −r(cos α₀, sin α₀), the same step: the
  planar flow driven by the target's projection (e₁·a, e₂·a)); the normal coordinate n·o
  is N(0, σ²) whatever the configuration. So ℓ_t(θ) = ℓ_t^planar(r, α₀; projected a, o)
  + log N(n·o; 0, σ²), and the adapted proposal is the planar one (the normal factor is
  a constant of α).
* **prismatic-3d**, θ = (t, a), the line u = n: the along-line coordinate u·o sees the
  planar prismatic with φ = 0 (its axis the frame's first), the across coordinates e₁·o
  and e₂·o are N(0, σ²) each; the planar prismatic's terms take (u·o, e₁·o), the factor
  of e₂·o is added.

No planar maths is repeated here: each function rotates, calls the planar closed form and
adds the normal factors. The free and fixed bodies in space use the planar functions
directly (they are written over the point's dimension). Units: metres and radians;
log-likelihoods in nats; pure JAX on one θ.
"""

from __future__ import annotations

import jax.numpy as jnp

from mechppl.models import closed_form as cf
from mechppl.models.registry import PRISMATIC, REVOLUTE
from mechppl.models.sphere import frame


def _normal(observation, *coords):
    """Σ log N(c; 0, σ²) of coordinates orthogonal to the mechanism's locus () [nats]."""
    c = jnp.stack(coords)
    return observation.log_prob_convolved(c, jnp.zeros_like(c), (None,) * len(coords))


def _revolute_frame(theta, target, obs):
    """(θ_planar (2,), target (2,), obs (2,), n·obs ()): the revolute in its plane."""
    R = frame(theta[0], theta[1])
    a, o = R.T @ target, R.T @ obs
    return theta[2:4], a[:2], o[:2], o[2]


def _prismatic_frame(theta, target, obs):
    """(θ_planar = (0,), target (2,), obs (2,), e₂·obs ()): the line as the first axis of
    the plane (u, e₁), e₂ across."""
    R = frame(theta[0], theta[1])
    P = jnp.stack([R[:, 2], R[:, 0]])  # rows u, e₁
    return jnp.zeros((1,), theta.dtype), P @ target, P @ obs, jnp.dot(R[:, 1], obs)


# (kind, θ, target (3,), obs (3,), σ_trans, observation, controller) -> () [nats]
def revolute3d_log_lik(kind, theta, target, obs, sigma_trans, observation, controller):
    th, a, o, on = _revolute_frame(theta, target, obs)
    ll = cf.revolute_log_lik(REVOLUTE, th, a, o, sigma_trans, observation, controller)
    return ll + _normal(observation, on)


def prismatic3d_log_lik(kind, theta, target, obs, sigma_trans, observation, controller):
    th, a, o, off = _prismatic_frame(theta, target, obs)
    ll = cf.prismatic_log_lik(PRISMATIC, th, a, o, sigma_trans, observation, controller)
    return ll + _normal(observation, off)


# (kind, key, θ, nominal (1,), obs (3,), σ_trans, observation) -> (x (1,), log_w ())
def revolute3d_adapted(kind, key, theta, nominal, obs, sigma_trans, observation):
    """The planar revolute's proposal on its nodes in the circle's plane; the weight is its
    unbiased estimate of the in-plane factor times the exact normal factor."""
    th, _, o, on = _revolute_frame(theta, obs, obs)
    x, lw = cf.revolute_adapted(REVOLUTE, key, th, nominal, o, sigma_trans, observation)
    return x, lw + _normal(observation, on)


def prismatic3d_adapted(kind, key, theta, nominal, obs, sigma_trans, observation):
    """The Gaussian posterior of β; the weight is exactly ℓ_t(θ)."""
    th, _, o, off = _prismatic_frame(theta, obs, obs)
    x, lw = cf.prismatic_adapted(PRISMATIC, key, th, nominal, o, sigma_trans, observation)
    return x, lw + _normal(observation, off)
