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

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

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

#: The most memory a batch's grid transition may imply [bytes] (float32, (G, n, n) per type
#: group and run, every run of a batch at once); a config above it is refused before any work.
GRID_MEMORY_BUDGET = 4 * 2**30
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
        from mechppl.models.registry import type_names

        if v not in type_names():
            raise ValueError(f"unknown mechanism type {v!r}; allowed: {', '.join(type_names())}")
        return v

    @model_validator(mode="after")
    def _one_parametrisation(self):
        if self.theta is not None and self.explicit is not None:
            raise ValueError("give theta or explicit, not both")
        for v in self.theta or []:
            _finite(v, "theta")
        return self


class PriorDraw(_Strict):
    """Mechanisms drawn from each type's default prior (SPEC §3): ``count`` per type,
    reproducibly from ``seed``."""

    types: list[str] = Field(min_length=1)
    count: int = Field(1, ge=1, le=MECHANISMS_MAX)
    seed: int = Field(0, ge=0, le=SEED_MAX)

    @field_validator("types")
    @classmethod
    def _known_types(cls, v):
        from mechppl.models.registry import get_type, type_names

        for t in v:
            if t not in type_names() and (":" not in t or not get_type(t)):
                raise ValueError(
                    f"unknown mechanism type {t!r}; allowed: {', '.join(type_names())}"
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
    hypothesis (default uniform)."""

    types: list[str] = []
    prior: list[float] | None = None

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
    gripper); ``k`` sampled observations per action (entropy); ``over``: entropy of the
    hypothesis or the state."""

    set: Literal["absolute", "relative"] = "relative"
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


# --- errors -------------------------------------------------------------------------------


_TAGS = {
    "grid": GridSpec,
    "particle": ParticleSpec,
    "quadrature": QuadratureSpec,
    "registered": RegisteredFilter,
}


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The pydantic model a location's last key belongs to (for listing allowed keys)."""
    model: Any = StudyConfig
    parts = list(loc[:-1])
    i = 0
    while i < len(parts):
        part = parts[i]
        if isinstance(part, int):
            i += 1
            continue
        if model is StudyConfig and part == "filter":
            if i + 1 < len(parts) and parts[i + 1] in _TAGS:
                model, i = _TAGS[parts[i + 1]], i + 2
                continue
            return None
        field = model.model_fields.get(part)
        model = None if field is None else _first_model(field.annotation)
        if model is None:
            return None
        i += 1
    return model


def _first_model(ann):
    import typing

    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in typing.get_args(ann):
        m = _first_model(a)
        if m is not None:
            return m
    return None


def _where(loc: tuple) -> str:
    parts = []
    for p in loc:
        if isinstance(p, int):
            parts.append(f"[{p}]")
        elif p in _TAGS and parts and parts[-1] == "filter":
            continue  # the discriminator's tag
        else:
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "(top level)"


def format_validation_error(err: ValidationError, source: str = "config") -> str:
    """One line for the first problem of a pydantic error: where, what, what is allowed."""
    e = err.errors()[0]
    loc, kind, msg = tuple(e["loc"]), e["type"], e["msg"]
    where = _where(loc)
    if kind == "extra_forbidden":
        model = _model_at(loc)
        allowed = f"; allowed keys here: {', '.join(model.model_fields)}" if model else ""
        tag = loc[1] if len(loc) > 2 and loc[0] == "filter" and loc[1] in _TAGS else None
        kind_note = f" for filter kind {tag!r}" if tag in BUILTIN_FILTERS else ""
        text = f"unknown key {where!r}{kind_note}{allowed}"
    elif kind == "missing":
        text = f"missing key {where!r}"
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        names = [repr(n) for n in registered_filters()]
        text = (
            f"{where}.kind: must be one of {', '.join(names)}"
            if kind == "union_tag_invalid"
            else f"{where}: needs kind = {', '.join(names[:-1])} or {names[-1]}"
        )
    else:
        msg = msg.removeprefix("Value error, ")
        got = e.get("input")
        shown = repr(got)
        if len(shown) > 60:
            shown = shown[:56] + "...'"
        if isinstance(got, dict) and msg.startswith(f"{where}."):
            text = msg  # a table's own check: its message names the key
        elif "; got " in msg:
            text = f"{where}: {msg}"  # the check's own message shows the value
        else:
            text = f"{where}: {msg}; got {shown}"
    count = len(err.errors())
    more = f" (and {count - 1} more problem{'s' if count > 2 else ''})" if count > 1 else ""
    return f"{source}: {text}{more}"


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
        raise ConfigError(format_validation_error(err, source)) from None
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


# --- building -----------------------------------------------------------------------------


@dataclass(frozen=True)
class BuiltStudy:
    """A validated config made concrete.

    Attributes:
        config: the :class:`StudyConfig`.
        filt: the ``BeliefFilter``.
        hypothesis_names / hypothesis_types: (H,) of the filter.
        truths: the true mechanisms (M,), ``Mechanism`` objects.
        truth_names: (M,) unique names.
        true_hypothesis: (M,) index of the hypothesis equal to each truth (the same
            type and θ for pairs; the same type for type-level filters), -1 if none.
        worlds: (M,) ``World`` objects (noise, bias), or ``PhysicsWorld`` objects for
            ``world.kind = "physics"``.
        world_noise: the world's ``Noise`` [m].
        filter_noise: the filter's ``Noise`` [m] (``None`` when learned).
    """

    config: StudyConfig
    filt: Any
    hypothesis_names: tuple[str, ...]
    hypothesis_types: tuple[str, ...]
    truths: tuple
    truth_names: tuple[str, ...]
    true_hypothesis: tuple[int, ...]
    worlds: tuple
    world_noise: Any
    filter_noise: Any


def _mechanism(spec: MechanismSpec, where: str):
    from mechppl.models.base import Mechanism
    from mechppl.models.registry import get_type

    kind = get_type(spec.type)
    try:
        if spec.explicit is not None:
            theta = kind.from_explicit(
                **{k: (tuple(v) if isinstance(v, list) else v) for k, v in spec.explicit.items()}
            )
        elif spec.theta is not None:
            theta = spec.theta
        else:
            theta = ()
        return Mechanism(kind, tuple(float(v) for v in theta), label=spec.name or "")
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {' '.join(str(err).split())}") from None


def _draws(draw: PriorDraw, where: str) -> list:
    import jax
    import numpy as np

    from mechppl.models.base import Mechanism
    from mechppl.models.registry import get_type

    out = []
    for ti, tname in enumerate(draw.types):
        kind = get_type(tname)
        prior = kind.default_prior()
        if prior is None or kind.n_params == 0:
            thetas = np.zeros((draw.count, 0))
        else:
            key = jax.random.fold_in(jax.random.PRNGKey(draw.seed), ti)
            thetas = np.asarray(prior.sample(key, (draw.count,)), dtype=float)
        for i, th in enumerate(thetas):
            try:
                out.append(Mechanism(kind, tuple(th), label=f"{tname}~{i}"))
            except ValueError as err:
                raise ConfigError(f"{where}: draw {i} of {tname}: {err}") from None
    return out


def _mechanisms(ms: MechanismSet, where: str) -> list:
    from mechppl.models.instances import INSTANCES

    out = [INSTANCES[n] for n in ms.instances]
    out += [_mechanism(s, f"{where}.mechanisms[{i}]") for i, s in enumerate(ms.mechanisms)]
    if ms.draw is not None:
        out += _draws(ms.draw, f"{where}.draw")
    if len(out) > MECHANISMS_MAX:
        raise ConfigError(f"{where}: at most {MECHANISMS_MAX} mechanisms; got {len(out)}")
    return out


def _unique(names) -> tuple[str, ...]:
    names = list(names)
    if len(set(names)) == len(names):
        return tuple(names)
    return tuple(f"{n}#{i}" if names.count(n) > 1 else n for i, n in enumerate(names))


def _filter_noise(spec, where: str = "filter"):
    """The filter's ``Noise`` of a filter table (``None`` for learned noise)."""
    return _resolved(spec).filter


def _resolved(spec):
    from mechppl.models.noise import resolve_noise

    return resolve_noise(spec.noise, sigma_obs=spec.sigma_obs, sigma_trans=spec.sigma_trans)


def _duplicate_pairs(pairs: list) -> None:
    """Refuse two hypotheses that are one mechanism (the same type and θ: it would get twice
    the prior) or share a name (the dataset's ``hypothesis`` coordinate names each once)."""
    for j, b in enumerate(pairs):
        for i in range(j):
            a = pairs[i]
            if _same(a, b):
                raise ConfigError(
                    f"hypotheses: {b.name!r} (hypothesis {j + 1}) is {a.name!r} (hypothesis "
                    f"{i + 1}) again, the same {a.kind.name} with the same parameters: a "
                    "duplicate would get twice the prior; give each hypothesis once"
                )
            if a.name == b.name:
                raise ConfigError(
                    f"hypotheses: two hypotheses are named {a.name!r} (hypotheses {i + 1} and "
                    f"{j + 1}); give hypotheses.mechanisms distinct names"
                )


def _check_types_for(kind: str, types: list) -> None:
    """Refuse a type the filter cannot run (the schema refuses a type given twice)."""
    from mechppl.models import type_names

    if kind == "quadrature":
        from mechppl.inference.quadrature import has_quadrature

        closed = [t for t in type_names() if has_quadrature(t)]
        bad = [t for t in types if not has_quadrature(t)]
        if bad:
            raise ConfigError(
                f"hypotheses.types: the quadrature filter integrates closed-form transitions "
                f"only ({', '.join(closed)}); {', '.join(map(repr, bad))} "
                f"{'is' if len(bad) == 1 else 'are'} not: use filter kind 'particle' (every "
                "type) or 'grid'"
            )


def _grid_axis_cells(kind, resolution: float, margin: float) -> float:
    """An estimate of one pair's cells before building them: each configuration axis
    spans at most the widened workspace, 2 (0.15 + margin) m of handle travel."""
    from mechppl.domain import WORKSPACE_HALF_WIDTH

    span = 2.0 * (WORKSPACE_HALF_WIDTH + margin)
    return float((span / resolution + 1.0) ** kind.n_config)


def grid_memory_bytes(group_shapes, runs: int, n_noise: int = 1) -> float:
    """Bytes of the grid prediction's float32 (G, n, n) transition per type group, for
    ``runs`` runs at once (a batch is vmapped) and ``n_noise`` σ_obs values (``learned``)."""
    return 4.0 * runs * n_noise * float(sum(g * float(n) ** 2 for g, n in group_shapes))


def _check_grid_memory(shapes, runs: int, n_noise: int, res: float, exact: bool) -> None:
    need = grid_memory_bytes(shapes, runs, n_noise)
    if need > GRID_MEMORY_BUDGET:
        cells = sum(g * n for g, n in shapes)
        raise ConfigError(
            f"filter.resolution: {res:g} m implies {'' if exact else 'about '}{need:.3g} bytes "
            f"of grid transition per batch ({cells:.3g} cells, {runs} runs at once); at most "
            f"{GRID_MEMORY_BUDGET / 2**30:g} GiB (mechppl.studies.config.GRID_MEMORY_BUDGET): "
            "use a coarser filter.resolution or a smaller run.batch_trials"
        )


def _grid_shapes(pairs: list, res: float, margin: float) -> list:
    """(G, n) per type group, estimated: n the largest pair's estimated cells."""
    groups: dict = {}
    for m in pairs:
        n = _grid_axis_cells(m.kind, res, margin)
        g, n0 = groups.get(m.kind.name, (0, 0.0))
        groups[m.kind.name] = (g + 1, max(n0, n))
    return list(groups.values())


def build_filter(cfg: StudyConfig, pairs: list, runs: int = 1):
    """The config's filter (``pairs``: the grid's hypotheses as ``Mechanism`` objects;
    ``runs``: how many runs a batch vmaps, for the grid's memory check): the keys checked
    here, the filter made by :func:`mechppl.inference.spec.build_filter`."""
    # lazy, as this module's other JAX imports: the CLI's help reads the bundled configs
    from mechppl.inference.spec import FilterSpec, noise_fields
    from mechppl.inference.spec import build_filter as build

    f, h = cfg.filter, cfg.hypotheses
    prior = None if h.prior is None else tuple(h.prior)
    if f.kind in TYPE_FILTERS:
        _check_types_for(f.kind, h.types)
    if f.kind == "grid":
        _duplicate_pairs(pairs)
        from mechppl.inference.grid import DEFAULT_MARGIN, DEFAULT_RESOLUTION

        if h.types:
            raise ConfigError(
                "hypotheses.types: the grid filter's hypotheses are model-parameter pairs; "
                "give hypotheses.instances, hypotheses.mechanisms or hypotheses.draw "
                "(types are for filter kind 'particle' or 'quadrature')"
            )
        if not pairs:
            raise ConfigError(
                "hypotheses: empty; give instances, mechanisms or draw for the grid filter"
            )
        if h.prior is not None and len(h.prior) != len(pairs):
            raise ConfigError(
                f"hypotheses.prior: needs one probability per hypothesis ({len(pairs)}); "
                f"got {len(h.prior)}"
            )
        res = DEFAULT_RESOLUTION if f.resolution is None else f.resolution
        margin = DEFAULT_MARGIN if f.margin is None else f.margin
        learned = f.noise == "learned"
        if learned and f.sigma_obs is not None:
            raise ConfigError(
                "filter.sigma_obs: noise 'learned' learns sigma_obs; do not also fix it"
            )
        noise = _resolved(f)
        n_noise = len(noise.learned_sigma_obs) if learned else 1
        # before building the cells (at 1e-6 m a free pair alone has 1e11 candidates) ...
        _check_grid_memory(_grid_shapes(pairs, res, margin), runs, n_noise, res, exact=False)
        kw = dict(prior=prior, resolution=res, margin=margin, transition=f.transition)
        filt = build(FilterSpec("grid", tuple(pairs), **noise_fields(noise), **kw))
        grid = filt.components[0] if learned else filt  # ... and the cells built, exactly
        shapes = [(g.configs.shape[0], g.configs.shape[1]) for g in grid.groups]
        _check_grid_memory(shapes, runs, n_noise, res, exact=True)
        return filt
    if pairs:
        raise ConfigError(
            f"hypotheses: the {f.kind} filter's hypotheses are types; give hypotheses.types "
            "(instances, mechanisms and draw are for filter kind 'grid')"
        )
    if not h.types:
        raise ConfigError(f"hypotheses.types: the {f.kind} filter needs at least one type")
    if h.prior is not None and len(h.prior) != len(h.types):
        raise ConfigError(
            f"hypotheses.prior: needs one probability per type ({len(h.types)}); got {len(h.prior)}"
        )
    if f.kind == "quadrature" and h.prior is not None:
        raise ConfigError("hypotheses.prior: the quadrature filter takes a uniform type prior")
    opts = {}
    if f.kind == "particle":
        opts = dict(
            n_particles=f.n_particles,
            resampling=f.resampling,
            ess_threshold=f.ess_threshold,
            proposal=f.proposal,
            rejuvenation=None if f.rejuvenation == "none" else f.rejuvenation,
        )
    elif f.kind == "quadrature":
        opts = dict(nodes=f.nodes)
    return build(FilterSpec(f.kind, tuple(h.types), noise=_filter_noise(f), prior=prior, **opts))


def _with_history(cfg: StudyConfig, filt):
    """The particle bank with ``filter.history`` where the config sets it."""
    h = getattr(cfg.filter, "history", None)
    return filt if h is None else dataclasses.replace(filt, history=h)


def _same(a, b) -> bool:
    import numpy as np

    return a.kind.name == b.kind.name and np.allclose(a.theta, b.theta, atol=1e-9, rtol=0)


def build_study(cfg: StudyConfig) -> BuiltStudy:
    """Make a validated config concrete; :class:`ConfigError` naming the key on failure."""
    from mechppl.models.noise import resolve_noise
    from mechppl.models.world import World

    pairs = _mechanisms(cfg.hypotheses, "hypotheses")
    truths = _mechanisms(cfg.truth, "truth")
    if not truths:
        raise ConfigError("truth: empty; give instances, mechanisms or draw")
    try:
        filt = _with_history(cfg, build_filter(cfg, pairs, runs=len(truths) * cfg.run.batch_trials))
    except ConfigError:
        raise
    except (TypeError, ValueError) as err:
        raise ConfigError(f"filter: {' '.join(str(err).split())}") from None
    w = cfg.world
    world_noise = resolve_noise(
        w.noise, world_sigma_obs=w.sigma_obs, world_sigma_trans=w.sigma_trans
    ).world
    try:
        if w.kind == "physics":
            from mechppl.physics import PhysicsWorld

            worlds = tuple(PhysicsWorld(m, noise=world_noise, physics=w.physics) for m in truths)
        else:
            worlds = tuple(World(m, noise=world_noise, bias=w.bias) for m in truths)
    except (TypeError, ValueError, KeyError) as err:
        raise ConfigError(f"world: {' '.join(str(err).split())}") from None
    names = tuple(filt.hypothesis_names)
    types = tuple(filt.hypothesis_types)
    if cfg.filter.kind == "grid":
        true_h = tuple(next((i for i, p in enumerate(pairs) if _same(m, p)), -1) for m in truths)
    else:
        true_h = tuple(types.index(m.kind.name) if m.kind.name in types else -1 for m in truths)
    return BuiltStudy(
        cfg,
        filt,
        names,
        types,
        tuple(truths),
        _unique(m.name for m in truths),
        true_h,
        worlds,
        world_noise,
        _filter_noise(cfg.filter),
    )


def validate(name_or_path) -> tuple[StudyConfig, str, BuiltStudy]:
    """Load, validate and build a config (the CLI's prepare phase)."""
    cfg, text = load_config(name_or_path)
    return cfg, text, build_study(cfg)
