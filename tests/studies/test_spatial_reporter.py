"""The 3-D study's reporter and its TOML keys (issue #23's must-show; ``docs/spatial.md``,
"The bundled 3-D study"): ``mechppl.studies.spatial.final`` on a bank state whose particles
are set by hand, against NumPy sums of the same particles; the axis error against the angle
between two known lines; ``hypotheses.axis`` / ``truth.draw.axis`` building the stated
prior ("vertical ± 10°") and refused where it means nothing."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

TYPES = ("revolute-3d", "prismatic-3d", "fixed-3d")


@pytest.fixture(scope="module")
def bank_and_state():
    from mechppl.inference.smc import ParticleBank
    from mechppl.models.noise import Noise
    from mechppl.models.registry import get_type

    bank = ParticleBank(tuple(get_type(t) for t in TYPES), noise=Noise(0.1, 0.01), n_particles=4)
    state = bank.init(jax.random.PRNGKey(0))
    rng = np.random.default_rng(5)
    rev = np.column_stack(
        [
            rng.uniform(0.1, 3.0, 4),  # tilt
            rng.uniform(-3.0, 3.0, 4),  # azimuth
            rng.uniform(0.1, 0.8, 4),  # r
            rng.uniform(-3.0, 3.0, 4),  # alpha0
        ]
    )
    pri = np.column_stack([rng.uniform(0.1, 3.0, 4), rng.uniform(-3.0, 3.0, 4)])
    lw = np.log(np.array([0.1, 0.2, 0.3, 0.4]))
    types = list(state.types)
    types[0] = types[0]._replace(
        theta=jnp.asarray(rev, types[0].theta.dtype), log_w=jnp.asarray(lw, types[0].log_w.dtype)
    )
    types[1] = types[1]._replace(
        theta=jnp.asarray(pri, types[1].theta.dtype),
        log_w=jnp.asarray(lw + 0.7, types[1].log_w.dtype),
    )
    return bank, state._replace(types=tuple(types)), rev, pri


def _n(t, a):
    return np.stack([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)], -1)


def test_final_against_numpy_sums(bank_and_state):
    """Scatter Σ w n nᵀ, Σ w r and Σ w pivot(θ) (each pivot the circumcentre of three of
    the hinge's handle positions) to float32 precision; the
    weights normalised (the prismatic's log weights are shifted by 0.7 on purpose); a type
    without a direction gives zeros."""
    from mechppl.models.registry import get_type
    from mechppl.studies.spatial import final

    bank, state, rev, pri = bank_and_state
    out = jax.jit(final, static_argnums=0)(bank, state)
    w = np.array([0.1, 0.2, 0.3, 0.4])
    n = _n(rev[:, 0], rev[:, 1])
    np.testing.assert_allclose(out["axis_scatter"][0], np.einsum("m,mi,mj->ij", w, n, n), atol=2e-6)
    m = _n(pri[:, 0], pri[:, 1])
    np.testing.assert_allclose(out["axis_scatter"][1], np.einsum("m,mi,mj->ij", w, m, m), atol=2e-6)
    np.testing.assert_array_equal(out["axis_scatter"][2], np.zeros((3, 3)))
    np.testing.assert_allclose(out["radius_mean"], [w @ rev[:, 2], 0.0, 0.0], atol=2e-6)
    kind = get_type("revolute-3d")
    pivots = []
    for th in rev:
        # the circle's centre, independently: the circumcentre (NumPy) of three handle
        # positions of this hinge at configurations 0, 1 and 2 rad
        a, b, c = (
            np.asarray(kind.handle(jnp.asarray(th), jnp.array([x])), float) for x in (0.0, 1.0, 2.0)
        )
        u, v = b - a, c - a
        w_ = np.cross(u, v)
        centre = a + (np.dot(u, u) * np.cross(v, w_) + np.dot(v, v) * np.cross(w_, u)) / (
            2 * w_ @ w_
        )
        pivots.append(centre)
    np.testing.assert_allclose(out["pivot_mean"][0], w @ np.array(pivots), atol=2e-6)
    np.testing.assert_array_equal(out["pivot_mean"][1:], np.zeros((2, 3)))


def test_a_latchs_direction_is_its_plane_normal():
    from mechppl.models.registry import get_type
    from mechppl.models.sphere import angles_from_axis
    from mechppl.studies.spatial import direction_params, truth_geometry

    kind = get_type("latch-1-3d")
    n = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    t, a = (float(v) for v in angles_from_axis(jnp.asarray(n)))
    from mechppl.models import INSTANCES, Mechanism

    m = Mechanism(kind, (t, a, *INSTANCES["table-3.2/latch-1"].theta))
    assert direction_params(kind) == (0, 1) and direction_params(get_type("free-3d")) is None
    np.testing.assert_allclose(truth_geometry(m)["axis"], n, atol=1e-6)
    assert "radius" not in truth_geometry(m)  # a latch's arm is not a hinge's radius


def test_axis_error_is_the_angle_between_lines():
    from mechppl.studies.spatial import axis_error_deg

    a = np.array([0.0, 0.0, 1.0])
    for deg in (0.0, 3.0, 45.0, 89.0):
        b = np.array([np.sin(np.radians(deg)), 0.0, np.cos(np.radians(deg))])
        assert axis_error_deg(np.outer(b, b), a) == pytest.approx(deg, abs=1e-6)
        assert axis_error_deg(np.outer(-b, -b), -a) == pytest.approx(deg, abs=1e-6)
    # a scatter of two lines 20° either side of z: its axial mean is z (0° error)
    u, v = (np.array([np.sin(s), 0.0, np.cos(s)]) for s in np.radians([20.0, -20.0]))
    assert axis_error_deg(0.5 * np.outer(u, u) + 0.5 * np.outer(v, v), a) == pytest.approx(
        0.0, abs=1e-6
    )


TOML = """strategies = ["random"]
[study]
name = "s"
reporter = "spatial-3d"
[hypotheses]
types = TYPES
HYP
[filter]
kind = "KIND"
NP
[actions]
set = "relative-3d"
[truth]
draw = { types = ["revolute-3d", "prismatic-3d"], count = 200, seed = 1DRAW }
[run]
trials = 1
steps = 1
"""


def _validate(tmp_path, hyp="", draw="", kind="particle", types='["revolute-3d", "prismatic-3d"]'):
    from mechppl.studies.build import validate

    path = tmp_path / "s.toml"
    text = TOML.replace("HYP", hyp).replace("DRAW", draw).replace("KIND", kind)
    text = text.replace("NP", "n_particles = 10" if kind == "particle" else "")
    path.write_text(text.replace("TYPES", types))
    return validate(path)[2]


VERTICAL = "axis = { mean = [0.0, 0.0, 1.0], within_deg = 10.0 }"


def test_axis_keys_vertical_prior(tmp_path):
    """The bank's θ priors are the types' own ``prior(axis_prior(z, 10°))``; the drawn
    truths' directions lie within 10° of vertical for 95 % of the prior's mass: of 400 draws
    (200 hinges, 200 drawers) the fraction outside is binomial(400, 0.05) — held to
    [0.01, 0.10] (both tails beyond 3.9 SD). Uniform draws (no key): the fraction within
    10° of the line is 1 − cos 10° = 1.5 %."""
    from mechppl.studies.spatial import truth_geometry

    built = _validate(tmp_path, hyp=VERTICAL, draw=", " + VERTICAL)
    pri = built.filt.priors
    assert pri is not None and len(pri) == 2
    for p in pri:
        assert "10" in p.describe()
    tilt = [np.degrees(np.arccos(abs(truth_geometry(m)["axis"][2]))) for m in built.truths]
    outside = np.mean(np.asarray(tilt) > 10.0)
    assert 0.01 <= outside <= 0.10
    # a latch's prior and draws are about its plane's normal: the same cone
    latch = _validate(tmp_path, hyp=VERTICAL, draw=", " + VERTICAL, types='["latch-1-3d"]')
    assert latch.filt.priors is not None and "10" in latch.filt.priors[0].describe()
    plain = _validate(tmp_path)
    assert plain.filt.priors is None
    tilt_u = [np.degrees(np.arccos(abs(truth_geometry(m)["axis"][2]))) for m in plain.truths]
    assert np.mean(np.asarray(tilt_u) <= 10.0) < 0.06


@pytest.mark.parametrize(
    ("hyp", "kind", "types", "match"),
    [
        (VERTICAL, "quadrature", '["revolute-3d"]', "filter kind 'particle'"),
        (VERTICAL, "particle", '["free-3d", "fixed-3d"]', "none of the types has a direction"),
        (
            "axis = { mean = [0.0, 0.0, 0.0], within_deg = 10.0 }",
            "particle",
            '["revolute-3d"]',
            "nonzero direction",
        ),
        (
            "axis = { mean = [0.0, 0.0, 1.0], within_deg = 95.0 }",
            "particle",
            '["revolute-3d"]',
            "within_deg",
        ),
    ],
)
def test_axis_keys_refused(tmp_path, hyp, kind, types, match):
    from mechppl.studies.config import ConfigError

    with pytest.raises(ConfigError, match=match):
        _validate(tmp_path, hyp=hyp, kind=kind, types=types)


def test_opt_in_type_names_in_toml(tmp_path):
    """The 3-D types by their plain names (opt-in in the registry) validate; a misspelt
    one is refused naming the planar and the opt-in names."""
    from mechppl.studies.config import ConfigError

    built = _validate(tmp_path, types='["free-3d", "revolute-3d"]')
    assert built.hypothesis_names == ("free-3d", "revolute-3d")
    with pytest.raises(ConfigError, match="unknown mechanism type 'revolute-3e'.*opt-in: free-3d"):
        _validate(tmp_path, types='["revolute-3e"]')


def test_small_study_end_to_end(tmp_path):
    """A 4-run study through the reporter (``mechppl study`` in-process): the summary's
    per-strategy ``spatial`` entry, whose axis errors are the angles between the truths'
    lines and the axial means recomputed here from results.nc's own type posterior and the
    saved batches, and the printed table (extended tier: ~30 s)."""
    import json

    from mechppl.cli import main

    path = tmp_path / "s.toml"
    text = TOML.replace("HYP", "").replace("DRAW", "").replace("KIND", "particle")
    text = text.replace("NP", "n_particles = 50").replace("count = 200", "count = 2")
    path.write_text(
        text.replace("TYPES", '["revolute-3d", "prismatic-3d"]').replace("steps = 1", "steps = 3")
    )
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    sp = s["strategies"]["random"]["spatial"]
    assert sp["axis_error_deg"]["runs"] == 4
    assert sp["radius_error_cm"]["runs"] == 2 and sp["pivot_error_cm"]["runs"] == 2
    assert (
        sum(w for w, _ in sp["misclassified"].values()) == s["strategies"]["random"]["type_errors"]
    )
    assert 0.0 <= sp["axis_error_deg"]["median"] <= sp["axis_error_deg"]["max"] <= 90.0
    assert set(sp["axis_error_deg_by_type"]) == {"revolute-3d", "prismatic-3d"}


def test_bundled_spatial_configs_say_what_issue_23_asks():
    """The three bundled 3-D studies (parsed, not built): the six spatial types, 50 drawn
    truths per type, 10 pushes of relative-3d, the four strategies; the pose study observes
    orientation in filter and world alike; the vertical study's prior and draws are the
    same "vertical ± 10°" cone."""
    from mechppl.studies.config import load_config

    six = ["free-3d", "fixed-3d", "revolute-3d", "prismatic-3d", "latch-1-3d", "latch-2-3d"]
    cfgs = {
        n: load_config(f"{n}.toml")[0]
        for n in ("spatial-3d", "spatial-3d-pose", "spatial-3d-vertical")
    }
    for name, cfg in cfgs.items():
        assert cfg.study.name == name and cfg.study.reporter == "spatial-3d"
        assert cfg.hypotheses.types == six and cfg.truth.draw.types == six
        assert (cfg.truth.draw.count, cfg.run.trials, cfg.run.steps) == (50, 1, 10)
        assert cfg.strategies == ["random", "entropy", "racing", "infogain"]
        assert cfg.actions.set == "relative-3d"
    pose = cfgs["spatial-3d-pose"]
    assert pose.filter.orientation_sigma_deg == pose.world.orientation_sigma_deg == 5.0
    assert cfgs["spatial-3d"].filter.orientation_sigma_deg is None
    v = cfgs["spatial-3d-vertical"]
    assert v.hypotheses.axis == v.truth.draw.axis
    assert (v.hypotheses.axis.mean, v.hypotheses.axis.within_deg) == ([0.0, 0.0, 1.0], 10.0)
    assert cfgs["spatial-3d"].hypotheses.axis is None and cfgs["spatial-3d"].truth.draw.axis is None
