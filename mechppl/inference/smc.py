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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from mechppl.domain import check_targets
from mechppl.inference.base import (
    Predictive,
    diagnose_unexplained,
    is_concrete,
    warn_if_newly_unexplained,
    warn_if_unexplained,
)
from mechppl.inference.marginal import adapted_move, has_marginal, step_log_lik
from mechppl.inference.resampling import RESAMPLERS, get_resampler
from mechppl.models.base import (
    DEFAULT_CONTROLLER,
    Controller,
    Mechanism,
    MechanismType,
    check_prior_anchored,
)
from mechppl.models.noise import Noise, check_noise, get_noise, perturb
from mechppl.models.observation import Disc, Gaussian, resolve_observation
from mechppl.models.registry import FIXED, FREE, LATCH1, PRISMATIC, REVOLUTE, get_type
from mechppl.models.simulate import step_all

#: The five-type bank of thesis §5.4.2.
DEFAULT_TYPES: tuple[MechanismType, ...] = (FREE, FIXED, REVOLUTE, PRISMATIC, LATCH1)

#: Proposals of the bank (``ParticleBank(proposal=...)``).
PROPOSALS: tuple[str, ...] = ("bootstrap", "adapted")
#: Rejuvenation moves (``ParticleBank(rejuvenation=...)``).
REJUVENATIONS: tuple = (None, "mh", "jitter")

#: Smallest noise standard deviation (σ_trans, σ_obs) and disc radius a bank accepts [m].
#: A float32 handle near the workspace (|h| ≲ 1 m) is resolved to ~6e-8 m and the
#: kinematics add a few ulps, so at σ = 1e-6 m rounding moves log p(o | x) by ≲ 0.01 nat;
#: below it the likelihood measures rounding rather than the mechanism.
MIN_SIGMA = 1e-6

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

#: Under ``proposal="adapted", rejuvenation="mh"`` a closed-form type resamples (then
#: moves θ by MH) only when its θ weights' ESS falls below this many particles (or below
#: ``ess_threshold · n`` if that is smaller), not at ``ess_threshold · n``: its weights
#: are importance weights with exact increments, and resample-move tracks a posterior that
#: narrows step by step but cannot follow one push that is a surprise of tens of nats,
#: where the prior's draws can (measured: prismatic on the audit's revolute world,
#: 10³ particles, −66 ± 0.9 nats when resampling at n/2, −0.03 ± 0.03 at this trigger;
#: ``docs/smc.md``).
ADAPTED_MH_ESS = 20.0


class TypeParticles(NamedTuple):
    """The particles of one type.

    Attributes:
        theta: (n, n_params) parameters.
        x: (n, n_config) configurations.
        log_w: (n,) normalised log weights (logsumexp = 0 unless the type is dead).
        log_z: () running log evidence log Ẑ_m (−∞ once every particle had zero likelihood).
        eve: (n,) int32 index of each particle's initial ancestor.
        n_resampled: () int32 number of resampling events so far.
        ess: () effective sample size 1 / Σ W² of the current weights.
        resampled: () bool, whether the latest update began by resampling.
        min_ess: () the smallest ESS after any update's reweighting so far (n before the
            first update) — the reliability diagnostic (:meth:`ParticleBank.unreliable`).
        n_accepted / n_proposed: () int32 rejuvenation moves accepted / proposed (MH;
            jitter counts every move as accepted).
    """

    theta: jax.Array
    x: jax.Array
    log_w: jax.Array
    log_z: jax.Array
    eve: jax.Array
    n_resampled: jax.Array
    ess: jax.Array
    resampled: jax.Array
    min_ess: jax.Array
    n_accepted: jax.Array
    n_proposed: jax.Array


class BankState(NamedTuple):
    """State of the bank.

    Attributes:
        types: one :class:`TypeParticles` per type.
        t: () int32 number of updates so far.
        n_unexplained: () int32 number of updates whose best per-particle log-likelihood
            over every type and particle fell below :meth:`ParticleBank.unexplained_floor`
            (no hypothesis explains that observation).
        targets_hist, obs_hist: (L, 2) the first L = ``bank.history`` targets and
            observations [m] (zeros beyond ``t``), what the MH rejuvenation move's
            full-history likelihood needs.
    """

    types: tuple[TypeParticles, ...]
    t: jax.Array
    n_unexplained: jax.Array
    targets_hist: jax.Array
    obs_hist: jax.Array


class BankTrace(NamedTuple):
    """Per-step record of a run (T steps, H types).

    Attributes:
        log_evidence: (T, H) running log evidence after each step.
        ess: (T, H) ESS after each step's reweighting.
        resampled: (T, H) whether each step began by resampling.
        best_log_lik: (T,) best per-particle log p(o_t | x_t,i) over every type and
            particle [nats].
        unexplained: (T,) bool, ``best_log_lik`` below the bank's unexplained floor.
    """

    log_evidence: jax.Array
    ess: jax.Array
    resampled: jax.Array
    best_log_lik: jax.Array
    unexplained: jax.Array


def _check_x64(dtype: str) -> None:
    if dtype == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            "dtype='float64' needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) "
            "first (or use jax.enable_x64())"
        )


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
            not use ``noise.sigma_obs`` and needs a radius of at least :data:`MIN_SIGMA`.
            Anything else (e.g. a string) is a ``ValueError``.
        dtype: ``"float32"`` (default) or ``"float64"`` (needs ``jax_enable_x64``).
        controller: the compliant controller.
        proposal: ``"bootstrap"`` (default; the transition, thesis §5.2) or
            ``"adapted"``: the locally optimal proposal p(x_t | θ, x_{t−1}, a_t, o_t) for
            free, prismatic and revolute (:mod:`mechppl.inference.marginal`; Gaussian
            observation model only), the transition for the other types. Same target,
            same evidence in expectation, far less variance when σ_obs ≪ σ_trans or when
            a type fits badly. Under it those three types never resample: their weights
            are importance weights over θ from the prior (``docs/smc.md``, measured).
        rejuvenation: ``None`` (default), ``"mh"`` or ``"jitter"`` — a move on θ after
            every resampling of a type (resample-move; ``docs/smc.md``). ``"mh"``: for
            prismatic and revolute, ``mh_moves`` random-walk Metropolis–Hastings moves
            on (θ, x_t) whose target is the filter's own (past configurations integrated
            out exactly, :func:`~mechppl.inference.marginal.step_log_lik`), so it leaves
            the posterior invariant; for types without that factorisation (the latches),
            and for every type under a non-Gaussian observation model (the disc: the
            closed form is the Gaussian's), it falls back to ``"jitter"``. ``"jitter"``:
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

    #: action selection uses :meth:`predictive` (particles moved once per action) rather
    #: than a full bank update per sampled observation (:mod:`mechppl.actions`)
    selection_uses_predictive = True

    def __post_init__(self):
        types = self.types
        if isinstance(types, (str, MechanismType)):
            types = (types,)
        types = tuple(get_type(k) for k in types)
        if not types:
            raise ValueError("a particle bank needs at least one mechanism type")
        names = [k.name for k in types]
        if len(set(names)) != len(names):
            raise ValueError(f"mechanism types must be distinct; got {names}")
        object.__setattr__(self, "types", types)
        n = self.n_particles
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
            raise ValueError(f"n_particles must be a positive integer; got {n!r}")
        object.__setattr__(self, "n_particles", int(n))
        noise = check_noise(Noise(*self.noise), positive=True)
        for field, v in zip(noise._fields, noise, strict=True):
            if v < MIN_SIGMA:
                raise ValueError(
                    f"noise.{field} = {v!r} m is below the smallest accepted {MIN_SIGMA:g} m: "
                    "a float32 handle is only resolved to ~1e-7 m, so the likelihood would "
                    "measure rounding (give the noise in metres)"
                )
        object.__setattr__(self, "noise", noise)
        if self.resampling not in RESAMPLERS:
            get_resampler(self.resampling)  # raises with a hint
        thr = float(self.ess_threshold)
        if not math.isfinite(thr) or not 0.0 <= thr <= 1.0:
            raise ValueError(f"ess_threshold must be in [0, 1]; got {self.ess_threshold!r}")
        object.__setattr__(self, "ess_threshold", thr)
        if self.priors is not None:
            pri = tuple(self.priors)
            if len(pri) != len(types):
                raise ValueError(f"priors needs one entry per type ({len(types)}); got {len(pri)}")
            object.__setattr__(self, "priors", pri)
            # a user prior must keep θ anchored (SPEC §3): the bank never builds a Mechanism,
            # so check draws from it here, as custom_type does for its own prior
            for kind, prior in zip(types, pri, strict=True):
                if prior is not None and kind.n_params:
                    check_prior_anchored(kind, prior)
        if self.type_prior is not None:
            tp = np.asarray(self.type_prior, dtype=float)
            if (
                tp.shape != (len(types),)
                or not np.all(np.isfinite(tp))
                or np.any(tp < 0)
                or tp.sum() <= 0
            ):
                raise ValueError(
                    f"type_prior must be {len(types)} non-negative numbers with a positive sum; "
                    f"got {self.type_prior!r}"
                )
            object.__setattr__(self, "type_prior", tuple(float(v) for v in tp / tp.sum()))
        obs_model = resolve_observation(self.observation, noise.sigma_obs, "the particle bank")
        if isinstance(obs_model, Disc) and obs_model.radius < MIN_SIGMA:
            raise ValueError(
                f"the disc radius = {obs_model.radius!r} m is below the smallest accepted "
                f"{MIN_SIGMA:g} m: a float32 handle is only resolved to ~1e-7 m (give the "
                "radius in metres)"
            )
        object.__setattr__(self, "observation", obs_model)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64'; got {self.dtype!r}")
        if self.proposal not in PROPOSALS:
            raise ValueError(
                f"unknown proposal {self.proposal!r}; choose one of {', '.join(PROPOSALS)}"
            )
        if self.proposal == "adapted" and not isinstance(obs_model, Gaussian):
            raise ValueError(
                "proposal='adapted' needs the Gaussian observation model (the disc model's "
                "optimal proposal is not implemented); use proposal='bootstrap'"
            )
        if self.rejuvenation not in REJUVENATIONS:
            raise ValueError(
                f"unknown rejuvenation {self.rejuvenation!r}; choose one of "
                f"{', '.join(map(repr, REJUVENATIONS))}"
            )
        for name in ("mh_moves", "history", "n_predictive"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")
            object.__setattr__(self, name, int(v))
        a = float(self.jitter_shrink)
        if not 0.0 < a < 1.0:
            raise ValueError(f"jitter_shrink must be in (0, 1); got {self.jitter_shrink!r}")
        object.__setattr__(self, "jitter_shrink", a)
        r = float(self.reliable_ess)
        if not math.isfinite(r) or not 0.0 <= r <= 1.0:
            raise ValueError(
                f"reliable_ess must be a fraction of n_particles in [0, 1]; got "
                f"{self.reliable_ess!r}"
            )
        m = float(self.reliable_min_ess)
        if not math.isfinite(m) or m < 0.0:
            raise ValueError(
                f"reliable_min_ess must be a non-negative number of particles; got "
                f"{self.reliable_min_ess!r}"
            )
        object.__setattr__(self, "reliable_min_ess", m)
        object.__setattr__(self, "reliable_ess", r)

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

    def update(self, key, state: BankState, target, obs) -> BankState:
        """Belief after commanding ``target`` (2,) [m] and observing ``obs`` (2,) [m].

        Called with concrete arrays (not under ``jit``/``vmap``), it warns with
        :class:`~mechppl.inference.base.NoHypothesisExplainsData` when this observation is
        one no hypothesis explains (``n_unexplained`` went up; see :meth:`diagnosis`).
        """
        _check_point(target, "target")
        _check_point(obs, "obs")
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
        """One draw (2,): m ~ posterior, particle ~ W_m, x' ~ transition, o ~ observation."""
        return _sample_observation(self, key, state, jnp.asarray(target, self.dtype))

    def predictive(self, key, state: BankState, targets) -> Predictive:
        """One-step predictive for each of ``targets`` (A, 2) [m]: each type's particles
        subsampled by weight (systematic, M = min(n_predictive, n) per type) and moved once
        under every action with transition noise; point weights p(m | o) / M. A
        :class:`~mechppl.inference.base.Predictive` with P = H · M points."""
        return _predictive(self, key, state, jnp.asarray(targets, self.dtype))

    def nominal_observations(self, state: BankState, target) -> jax.Array:
        """Noise-free handle (H, 2) of each type's highest-weight particle moved to ``target``."""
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
                self.reliable_floor(self.proposal == "adapted" and has_marginal(k))
                for k in self.types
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
        out = []
        for kind in self.types:
            if self.rejuvenation is None or kind.n_params == 0:
                out.append("none")
            elif self.rejuvenation == "mh" and _exact_mh(self, kind):
                out.append("mh")
            else:
                out.append("jitter")
        return tuple(out)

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
            targets: (T, 2) absolute targets [m]; observations: (T, 2) [m].

        Returns:
            (final state, :class:`BankTrace` with (T, H) arrays).
        """
        _check_x64(self.dtype)
        tg, ob = check_sequence(targets, observations)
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
        tg, ob = check_sequence(targets, observations)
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
        when no particle's disc holds the observation.
        """
        return self.observation.unexplained_floor()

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
        return diagnose_unexplained(state.n_unexplained, state.t, self.observation)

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
        post = np.asarray(self.posterior(state))
        best = (-1.0, 0, 0)
        for h, tp in enumerate(state.types):
            w = np.exp(np.asarray(tp.log_w, dtype=float))
            i = int(np.argmax(w))
            if post[h] * w[i] > best[0]:
                best = (post[h] * w[i], h, i)
        wmax, h, i = best
        tp = state.types[h]
        mech = Mechanism(
            self.types[h],
            tuple(np.asarray(tp.theta[i], dtype=float)),
            label=f"MAP particle ({self.types[h].name})",
        )
        return mech, np.asarray(tp.x[i]), float(wmax)

    def posterior_mean(self, state: BankState, type_name: str | None = None) -> Mechanism:
        """Weighted posterior mean of θ within a type (default: the MAP type).

        Circular parameters are averaged on their own circle — the type's period
        (``MechanismType.param_periods``: π for the prismatic axis, 2π for the revolute
        α₀), whatever the prior — and reported in the branch of the type's MAP particle
        (:func:`mechppl.inference.circular.summarise`), so an axis along x whose MAP is
        3.13 rad has its mean near 3.13, not near π/2.
        """
        from mechppl.inference.circular import circular_mean

        if type_name is None:
            h = int(np.argmax(np.asarray(self.posterior(state))))
        else:
            names = self.hypothesis_names
            kname = get_type(type_name).name
            if kname not in names:
                raise ValueError(f"type {type_name!r} is not in this bank ({', '.join(names)})")
            h = names.index(kname)
        kind = self.types[h]
        tp = state.types[h]
        w = np.exp(np.asarray(tp.log_w, dtype=float))
        w = w / w.sum() if w.sum() > 0 else np.full_like(w, 1.0 / w.size)
        th = np.asarray(tp.theta, dtype=float)
        periods = _param_periods(kind, self.prior_of(h))
        i_map = int(np.argmax(w))
        mean = np.empty(kind.n_params)
        for j in range(kind.n_params):
            if periods[j] is None:
                mean[j] = np.sum(w * th[:, j])
            else:
                mean[j] = circular_mean(th[:, j], w, periods[j], th[i_map, j])
        return Mechanism(kind, tuple(mean), label=f"posterior mean ({kind.name})")


# ---------------------------------------------------------------- validation
def _check_point(a, name: str) -> None:
    if not is_concrete(a):
        return
    arr = np.asarray(a, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"{name} must have shape (2,); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values: {arr}")


def _check_count(n, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise ValueError(f"{name} must be a positive integer; got {n!r}")
    return int(n)


def check_sequence(targets, observations) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (T, 2) target sequence and matching (T, 2) observations.

    Raises:
        ValueError: wrong shape, NaN/inf, or lengths that differ.
    """
    tg = check_targets(targets, workspace=False)
    ob = np.asarray(observations, dtype=float)
    if ob.ndim == 1:
        ob = ob[None, :]
    if ob.ndim != 2 or ob.shape[-1] != 2:
        raise ValueError(f"observations must have shape (T, 2); got {np.shape(observations)}")
    if ob.shape[0] != tg.shape[0]:
        raise ValueError(
            f"got {tg.shape[0]} actions but {ob.shape[0]} observations; they must match"
        )
    if not np.all(np.isfinite(ob)):
        i = int(np.argmax(~np.all(np.isfinite(ob), axis=1)))
        raise ValueError(f"observations[{i}] contains NaN or infinite values")
    return tg, ob


def _param_periods(kind: MechanismType, prior):
    """Per parameter its period (None: linear): the type's own
    (:func:`mechppl.inference.circular.param_periods`), whatever the prior."""
    from mechppl.inference.circular import param_periods

    return list(param_periods(kind, prior))


def _support_low(prior, j):
    """The prior's lower support bound of parameter ``j`` (read through ``to_event``), or
    None."""
    from mechppl.inference.circular import _support_bounds

    return _support_bounds(prior, j)[0]


def _support_high(prior, j):
    """The prior's upper support bound of parameter ``j`` (read through ``to_event``), or
    None."""
    from mechppl.inference.circular import _support_bounds

    return _support_bounds(prior, j)[1]


# ---------------------------------------------------------------- pure core
def _posterior_from_log_z(log_prior, log_z):
    lp = log_prior + log_z
    m = jnp.max(lp)
    alive = jnp.isfinite(m)
    p = jnp.exp(lp - jnp.where(alive, m, 0.0))
    p = p / jnp.where(alive, jnp.sum(p), 1.0)
    return jnp.where(alive, p, jnp.exp(log_prior))


def _ess(log_w):
    w = jnp.exp(log_w)
    return 1.0 / jnp.sum(w * w)


def _init_type(bank: ParticleBank, h: int, key) -> TypeParticles:
    kind = bank.types[h]
    n = bank.n_particles
    dt = jnp.dtype(bank.dtype)
    if kind.n_params:
        theta = jnp.asarray(bank.prior_of(h).sample(key, (n,)), dt).reshape(n, kind.n_params)
    else:
        theta = jnp.zeros((n, 0), dt)
    x = jax.vmap(kind.start)(theta).astype(dt).reshape(n, kind.n_config)
    log_w = jnp.full((n,), -math.log(n), dt)
    zero = jnp.zeros((), jnp.int32)
    return TypeParticles(
        theta,
        x,
        log_w,
        jnp.zeros((), dt),
        jnp.arange(n, dtype=jnp.int32),
        zero,
        jnp.asarray(float(n), dt),
        jnp.zeros((), bool),
        jnp.asarray(float(n), dt),
        zero,
        zero,
    )


def _init_impl(bank: ParticleBank, key) -> BankState:
    keys = jax.random.split(key, bank.n_types)
    hist = jnp.zeros((bank.history, 2), jnp.dtype(bank.dtype))
    return BankState(
        tuple(_init_type(bank, h, keys[h]) for h in range(bank.n_types)),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
        hist,
        hist,
    )


_init = jax.jit(_init_impl, static_argnums=0)


def _move(bank: ParticleBank, kind: MechanismType, key, theta, x, target):
    """Transition proposal for all particles of one type: (n, c) -> (n, c)."""
    n = theta.shape[0]
    if kind.n_config == 0:
        return x
    nominal = step_all(kind, bank.controller, theta, x, target)
    keys = jax.random.split(key, n)
    return jax.vmap(lambda k, th, xx: perturb(kind, k, th, xx, bank.noise.sigma_trans))(
        keys, theta, nominal
    )


def _adapted(bank: ParticleBank, kind: MechanismType, key, theta, x, target, obs):
    """Locally optimal proposal: (x' (n, c), log incremental weight (n,))."""
    n = theta.shape[0]
    nominal = step_all(kind, bank.controller, theta, x, target)
    keys = jax.random.split(key, n)
    s_t, s_o = bank.noise.sigma_trans, bank.noise.sigma_obs
    return jax.vmap(lambda k, th, nom: adapted_move(kind, k, th, nom, obs, s_t, s_o))(
        keys, theta, nominal
    )


# ------------------------------------------------------------------ rejuvenation
def _circular_periods(bank: ParticleBank, h: int) -> tuple:
    """Per parameter: the period of a circular (wrapped, full-support) angle, else None."""
    kind = bank.types[h]
    prior = bank.prior_of(h)
    out = []
    for j, unit in enumerate(kind.param_units):
        lo, hi = _support_low(prior, j), _support_high(prior, j)
        if unit == "rad" and lo is not None and hi is not None:
            width = hi - lo
            if abs(width - np.pi) < 1e-6 or abs(width - 2 * np.pi) < 1e-6:
                out.append((lo, width))
                continue
        out.append(None)
    return tuple(out)


def _cloud_moments(theta, w, periods):
    """Weighted mean and SD of θ (n, p), circular parameters on their circle."""
    cols_m, cols_s = [], []
    for j, per in enumerate(periods):
        v = theta[:, j]
        if per is None:
            m = jnp.sum(w * v)
            d = v - m
        else:
            lo, p = per
            ang = 2 * jnp.pi * (v - lo) / p
            m_ang = jnp.arctan2(jnp.sum(w * jnp.sin(ang)), jnp.sum(w * jnp.cos(ang)))
            m = lo + (m_ang % (2 * jnp.pi)) * p / (2 * jnp.pi)
            d = _wrap_diff(v - m, p)
        cols_m.append(m)
        cols_s.append(jnp.sqrt(jnp.sum(w * d * d)))
    return jnp.stack(cols_m), jnp.stack(cols_s)


def _wrap_diff(d, p):
    return (d + p / 2) % p - p / 2


def _wrap_into(theta, periods):
    cols = []
    for j, per in enumerate(periods):
        v = theta[..., j]
        if per is not None:
            lo, p = per
            v = lo + (v - lo) % p
        cols.append(v)
    return jnp.stack(cols, axis=-1)


def _jitter(bank: ParticleBank, h: int, key, theta, w):
    """Liu–West shrinkage kernel on θ (n, p); moves leaving the prior's support are undone."""
    periods = _circular_periods(bank, h)
    mean, sd = _cloud_moments(theta, w, periods)
    a = bank.jitter_shrink
    d = jnp.stack(
        [
            (theta[:, j] - mean[j]) if per is None else _wrap_diff(theta[:, j] - mean[j], per[1])
            for j, per in enumerate(periods)
        ],
        axis=1,
    )
    eps = jax.random.normal(key, theta.shape, theta.dtype)
    prop = _wrap_into(mean + a * d + math.sqrt(1 - a * a) * sd * eps, periods)
    ok = jnp.isfinite(bank.prior_of(h).log_prob(prop))
    return jnp.where(ok[:, None], prop, theta).astype(theta.dtype)


def _mh_rejuvenate(bank: ParticleBank, h: int, key, tp: TypeParticles, state: BankState):
    """``mh_moves`` random-walk MH moves on (θ, x) of freshly resampled particles.

    Target (past configurations integrated out; ``docs/smc.md``):
    log p(θ) + Σ_{s < t−1} ℓ_s(θ) + log p(o_{t−1} | θ, x), with x ~ p(x | θ, a_{t−1}) in
    the proposal (so its density cancels). θ' = θ + (2.38/√p) s ε, s the cloud's SD.
    Under ``proposal="adapted"`` the target is the θ-posterior log p(θ) + Σ_{s ≤ t−1} ℓ_s(θ)
    (every configuration integrated out: the particles' x enters no later increment) and
    x is kept.
    """
    kind = bank.types[h]
    prior = bank.prior_of(h)
    periods = _circular_periods(bank, h)
    n, p = tp.theta.shape
    dt = tp.theta.dtype
    s_t, s_o = bank.noise.sigma_trans, bank.noise.sigma_obs
    hist_len = bank.history
    t = state.t  # observations so far; the latest is index t − 1
    last = jnp.clip(t - 1, 0, hist_len - 1)
    a_last, o_last = state.targets_hist[last], state.obs_hist[last]
    # the adapted bank's particles carry θ only (their configuration enters no later
    # increment), so its target is the θ-posterior with every step integrated out
    marginal = bank.proposal == "adapted"
    n_hist = t if marginal else t - 1
    mask = (jnp.arange(hist_len) < jnp.minimum(n_hist, hist_len)).astype(dt)

    def hist_ll(th):
        ll = jax.vmap(lambda a, o: step_log_lik(kind, th, a, o, s_t, s_o, bank.controller))(
            state.targets_hist, state.obs_hist
        )
        return jnp.sum(jnp.where(mask > 0, ll, 0.0))

    def log_target(th, x):
        lp = prior.log_prob(th)
        if marginal:
            return lp + hist_ll(th)
        last_ll = bank.observation.log_prob(o_last, kind.handle(th, x))
        return lp + hist_ll(th) + last_ll

    cur = jax.vmap(log_target)(tp.theta, tp.x).astype(dt)
    _, sd = _cloud_moments(tp.theta, jnp.full((n,), 1.0 / n, dt), periods)
    scale = (2.38 / math.sqrt(p)) * sd

    def one_move(carry, k):
        th, x, lt, acc = carry
        k1, k2, k3 = jax.random.split(k, 3)
        th_p = _wrap_into(th + scale * jax.random.normal(k1, th.shape, dt), periods)
        if marginal:
            x_p = x
        else:
            nom = jax.vmap(lambda a: kind.step(a, kind.start(a), a_last, bank.controller))(th_p)
            kx = jax.random.split(k2, n)
            x_p = jax.vmap(lambda kk, a, xx: perturb(kind, kk, a, xx, s_t))(kx, th_p, nom)
            x_p = x_p.astype(dt).reshape(x.shape)
        lt_p = jax.vmap(log_target)(th_p, x_p).astype(dt)
        log_u = jnp.log(jax.random.uniform(k3, (n,), dt))
        ok = jnp.isfinite(lt_p) & (log_u < lt_p - lt)
        th = jnp.where(ok[:, None], th_p, th)
        x = jnp.where(ok[:, None], x_p, x)
        lt = jnp.where(ok, lt_p, lt)
        return (th, x, lt, acc + jnp.sum(ok).astype(jnp.int32)), None

    keys = jax.random.split(key, bank.mh_moves)
    (th, x, _, acc), _ = jax.lax.scan(
        one_move, (tp.theta, tp.x, cur, jnp.zeros((), jnp.int32)), keys
    )
    within = t <= hist_len
    th = jnp.where(within, th, tp.theta)
    x = jnp.where(within, x, tp.x)
    acc = jnp.where(within, acc, 0)
    return tp._replace(
        theta=th,
        x=x,
        n_accepted=tp.n_accepted + acc,
        n_proposed=tp.n_proposed + jnp.where(within, jnp.int32(n * bank.mh_moves), 0),
    )


def _exact_mh(bank: ParticleBank, kind: MechanismType) -> bool:
    """Whether ``rejuvenation="mh"`` has an exact move for ``kind``: its target needs the
    closed-form per-step likelihood, written for the Gaussian observation model only (with
    another model, e.g. the disc, the type is jittered and flagged, as the latches are)."""
    return has_marginal(kind) and isinstance(bank.observation, Gaussian)


def _rejuvenate(bank: ParticleBank, h: int, key, tp: TypeParticles, state: BankState, w_before):
    kind = bank.types[h]
    if bank.rejuvenation == "mh" and _exact_mh(bank, kind):
        return _mh_rejuvenate(bank, h, key, tp, state)
    th = _jitter(bank, h, key, tp.theta, w_before)
    n = bank.n_particles
    return tp._replace(
        theta=th, n_accepted=tp.n_accepted + jnp.int32(n), n_proposed=tp.n_proposed + jnp.int32(n)
    )


def _update_type(bank: ParticleBank, h: int, tp: TypeParticles, key, target, obs, state: BankState):
    kind = bank.types[h]
    n = bank.n_particles
    k_res, k_mv, k_rj = jax.random.split(key, 3)
    resampler = get_resampler(bank.resampling)
    do_res = tp.ess < bank.ess_threshold * n
    rejuvenate = bank.rejuvenation is not None and kind.n_params > 0
    if bank.proposal == "adapted" and has_marginal(kind):
        # the adapted increment depends on θ only (the configuration carries nothing
        # across steps for these types), so resampling alone would only duplicate θ
        # values and never create new ones: importance sampling over θ from the prior is
        # the better estimator here (measured in docs/smc.md: exact to 0.004 nats where
        # resampling was 2-4 nats off). With rejuvenation="mh" a degenerate θ weight
        # (ESS below ADAPTED_MH_ESS particles) triggers resampling followed by exact MH
        # moves on θ (resample-move), while the MH target covers every step so far
        # (t ≤ history); not at ess_threshold · n, where resample-move lost a surprising
        # push's mass (docs/smc.md)
        if bank.rejuvenation == "mh" and kind.n_params > 0:
            trigger = min(ADAPTED_MH_ESS, bank.ess_threshold * n)
            do_res = (tp.ess < trigger) & (state.t <= bank.history)
        else:
            do_res = jnp.zeros((), bool)

    def res(tp):
        w = jnp.exp(tp.log_w)
        anc = resampler(k_res, w, n)
        out = tp._replace(
            theta=tp.theta[anc],
            x=tp.x[anc],
            eve=tp.eve[anc],
            log_w=jnp.full_like(tp.log_w, -math.log(n)),
            n_resampled=tp.n_resampled + 1,
        )
        if rejuvenate:
            out = _rejuvenate(bank, h, k_rj, out, state, w)
        return out

    if kind.n_params == 0 and kind.n_config == 0:
        # identical particles: resampling is the identity on them, so lineages (eve) are
        # kept — the type's evidence is exact and its single-run error bar stays 0
        tp = jax.lax.cond(
            do_res,
            lambda t: t._replace(
                log_w=jnp.full_like(t.log_w, -math.log(n)), n_resampled=t.n_resampled + 1
            ),
            lambda t: t,
            tp,
        )
    else:
        tp = jax.lax.cond(do_res, res, lambda t: t, tp)
    dt = tp.log_w.dtype
    if bank.proposal == "adapted" and has_marginal(kind) and kind.n_config > 0:
        x, incr_w = _adapted(bank, kind, k_mv, tp.theta, tp.x, target, obs)
        x = x.astype(dt)
        hs = jax.vmap(kind.handle)(tp.theta, x).reshape(n, 2).astype(dt)
        ll = bank.observation.log_prob(obs, hs).astype(dt)  # for the unexplained check
        lw_incr = incr_w.astype(dt)
    else:
        x = _move(bank, kind, k_mv, tp.theta, tp.x, target).astype(dt)
        hs = jax.vmap(kind.handle)(tp.theta, x).reshape(n, 2).astype(dt)
        ll = bank.observation.log_prob(obs, hs).astype(dt)
        lw_incr = ll
    a = tp.log_w + lw_incr
    incr = logsumexp(a)
    ok = jnp.isfinite(incr)
    log_w = jnp.where(ok, a - jnp.where(ok, incr, 0.0), tp.log_w)
    log_z = jnp.where(ok, tp.log_z + incr, -jnp.inf).astype(tp.log_z.dtype)
    ess = _ess(log_w).astype(tp.ess.dtype)
    tp = tp._replace(
        x=x,
        log_w=log_w,
        log_z=log_z,
        ess=ess,
        resampled=do_res,
        min_ess=jnp.minimum(tp.min_ess, jnp.where(ok, ess, 0.0)).astype(tp.min_ess.dtype),
    )
    return tp, jnp.max(ll)


def _step(bank: ParticleBank, key, state: BankState, target, obs):
    """One update; also the step's best per-particle log-likelihood () over all types."""
    keys = jax.random.split(key, bank.n_types)
    out = [
        _update_type(bank, h, tp, keys[h], target, obs, state) for h, tp in enumerate(state.types)
    ]
    best = jnp.max(jnp.stack([b for _, b in out]))
    # NaN counts as unexplained too: only a best at or above the floor explains o_t
    unexplained = ~(best >= bank.observation.unexplained_floor())
    i = jnp.minimum(state.t, bank.history - 1)
    keep = state.t < bank.history
    tg_h = jnp.where(keep, state.targets_hist.at[i].set(target), state.targets_hist)
    ob_h = jnp.where(keep, state.obs_hist.at[i].set(obs), state.obs_hist)
    new = BankState(
        tuple(tp for tp, _ in out),
        state.t + 1,
        state.n_unexplained + unexplained.astype(jnp.int32),
        tg_h.astype(state.targets_hist.dtype),
        ob_h.astype(state.obs_hist.dtype),
    )
    return new, best, unexplained


def _update_impl(bank: ParticleBank, key, state: BankState, target, obs) -> BankState:
    return _step(bank, key, state, target, obs)[0]


_update = jax.jit(_update_impl, static_argnums=0)


def _run_impl(bank: ParticleBank, key, targets, observations):
    k0, ks = jax.random.split(key)
    state = _init_impl(bank, k0)
    keys = jax.random.split(ks, targets.shape[0])

    def body(s, inp):
        k, tg, ob = inp
        s, best, unexplained = _step(bank, k, s, tg, ob)
        rec = BankTrace(
            jnp.stack([tp.log_z for tp in s.types]),
            jnp.stack([tp.ess for tp in s.types]),
            jnp.stack([tp.resampled for tp in s.types]),
            best,
            unexplained,
        )
        return s, rec

    return jax.lax.scan(body, state, (keys, targets, observations))


_run = jax.jit(_run_impl, static_argnums=0)
_run_many = jax.jit(jax.vmap(_run_impl, in_axes=(None, 0, None, None)), static_argnums=0)


def _pick(key, log_w):
    return jax.random.categorical(key, log_w)


def _sample_observation(bank: ParticleBank, key, state: BankState, target):
    keys = jax.random.split(key, 2 * bank.n_types + 2)
    cands = []
    for h, (kind, tp) in enumerate(zip(bank.types, state.types, strict=True)):
        i = _pick(keys[2 * h], jnp.where(jnp.isfinite(tp.log_w), tp.log_w, -jnp.inf))
        th, xx = tp.theta[i], tp.x[i]
        if kind.n_config:
            nom = kind.step(th, xx, target, bank.controller)
            xx = perturb(kind, keys[2 * h + 1], th, nom, bank.noise.sigma_trans)
        cands.append(kind.handle(th, xx).astype(tp.log_w.dtype))
    cands = jnp.stack(cands)
    post = _posterior_from_log_z(bank.log_type_prior(), jnp.stack([tp.log_z for tp in state.types]))
    m = jax.random.categorical(keys[-2], jnp.log(post))
    return bank.observation.sample(keys[-1], cands[m])


_sample_observation = jax.jit(_sample_observation, static_argnums=0)


def _predictive_impl(bank: ParticleBank, key, state: BankState, targets) -> Predictive:
    a = targets.shape[0]
    m = min(bank.n_predictive, bank.n_particles)
    post = _posterior_from_log_z(bank.log_type_prior(), jnp.stack([tp.log_z for tp in state.types]))
    keys = jax.random.split(key, 2 * bank.n_types)
    resampler = get_resampler("systematic")
    hs, lws, hyp = [], [], []
    for h, (kind, tp) in enumerate(zip(bank.types, state.types, strict=True)):
        dt = tp.log_w.dtype
        anc = resampler(keys[2 * h], jnp.exp(tp.log_w), m)
        th = jnp.tile(tp.theta[anc], (a, 1))
        x = jnp.tile(tp.x[anc], (a, 1))
        tg = jnp.repeat(targets, m, axis=0)
        if kind.n_config:
            nom = step_all(kind, bank.controller, th, x, tg)
            ks = jax.random.split(keys[2 * h + 1], a * m)
            x = jax.vmap(lambda k, t_, xx, kd=kind: perturb(kd, k, t_, xx, bank.noise.sigma_trans))(
                ks, th, nom
            )
        hnd = jax.vmap(kind.handle)(th, x.astype(dt)).reshape(a, m, 2).astype(dt)
        hs.append(hnd)
        lw = jnp.log(post[h]).astype(dt) - math.log(m)
        lws.append(jnp.full((a, m), lw, dt))
        hyp.append(jnp.full((m,), h, jnp.int32))
    return Predictive(
        jnp.concatenate(hs, axis=1), jnp.concatenate(lws, axis=1), jnp.concatenate(hyp)
    )


_predictive = jax.jit(_predictive_impl, static_argnums=0)


def _nominal_observations(bank: ParticleBank, state: BankState, target):
    out = []
    for kind, tp in zip(bank.types, state.types, strict=True):
        i = jnp.argmax(tp.log_w)
        th, xx = tp.theta[i], tp.x[i]
        out.append(
            kind.handle(th, kind.step(th, xx, target, bank.controller)).astype(tp.log_w.dtype)
        )
    return jnp.stack(out)


_nominal_observations = jax.jit(_nominal_observations, static_argnums=0)


__all__ = [
    "DEFAULT_TYPES",
    "MIN_SIGMA",
    "BankState",
    "BankTrace",
    "ParticleBank",
    "TypeParticles",
    "check_sequence",
]
