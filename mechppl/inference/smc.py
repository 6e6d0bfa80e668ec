"""A bank of bootstrap particle filters, one per mechanism type (SPEC §5; thesis §5.1–5.2).

Each type m keeps n particles (θ_i, x_i) drawn from its prior, every one anchored (its
handle starts at the origin, x_i = x₀(θ_i)), with normalised log weights log W_i and a
running log evidence

    log Ẑ_m = Σ_t log Σ_i W_{t-1,i} p(o_t | θ_i, x_{t,i}),

the evidence of exactly the NumPyro program :func:`mechppl.models.program.mechanism_program`.
The proposal is the transition model: x_t,i = perturb(step(θ_i, x_{t-1,i}, a_{t-1})).
The model posterior is p(m | o) ∝ p(m) Ẑ_m.

**Resampling** is ESS-triggered and *lazy*: an update first resamples a type's particles
if the ESS of its current weights is below ``ess_threshold * n`` (thesis: 0.5), then
moves and reweights them. Because the evidence increment always uses the current
normalised weights (uniform right after resampling), it stays correct when a step does
not resample. ``state.ess`` is the ESS after the latest reweighting; ``state.resampled``
says whether the latest update began by resampling. Particles also carry their *Eve*
index (the prior draw they descend from) for the single-run variance estimator in
:mod:`mechppl.inference.evidence`.

**Unexplained observations** (docs/hardening.md). A Gaussian likelihood is never zero, so an
observation 100 m from every handle still gives a normalised posterior — one that is
confident and meaningless. Each update therefore records the best per-particle
log-likelihood max_{m,i} log p(o_t | x_t,i) over every type and particle
(``BankTrace.best_log_lik``) and counts the steps where it falls below the observation
model's ``unexplained_floor()`` (Gaussian: :func:`mechppl.inference.base.unexplained_log_lik`;
disc: one nat below the in-disc density) (``BankState.n_unexplained``);
:meth:`ParticleBank.diagnosis` / :meth:`ParticleBank.explains_data` report it (as the
grid filter's do) and the user-facing ``run``, ``run_replicates`` and ``update`` warn with
:class:`~mechppl.inference.base.NoHypothesisExplainsData`. The check is on the particle
approximation: a bank of very few particles can miss data a larger one would explain
(with 500 per type, Table 3.2's six worlds under the ch. 5 noise are not flagged —
tested). Noise below :data:`MIN_SIGMA` (1e-6 m) is refused: a float32 handle position is
only resolved to ~1e-8–1e-7 m, so a narrower likelihood measures rounding, not the
mechanism.

**Dtype.** Every array the bank carries is in its ``dtype``, whatever the model functions
return (with ``jax_enable_x64`` on, e.g. ``jnp.ones`` in a type's ``config_scale`` is
float64); the bank casts at the model boundary so a float32 bank runs under x64.

**Observation model.** ``observation=`` takes a
:class:`~mechppl.models.observation.Gaussian` (default ``Gaussian(noise.sigma_obs)``, the
program's model) or a :class:`~mechppl.models.observation.Disc` (uniform within a radius of
the handle, thesis Eq. 4.7) from :mod:`mechppl.models.observation`, the objects the world,
the program and the grid filter use.

**Zero likelihood.** If every particle of a type gets zero likelihood (possible with the
bounded ``Disc`` model; the Gaussian one is never exactly zero in log space), the
increment is −∞: its log evidence becomes −∞ and stays so, its weights are left unchanged
(no 0/0), and the posterior gives it probability zero. If every type is dead,
:meth:`ParticleBank.posterior` falls back to the prior over types (nothing is NaN).

Shapes: H types; per type θ (n, n_params), x (n, n_config). Units: metres and radians.
One update is a pure jitted function, a run is a ``lax.scan``, replicates a ``vmap``.

**Layout.** This module holds the public class; the state types and the jitted
init/update/run are in :mod:`mechppl.inference.bank_core`, the θ moves in
:mod:`mechppl.inference.rejuvenation`, the read-outs (predictive, sampled and nominal
observations, estimates) in :mod:`mechppl.inference.bank_readout` and the checks of options
and inputs in :mod:`mechppl.inference.bank_checks` — every one re-exported from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.bank_checks import (
    MIN_SIGMA,
    _check_count,
    _check_options,
    _check_point,
    _check_x64,
    bank_dim,
    check_sequence,
    described_observation,
    unexplained_floor,
)
from mechppl.inference.bank_core import (  # noqa: F401  (re-exported: the bank's core)
    BankState,
    BankTrace,
    TypeParticles,
    _ess,
    _init,
    _init_impl,
    _init_type,
    _posterior_from_log_z,
    _run,
    _run_impl,
    _run_many,
    _step,
    _update,
    _update_impl,
    _update_type,
)
from mechppl.inference.bank_kernels import (  # noqa: F401  (re-exported: the kernels)
    ADAPTED_MH_ESS,
    type_kernel,
)
from mechppl.inference.bank_pose import obs_dim, pose_model
from mechppl.inference.bank_readout import (  # noqa: F401  (re-exported: the read-outs)
    _nominal_observations,
    _param_periods,
    _pick,
    _predictive,
    _predictive_impl,
    _sample_observation,
)
from mechppl.inference.bank_readout import axis_summary as _axis_summary
from mechppl.inference.bank_readout import map_particle as _map_particle
from mechppl.inference.bank_readout import posterior_mean as _posterior_mean
from mechppl.inference.base import (
    Predictive,
    diagnose_unexplained,
    is_concrete,
    warn_if_newly_unexplained,
    warn_if_unexplained,
)
from mechppl.inference.rejuvenation import (  # noqa: F401  (re-exported: the θ moves)
    _circular_periods,
    _cloud_moments,
    _exact_mh,
    _jitter,
    _mh_rejuvenate,
    _support_high,
    _support_low,
    _wrap_diff,
    _wrap_into,
)
from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    Mechanism,
    MechanismType,
)
from mechppl.models.force import GripperForce
from mechppl.models.noise import Noise, get_noise
from mechppl.models.observation import Disc, Gaussian
from mechppl.models.pose import Pose
from mechppl.models.registry import FIXED, FREE, LATCH1, PRISMATIC, REVOLUTE

#: The five-type bank of thesis §5.4.2.
DEFAULT_TYPES: tuple[MechanismType, ...] = (FREE, FIXED, REVOLUTE, PRISMATIC, LATCH1)


#: The θ-weight ESS below which importance sampling over θ (an adapted closed-form type:
#: weights from the prior, or from the last resample-move) is flagged unreliable, in
#: particles (``ParticleBank.unreliable``). Its increments are exact functions of θ, so its
#: error bar holds while a few θ carry the weight (measured: adapted revolute, ESS 3–13 of
#: 1000, within 1 se); below 5 the estimate rests on one or two θ (``docs/smc.md``,
#: "Evidence audit").
RELIABLE_IS_ESS = 5.0

#: The default ``ParticleBank.reliable_min_ess``: the fewest particles, whatever n, a
#: resampling filter's reweighting ESS may fall to before its estimate is flagged; the
#: floor is max(``reliable_ess`` · n, this). Measured in the evidence audit (two runs of
#: 10³–10⁶ particles on fresh bank keys, ``docs/smc.md``): every row outside 4 se had an
#: ESS below 20 particles or below 1 % of n — ESS 14–19 of 10³ (1 % of n alone let it
#: through), ESS 28–35 of 10⁴ (20 particles alone let that through).
RELIABLE_MIN_ESS = 20.0


@dataclass(frozen=True)
class ParticleBank:
    """The bank of bootstrap particle filters (a :class:`~mechppl.inference.base.BeliefFilter`).

    Hashable (a static ``jit`` argument); its state is a :class:`BankState` pytree.

    Args:
        types: mechanism types (or names), one filter each; default free, fixed,
            revolute, prismatic, latch-1 (thesis §5.4.2).
        n_particles: particles per type (thesis: 10,000). Any size is accepted. Checked
            sizes (``docs/smc.md``, "Sizes checked per dtype"): float32 evidence against
            exact references at 3·10⁵, 10⁶ and 4·10⁶ on data that kill most particles
            (``tests/inference/test_bank_float32.py``, ``test_bank_scale.py``), every type
            run at 10⁶ and 4·10⁶ (``benchmarks/bench_smc.py --scale``), the resampler's
            offspring counts at 10⁵–10⁶ and its fixed-point bins to 10⁷ (exact up to
            1.6·10⁷, beyond that a float CDF whose bins are quantised at ulp(1)); float64
            at 300–500 particles in the tests and at 10³–10⁶ against the references in
            the evidence audit (``docs/smc.md``, "Evidence audit").
        noise: the filter's noise (default: thesis ch. 5, σ_trans 0.10 m, σ_obs 0.01 m);
            both finite and at least :data:`MIN_SIGMA` (1e-6 m).
        resampling: ``"systematic"`` (default), ``"stratified"``, ``"multinomial"``,
            ``"residual"``.
        ess_threshold: resample when ESS < ess_threshold · n; 0 never resamples, 1 always.
        priors: optional tuple, one NumPyro distribution (event shape (n_params,)) or
            ``None`` per type, replacing the type's default prior.
        type_prior: optional prior probabilities over the types (H,), default uniform.
        observation: the observation model from :mod:`mechppl.models.observation`:
            ``None`` (default) is ``Gaussian(noise.sigma_obs)`` (N(h, σ_obs² I), the
            program's model); a ``Gaussian`` must be isotropic with σ equal to
            ``noise.sigma_obs`` (two different σ are ambiguous: ``ValueError``); a
            ``Disc(radius)`` (uniform within ``radius`` of the handle, thesis Eq. 4.7) does
            not use ``noise.sigma_obs`` and needs a radius of at least :data:`MIN_SIGMA`;
            another object with an observation model's members is used as is. Anything
            else (e.g. a string) is a ``ValueError``. After construction this field holds
            the resolved model, the one place σ_obs is read from: every density of the
            bank (reweighting, the closed forms of the adapted proposal and the MH move)
            goes through it; ``noise.sigma_obs`` is only the constructor's input.
        orientation_sigma_deg: σ_rot [°] of an observed grasp orientation (0 < σ_rot ≤ 30;
            ``None``, the default: positions only). Observations are then (D + 4,): the
            position, then the unit quaternion (w, x, y, z) (:mod:`mechppl.inference.bank_pose`;
            ``observation=Pose(position, sigma_deg)`` sets it too; ``observation`` then
            holds the position model and :attr:`pose` the whole one).
        force: a :class:`~mechppl.models.force.GripperForce` (k_g [N/m], F_cap [N], σ_F
            [N]): the gripper's force at rest is observed too, the force columns (D,) [N]
            last in each observation; its density at each particle's handle and the
            step's target is added to the weight (:mod:`mechppl.inference.bank_pose`).
            ``proposal="adapted"`` draws from the fused position (``bank_kernels.
            fused_proposal``); ``rejuvenation="mh"`` jitters (no closed form takes the
            force). ``observation=Pose(position, force=...)`` sets it too.
        dtype: ``"float32"`` (default) or ``"float64"`` (needs ``jax_enable_x64``).
        controller: the compliant controller.
        proposal: ``"bootstrap"`` (default; the transition, thesis §5.2) or
            ``"adapted"``: the locally optimal proposal p(x_t | θ, x_{t−1}, a_t, o_t) for
            the types whose :class:`~mechppl.models.base.Marginal` gives it (free,
            prismatic, revolute; :mod:`mechppl.inference.marginal`; an observation model
            with the Gaussian convolution only,
            :func:`~mechppl.models.observation.has_convolution`), the transition for the
            others (:attr:`proposals`). Same target, same evidence in expectation, far
            less variance when σ_obs ≪ σ_trans or when a type fits badly. Under it those
            three types never resample: their weights are importance weights over θ from
            the prior (``docs/smc.md``, measured).
        rejuvenation: ``None`` (default), ``"mh"`` or ``"jitter"`` — a move on θ after
            every resampling of a type (resample-move; ``docs/smc.md``). ``"mh"``: for
            prismatic and revolute, ``mh_moves`` random-walk Metropolis–Hastings moves
            on (θ, x_t) whose target is the filter's own (past configurations integrated
            out exactly, :func:`~mechppl.inference.marginal.step_log_lik`), so it leaves
            the posterior invariant; for types without that factorisation (the latches),
            and for every type under an observation model without the Gaussian
            convolution (the disc: no closed form), it falls back to ``"jitter"``.
            ``"jitter"``:
            Liu–West kernel shrinkage θ' = θ̄ + a(θ − θ̄) + √(1 − a²) s ε
            (a = ``jitter_shrink``, s the cloud's SD), which keeps the cloud's mean and
            variance but targets a model whose θ diffuses: biased, measured in
            ``docs/smc.md``.
        mh_moves: MH moves per rejuvenation (default 2).
        jitter_shrink: Liu–West shrinkage a in (0, 1) (default 0.98).
        history: the most steps the MH move's likelihood covers (default 16); a run with
            more steps moves θ against the first ``history`` only (a warning says so).
        n_predictive: particles per type in the one-step predictive that action selection
            uses (:meth:`predictive`; default 1000, at most ``n_particles``).
        reliable_ess, reliable_min_ess: a type's evidence is flagged *unreliable* when
            the ESS after some update's reweighting fell below
            max(``reliable_ess`` · n, ``reliable_min_ess``) particles (defaults 0.01 and
            :data:`RELIABLE_MIN_ESS` = 20; both 0 turn the ESS rule off): its error bar is
            then not to be trusted (:meth:`unreliable`, shown by
            :func:`~mechppl.inference.evidence.evidence_table`; calibrated in
            ``docs/smc.md``, "Evidence audit").
    """

    types: tuple[MechanismType, ...] = DEFAULT_TYPES
    n_particles: int = 10_000
    noise: Noise = get_noise("thesis-ch5").filter
    resampling: str = "systematic"
    ess_threshold: float = 0.5
    priors: tuple | None = None
    type_prior: tuple[float, ...] | None = None
    observation: Gaussian | Disc | None = None
    dtype: str = "float32"
    controller: Controller = DEFAULT_CONTROLLER
    proposal: str = "bootstrap"
    rejuvenation: str | None = None
    mh_moves: int = 2
    jitter_shrink: float = 0.98
    history: int = 16
    reliable_ess: float = 0.01
    reliable_min_ess: float = RELIABLE_MIN_ESS
    n_predictive: int = 1000
    orientation_sigma_deg: float | None = None
    force: GripperForce | None = None

    #: action selection uses :meth:`predictive` (particles moved once per action) rather
    #: than a full bank update per sampled observation (:mod:`mechppl.actions`)
    selection_uses_predictive = True

    def __post_init__(self):
        _check_options(self)  # validates and normalises every field (bank_checks)

    # ----------------------------------------------------------- protocol attrs
    @property
    def hypothesis_names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.types)

    @property
    def hypothesis_types(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.types)

    @property
    def n_types(self) -> int:
        return len(self.types)

    def prior_of(self, i: int):
        """The prior over θ of type ``i`` (a NumPyro distribution, or None if n_params = 0)."""
        if self.priors is not None and self.priors[i] is not None:
            return self.priors[i]
        return self.types[i].default_prior()

    def log_type_prior(self) -> jax.Array:
        """log p(m), (H,)."""
        if self.type_prior is None:
            return jnp.full((self.n_types,), -math.log(self.n_types), dtype=self.dtype)
        with np.errstate(divide="ignore"):
            return jnp.asarray(np.log(np.asarray(self.type_prior)), dtype=self.dtype)

    # ------------------------------------------------------------------ protocol
    def init(self, key) -> BankState:
        """Prior belief: n anchored particles per type drawn from its prior, uniform weights."""
        _check_x64(self.dtype)
        return _init(self, key)

    @property
    def dim(self) -> int:
        """The size D of targets, observations and handles: the types' ``dim`` (2 planar,
        3 for :mod:`mechppl.models.spatial`; one per bank)."""
        return bank_dim(self)

    @property
    def obs_dim(self) -> int:
        """The width of one observation: :attr:`dim`, + 4 with the orientation observed."""
        return obs_dim(self)

    @property
    def pose(self) -> Pose:
        """The whole observation model, ``Pose(observation, orientation_sigma_deg)``."""
        return pose_model(self)

    def update(self, key, state: BankState, target, obs) -> BankState:
        """Belief after commanding ``target`` (D,) [m] and observing ``obs`` (:attr:`obs_dim`,).

        Called with concrete arrays (not under ``jit``/``vmap``), it warns with
        :class:`~mechppl.inference.base.NoHypothesisExplainsData` when this observation is
        one no hypothesis explains (``n_unexplained`` went up; see :meth:`diagnosis`).
        """
        _check_point(target, "target", self.dim)
        _check_point(obs, "obs", self.obs_dim)
        if is_concrete(obs):
            self.pose.check(obs, self.dim)
        new = _update(
            self, key, state, jnp.asarray(target, self.dtype), jnp.asarray(obs, self.dtype)
        )
        warn_if_newly_unexplained(self, state, new, obs, stacklevel=2)
        return new

    def log_evidence(self, state: BankState) -> jax.Array:
        """Running log Ẑ_m, (H,)."""
        return jnp.stack([tp.log_z for tp in state.types])

    def posterior(self, state: BankState) -> jax.Array:
        """p(m | o_1:t) ∝ p(m) Ẑ_m, (H,); the prior if every type is dead."""
        return _posterior_from_log_z(self.log_type_prior(), self.log_evidence(state))

    def sample_observation(self, key, state: BankState, target) -> jax.Array:
        """One draw (D,): m ~ posterior, particle ~ W_m, x' ~ transition, o ~ observation."""
        return _sample_observation(self, key, state, jnp.asarray(target, self.dtype))

    def predictive(self, key, state: BankState, targets) -> Predictive:
        """One-step predictive for each of ``targets`` (A, D) [m]: each type's particles
        subsampled by weight (systematic, M = min(n_predictive, n) per type) and moved once
        under every action with transition noise; point weights p(m | o) / M. A
        :class:`~mechppl.inference.base.Predictive` with P = H · M points."""
        return _predictive(self, key, state, jnp.asarray(targets, self.dtype))

    def nominal_observations(self, state: BankState, target) -> jax.Array:
        """Noise-free handle (H, D) of each type's highest-weight particle moved to ``target``."""
        return _nominal_observations(self, state, jnp.asarray(target, self.dtype))

    # ------------------------------------------------------------------ extras
    def ess(self, state: BankState) -> jax.Array:
        """ESS of each type's current weights, (H,)."""
        return jnp.stack([tp.ess for tp in state.types])

    def unreliable(self, state: BankState) -> np.ndarray:
        """Which types' evidence estimates are *unreliable*, (H,) bool (batched: (R, H)).

        A type is flagged when its reported error bar is not to be trusted (calibrated
        against exact references, ``docs/smc.md``, "Evidence audit"):

        * **degenerate weights** — the ESS after some update's reweighting fell below
          :meth:`reliable_floor` particles: the estimate then rests on a handful of
          particles, so log Ẑ can sit far from the truth while its error bar (replicate
          spread or single-run estimate) stays small — usually *below* the truth (a
          badly fitting type whose filter missed the mass), but *above* it when float32
          resampling revived particles of negligible weight. For the adapted
          closed-form types the increments are exact functions of θ, so this ESS is that
          of the θ weights (importance weights from the prior, or after the last
          resample-move);
        * **a biased move** — the type was rejuvenated by Liu–West jitter
          (``rejuvenation="jitter"``, or ``"mh"`` on a type without an exact move: the
          latches; :attr:`rejuvenation_moves`), which targets a model whose θ diffuses.

        Dead types are not flagged (their −∞ is exact for the particle system). Concrete
        states only.
        """
        m = np.stack([np.asarray(tp.min_ess, dtype=float) for tp in state.types], axis=-1)
        prop = np.stack([np.asarray(tp.n_proposed) for tp in state.types], axis=-1)
        dead = np.isneginf(np.asarray(self.log_evidence(state), dtype=float))
        if dead.shape != m.shape:
            dead = np.moveaxis(dead, 0, -1)
        return self.flags_from(m, prop > 0) & ~dead

    def flags_from(self, min_ess, moved) -> np.ndarray:
        """The :meth:`unreliable` rule on recorded diagnostics: ``min_ess`` (..., H) the
        smallest reweighting ESS of each type, ``moved`` (..., H) bool whether its
        rejuvenation ran; (..., H) bool (dead types not excluded here)."""
        jittered = np.asarray([mv == "jitter" for mv in self.rejuvenation_moves])
        return (np.asarray(min_ess, float) < self.type_floors()) | (
            jittered & np.asarray(moved, bool)
        )

    def type_floors(self) -> np.ndarray:
        """Each type's :meth:`reliable_floor` (H,) [particles]: the importance floor for the
        adapted closed-form types, the resampling floor for the rest."""
        return np.asarray(
            [
                self.reliable_floor(type_kernel(self, h).proposal.importance)
                for h in range(self.n_types)
            ]
        )

    def reliable_floor(self, importance: bool = False) -> float:
        """The ESS (in particles) below which a type's estimate is flagged unreliable:
        max(``reliable_ess`` · n, ``reliable_min_ess``) for a resampling filter; for
        importance sampling over θ (an adapted closed-form type: exact increments, so only
        its θ weights — from the prior, or from the last resample-move — can degenerate)
        at most :data:`RELIABLE_IS_ESS`."""
        floor = max(self.reliable_ess * self.n_particles, self.reliable_min_ess)
        return min(floor, RELIABLE_IS_ESS) if importance else floor

    @property
    def rejuvenation_moves(self) -> tuple[str, ...]:
        """What the rejuvenation does for each type, (H,) strings: ``"none"``,
        ``"mh"`` (exact: random-walk MH on θ whose target is the filter's own posterior,
        :func:`~mechppl.inference.marginal.step_log_lik`) or ``"jitter"`` (Liu–West
        shrinkage, biased; what ``rejuvenation="mh"`` falls back to for types without a
        closed-form per-step likelihood — the latches, and every type under the disc
        observation model; such a type is flagged :meth:`unreliable` once jittered)."""
        return tuple(type_kernel(self, h).move.name for h in range(self.n_types))

    @property
    def proposals(self) -> tuple[str, ...]:
        """The proposal each type moves with, (H,) strings: ``"adapted"`` (its
        :class:`~mechppl.models.base.Marginal` gives one) or ``"bootstrap"`` (the
        transition: every type under ``proposal="bootstrap"``, and the types without
        ``marginal.adapted`` — the latches — under ``proposal="adapted"``)."""
        return tuple(type_kernel(self, h).proposal.name for h in range(self.n_types))

    def acceptance(self, state: BankState) -> np.ndarray:
        """Rejuvenation moves accepted / proposed per type, (H,) (NaN where none were
        proposed). Concrete states only."""
        acc = np.stack([np.asarray(tp.n_accepted, dtype=float) for tp in state.types], -1)
        pro = np.stack([np.asarray(tp.n_proposed, dtype=float) for tp in state.types], -1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(pro > 0, acc / np.maximum(pro, 1), np.nan)

    def dead(self, state: BankState) -> np.ndarray:
        """Which types have had every particle at zero likelihood (log Ẑ = −∞), (H,) bool."""
        return np.asarray(jnp.isneginf(self.log_evidence(state)))

    def run(self, key, targets, observations) -> tuple[BankState, BankTrace]:
        """Filter a whole action/observation sequence from the prior with one ``lax.scan``.

        The bank-specific trace producer: the generic
        :func:`mechppl.inference.run_filter` (same key convention, so the same final
        state) records what every filter has; this one records the bank's per-step extras
        (:class:`BankTrace`: ESS, resampling flags, best per-particle log-likelihood) that
        the evidence error bars of :mod:`mechppl.inference.evidence` use.

        Args:
            key: PRNG key (the init and every step's key derive from it).
            targets: (T, D) absolute targets [m]; observations: (T, :attr:`obs_dim`) [m]
                (D = :attr:`dim`; the quaternions after the positions).

        Returns:
            (final state, :class:`BankTrace` with (T, H) arrays).
        """
        _check_x64(self.dtype)
        tg, ob = check_sequence(targets, observations, self.dim, self.obs_dim)
        self.pose.check(ob, self.dim)
        self._warn_history(tg.shape[0])
        out = _run(self, key, jnp.asarray(tg, self.dtype), jnp.asarray(ob, self.dtype))
        self.warn_if_unexplained(out[0], stacklevel=3)
        return out

    def run_replicates(self, key, targets, observations, n_replicates: int):
        """``n_replicates`` independent runs (vmapped); a batched state and trace (R, ...).

        Replicate r uses ``split(key, n_replicates)[r]`` as :meth:`run`'s key.

        Warns like :meth:`run` if any replicate met an observation no hypothesis explains.
        """
        _check_x64(self.dtype)
        r = _check_count(n_replicates, "n_replicates")
        tg, ob = check_sequence(targets, observations, self.dim, self.obs_dim)
        self.pose.check(ob, self.dim)
        self._warn_history(tg.shape[0])
        keys = jax.random.split(key, r)
        out = _run_many(self, keys, jnp.asarray(tg, self.dtype), jnp.asarray(ob, self.dtype))
        self.warn_if_unexplained(out[0], stacklevel=3)
        return out

    def _warn_history(self, steps: int) -> None:
        if self.rejuvenation == "mh" and steps > self.history:
            import warnings

            warnings.warn(
                f"rejuvenation='mh' covers the first history={self.history} steps; this run "
                f"has {steps}, so later resamplings are not followed by a move (raise "
                "ParticleBank(history=...))",
                RuntimeWarning,
                stacklevel=3,
            )

    # ------------------------------------------------------------ diagnosis
    @property
    def unexplained_floor(self) -> float:
        """Per-step log-likelihood floor [nats] below which no hypothesis explains o_t.

        The observation model's ``unexplained_floor()``. Gaussian model:
        :func:`~mechppl.inference.base.unexplained_log_lik` at σ_obs, the log density at
        the distance whose χ²(2) tail is 1e-6 (5.26 σ_obs; −6.44 nats at σ_obs = 0.01 m).
        Disc model: one nat below the in-disc density, so a step is unexplained exactly
        when no particle's disc holds the observation. A 3-D bank: the same tail under
        χ²(3) (:func:`~mechppl.inference.bank_checks.unexplained_floor`).
        """
        return unexplained_floor(self)

    def explains_data(self, state: BankState) -> bool:
        """Whether every observation so far is explained by some hypothesis:
        ``state.n_unexplained == 0`` (concrete state; for replicates, in every one)."""
        return not bool(np.any(np.asarray(state.n_unexplained) > 0))

    def diagnosis(self, state: BankState) -> str:
        """A one-line reading of ``n_unexplained`` (concrete state, or batched replicates).

        A step is *unexplained* when the best per-particle log-likelihood over every type
        and particle is below :attr:`unexplained_floor`; the type posterior is then still
        normalised (the least bad type wins) but ranks models none of which fits. The
        wording is :func:`mechppl.inference.base.diagnose_unexplained`'s, as the grid's.
        """
        return diagnose_unexplained(state.n_unexplained, state.t, described_observation(self))

    def warn_if_unexplained(self, state: BankState, *, stacklevel: int = 2) -> bool:
        """Warn :class:`~mechppl.inference.base.NoHypothesisExplainsData` with
        :meth:`diagnosis` if a concrete ``state`` (or batch) has unexplained observations;
        return whether it warned. Traced states are left alone (returns False)."""
        return warn_if_unexplained(self, state, stacklevel=stacklevel + 1)

    def weights(self, state: BankState) -> tuple[jax.Array, ...]:
        """Normalised within-type weights W (n,) of every type."""
        return tuple(jnp.exp(tp.log_w) for tp in state.types)

    def map_particle(self, state: BankState):
        """The thesis's estimate: the particle with the largest bank-wide weight p(m|o) W_i.

        Returns:
            (Mechanism, x (n_config,) its current configuration, bank-wide weight).
        """
        return _map_particle(self, state)

    def posterior_mean(self, state: BankState, type_name: str | None = None) -> Mechanism:
        """Weighted posterior mean of θ within a type (default: the MAP type).

        Circular parameters are averaged on their own circle — the type's period
        (``MechanismType.param_periods``: π for the prismatic axis, 2π for the revolute
        α₀), whatever the prior — and reported in the branch of the type's MAP particle
        (:func:`mechppl.inference.circular.summarise`), so an axis along x whose MAP is
        3.13 rad has its mean near 3.13, not near π/2. A direction on S² (the 3-D types'
        axis) is the axial mean (:meth:`axis_summary`), not a mean of its chart.
        """
        return _posterior_mean(self, state, type_name)

    def axis_summary(self, state: BankState, type_name: str | None = None):
        """The mean axis of a type with a direction on S² (the 3-D revolute's axis, the
        prismatic's line; default: the MAP type) as a unit vector, its tilt from vertical
        and its spread in degrees, n ~ −n folded
        (:class:`~mechppl.inference.circular.AxisSummary`)."""
        return _axis_summary(self, state, type_name)


__all__ = [
    "DEFAULT_TYPES",
    "MIN_SIGMA",
    "BankState",
    "BankTrace",
    "ParticleBank",
    "TypeParticles",
    "check_sequence",
]
