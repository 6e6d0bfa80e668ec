"""The interface every mechanism type implements, and the compliant-controller settings.

A *mechanism type* (free, fixed, revolute, ...) is a stateless, hashable object that
knows its kinematics; a *mechanism* (:class:`Mechanism`) is a type together with one
parameter vector θ. All hot-path methods take **single** states and are pure JAX, so a
batch is a ``jax.vmap`` away (:func:`mechppl.models.simulate.batch_step`).

Shapes: θ is ``(n_params,)``, a configuration x is ``(n_config,)``, a handle position or
a target is ``(dim,)``: ``(2,)`` for the thesis's planar types, ``(3,)`` for the spatial
ones (:mod:`mechppl.models.spatial`). Units: metres and radians (SPEC §1).

To add a type, subclass :class:`MechanismType` and implement ``start``, ``handle``,
``step`` (and optionally ``substep`` to get the generic sub-stepped controller), plus
``default_prior`` and ``validate``; a type whose steps are independent given θ may also
carry a :class:`Marginal` (its closed forms) — see ``docs/custom_mechanisms.md`` and
``examples/drawer.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Controller(NamedTuple):
    """The compliant controller of SPEC §2, quasi-statically.

    In each of ``substeps`` sub-steps the handle moves toward the target by at most
    ``delta`` metres along the motions the mechanism allows (see ``docs/decisions.md``).
    ``delta * substeps`` (0.5 m by default) exceeds the workspace diagonal, so an
    unobstructed handle always reaches any workspace target.
    """

    delta: float = 0.005
    substeps: int = 100

    @property
    def reach(self) -> float:
        """Total handle travel available in one action [m]."""
        return self.delta * self.substeps


DEFAULT_CONTROLLER = Controller()


class Marginal(NamedTuple):
    """What a type knows with its configuration integrated out (``docs/custom_mechanisms.md``).

    A type carries one (:attr:`MechanismType.marginal`) when, given θ, its steps are
    independent: the nominal next configuration ``step(θ, x, a)`` does not depend on x
    wherever the likelihood is not negligible (the controller's reach covers every
    workspace move), so p(o_1:T | θ) = Π_t p(o_t | θ, a_t). That alone admits it to the
    quadrature filter, the collapsed programs (NUTS, nested sampling) with the generic
    K-node rule over a single configuration variable; each function given adds a use.
    All are pure JAX on one θ; σ in metres, log densities in nats.

    The closed forms integrate x against the filter's observation model, given as
    ``observation``: an isotropic model with the Gaussian convolution
    (:func:`mechppl.models.observation.has_convolution`: ``log_prob_convolved`` — log
    N(o; mean, V + σ² I) —, ``log_prob_sq``, ``variance``, ``axis_cdf``); a filter whose
    observation model has none (the disc) uses none of them.

    Attributes:
        log_lik: ``(kind, θ, target, obs, σ_trans, observation, controller) -> ()``, the
            exact ℓ_t(θ) = log p(o_t | θ, a_t): the particle bank's exact MH rejuvenation
            (``rejuvenation="mh"``).
        adapted: ``(kind, key, θ, nominal (n_config,), obs, σ_trans, observation) -> (x
            (n_config,), log_w ())``, a draw from p(x | θ, nominal, o_t) and its weight, an
            unbiased estimate of exp ℓ_t(θ): the bank's ``proposal="adapted"`` (a type
            without configuration needs only ``log_lik``).
        cell: ``(kind, θ, nominal, obs, σ_trans, observation) -> (log_lik, fit, kl, mean
            (2,), cov (2, 2), cdf (2,))``, the quadrature filter's per-cell terms
            (:class:`mechppl.inference.quadrature.StepTerms`); ``None``: the generic rule
            (no configuration, or K nodes over one configuration variable).
        cells: the quadrature filter's default θ grid, cells per parameter (``None``: 64
            each).
    """

    log_lik: Callable | None = None
    adapted: Callable | None = None
    cell: Callable | None = None
    cells: tuple[int, ...] | None = None


def wrap_angle(a):
    """Wrap angles to [-π, π)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def clip_norm(v, max_norm):
    """Scale vector ``v`` (..., 2) so its length is at most ``max_norm``."""
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v * jnp.minimum(1.0, max_norm / jnp.maximum(n, 1e-300))


def toward(current, goal, max_step):
    """Move scalar ``current`` toward ``goal`` by at most ``max_step``."""
    return current + jnp.clip(goal - current, -max_step, max_step)


@dataclass(frozen=True)
class MechanismType:
    """Base class of a mechanism type (hashable, so usable as a static jit argument).

    Subclasses set the class attributes below and implement the kinematics.

    Attributes:
        name: registry name, e.g. ``"revolute"``.
        param_names / param_units: names and units of the free parameters θ.
        param_periods: the period of each circular parameter (None for the others): every
            reported mean, SD and interval of θ is taken on that circle.
        config_names / config_units: names and units of the configuration x.
        angular: for each configuration variable, whether it is an angle (wrapped, and
            its noise is scaled by a radius: σ_angle = σ_trans / radius, SPEC §4).
        dim: the dimension of the handle position and of a target: 2 (the thesis's
            horizontal plane, every type in ``simple.py`` and ``latch.py``) or 3
            (``spatial.py``).
    """

    name: str = field(default="", init=False)
    param_names: tuple[str, ...] = field(default=(), init=False)
    param_units: tuple[str, ...] = field(default=(), init=False)
    #: per parameter, its period when it is an angle on a circle (π for an axis, 2π for a
    #: direction), else None; empty: derived from the units and the prior
    #: (:func:`mechppl.inference.circular.param_periods`)
    param_periods: tuple = field(default=(), init=False)
    config_names: tuple[str, ...] = field(default=(), init=False)
    config_units: tuple[str, ...] = field(default=(), init=False)
    angular: tuple[bool, ...] = field(default=(), init=False)
    #: whether ``step`` is a closed form of the sub-stepped flow (else it *is* the flow)
    closed_form: bool = field(default=False, init=False)
    #: the type's closed forms when its steps are independent given θ, else None
    marginal: Marginal | None = field(default=None, init=False, repr=False, compare=False)
    #: handle / target dimension (2: the plane; 3: space); not in repr or eq, so a planar
    #: type's printed form and identity are what they were before the spatial types
    dim: int = field(default=2, init=False, repr=False, compare=False)
    #: the indices (tilt, azimuth) of a direction on S² in θ, in the chart of
    #: :mod:`mechppl.models.sphere` (moves past a pole fold back with R(−t, a) =
    #: R(t, a + π); summaries report the axis, n ~ −n), or None
    axis_params: tuple[int, int] | None = field(default=None, init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ sizes
    @property
    def n_params(self) -> int:
        return len(self.param_names)

    @property
    def n_config(self) -> int:
        return len(self.config_names)

    # -------------------------------------------------------- to implement
    def start(self, theta):
        """Anchored start configuration x₀(θ), (n_config,): puts the handle at the origin."""
        raise NotImplementedError

    def handle(self, theta, x):
        """Forward kinematics: handle position (dim,) [m] for configuration ``x``."""
        raise NotImplementedError

    def orientation(self, theta, x):
        """The orientation (3, 3) of a rigidly grasped handle at configuration ``x``,
        relative to its start pose: the rotation matrix R with R = I at ``start(θ)``, in
        the float dtype of the inputs (a planar type's plane is z = 0, its turns are about
        +z). The default is the identity — a body that only translates (fixed, free,
        prismatic, latch-2) and every user type that says nothing; a revolute's grasp
        turns with its leaf (``docs/spatial.md``, "The pose observation model")."""
        dt = jnp.result_type(theta, x, float)
        return jnp.eye(3, dtype=dt)

    def step(self, theta, x, target, controller: Controller = DEFAULT_CONTROLLER):
        """Nominal next configuration after one compliant move toward ``target`` (dim,)."""
        return controller_flow(self, theta, x, target, controller)

    def substep(self, theta, x, target, delta):
        """One sub-step of the controller: move at most ``delta`` metres toward target."""
        raise NotImplementedError(f"{self.name} defines no sub-step")

    def project(self, theta, x):
        """Map any configuration into the mechanism's joint box (wrap angles, clamp limits).

        Configuration noise may carry x past a joint stop; the stop holds the handle, so
        the kinematics and the controller see ``project(x)``.
        """
        if not any(self.angular):
            return x
        return jnp.where(jnp.asarray(self.angular, dtype=bool), wrap_angle(x), x)

    def config_scale(self, theta, x):
        """Metres of handle travel per unit of each configuration variable, (n_config,).

        Transition noise on variable i has standard deviation σ_trans / scale_i.
        """
        return jnp.ones((self.n_config,), dtype=jnp.result_type(x))

    def default_prior(self):
        """The broad prior over θ (SPEC §3) as a NumPyro distribution, event shape (n_params,)."""
        return None

    def validate(self, theta) -> np.ndarray:
        """Check a parameter vector; return it as a float array or raise ``ValueError``."""
        arr = np.asarray(theta, dtype=float)
        if arr.shape != (self.n_params,):
            raise ValueError(
                f"{self.name} takes {self.n_params} parameters {self.param_names}; "
                f"got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{self.name} parameters contain NaN or infinite values: {arr}")
        return arr

    def from_explicit(self, **kwargs) -> np.ndarray:
        """θ from the thesis's explicit parameters (pivot, axis point, ...); see subclasses."""
        if kwargs:
            raise TypeError(f"{self.name} takes no explicit parameters; got {sorted(kwargs)}")
        return np.zeros((0,))

    def explicit(self, theta) -> dict[str, object]:
        """The thesis-style explicit parameters of θ (inverse of :meth:`from_explicit`)."""
        return {}

    def locus(self, theta, n: int = 200) -> np.ndarray:
        """Sample of reachable handle positions (M, dim) for plotting."""
        return np.zeros((1, self.dim))


def controller_flow(kind: MechanismType, theta, x, target, controller: Controller):
    """The sub-stepped compliant-controller flow: ``controller.substeps`` calls of
    ``kind.substep``. Pure JAX; single state."""
    x = kind.project(theta, x)

    def body(_, xc):
        return kind.substep(theta, xc, target, controller.delta)

    return jax.lax.fori_loop(0, controller.substeps, body, x)


_REACH_TOL = 1e-6


def check_anchored(kind: MechanismType, theta, tol: float = _REACH_TOL) -> None:
    """Raise ``ValueError`` unless the start configuration puts the handle at the origin.

    SPEC §3 (anchoring): every mechanism starts with its handle at the gripper's start,
    the origin. Also checks the shapes the interface promises: ``start(θ)`` is
    (n_config,) and ``handle(θ, x₀)`` is (kind.dim,), both finite.

    Args:
        kind: the mechanism type.
        theta: a concrete parameter vector (n_params,).
        tol: allowed distance of the start handle from the origin [m] (1e-6).
    """
    th = jnp.asarray(theta, dtype=jnp.result_type(float))
    x0 = kind.start(th)
    if tuple(jnp.shape(x0)) != (kind.n_config,):
        raise ValueError(
            f"{kind.name}: start(theta) must return the configuration, shape "
            f"({kind.n_config},) for {kind.config_names}; got shape {tuple(jnp.shape(x0))}"
        )
    h = np.asarray(kind.handle(th, x0), dtype=float)
    if kind.dim != 2:
        _check_anchored_nd(kind, th, h, tol)
        return
    if h.shape != (2,):
        raise ValueError(
            f"{kind.name}: handle(theta, x) must return a position of shape (2,); got shape "
            f"{h.shape}"
        )
    if not np.all(np.isfinite(h)) or np.hypot(*h) > tol:
        raise ValueError(
            f"{kind.name}: the origin is not reachable — at θ = "
            f"{tuple(round(float(v), 6) for v in np.asarray(th))} the handle starts at "
            f"({h[0]:.4g}, {h[1]:.4g}), not (0, 0) (SPEC §3: every mechanism is anchored; "
            "start(theta) must put the handle at the origin)"
        )


def _check_anchored_nd(kind: MechanismType, th, h: np.ndarray, tol: float) -> None:
    """:func:`check_anchored`'s shape and origin checks for a ``dim``-dimensional handle."""
    d = int(kind.dim)
    if h.shape != (d,):
        raise ValueError(
            f"{kind.name}: handle(theta, x) must return a position of shape ({d},); got shape "
            f"{h.shape}"
        )
    if not np.all(np.isfinite(h)) or float(np.linalg.norm(h)) > tol:
        at = ", ".join(f"{v:.4g}" for v in h)
        zero = ", ".join("0" * d)
        raise ValueError(
            f"{kind.name}: the origin is not reachable — at θ = "
            f"{tuple(round(float(v), 6) for v in np.asarray(th))} the handle starts at "
            f"({at}), not ({zero}) (SPEC §3: every mechanism is anchored; "
            "start(theta) must put the handle at the origin)"
        )


def check_planar(kind: MechanismType, where: str) -> None:
    """Raise ``ValueError`` unless ``kind`` lives in the plane (``dim`` 2).

    The grid and quadrature filters work on 2-D targets and handles (SPEC §1); a 3-D type
    (:mod:`mechppl.models.spatial`) reaches them in a later slice of ``docs/spatial.md``
    (the particle bank takes one already, bootstrap only, and the kinematic world and the
    closed loop run it). ``where`` names the refusing part ("the grid filter", ...).
    """
    dim = getattr(kind, "dim", 2)
    if dim != 2:
        raise ValueError(
            f"{where} works in the plane (2-D targets and handles, SPEC §1); {kind.name!r} "
            f"is a {dim}-D type, which it does not accept yet (docs/spatial.md; the particle "
            "bank does, with proposal='bootstrap')"
        )


#: How many prior draws :func:`check_prior_anchored` checks, and with which seed.
PRIOR_CHECK_SAMPLES: int = 8
PRIOR_CHECK_SEED: int = 0


def check_prior_anchored(
    kind: MechanismType, prior=None, *, n: int = PRIOR_CHECK_SAMPLES, seed: int = PRIOR_CHECK_SEED
) -> None:
    """Check anchoring (SPEC §3) for a type used at the level of its prior.

    Filters that sample θ from a prior (the particle bank) never build a
    :class:`Mechanism`, so the per-θ check of ``Mechanism`` does not run for them. This
    draws ``n`` θ from ``prior`` (default: ``kind.default_prior()``) with a fixed seed and
    runs :func:`check_anchored` on each. A type without parameters is checked at θ = ().
    A type with parameters and no prior is left to the per-θ check (nothing to draw).

    Raises:
        ValueError: a drawn θ whose start handle is not the origin (message names θ), or
        a prior whose draws do not have shape (n_params,).
    """
    if kind.n_params == 0:
        check_anchored(kind, np.zeros((0,)))
        return
    prior = kind.default_prior() if prior is None else prior
    if prior is None:
        return
    draws = np.asarray(prior.sample(jax.random.PRNGKey(int(seed)), (int(n),)), dtype=float)
    if draws.shape != (int(n), kind.n_params):
        raise ValueError(
            f"{kind.name}: the prior's draws must have shape (n_params,) = ({kind.n_params},) "
            f"for {kind.param_names}; got {draws.shape[1:]}"
        )
    for th in draws:
        try:
            check_anchored(kind, th)
        except ValueError as e:
            raise ValueError(f"{e} — θ drawn from the type's prior") from None


@dataclass(frozen=True)
class Mechanism:
    """A mechanism instance: a type with one parameter vector.

    Args:
        kind: the mechanism type.
        theta: parameter vector (n_params,), validated by ``kind.validate`` and checked to
            be anchored (:func:`check_anchored`: the handle at x₀ is the origin, SPEC §3).
        label: optional display name (e.g. ``"table-3.3/revolute-1"``).

    Raises:
        ValueError: invalid parameters, or a start handle away from the origin.
    """

    kind: MechanismType
    theta: tuple[float, ...]
    label: str = ""

    def __post_init__(self):
        if not isinstance(self.kind, MechanismType):
            raise ValueError(f"kind must be a MechanismType; got {self.kind!r}")
        arr = self.kind.validate(self.theta)
        # SPEC §3: every mechanism, whatever its type, starts with its handle at the origin
        check_anchored(self.kind, arr)
        object.__setattr__(self, "theta", tuple(float(v) for v in arr))

    @property
    def theta_array(self) -> jnp.ndarray:
        return jnp.asarray(self.theta, dtype=jnp.result_type(float))

    @property
    def name(self) -> str:
        return self.label or self.kind.name

    @property
    def params(self) -> dict[str, float]:
        """Free parameters θ by name."""
        return dict(zip(self.kind.param_names, self.theta, strict=True))

    def start(self):
        return self.kind.start(self.theta_array)

    def handle(self, x):
        return self.kind.handle(self.theta_array, jnp.asarray(x))

    def step(self, x, target, controller: Controller = DEFAULT_CONTROLLER):
        return self.kind.step(self.theta_array, jnp.asarray(x), jnp.asarray(target), controller)

    def describe(self) -> str:
        """One line: type, θ and the explicit (thesis) parameters."""
        p = ", ".join(
            f"{k}={format_number(v)} {u}"
            for (k, v), u in zip(self.params.items(), self.kind.param_units, strict=True)
        )
        e = ", ".join(f"{k}={format_value(v)}" for k, v in self.kind.explicit(self.theta).items())
        return f"{self.name} ({self.kind.name}{': ' + p if p else ''}{'; ' + e if e else ''})"


def format_number(v, digits: int = 4, tiny: float = 1e-6) -> str:
    """``v`` with ``digits`` significant digits; ``|v| < tiny`` (float32 round-off such as
    -2.36e-08) prints as ``0``, and there is no negative zero."""
    v = float(v)
    if math.isfinite(v) and abs(v) < tiny:
        return "0"
    s = f"{v:.{digits}g}"
    return "0" if s == "-0" else s


def format_value(v, digits: int = 4) -> str:
    """A number or a point ``(x, y)``, formatted by :func:`format_number`."""
    if isinstance(v, (tuple, list)) or (hasattr(v, "shape") and getattr(v, "ndim", 0) > 0):
        return "(" + ", ".join(format_number(u, digits) for u in v) + ")"
    return format_number(v, digits)
