"""The noise settings: presets, overrides and their resolution (SPEC §4; thesis §3.2.4–3.2.5,
§5.3.1, §5.4.2).

Plain Python, no JAX: the command line lists the presets in ``--help`` without importing
JAX. The transition model that uses these numbers is :mod:`mechppl.models.noise`.

Transition noise is Gaussian on the configuration variables only, with angles scaled so
their noise is in metres of handle travel (σ_α = σ_trans / radius) and wrapped.
Observation noise is isotropic Gaussian on the handle position.

:func:`resolve_noise` turns a preset name and overrides into the filter's and the world's
:class:`Noise` — the one resolution every command and study uses.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import NamedTuple


class Noise(NamedTuple):
    """Standard deviations [m]: ``sigma_trans`` of handle travel, ``sigma_obs`` per axis."""

    sigma_trans: float
    sigma_obs: float


class NoiseSetting(NamedTuple):
    """A named pairing of the filter's noise model and the simulated world's noise."""

    name: str
    filter: Noise
    world: Noise


#: The thesis's two settings (SPEC §4 table), a noiseless world, and
#: ``thesis-ch3-effective``: the ch. 3 world with a filter σ_obs of 0.055 m, which
#: reproduces Table 3.4 within 0.04 (docs/grid.md, "the observation-noise finding") — a
#: measured effective value, *not* the thesis's stated σ_obs (0.10 m, §3.2.5).
NOISE_PRESETS: dict[str, NoiseSetting] = {
    "thesis-ch3": NoiseSetting("thesis-ch3", filter=Noise(0.01, 0.10), world=Noise(0.0, 0.01)),
    "thesis-ch3-effective": NoiseSetting(
        "thesis-ch3-effective", filter=Noise(0.01, 0.055), world=Noise(0.0, 0.01)
    ),
    "thesis-ch5": NoiseSetting("thesis-ch5", filter=Noise(0.10, 0.01), world=Noise(0.025, 0.01)),
    "none": NoiseSetting("none", filter=Noise(0.01, 0.10), world=Noise(0.0, 0.0)),
}


def get_noise(name: str) -> NoiseSetting:
    """A noise preset by name (``thesis-ch3``, ``thesis-ch5``, ``none``)."""
    if name in NOISE_PRESETS:
        return NOISE_PRESETS[name]
    close = difflib.get_close_matches(name, list(NOISE_PRESETS), n=2)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"unknown noise setting {name!r}{hint} (known: {', '.join(NOISE_PRESETS)})")


#: the noise option that makes the filter's σ_trans and σ_obs unknowns
#: (inference.noise_marginal): their product grid, marginalised exactly
LEARNED = "learned"
#: the σ_obs grid of learned noise [m]: log-spaced from 5 mm to 20 cm (9 values), covering
#: the thesis world's 0.01 m and its filter's 0.10 m with room on both sides
DEFAULT_SIGMA_OBS = (0.005, 0.0079, 0.0126, 0.02, 0.0317, 0.0502, 0.0796, 0.126, 0.2)
#: the σ_trans grid of learned noise [m]: 3 log-spaced values (half a decade apart) over
#: the 0.01–0.10 m the kinematic worlds and the thesis's two filters use (ch. 3 filter
#: 0.01, ch. 5 world 0.025, ch. 5 filter 0.10); times :data:`DEFAULT_SIGMA_OBS`, 27 levels
#: (docs/decisions.md, "σ_trans learned too")
LEARNED_SIGMA_TRANS = (0.01, 0.0316, 0.1)


@dataclass(frozen=True)
class ResolvedNoise:
    """A run's noise: the filter's (``None`` when learned) and the simulated world's.

    Attributes:
        name: the preset or ``"learned"``, with ``+overrides`` when options changed it.
        filter: the filter's ``Noise`` [m], or ``None`` for learned noise.
        world: the simulated world's ``Noise`` [m].
        learned_sigma_obs: the σ_obs grid [m] of learned noise (empty otherwise).
        learned_sigma_trans: the σ_trans grid [m] of learned noise (one value when fixed
            by an override; empty otherwise); the components are the product grid.
    """

    name: str
    filter: Noise | None
    world: Noise
    learned_sigma_obs: tuple = ()
    learned_sigma_trans: tuple = ()

    def describe(self) -> dict:
        """JSON-ready description."""
        if self.filter is None:
            st = list(self.learned_sigma_trans)
            f = {"learned_sigma_obs_m": list(self.learned_sigma_obs)}
            f |= {"sigma_trans_m": st[0]} if len(st) == 1 else {"learned_sigma_trans_m": st}
        else:
            f = {"sigma_trans_m": self.filter.sigma_trans, "sigma_obs_m": self.filter.sigma_obs}
        w = {"sigma_trans_m": self.world.sigma_trans, "sigma_obs_m": self.world.sigma_obs}
        return {"name": self.name, "filter": f, "world": w}


def resolve_noise(
    preset: str = "thesis-ch3",
    *,
    sigma_obs: float | None = None,
    sigma_trans: float | None = None,
    world_sigma_obs: float | None = None,
    world_sigma_trans: float | None = None,
    learned_sigma_obs=None,
    learned_sigma_trans=None,
) -> ResolvedNoise:
    """The filter's and the world's noise from a preset (:data:`NOISE_PRESETS`, or
    :data:`LEARNED`) and overrides [m] (``None`` keeps the preset's value).

    ``"learned"`` takes the ``thesis-ch3`` preset's world and leaves the filter's σ_trans
    and σ_obs unknown, over the product of the grids ``learned_sigma_trans`` and
    ``learned_sigma_obs`` (:func:`mechppl.inference.noise_marginal.learned_noise`);
    ``sigma_trans`` fixes σ_trans to that one value (σ_obs learned alone). The grids
    default to :data:`LEARNED_SIGMA_TRANS` and :data:`DEFAULT_SIGMA_OBS` (read when
    called).

    Raises:
        ValueError: an unknown preset (with the nearest name), an override that is not a
        finite non-negative number (the filter's must be positive), or ``sigma_obs`` with
        learned noise.
    """
    overrides = {
        "sigma_obs": sigma_obs,
        "sigma_trans": sigma_trans,
        "world_sigma_obs": world_sigma_obs,
        "world_sigma_trans": world_sigma_trans,
    }
    for k, v in overrides.items():
        if v is not None and not (math.isfinite(float(v)) and float(v) >= 0):
            raise ValueError(f"{k} must be a finite non-negative noise [m]; got {v!r}")
    for k in ("sigma_obs", "sigma_trans"):
        if overrides[k] is not None and float(overrides[k]) <= 0:
            raise ValueError(f"the filter's {k} must be positive; got {overrides[k]!r}")
    learned = preset == LEARNED
    if learned and sigma_obs is not None:
        raise ValueError("noise 'learned' learns sigma_obs: do not also fix it with sigma_obs")
    base = get_noise("thesis-ch3" if learned else str(preset))
    world = Noise(
        base.world.sigma_trans if world_sigma_trans is None else float(world_sigma_trans),
        base.world.sigma_obs if world_sigma_obs is None else float(world_sigma_obs),
    )
    st = base.filter.sigma_trans if sigma_trans is None else float(sigma_trans)
    name = (LEARNED if learned else base.name) + "".join(
        f"+{k}" for k, v in overrides.items() if v is not None
    )
    if learned:
        if learned_sigma_obs is None:
            learned_sigma_obs = DEFAULT_SIGMA_OBS
        if learned_sigma_trans is None:
            learned_sigma_trans = LEARNED_SIGMA_TRANS
        sts = tuple(learned_sigma_trans) if sigma_trans is None else (st,)
        return ResolvedNoise(
            name, None, world, tuple(float(v) for v in learned_sigma_obs), tuple(map(float, sts))
        )
    so = base.filter.sigma_obs if sigma_obs is None else float(sigma_obs)
    return ResolvedNoise(name, Noise(st, so), world)


def check_noise(noise: Noise, *, positive: bool = False) -> Noise:
    """Validate a :class:`Noise` (finite, non-negative; strictly positive if asked)."""
    for field, v in zip(noise._fields, noise, strict=True):
        v = float(v)
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            need = "positive" if positive else "non-negative"
            raise ValueError(f"{field} must be finite and {need}; got {v!r}")
    return Noise(float(noise[0]), float(noise[1]))
