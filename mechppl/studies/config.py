"""Studies from a file: the TOML schema of ``mechppl study CONFIG.toml``.

A study config names the hypothesis space, the filter, the strategies and actions, the
true mechanisms, the simulated world and the run (trials, steps, seed, batches). It is
validated with pydantic (:class:`StudyConfig`; every key in ``docs/studies.md``) and then
*built* (:func:`build_study`): mechanisms are constructed and checked to be anchored,
strategies looked up in the registry, and the filter constructed — so every mistake is a
:class:`ConfigError` naming the key and the allowed values before any work starts.

Loading is :func:`load_config` (a path or TOML text) -> :class:`StudyConfig`; the bundled
thesis studies live in ``mechppl/studies/configs/`` (:func:`bundled_configs`).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

#: Bounds of the counts (a batch vmaps true mechanisms x batch_trials runs at once).
TRIALS_MAX = 100_000
STEPS_MAX = 100
K_MAX = 1000
MECHANISMS_MAX = 1000
SEED_MAX = 2**32 - 1
#: The names of the key functions of :data:`mechppl.studies.runner.KEY_FUNCTIONS`.
KEY_SCHEMES = ("fold_in", "thesis", "chapter5", "robot")
#: The simulated worlds: the kinematic model (jitted) or MuJoCo (host-stepped).
WORLD_KINDS = ("kinematic", "physics")

#: The filters whose hypotheses are types, and what a type needs for each.
TYPE_FILTERS = ("particle", "quadrature")
#: the built-in filter kinds, each its own table of keys; another registered kind
#: (mechppl.inference.spec.register_filter) takes the keys of :class:`RegisteredFilter`
BUILTIN_FILTERS = ("grid", "particle", "quadrature")

#: where the bundled configs live (package data)
CONFIG_PACKAGE = "mechppl.studies"
CONFIG_FOLDER = "configs"


class ConfigError(ValueError):
    """A study config that cannot be used (a user error: exit code 2 in the CLI)."""


def _finite(v, what: str):
    if v is not None and not math.isfinite(float(v)):
        raise ValueError(f"{what} must be a finite number; got {v!r}")
    return v


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


# --- mechanisms ---------------------------------------------------------------------------


class MechanismSpec(_Strict):
    """One mechanism by type and parameters: ``theta`` (anchored θ, the filters' own
    parametrisation) or ``explicit`` (the thesis's explicit parameters, e.g. ``pivot``,
    ``radius``); neither for the parameter-free types (free, fixed)."""

    type: str
    name: str | None = None
    theta: list[float] | None = None
    explicit: dict[str, float | list[float]] | None = None

    @field_validator("type")
    @classmethod
    def _known_type(cls, v):
        PriorDraw._known_types([v])  # a registered name or an importable "module:attr"
        return v

    @model_validator(mode="after")
    def _one_parametrisation(self):
        if self.theta is not None and self.explicit is not None:
            raise ValueError("give theta or explicit, not both")
        for v in self.theta or []:
            _finite(v, "theta")
        return self


class AxisPriorSpec(_Strict):
    """A prior on S² for every type with a direction (a 3-D type's ``axis_params``: the
    revolute's hinge axis, the prismatic's direction, a latch's plane normal): the von
    Mises–Fisher cone holding ``mass`` of the prior within ``within_deg`` of ``mean``
    (:func:`mechppl.models.sphere.axis_prior`; ``{mean = [0, 0, 1], within_deg = 10}`` is
    "vertical ± 10°"). Absent: uniform on S² (the types' default)."""

    mean: list[float] = Field(min_length=3, max_length=3)
    within_deg: Annotated[float, Field(gt=0, lt=90, allow_inf_nan=False)]
    mass: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 0.95

    @field_validator("mean")
    @classmethod
    def _direction(cls, v):
        if any(not math.isfinite(x) for x in v) or math.hypot(*v) < 1e-9:
            raise ValueError(f"mean must be a finite nonzero direction (3,); got {v}")
        return v

    def prior_of(self, kind):
        """``kind.prior(axis_prior(...))`` for a type with a direction (a hinge's axis, a
        drawer's line, a latch's plane normal: ``direction_params``), else ``None`` (the
        type's default prior)."""
        from mechppl.models.spatial_latch import direction_params
        from mechppl.models.sphere import axis_prior

        if direction_params(kind) is None:
            return None

        return kind.prior(axis_prior(tuple(self.mean), self.within_deg, self.mass))


class PriorDraw(_Strict):
    """Mechanisms drawn from each type's default prior (SPEC §3): ``count`` per type,
    reproducibly from ``seed``; ``axis``: the directions' prior instead of uniform on S²
    (:class:`AxisPriorSpec`)."""

    types: list[str] = Field(min_length=1)
    count: int = Field(1, ge=1, le=MECHANISMS_MAX)
    seed: int = Field(0, ge=0, le=SEED_MAX)
    axis: AxisPriorSpec | None = None

    @field_validator("types")
    @classmethod
    def _known_types(cls, v):
        from mechppl.models.registry import get_type, opt_in_names, type_names

        for t in v:
            if t in type_names():
                continue
            if t in opt_in_names() or ":" in t:  # free-3d, revolute-stops, ...; "module:attr"
                try:
                    get_type(t)
                except ValueError as err:
                    raise ValueError(str(err)) from None
                continue
            raise ValueError(
                f"unknown mechanism type {t!r}; allowed: {', '.join(type_names())}; "
                f"opt-in: {', '.join(opt_in_names())}"
            )
        if len(set(v)) != len(v):
            raise ValueError(f"types must be distinct; got {v}")
        return v


class MechanismSet(_Strict):
    """A set of mechanisms: named thesis instances, explicit ones, and draws from priors
    (in that order)."""

    instances: list[str] = []
    mechanisms: list[MechanismSpec] = []
    draw: PriorDraw | None = None

    @field_validator("instances")
    @classmethod
    def _known_instances(cls, v):
        from mechppl.models.instances import INSTANCES

        for name in v:
            if name not in INSTANCES:
                raise ValueError(
                    f"unknown instance {name!r}; allowed: {', '.join(INSTANCES)} "
                    "(see `mechppl instances`)"
                )
        return v


class Hypotheses(MechanismSet):
    """The filter's hypothesis space: model-parameter pairs (grid filter) or ``types``
    (particle bank, quadrature filter); ``prior``: prior probabilities, one per
    hypothesis (default uniform); ``axis``: the particle bank's prior on S² for its types
    with a direction (:class:`AxisPriorSpec`; default uniform)."""

    types: list[str] = []
    prior: list[float] | None = None
    axis: AxisPriorSpec | None = None

    @field_validator("types")
    @classmethod
    def _known_types(cls, v):
        return PriorDraw._known_types(v)

    @field_validator("prior")
    @classmethod
    def _prior(cls, v):
        if v is not None:
            if not v or any(not math.isfinite(p) or p < 0 for p in v) or sum(v) <= 0:
                raise ValueError("prior must be non-negative finite numbers with a positive sum")
        return v


# --- filter -------------------------------------------------------------------------------

Sigma = Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)]


def _noise_preset(v: str, learned: bool = False) -> str:
    from mechppl.models.noise import NOISE_PRESETS

    allowed = [*NOISE_PRESETS, *(["learned"] if learned else [])]
    if v not in allowed:
        raise ValueError(f"unknown noise preset {v!r}; allowed: {', '.join(allowed)}")
    return v


class _FilterBase(_Strict):
    #: a noise preset's filter part (mechppl.models.noise.NOISE_PRESETS)
    noise: str = "thesis-ch3"
    sigma_trans: Sigma | None = None
    sigma_obs: Sigma | None = None

    @field_validator("noise")
    @classmethod
    def _preset(cls, v):
        return _noise_preset(v)


class GridSpec(_FilterBase):
    """The exact grid filter (thesis ch. 3): hypotheses are model-parameter pairs."""

    kind: Literal["grid"] = "grid"
    resolution: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] | None = None
    margin: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] | None = None
    transition: Literal["normalised", "unnormalised-ablation"] = "normalised"

    @field_validator("noise")
    @classmethod
    def _preset(cls, v):  # the grid may also learn sigma_obs
        return _noise_preset(v, learned=True)


class ParticleSpec(_FilterBase):
    """The particle bank (thesis ch. 5): hypotheses are types; ``None`` is the bank's own
    ``proposal``/``rejuvenation``."""

    kind: Literal["particle"] = "particle"
    noise: str = "thesis-ch5"
    n_particles: int = Field(1000, ge=1, le=1_000_000)
    resampling: Literal["systematic", "stratified", "multinomial", "residual"] = "systematic"
    ess_threshold: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.5
    proposal: Literal["bootstrap", "adapted"] | None = None
    rejuvenation: Literal["none", "mh", "jitter"] | None = None
    #: the most steps the MH move's likelihood covers (default: the bank's, 16)
    history: int | None = Field(None, ge=1, le=10_000)
    #: σ_rot [°] of the observed grasp orientation (default: positions only); the world
    #: must report it (``world.orientation_sigma_deg``)
    orientation_sigma_deg: Annotated[float, Field(gt=0, le=30, allow_inf_nan=False)] | None = None


class QuadratureSpec(_FilterBase):
    """The exact quadrature filter over types (free, fixed, revolute, prismatic)."""

    kind: Literal["quadrature"] = "quadrature"
    noise: str = "thesis-ch5"
    nodes: int = Field(128, ge=8, le=4096)


class RegisteredFilter(_FilterBase):
    """A filter kind added with :func:`mechppl.inference.spec.register_filter`: its
    hypotheses are ``hypotheses.types``, its noise the preset and overrides."""

    kind: str


def registered_filters() -> tuple[str, ...]:
    """Every filter kind a config may name: the built-in ones, then those registered."""
    # lazy: the CLI's help lists the bundled configs without importing JAX
    from mechppl.inference.spec import filter_names

    return (*BUILTIN_FILTERS, *(n for n in filter_names() if n not in BUILTIN_FILTERS))


def _filter_tag(v):
    """The union's tag: a built-in kind, ``"registered"`` for another registered kind; an
    unknown kind is returned as is (no tag: pydantic's ``union_tag_invalid``)."""
    kind = v.get("kind") if isinstance(v, dict) else getattr(v, "kind", None)
    if kind in BUILTIN_FILTERS or not isinstance(kind, str):
        return kind
    return "registered" if kind in registered_filters() else kind


FilterConfig = Annotated[
    Annotated[GridSpec, Tag("grid")]
    | Annotated[ParticleSpec, Tag("particle")]
    | Annotated[QuadratureSpec, Tag("quadrature")]
    | Annotated[RegisteredFilter, Tag("registered")],
    Discriminator(_filter_tag),
]


# --- the rest -----------------------------------------------------------------------------


class Actions(_Strict):
    """Candidate actions: ``set`` absolute (fixed targets) or relative (pushes from the
    gripper), planar or their 3-D sets (``-3d``, for 3-D types; the study builder refuses a
    set of another dimension than the filter's); ``k`` sampled observations per action
    (entropy); ``over``: entropy of the hypothesis or the state."""

    set: Literal["absolute", "relative", "absolute-3d", "relative-3d"] = "relative"
    k: int = Field(10, ge=1, le=K_MAX)
    over: Literal["hypothesis", "state"] = "hypothesis"


class WorldSpec(_Strict):
    """The simulated world: ``kind`` the kinematic model (jitted, the default) or the MuJoCo
    physics world (``mechppl.physics``, host-stepped) with its ``physics`` preset; a noise
    preset's world part, overrides [m], and the bias (the fraction of the nominal move made,
    thesis §5.3.1; kinematic worlds only — in physics the physics is the bias)."""

    kind: Literal["kinematic", "physics"] = "kinematic"
    physics: Literal["ideal", "realistic"] | None = None
    noise: str = "thesis-ch3"
    sigma_trans: Annotated[float, Field(ge=0, le=10.0, allow_inf_nan=False)] | None = None
    sigma_obs: Annotated[float, Field(ge=0, le=10.0, allow_inf_nan=False)] | None = None
    bias: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 1.0
    #: σ_rot [°] of the grasp orientation the world reports (R_obs = R_true Exp(ε);
    #: default: positions only); the filter must observe it (``filter.orientation_sigma_deg``)
    orientation_sigma_deg: Annotated[float, Field(gt=0, le=30, allow_inf_nan=False)] | None = None

    @field_validator("noise")
    @classmethod
    def _preset(cls, v):
        return _noise_preset(v)

    @model_validator(mode="after")
    def _physics_only_with_kind_physics(self):
        if self.kind == "kinematic" and self.physics is not None:
            raise ValueError(
                "world.physics is a key of kind = 'physics' only; set world.kind = 'physics' "
                "or remove world.physics"
            )
        if self.kind == "physics":
            if self.bias != 1.0:
                raise ValueError(
                    "world.bias: the physics world has no bias (the physics is the bias); "
                    "remove it or use world.kind = 'kinematic'"
                )
            if self.physics is None:
                object.__setattr__(self, "physics", "ideal")
        return self


class RunSpec(_Strict):
    """Trials per true mechanism and strategy, actions per run, the seed, trials per batch
    and the key scheme."""

    trials: int = Field(10, ge=1, le=TRIALS_MAX)
    steps: int = Field(10, ge=1, le=STEPS_MAX)
    seed: int = Field(0, ge=0, le=SEED_MAX)
    batch_trials: int = Field(10, ge=1, le=TRIALS_MAX)
    keys: Literal["fold_in", "thesis", "chapter5", "robot"] = "fold_in"
    #: the integer each strategy's keys are folded from, one per strategy (default: its
    #: position in ``strategies``), so a study of a subset repeats the full study's runs
    strategy_keys: list[Annotated[int, Field(ge=0, le=SEED_MAX)]] | None = None


class StudyInfo(_Strict):
    name: str = Field("study", min_length=1, max_length=100, pattern=r"^[A-Za-z0-9._-]+$")
    title: str = ""
    #: the reporter plug-in that writes the study's summary, tables and figures
    #: (:func:`mechppl.studies.runner.register_reporter`; default: the generic one)
    reporter: str | None = None


class StudyConfig(_Strict):
    """A whole study config (the TOML file's top level)."""

    strategies: list[str] = Field(min_length=1)
    study: StudyInfo = StudyInfo()
    hypotheses: Hypotheses
    filter: FilterConfig = GridSpec()
    actions: Actions = Actions()
    truth: MechanismSet
    world: WorldSpec = WorldSpec()
    run: RunSpec = RunSpec()

    @field_validator("strategies")
    @classmethod
    def _known_strategies(cls, v):
        from mechppl.actions import STRATEGIES

        for s in v:
            if s not in STRATEGIES:
                raise ValueError(f"unknown strategy {s!r}; allowed: {', '.join(STRATEGIES)}")
        if len(set(v)) != len(v):
            raise ValueError(f"strategies must be distinct; got {v}")
        return v

    @model_validator(mode="after")
    def _one_key_per_strategy(self):
        ids = self.run.strategy_keys
        if ids is not None and (len(ids) != len(self.strategies) or len(set(ids)) != len(ids)):
            raise ValueError(
                f"run.strategy_keys: needs one distinct integer per strategy "
                f"({len(self.strategies)}); got {ids}"
            )
        return self

    @model_validator(mode="before")
    @classmethod
    def _default_filter_kind(cls, data):
        f = data.get("filter") if isinstance(data, dict) else None
        if isinstance(f, dict) and "kind" not in f:
            data = {**data, "filter": {**f, "kind": "grid"}}
        return data

    def canonical(self) -> str:
        """The config as canonical JSON (defaults filled in, keys sorted): what a study
        folder's identity is made of. A kinematic world leaves out ``world.kind`` and
        ``world.physics``, and the optional keys left unset (``study.reporter``,
        ``run.strategy_keys``, ``filter.history``) are left out, so configs from before
        those keys keep their digest."""
        data = self.model_dump(mode="json")
        if data["world"]["kind"] == "kinematic":
            del data["world"]["kind"], data["world"]["physics"]
        for table, key in (("study", "reporter"), ("run", "strategy_keys"), ("filter", "history")):
            if data[table].get(key, 0) is None:
                del data[table][key]
        return json.dumps(data, sort_keys=True, separators=(",", ":"))

    def digest(self) -> str:
        """SHA-256 of :meth:`canonical` (hex, 16 characters)."""
        return hashlib.sha256(self.canonical().encode()).hexdigest()[:16]


# --- loading ------------------------------------------------------------------------------


def parse_config(text: str, source: str = "config") -> StudyConfig:
    """Validate TOML text; :class:`ConfigError` (one line) on any problem."""
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))  # a byte-order mark is no statement
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML: {' '.join(str(err).split())}") from None
    except (TypeError, ValueError, RecursionError) as err:
        raise ConfigError(f"{source}: not valid TOML: {' '.join(str(err).split())}") from None
    try:
        return StudyConfig.model_validate(data)
    except ValidationError as err:
        from mechppl.studies.config_errors import format_validation_error

        tags = {
            "grid": GridSpec,
            "particle": ParticleSpec,
            "quadrature": QuadratureSpec,
            "registered": RegisteredFilter,
        }
        raise ConfigError(
            format_validation_error(
                err,
                source,
                root=StudyConfig,
                tags=tags,
                builtin=BUILTIN_FILTERS,
                registered=registered_filters(),
            )
        ) from None
    except RecursionError:
        raise ConfigError(f"{source}: nested too deeply") from None


def read_config_text(path) -> str:
    """The text of a config file, or :class:`ConfigError` (missing, a folder, not UTF-8)."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"config file {str(p)!r} does not exist")
    if p.is_dir():
        raise ConfigError(f"config file {str(p)!r} is a folder")
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise ConfigError(f"config file {str(p)!r}: {err.strerror or err}") from None
    if len(raw) > 1_000_000:
        raise ConfigError(f"config file {str(p)!r} is over 1 MB; a study config is a few lines")
    try:
        return raw.decode("utf-8-sig")  # a byte-order mark, as editors on Windows write
    except UnicodeDecodeError as err:
        raise ConfigError(f"config file {str(p)!r} is not UTF-8 text ({err.reason})") from None


def bundled_configs() -> dict[str, Path]:
    """The bundled study configs: name (file stem) -> path."""
    folder = resources.files(CONFIG_PACKAGE) / CONFIG_FOLDER
    return {
        Path(str(p)).stem: Path(str(p))
        for p in sorted(folder.iterdir(), key=str)
        if str(p).endswith(".toml")
    }


def resolve_config(name_or_path) -> tuple[Path, str]:
    """(path, text) of a config: an existing file, or a bundled config by its file name
    (``thesis-3.6.toml``)."""
    p = Path(str(name_or_path))
    if p.exists():
        return p, read_config_text(p)
    bundled = bundled_configs()
    stem = p.name.removesuffix(".toml")
    if p.parent == Path(".") and str(p).endswith(".toml") and stem in bundled:
        return bundled[stem], read_config_text(bundled[stem])
    return p, read_config_text(p)  # raises: does not exist


def load_config(path) -> tuple[StudyConfig, str]:
    """(config, its text) from a path or a bundled config's file name."""
    p, text = resolve_config(path)
    return parse_config(text, source=str(p)), text


#: names that moved to :mod:`mechppl.studies.build` (still importable from here)
_BUILD_NAMES = frozenset(
    (
        "BuiltStudy",
        "GRID_MEMORY_BUDGET",
        "_mechanism",
        "_draws",
        "_mechanisms",
        "_unique",
        "_filter_noise",
        "_resolved",
        "_duplicate_pairs",
        "_check_types_for",
        "_grid_axis_cells",
        "grid_memory_bytes",
        "_check_grid_memory",
        "_grid_shapes",
        "build_filter",
        "_with_history",
        "_same",
        "build_study",
        "validate",
    )
)


def __getattr__(name: str):
    if name in _BUILD_NAMES:  # lazily: build imports this module
        import importlib

        return getattr(importlib.import_module("mechppl.studies.build"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
