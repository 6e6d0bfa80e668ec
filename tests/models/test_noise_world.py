"""Noise (SPEC §4) and the simulated world (thesis §3.2.5, §5.3.1)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import (
    LATCH1,
    NOISE_PRESETS,
    REVOLUTE,
    Noise,
    World,
    get_instance,
    get_noise,
    perturb,
)


def test_presets_match_spec_table():
    """SPEC §4: filter (σ_trans, σ_obs) and world noise of the thesis's two settings."""
    ch3, ch5 = get_noise("thesis-ch3"), get_noise("thesis-ch5")
    assert ch3.filter == Noise(0.01, 0.10) and ch3.world == Noise(0.0, 0.01)
    assert ch5.filter == Noise(0.10, 0.01) and ch5.world == Noise(0.025, 0.01)
    assert set(NOISE_PRESETS) == {"thesis-ch3", "thesis-ch3-effective", "thesis-ch5", "none"}
    # the measured effective setting (docs/grid.md): the ch. 3 world, filter σ_obs 0.055
    eff = get_noise("thesis-ch3-effective")
    assert eff.filter == Noise(0.01, 0.055) and eff.world == ch3.world
    with pytest.raises(ValueError, match="unknown noise"):
        get_noise("thesis-ch4")


def test_angle_noise_is_metres_of_travel(key):
    """σ_α = σ_trans / r: the handle's spread is σ_trans whatever the radius (SPEC §4)."""
    sig = 0.01
    for r in (0.1, 0.6):
        th = jnp.array([r, 0.0])
        keys = jax.random.split(key, 20000)
        a = jax.vmap(lambda k, th=th: perturb(REVOLUTE, k, th, jnp.array([3.1]), sig))(keys)
        # wrapped: 3.1 + noise crosses pi for the small radius
        d = np.angle(np.exp(1j * (np.asarray(a[:, 0]) - 3.1)))
        assert np.std(d) * r == pytest.approx(sig, rel=0.03)
        assert np.all(np.abs(np.asarray(a)) <= np.pi + 1e-6)


def test_latch1_angle_noise_scales_with_arm_length(key):
    th = jnp.array([0.1, 0.0, 0.1])
    keys = jax.random.split(key, 20000)
    x = jax.vmap(lambda k: perturb(LATCH1, k, th, jnp.array([0.0, 0.05]), 0.01))(keys)
    s = np.std(np.asarray(x), axis=0)
    assert s[0] == pytest.approx(0.01 / 0.15, rel=0.03)
    assert s[1] == pytest.approx(0.01, rel=0.03)


def test_world_run_is_reproducible_and_noisy_at_the_stated_level(key):
    mech = get_instance("table-3.2/free")
    world = World(mech, noise=Noise(0.0, 0.01))
    targets = np.tile([[0.12, 0.0], [0.0, 0.12]], (200, 1))
    a = world.run(key, targets)
    b = world.run(key, targets)
    np.testing.assert_array_equal(a.observations, b.observations)
    resid = a.observations - a.handles[1:]
    assert resid.std() == pytest.approx(0.01, rel=0.05)
    np.testing.assert_allclose(a.handles[1:], targets, atol=1e-6)
    assert a.configs.shape == (401, 2) and a.handles.shape == (401, 2)


def test_world_bias_moves_a_fraction_of_the_way(key):
    """§5.3.1: a biased world moves only a fraction f of the way to the nominal state."""
    mech = get_instance("table-3.3/prismatic-2")  # axis along x
    world = World(mech, noise=Noise(0.0, 0.0), bias=0.4)
    run = world.run(key, [[0.1, 0.0], [0.1, 0.0]])
    np.testing.assert_allclose(run.handles[1:, 0], [0.04, 0.04 + 0.4 * 0.06], atol=1e-6)
    with pytest.raises(ValueError, match="bias"):
        World(mech, bias=1.5)


def test_world_rejects_bad_actions(key):
    world = World(get_instance("table-3.2/free"))
    with pytest.raises(ValueError, match="outside the workspace"):
        world.run(key, [[0.3, 0.0]])
    with pytest.raises(ValueError, match="shape"):
        world.run(key, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        world.run(key, [[np.nan, 0.0]])
    with pytest.raises(ValueError, match="non-negative"):
        World(get_instance("table-3.2/free"), noise=Noise(-0.1, 0.01))
