"""Kinematics, anchoring, validation and explicit constructors (SPEC §3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import (
    FIXED,
    FREE,
    INSTANCES,
    LATCH1,
    LATCH2,
    PRISMATIC,
    REVOLUTE,
    THESIS_TYPES,
    Mechanism,
    get_instance,
    get_type,
)


@pytest.mark.parametrize("name", list(INSTANCES))
def test_every_thesis_instance_starts_at_origin(name):
    """SPEC §3: every instance of Tables 3.2 and 3.3 puts its handle at the origin."""
    m = get_instance(name)
    np.testing.assert_allclose(np.asarray(m.handle(m.start())), [0.0, 0.0], atol=1e-6)


def test_instance_counts_and_names():
    assert sum(k.startswith("table-3.2/") for k in INSTANCES) == 6
    assert sum(k.startswith("table-3.3/") for k in INSTANCES) == 10
    assert get_instance("table-3.3/latch-1-1").kind is LATCH1


def test_explicit_parameters_round_trip():
    """Thesis-style parameters give the anchored θ, and back (SPEC §3 table)."""
    rev = get_instance("table-3.2/revolute")
    np.testing.assert_allclose(rev.params["r"], 0.3 * np.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(rev.params["alpha0"], -3 * np.pi / 4, rtol=1e-12)
    np.testing.assert_allclose(REVOLUTE.explicit(rev.theta)["pivot"], (0.3, 0.3), atol=1e-6)
    # prismatic angle is modulo pi: -3pi/4 is the same axis as pi/4
    p1 = get_instance("table-3.3/prismatic-1")
    np.testing.assert_allclose(p1.params["phi"], np.pi / 4, atol=1e-12)
    l1 = get_instance("table-3.3/latch-1-1")
    np.testing.assert_allclose(LATCH1.explicit(l1.theta)["pivot"], (0.27, 0.0), atol=1e-6)
    l2 = get_instance("table-3.3/latch-2-2")
    np.testing.assert_allclose(LATCH2.explicit(l2.theta)["axis_point"], (0.1, 0.1), atol=1e-6)


@pytest.mark.parametrize("kind", THESIS_TYPES[2:], ids=lambda k: k.name)
def test_prior_samples_are_anchored_and_valid(kind, key):
    """The anchored parameterisation: every prior draw starts at the origin (SPEC §3)."""
    theta = kind.default_prior().sample(key, (256,))
    h = jax.vmap(lambda t: kind.handle(t, kind.start(t)))(theta)
    np.testing.assert_allclose(np.asarray(h), 0.0, atol=2e-6)
    for t in np.asarray(theta)[:16]:
        kind.validate(t)


def test_revolute_forward_kinematics_against_numpy():
    r, a0 = 0.25, 0.7
    p = -r * np.array([np.cos(a0), np.sin(a0)])
    for a in np.linspace(-3, 3, 7):
        h = np.asarray(REVOLUTE.handle(jnp.array([r, a0]), jnp.array([a])))
        np.testing.assert_allclose(h, p + r * np.array([np.cos(a), np.sin(a)]), atol=1e-6)


def test_latch_forward_kinematics_against_numpy():
    th = np.array([0.17, 0.4, 0.1])
    p = -(0.27) * np.array([np.cos(0.4), np.sin(0.4)])
    h = np.asarray(LATCH1.handle(jnp.asarray(th), jnp.array([1.0, 0.05])))
    np.testing.assert_allclose(h, p + 0.22 * np.array([np.cos(1.0), np.sin(1.0)]), atol=1e-6)
    th2 = np.array([0.3, 0.1, 0.08])
    u = np.array([np.cos(0.3), np.sin(0.3)])
    v = np.array([-np.sin(0.3), np.cos(0.3)])
    a = -(0.1 * u + 0.08 * v)
    h2 = np.asarray(LATCH2.handle(jnp.asarray(th2), jnp.array([0.2, 0.03])))
    np.testing.assert_allclose(h2, a + 0.2 * u + 0.03 * v, atol=1e-6)


@pytest.mark.parametrize(
    "kind, theta, match",
    [
        (REVOLUTE, [-0.1, 0.0], "radius r must be positive"),
        (REVOLUTE, [np.nan, 0.0], "NaN"),
        (REVOLUTE, [0.1], "takes 2 parameters"),
        (LATCH1, [0.1, 0.0, 0.03], "catch does not fit"),
        (LATCH1, [0.1, 0.0, -0.1], "must be positive"),
        (LATCH2, [0.0, 0.1, 0.02], "catch does not fit"),
        (PRISMATIC, [np.inf], "NaN or infinite"),
        (FREE, [1.0], "takes 0 parameters"),
    ],
)
def test_invalid_parameters_raise(kind, theta, match):
    with pytest.raises(ValueError, match=match):
        Mechanism(kind, theta)


@pytest.mark.parametrize(
    "kind, kwargs",
    [
        (REVOLUTE, {"pivot": (0.3, 0.3), "radius": 0.3}),
        (PRISMATIC, {"point": (0.1, 0.0), "angle": np.pi / 2}),
        (FIXED, {"position": (0.05, 0.0)}),
        (LATCH1, {"pivot": (-0.2, 0.0), "radius": 0.1, "alpha_latch": 0.5, "beta_latch": 0.1}),
        (
            LATCH2,
            {"axis_point": (0.0, 0.0), "axis_angle": 0.0, "beta1_latch": 0.1, "beta2_latch": 0.1},
        ),
    ],
)
def test_unreachable_origin_raises(kind, kwargs):
    with pytest.raises(ValueError, match="origin is not reachable"):
        kind.from_explicit(**kwargs)


def test_unknown_names_raise_with_suggestions():
    with pytest.raises(ValueError, match="did you mean 'revolute'"):
        get_type("revolut")
    with pytest.raises(ValueError, match="unknown instance"):
        get_instance("table-3.4/free")
    assert get_type("RevPrisL") is LATCH1
