"""One description of a filter and a registry of the filters that build from it.

A :class:`FilterSpec` is a frozen description — the filter's ``kind`` (a registered name:
``"particle"``, ``"grid"``, ``"quadrature"`` or one added with :func:`register_filter`),
its hypotheses, its noise and the options of its kind — and :func:`build_filter` is the
one way a command, a study or the online identifier makes a filter from it::

    bank = build_filter(FilterSpec("particle", ("free", "revolute"), n_particles=2000))
    grid = build_filter(FilterSpec("grid", TABLE_3_3, noise=Noise(0.01, 0.10)))
    learned = build_filter(FilterSpec("grid", TABLE_3_3, learned=LearnedNoise()))

A field left ``None`` is the filter's own default. :func:`spec_of` is the inverse:
``build_filter(spec_of(f)) == f`` for every filter the registered builders make (the
filters are frozen, hashable descriptions, compared by content).

A new filter is one module and one line::

    register_filter("toy", ToyFilter.from_spec, fields=("hypotheses", "noise"),
                    describe=ToyFilter.spec, cls=ToyFilter)
"""

from __future__ import annotations

import dataclasses
import difflib
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from mechppl.inference.base import BeliefFilter
from mechppl.inference.grid import GridFilter
from mechppl.inference.noise_marginal import NoiseMarginal, learned_noise
from mechppl.inference.quadrature import QuadratureFilter
from mechppl.inference.smc import ParticleBank
from mechppl.models.noise import DEFAULT_SIGMA_OBS, Noise
from mechppl.models.observation import Gaussian
from mechppl.models.registry import get_type


class LearnedNoise(NamedTuple):
    """Noise learned from the data: the exact marginal over a grid of σ_obs (and σ_trans)
    values of one filter per level (:func:`~mechppl.inference.noise_marginal.learned_noise`).

    Attributes:
        sigma_obs: the σ_obs levels [m]; sigma_trans: one σ_trans [m] or several (the grid
            is their product); log_weights: the levels' log prior weights (``None``:
            uniform).
    """

    sigma_obs: tuple = DEFAULT_SIGMA_OBS
    sigma_trans: float | tuple = 0.01
    log_weights: tuple | None = None


@dataclass(frozen=True)
class FilterSpec:
    """What a filter is, as data (``None``: the filter's own default).

    Attributes:
        kind: a registered filter name (:func:`filter_names`).
        hypotheses: type names or ``MechanismType`` objects (particle, quadrature) or
            ``Mechanism`` model-parameter pairs (grid).
        noise: the filter's ``Noise(sigma_trans, sigma_obs)`` [m]; ``None`` with ``learned``.
        prior: prior probabilities over the hypotheses (H,).
        observation: the observation model (``Gaussian``/``Disc``; for the particle bank
            also a ``Pose`` with ``sigma_deg``: the orientation observed); controller; dtype.
        n_particles, resampling, ess_threshold, proposal, rejuvenation, mh_moves,
            jitter_shrink, history, reliable_ess, reliable_min_ess, n_predictive,
            theta_priors: the particle bank's options (:class:`~mechppl.inference.ParticleBank`;
            ``theta_priors`` its per-type ``priors``).
        resolution, margin, transition: the grid filter's [m].
        nodes, grids: the quadrature filter's configuration nodes and θ grids (one per
            hypothesis).
        learned: :class:`LearnedNoise` to marginalise the filter over noise levels.
    """

    kind: str = "particle"
    hypotheses: tuple | None = None
    noise: Noise | None = None
    prior: tuple | None = None
    observation: Any = None
    controller: Any = None
    dtype: str | None = None
    n_particles: int | None = None
    resampling: str | None = None
    ess_threshold: float | None = None
    proposal: str | None = None
    rejuvenation: str | None = None
    mh_moves: int | None = None
    jitter_shrink: float | None = None
    history: int | None = None
    reliable_ess: float | None = None
    reliable_min_ess: float | None = None
    n_predictive: int | None = None
    theta_priors: tuple | None = None
    resolution: float | None = None
    margin: float | None = None
    transition: str | None = None
    nodes: int | None = None
    grids: tuple | None = None
    learned: LearnedNoise | None = None

    def __post_init__(self):
        for name in ("hypotheses", "prior", "theta_priors", "grids"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, tuple):
                object.__setattr__(self, name, tuple(v))
        if self.noise is not None:
            object.__setattr__(self, "noise", Noise(*self.noise))


def noise_fields(noise) -> dict:
    """The ``noise`` or ``learned`` field of a :class:`FilterSpec` for a resolved noise
    (:func:`mechppl.models.noise.resolve_noise`): ``FilterSpec(..., **noise_fields(r))``."""
    if noise.filter is not None:
        return {"noise": noise.filter}
    st = tuple(noise.learned_sigma_trans)
    return {"learned": LearnedNoise(noise.learned_sigma_obs, st[0] if len(st) == 1 else st)}


#: the option fields (each kind reads some; ``learned`` is build_filter's own)
_OPTIONS = tuple(
    f.name for f in dataclasses.fields(FilterSpec) if f.name not in ("kind", "learned")
)


class FilterEntry(NamedTuple):
    """A registered filter: its builder (``FilterSpec -> filter``), the spec fields it reads,
    and, for :func:`spec_of`, its class and describer (``filter -> FilterSpec``)."""

    name: str
    build: Callable
    fields: tuple
    describe: Callable | None
    cls: type | None


_FILTERS: dict[str, FilterEntry] = {}


def register_filter(
    name: str,
    builder: Callable,
    *,
    fields=_OPTIONS,
    describe: Callable | None = None,
    cls: type | None = None,
    overwrite: bool = False,
) -> FilterEntry:
    """Add a filter kind: ``builder(spec)`` makes the filter from a :class:`FilterSpec`.

    Args:
        name: the kind (``FilterSpec.kind``, ``filter.kind`` of a TOML study).
        builder: ``FilterSpec -> BeliefFilter``.
        fields: the spec fields the builder reads; a spec setting another is refused.
        describe: ``filter -> FilterSpec`` for :func:`spec_of` (with ``cls``, the class
            whose instances it describes).
        overwrite: replace a kind already registered.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a filter kind needs a non-empty name; got {name!r}")
    if name in _FILTERS and not overwrite:
        raise ValueError(f"a filter named {name!r} is already registered")
    unknown = set(fields) - set(_OPTIONS)
    if unknown:
        raise ValueError(f"unknown FilterSpec fields {sorted(unknown)}; known: {_OPTIONS}")
    if (describe is None) != (cls is None):
        raise ValueError("give describe and cls together (spec_of needs both)")
    _FILTERS[name] = FilterEntry(name, builder, tuple(fields), describe, cls)
    return _FILTERS[name]


def filter_names() -> tuple[str, ...]:
    """The registered filter kinds, in registration order."""
    return tuple(_FILTERS)


def get_filter(name: str) -> FilterEntry:
    """The registered filter ``name`` (ValueError with the nearest names on a typo)."""
    if name in _FILTERS:
        return _FILTERS[name]
    close = difflib.get_close_matches(str(name), list(_FILTERS), n=3)
    hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
    raise ValueError(f"unknown filter {name!r}{hint}; choose one of {', '.join(_FILTERS)}")


def build_filter(spec: FilterSpec):
    """The filter ``spec`` describes (a hashable ``BeliefFilter``).

    Raises:
        ValueError: an unknown kind, a field the kind does not take, ``noise`` given with
            ``learned``, or the filter's own refusal of a value.
        TypeError: a builder that returned no ``BeliefFilter``.
    """
    entry = get_filter(spec.kind)
    extra = [f for f in _OPTIONS if getattr(spec, f) is not None and f not in entry.fields]
    if extra:
        raise ValueError(f"the {spec.kind} filter takes no {', '.join(extra)}")
    if spec.learned is not None:
        if spec.noise is not None:
            raise ValueError("learned noise sets the components' noise; give noise=None")
        ln = LearnedNoise(*spec.learned)
        one = dataclasses.replace(spec, learned=None)
        return learned_noise(
            lambda n: build_filter(dataclasses.replace(one, noise=n)),
            sigma_obs=ln.sigma_obs,
            sigma_trans=ln.sigma_trans,
            log_weights=ln.log_weights,
        )
    filt = entry.build(spec)
    if not isinstance(filt, BeliefFilter):
        raise TypeError(f"the {spec.kind} builder returned {type(filt).__name__}, no BeliefFilter")
    return filt


def kind_of(filt) -> str:
    """The registered kind whose class ``filt`` is an instance of (ValueError if none)."""
    for e in _FILTERS.values():
        if e.cls is not None and isinstance(filt, e.cls):
            return e.name
    raise ValueError(f"{type(filt).__name__} is not a registered filter ({', '.join(_FILTERS)})")


def spec_of(filt, *, verify: bool = True) -> FilterSpec:
    """The :class:`FilterSpec` that :func:`build_filter` rebuilds ``filt`` from
    (``verify=False``: without building it again to check — for a caller that checks).

    Raises:
        ValueError: ``filt`` is no registered filter, or has options a spec does not hold
            (a grid filter's own cells; a type prior or noise-level weights that do not
            normalise to themselves in floating point): its rebuild would be another
            filter.
    """
    spec = _describe(filt)
    if not verify:
        return spec
    with warnings.catch_warnings():  # the build's warnings were given when filt was made
        warnings.simplefilter("ignore")
        same = build_filter(spec) == filt
    if not same:
        raise ValueError(f"this {type(filt).__name__} has options a FilterSpec cannot hold")
    return spec


def _describe(filt) -> FilterSpec:
    if isinstance(filt, NoiseMarginal):
        specs = [_describe(c) for c in filt.components]
        st = tuple(dict.fromkeys(s.noise.sigma_trans for s in specs))
        so = tuple(dict.fromkeys(s.noise.sigma_obs for s in specs))
        lw = None if len(set(filt.log_weights)) == 1 else filt.log_weights
        learned = LearnedNoise(so, st[0] if len(st) == 1 else st, lw)
        return dataclasses.replace(specs[0], noise=None, learned=learned)
    return get_filter(kind_of(filt)).describe(filt)


# ---------------------------------------------------------------- the built-in filters
def _observation(filt):
    """The filter's observation model, or ``None`` when it is the default one its noise
    implies (``Gaussian(noise.sigma_obs)``), so a spec can vary the noise alone."""
    return None if filt.observation == Gaussian(filt.noise.sigma_obs) else filt.observation


def _given(spec: FilterSpec, names: dict) -> dict:
    """``{filter argument: spec value}`` of the fields set (``names``: field -> argument)."""
    return {arg: getattr(spec, f) for f, arg in names.items() if getattr(spec, f) is not None}


#: spec field -> ParticleBank field
_BANK = {
    "hypotheses": "types",
    "prior": "type_prior",
    "theta_priors": "priors",
    **{
        f: f
        for f in (
            "noise observation controller dtype n_particles resampling ess_threshold proposal "
            "rejuvenation mh_moves jitter_shrink history reliable_ess reliable_min_ess "
            "n_predictive"
        ).split()
    },
}
_GRID = {f: f for f in "noise prior observation controller resolution margin transition".split()}
_QUADRATURE = {f: f for f in "noise observation controller nodes".split()}


def _bank(spec: FilterSpec) -> ParticleBank:
    return ParticleBank(**_given(spec, _BANK))


def _bank_spec(bank: ParticleBank) -> FilterSpec:
    kw = {f: getattr(bank, a) for f, a in _BANK.items()}
    obs = _observation(bank)
    if bank.orientation_sigma_deg is not None or bank.force is not None:  # in the Pose
        obs = bank.pose
    return FilterSpec("particle", **{**kw, "observation": obs})


def _grid(spec: FilterSpec) -> GridFilter:
    if not spec.hypotheses:
        raise ValueError("the grid filter needs hypotheses: model-parameter pairs (Mechanism)")
    return GridFilter(spec.hypotheses, **_given(spec, _GRID))


def _grid_spec(grid: GridFilter) -> FilterSpec:
    prior = tuple(float(v) for v in np.exp(np.asarray(grid.log_prior, dtype=float)))
    kw = {f: getattr(grid, f) for f in _GRID if f not in ("prior", "observation")}
    obs = _observation(grid)
    if grid.force is not None:  # the gripper's force travels in the Pose
        from mechppl.models.pose import Pose

        obs = Pose(grid.observation, force=grid.force)
    return FilterSpec("grid", grid.hypotheses, prior=prior, observation=obs, **kw)


def _quadrature(spec: FilterSpec) -> QuadratureFilter:
    kw = _given(spec, _QUADRATURE)
    if spec.hypotheses is not None:
        kw["types"] = spec.hypotheses
    if spec.grids is not None:
        names = [get_type(t).name for t in kw.get("types", ())]
        if len(spec.grids) != len(names):
            raise ValueError(f"grids: one θ grid per hypothesis ({len(names)})")
        kw["grids"] = dict(zip(names, spec.grids, strict=True))
    return QuadratureFilter(**kw)


def _quadrature_spec(q: QuadratureFilter) -> FilterSpec:
    kw = {f: getattr(q, f) for f in _QUADRATURE if f != "observation"}
    kw["observation"] = _observation(q)
    own = QuadratureFilter(q.kinds, **kw) == q  # the default θ grids: the spec leaves them out
    return FilterSpec("quadrature", q.kinds, grids=None if own else q.grids, **kw)


register_filter("particle", _bank, fields=tuple(_BANK), describe=_bank_spec, cls=ParticleBank)
register_filter("grid", _grid, fields=("hypotheses", *_GRID), describe=_grid_spec, cls=GridFilter)
register_filter(
    "quadrature",
    _quadrature,
    fields=("hypotheses", "grids", *_QUADRATURE),
    describe=_quadrature_spec,
    cls=QuadratureFilter,
)

__all__ = [
    "FilterEntry",
    "FilterSpec",
    "LearnedNoise",
    "build_filter",
    "filter_names",
    "get_filter",
    "kind_of",
    "noise_fields",
    "register_filter",
    "spec_of",
]
