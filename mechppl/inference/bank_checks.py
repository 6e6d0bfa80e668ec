"""Checks of the particle bank's options and inputs (:class:`~mechppl.inference.smc.ParticleBank`).

:func:`_check_options` validates and normalises every field of a new bank (its
``__post_init__``); :func:`check_sequence`, :func:`_check_point` and :func:`_check_count`
validate what its methods are given. Units: metres.

**Dimension** (``docs/spatial.md``, slice 3). Every type of one bank has the same
``MechanismType.dim`` D (2: the planar types; 3: :mod:`mechppl.models.spatial`); targets
and observations are (D,). A 3-D bank runs under the isotropic
:class:`~mechppl.models.observation.Gaussian` position model only (:func:`_check_spatial`):
the bootstrap or the adapted proposal, MH or jitter rejuvenation (the 3-D types' closed
forms, :mod:`mechppl.models.closed_form_3d`); the disc is planar and the orientation is
not wired yet.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import jax
import numpy as np

from mechppl.domain import check_targets
from mechppl.inference.bank_kernels import check_move, check_proposal
from mechppl.inference.base import is_concrete
from mechppl.inference.resampling import RESAMPLERS, get_resampler
from mechppl.models.base import MechanismType, check_planar, check_prior_anchored
from mechppl.models.force import GripperForce
from mechppl.models.noise import Noise, check_noise
from mechppl.models.observation import (
    Disc,
    Gaussian,
    has_convolution,
    resolve_observation,
)
from mechppl.models.pose import Pose
from mechppl.models.registry import get_type

if TYPE_CHECKING:
    from mechppl.inference.smc import ParticleBank

#: The built-in proposals of the bank (``ParticleBank(proposal=...)``; more with
#: :func:`~mechppl.inference.bank_kernels.register_proposal`).
PROPOSALS: tuple[str, ...] = ("bootstrap", "adapted")
#: The built-in rejuvenation moves (``ParticleBank(rejuvenation=...)``; more with
#: :func:`~mechppl.inference.bank_kernels.register_move`).
REJUVENATIONS: tuple = (None, "mh", "jitter")

#: Smallest noise standard deviation (σ_trans, σ_obs) and disc radius a bank accepts [m].
#: A float32 handle near the workspace (|h| ≲ 1 m) is resolved to ~6e-8 m and the
#: kinematics add a few ulps, so at σ = 1e-6 m rounding moves log p(o | x) by ≲ 0.01 nat;
#: below it the likelihood measures rounding rather than the mechanism.
MIN_SIGMA = 1e-6


def _check_x64(dtype: str) -> None:
    if dtype == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            "dtype='float64' needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) "
            "first (or use jax.enable_x64())"
        )


def _check_options(bank: ParticleBank) -> None:
    """Validate and normalise the fields of a new ``bank`` in place (frozen dataclass:
    ``object.__setattr__``); ``ValueError`` with a hint on anything not accepted."""
    types = bank.types
    if isinstance(types, (str, MechanismType)):
        types = (types,)
    types = tuple(get_type(k) for k in types)
    if not types:
        raise ValueError("a particle bank needs at least one mechanism type")
    names = [k.name for k in types]
    if len(set(names)) != len(names):
        raise ValueError(f"mechanism types must be distinct; got {names}")
    _check_dims(types)
    object.__setattr__(bank, "types", types)
    n = bank.n_particles
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"n_particles must be a positive integer; got {n!r}")
    object.__setattr__(bank, "n_particles", int(n))
    noise = check_noise(Noise(*bank.noise), positive=True)
    for field, v in zip(noise._fields, noise, strict=True):
        if v < MIN_SIGMA:
            raise ValueError(
                f"noise.{field} = {v!r} m is below the smallest accepted {MIN_SIGMA:g} m: "
                "a float32 handle is only resolved to ~1e-7 m, so the likelihood would "
                "measure rounding (give the noise in metres)"
            )
    object.__setattr__(bank, "noise", noise)
    if bank.resampling not in RESAMPLERS:
        get_resampler(bank.resampling)  # raises with a hint
    thr = float(bank.ess_threshold)
    if not math.isfinite(thr) or not 0.0 <= thr <= 1.0:
        raise ValueError(f"ess_threshold must be in [0, 1]; got {bank.ess_threshold!r}")
    object.__setattr__(bank, "ess_threshold", thr)
    if bank.priors is not None:
        pri = tuple(bank.priors)
        if len(pri) != len(types):
            raise ValueError(f"priors needs one entry per type ({len(types)}); got {len(pri)}")
        object.__setattr__(bank, "priors", pri)
        # a user prior must keep θ anchored (SPEC §3): the bank never builds a Mechanism,
        # so check draws from it here, as custom_type does for its own prior
        for kind, prior in zip(types, pri, strict=True):
            if prior is not None and kind.n_params:
                check_prior_anchored(kind, prior)
    if bank.type_prior is not None:
        tp = np.asarray(bank.type_prior, dtype=float)
        if (
            tp.shape != (len(types),)
            or not np.all(np.isfinite(tp))
            or np.any(tp < 0)
            or tp.sum() <= 0
        ):
            raise ValueError(
                f"type_prior must be {len(types)} non-negative numbers with a positive sum; "
                f"got {bank.type_prior!r}"
            )
        object.__setattr__(bank, "type_prior", tuple(float(v) for v in tp / tp.sum()))
    obs_model = _split_pose(bank)
    obs_model = resolve_observation(obs_model, noise.sigma_obs, "the particle bank")
    if isinstance(obs_model, Disc) and obs_model.radius < MIN_SIGMA:
        raise ValueError(
            f"the disc radius = {obs_model.radius!r} m is below the smallest accepted "
            f"{MIN_SIGMA:g} m: a float32 handle is only resolved to ~1e-7 m (give the "
            "radius in metres)"
        )
    object.__setattr__(bank, "observation", obs_model)
    if bank.dtype not in ("float32", "float64"):
        raise ValueError(f"dtype must be 'float32' or 'float64'; got {bank.dtype!r}")
    check_proposal(bank.proposal)
    check_move(bank.rejuvenation)
    if types[0].dim != 2:
        _check_spatial(bank, types, obs_model)
    if bank.proposal == "adapted" and not has_convolution(obs_model):
        raise ValueError(
            "proposal='adapted' needs an observation model with the Gaussian convolution "
            "(an isotropic Gaussian; the disc model's optimal proposal is not "
            "implemented); use proposal='bootstrap'"
        )
    for name in ("mh_moves", "history", "n_predictive"):
        v = getattr(bank, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
        object.__setattr__(bank, name, int(v))
    a = float(bank.jitter_shrink)
    if not 0.0 < a < 1.0:
        raise ValueError(f"jitter_shrink must be in (0, 1); got {bank.jitter_shrink!r}")
    object.__setattr__(bank, "jitter_shrink", a)
    r = float(bank.reliable_ess)
    if not math.isfinite(r) or not 0.0 <= r <= 1.0:
        raise ValueError(
            f"reliable_ess must be a fraction of n_particles in [0, 1]; got {bank.reliable_ess!r}"
        )
    m = float(bank.reliable_min_ess)
    if not math.isfinite(m) or m < 0.0:
        raise ValueError(
            f"reliable_min_ess must be a non-negative number of particles; got "
            f"{bank.reliable_min_ess!r}"
        )
    object.__setattr__(bank, "reliable_min_ess", m)
    object.__setattr__(bank, "reliable_ess", r)


def _split_pose(bank: ParticleBank):
    """The position model of ``bank.observation``, ``orientation_sigma_deg`` set from a
    :class:`~mechppl.models.pose.Pose` that observes the orientation (and checked: a
    positive σ_rot ≤ 30°; ``ValueError`` when the two disagree). A ``Pose`` without it is
    its position model, so the bank is the position-only bank, bit for bit."""
    obs, s = bank.observation, bank.orientation_sigma_deg
    force = bank.force
    if force is not None and not isinstance(force, GripperForce):
        raise ValueError(
            "force must be a GripperForce(stiffness, force_limit, sigma_force) from "
            f"mechppl.models.force, or None; got {force!r}"
        )
    if isinstance(obs, Pose) and obs.force is not None:
        if force is not None and force != obs.force:
            raise ValueError(
                f"force = {force!r} and observation = {obs!r} disagree: give the force "
                "model once (observation=Pose(position, force=...) or force=...)"
            )
        force = obs.force
    object.__setattr__(bank, "force", force)
    if isinstance(obs, Pose):
        if obs.orientation:
            if s is not None and not math.isclose(float(s), obs.sigma_deg, rel_tol=1e-12):
                raise ValueError(
                    f"orientation_sigma_deg = {s!r} and observation = {obs!r} disagree: give "
                    "the orientation noise once (observation=Pose(position, sigma_deg=...) or "
                    "orientation_sigma_deg=...)"
                )
            s = obs.sigma_deg
        obs = obs.position
    if s is not None:
        s = Pose(1.0, sigma_deg=s).sigma_deg  # the range check, with its message
    object.__setattr__(bank, "orientation_sigma_deg", s)
    return obs


def _check_dims(types) -> None:
    """``ValueError`` unless every type has one ``dim``, 2 or 3: a mixed bank would compare
    handles of different sizes against one observation."""
    dims = [getattr(k, "dim", 2) for k in types]
    if len(set(dims)) > 1:
        listing = ", ".join(f"{k.name!r} ({d}-D)" for k, d in zip(types, dims, strict=True))
        raise ValueError(
            f"the particle bank needs types of one dimension (targets and observations of "
            f"one size); got {listing}: use the planar types or the 3-D ones "
            "(mechppl.models.spatial), not both"
        )
    if dims[0] not in (2, 3):
        check_planar(types[0], "the particle bank")  # raises, naming the type


def _check_spatial(bank: ParticleBank, types, obs_model) -> None:
    """What a bank of 3-D types runs (module docstring): ``ValueError`` naming the option
    that works for anything else."""
    names = ", ".join(repr(k.name) for k in types)
    if bank.proposal not in ("bootstrap", "adapted"):
        raise ValueError(
            f"a bank of 3-D types ({names}) runs proposal='bootstrap' or 'adapted'; got "
            f"proposal={bank.proposal!r}"
        )
    if bank.rejuvenation not in (None, "mh", "jitter"):
        raise ValueError(
            f"a bank of 3-D types ({names}) runs rejuvenation='mh', 'jitter' or None; got "
            f"rejuvenation={bank.rejuvenation!r}"
        )
    if not (isinstance(obs_model, Gaussian) and obs_model.isotropic):
        raise ValueError(
            f"a bank of 3-D types ({names}) observes the handle's 3-D position with an "
            f"isotropic Gaussian (Gaussian(sigma), or observation=None); got {obs_model!r} "
            "(the disc is planar and has no 3-D closed form; the pose's orientation is not "
            "wired into the bank yet)"
        )


def bank_dim(bank: ParticleBank) -> int:
    """The size D of the bank's targets, observations and handles (its types' ``dim``)."""
    return int(getattr(bank.types[0], "dim", 2))


def unexplained_floor(bank: ParticleBank) -> float:
    """The bank's unexplained-data floor [nats] (a Python float, safe inside traces):
    the observation model's ``unexplained_floor()`` — planar χ²(2), unchanged; a 3-D bank
    (an isotropic Gaussian, :func:`_check_spatial`) asks it for ``dim=3`` (χ²(3):
    :func:`~mechppl.models.observation.unexplained_log_lik_3d`, −4.27 nats at σ = 0.01 m);
    with the orientation observed, plus its χ²(3) floor at σ_rot
    (:func:`mechppl.inference.bank_pose.unexplained_floor`)."""
    from mechppl.inference.bank_pose import unexplained_floor as pose_floor

    return pose_floor(bank)


def _check_point(a, name: str, dim: int = 2) -> None:
    if not is_concrete(a):
        return
    arr = np.asarray(a, dtype=float)
    if arr.shape != (dim,):
        raise ValueError(f"{name} must have shape ({dim},); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values: {arr}")


def _check_rows(a, name: str, dim: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[-1] != dim:
        raise ValueError(f"{name} must have shape (T, {dim}); got {np.shape(a)}")
    return arr


def _check_count(n, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"{name} must be a positive integer; got {n!r}")
    return int(n)


def check_sequence(
    targets, observations, dim: int = 2, obs_dim: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (T, D) target sequence and matching (T, D') observations (D = ``dim``;
    D' = ``obs_dim``, default D: D + 4 with the orientation observed).

    Raises:
        ValueError: wrong shape, NaN/inf, or lengths that differ.
    """
    tg = check_targets(targets, workspace=False, dim=dim)
    ob = _check_rows(observations, "observations", dim if obs_dim is None else obs_dim)
    if ob.shape[0] != tg.shape[0]:
        raise ValueError(
            f"got {tg.shape[0]} actions but {ob.shape[0]} observations; they must match"
        )
    if not np.all(np.isfinite(ob)):
        i = int(np.argmax(~np.all(np.isfinite(ob), axis=1)))
        raise ValueError(f"observations[{i}] contains NaN or infinite values")
    return tg, ob


def described_observation(bank: ParticleBank):
    """The observation model whose words the unexplained-data diagnosis uses: the bank's,
    with its ``force`` composed in (``ParticleBank(force=...)`` keeps the position model
    apart), so that σ_F is named beside σ_obs."""
    from mechppl.models.pose import Pose

    obs = bank.observation
    if bank.force is None or getattr(obs, "force", None) is not None:
        return obs
    if isinstance(obs, Pose):
        return Pose(obs.position, sigma_deg=obs.sigma_deg if obs.orientation else None,
                    force=bank.force)  # fmt: skip
    return Pose(obs, force=bank.force)
