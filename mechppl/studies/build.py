"""Building a validated study config: the mechanisms, the filter (through the filter
registry, :func:`mechppl.inference.spec.build_filter`), the worlds and the memory checks,
so every mistake is a :class:`~mechppl.studies.config.ConfigError` naming the key before
any work starts (:func:`build_study`; the schema is :mod:`mechppl.studies.config`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from mechppl.studies.config import (
    MECHANISMS_MAX,
    TYPE_FILTERS,
    ConfigError,
    MechanismSet,
    MechanismSpec,
    PriorDraw,
    StudyConfig,
    load_config,
)

#: The most memory a batch's grid transition may imply [bytes] (float32, (G, n, n) per type
#: group and run, every run of a batch at once); a config above it is refused before any work.
GRID_MEMORY_BUDGET = 4 * 2**30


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
        prior = draw.axis.prior_of(kind) if draw.axis is not None else None
        prior = kind.default_prior() if prior is None else prior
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
    if kind == "quadrature":
        from mechppl.inference.quadrature import has_quadrature, quadrature_types

        closed = quadrature_types()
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
    if h.axis is not None and f.kind != "particle":
        raise ConfigError("hypotheses.axis: a prior on S² is for filter kind 'particle'")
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
        n_noise = len(noise.learned_sigma_obs) * len(noise.learned_sigma_trans) if learned else 1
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
        if f.orientation_sigma_deg is not None:
            from mechppl.models.pose import Pose

            sigma_obs = _filter_noise(f).sigma_obs
            opts["observation"] = Pose(sigma_obs, sigma_deg=f.orientation_sigma_deg)
        if h.axis is not None:
            from mechppl.models.registry import get_type
            from mechppl.models.spatial_latch import direction_params

            kinds = [get_type(t) for t in h.types]
            if all(direction_params(k) is None for k in kinds):
                raise ConfigError(
                    "hypotheses.axis: none of the types has a direction on S² (3-D types: "
                    "revolute-3d, prismatic-3d, latch-1-3d, latch-2-3d)"
                )
            opts["theta_priors"] = tuple(h.axis.prior_of(k) for k in kinds)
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
    _check_orientation(cfg)
    obs = None
    if w.orientation_sigma_deg is not None:
        from mechppl.models.pose import Pose

        obs = Pose(world_noise.sigma_obs, sigma_deg=w.orientation_sigma_deg)
    try:
        if w.kind == "physics":
            from mechppl.physics import PhysicsWorld

            worlds = tuple(
                PhysicsWorld(m, noise=world_noise, physics=w.physics, observation=obs)
                for m in truths
            )
        else:
            worlds = tuple(
                World(m, noise=world_noise, bias=w.bias, observation=obs) for m in truths
            )
    except (TypeError, ValueError, KeyError) as err:
        raise ConfigError(f"world: {' '.join(str(err).split())}") from None
    _check_dimensions(cfg, filt, worlds)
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


def _check_orientation(cfg: StudyConfig) -> None:
    """Refuse a world that reports the grasp's orientation to a filter that does not
    observe it, or the reverse, naming both keys."""
    w = cfg.world.orientation_sigma_deg
    f = getattr(cfg.filter, "orientation_sigma_deg", None)
    if (w is None) != (f is None):
        raise ConfigError(
            "world.orientation_sigma_deg and filter.orientation_sigma_deg: set both (the "
            "world reports the grasp's orientation, the particle filter observes it) or "
            f"neither; got world {w!r}, filter {f!r}"
        )


def _check_dimensions(cfg: StudyConfig, filt, worlds) -> None:
    """Refuse true mechanisms or an action set of another dimension than the filter's
    (2-D or 3-D targets and observations), naming the keys, before anything is traced."""
    from mechppl.simulation.loop import check_dimensions

    try:
        check_dimensions(filt, worlds)
    except ValueError as err:
        raise ConfigError(f"truth and hypotheses: {' '.join(str(err).split())}") from None
    try:
        check_dimensions(filt, (), cfg.actions.set)
    except ValueError as err:
        raise ConfigError(f"actions.set: {' '.join(str(err).split())}") from None


def validate(name_or_path) -> tuple[StudyConfig, str, BuiltStudy]:
    """Load, validate and build a config (the CLI's prepare phase)."""
    cfg, text = load_config(name_or_path)
    return cfg, text, build_study(cfg)
