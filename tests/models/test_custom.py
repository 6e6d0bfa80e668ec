"""User-defined mechanism types (issue: the drawer example)."""

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.models import Mechanism, Noise, get_type, mechanism_program
from mechppl.models.custom import custom_type

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "drawer.py"


def _load_drawer():
    spec = importlib.util.spec_from_file_location("drawer_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_drawer_example_runs_and_respects_its_stops(tmp_path):
    mod = _load_drawer()
    run = mod.main(out=tmp_path / "drawer.png")
    y = run.handles[:, 1]
    # axis along +y, stops at -0.01 and +0.08: EVAL24's y-targets clip to the stops
    np.testing.assert_allclose(y.max(), 0.08, atol=1e-6)
    np.testing.assert_allclose(y.min(), -0.01, atol=1e-6)
    np.testing.assert_allclose(run.handles[:, 0], 0.0, atol=1e-6)
    assert get_type("drawer") is mod.DRAWER
    assert (tmp_path / "drawer.png").exists()


def test_custom_type_runs_in_the_numpyro_program(key):
    from numpyro.infer import Predictive

    drawer = _load_drawer().DRAWER
    out = Predictive(mechanism_program, num_samples=50)(
        key, drawer, jnp.array([[0.0, 0.12], [0.0, -0.12]]), Noise(0.01, 0.01)
    )
    assert out["x"].shape == (50, 2, 1) and np.all(np.isfinite(np.asarray(out["obs"])))


def test_custom_type_checks():
    with pytest.raises(ValueError, match="exactly one"):
        custom_type("bad", start=lambda t: jnp.zeros(1), handle=lambda t, x: jnp.zeros(2))
    with pytest.raises(ValueError, match="origin is not reachable"):
        custom_type(
            "offset",
            config_names=("s",),
            start=lambda t: jnp.zeros(1),
            handle=lambda t, x: x + 0.1 * jnp.ones(2),
            step=lambda t, x, g: x,
            example_theta=(),
        )
    drawer = _load_drawer().DRAWER
    with pytest.raises(ValueError, match="non-negative"):
        Mechanism(drawer, (0.0, -0.1, 0.1))
    # a black-box step type also works with the batched simulator
    shift = custom_type(
        "shift",
        config_names=("x", "y"),
        start=lambda t: jnp.zeros(2),
        handle=lambda t, x: x,
        step=lambda t, x, g: 0.5 * (x + g),
    )
    from mechppl.models import batch_step

    out = batch_step(shift)(jnp.zeros((3, 0)), jnp.zeros((3, 2)), jnp.ones((3, 2)) * 0.1)
    np.testing.assert_allclose(np.asarray(out), 0.05, atol=1e-7)
    jax.clear_caches()


def _offset_step(t, x, g):
    return x


def test_custom_type_without_example_theta_is_still_checked_for_anchoring():
    """Issue #8 item 5: ``handle = x[0] + 0.1`` with no example_theta was accepted and
    reached Mechanism, World, GridFilter and ParticleBank. The check now runs at creation
    (θ = () for a type without parameters; θ drawn from the prior otherwise) and in every
    Mechanism, whatever its type."""
    # the handle, literally: a scalar, not a position
    with pytest.raises(ValueError, match=r"handle\(theta, x\) must return a position of shape"):
        custom_type(
            "offset-scalar",
            config_names=("s",),
            start=lambda t: jnp.zeros(1),
            handle=lambda t, x: x[0] + 0.1,
            step=_offset_step,
        )
    # ... and as a position: 0.1 m right of the origin at x0
    with pytest.raises(ValueError, match=r"origin is not reachable .* \(0.1, 0\), not \(0, 0\)"):
        custom_type(
            "offset",
            config_names=("s",),
            start=lambda t: jnp.zeros(1),
            handle=lambda t, x: jnp.stack([x[0] + 0.1, 0.0]),
            step=_offset_step,
        )
    # start of the wrong shape
    with pytest.raises(ValueError, match=r"start\(theta\) must return the configuration, shape"):
        custom_type(
            "short-start",
            config_names=("a", "b"),
            start=lambda t: jnp.zeros(1),
            handle=lambda t, x: jnp.zeros(2),
            step=_offset_step,
        )


def test_prior_level_custom_type_is_checked_on_prior_draws():
    """The particle bank samples θ from the prior and never builds a Mechanism: a type whose
    prior draws start off the origin is refused at creation, naming the drawn θ."""
    import numpyro.distributions as dist

    def handle(t, x):
        return jnp.stack([x[0] + t[0], 0.0])

    with pytest.raises(ValueError, match=r"origin is not reachable — at θ = .* drawn from"):
        custom_type(
            "shifted",
            param_names=("c",),
            config_names=("s",),
            start=lambda t: jnp.zeros(1),
            handle=handle,
            step=_offset_step,
            prior=lambda: dist.Uniform(jnp.array([0.05]), jnp.array([0.2])).to_event(1),
        )
    # anchored for every θ: accepted, and its Mechanisms and the bank work
    ok = custom_type(
        "anchored",
        param_names=("c",),
        config_names=("s",),
        start=lambda t: jnp.zeros(1),
        handle=lambda t, x: jnp.stack([x[0] * jnp.cos(t[0]), 0.0]),
        step=_offset_step,
        prior=lambda: dist.Uniform(jnp.array([0.0]), jnp.array([1.0])).to_event(1),
    )
    assert Mechanism(ok, (0.3,)).theta == pytest.approx((0.3,))
    from mechppl.inference.smc import ParticleBank

    bank = ParticleBank(types=(ok,), n_particles=16)
    st = bank.init(jax.random.PRNGKey(0))
    assert np.asarray(bank.posterior(st)).shape == (1,)


def test_mechanism_checks_anchoring_at_its_theta():
    """No prior and no example: the type is accepted (nothing to draw), but every concrete θ
    is checked when a Mechanism is built, so World and GridFilter never see a bad one."""
    from mechppl.inference.grid import GridFilter
    from mechppl.models import World
    from mechppl.models.base import MechanismType

    kind = custom_type(
        "offset-by-c",
        param_names=("c",),
        config_names=("s",),
        start=lambda t: jnp.zeros(1),
        handle=lambda t, x: jnp.stack([x[0] + t[0], 0.0]),
        step=_offset_step,
    )
    assert Mechanism(kind, (0.0,)).theta == (0.0,)  # anchored at c = 0
    with pytest.raises(ValueError, match=r"offset-by-c: the origin is not reachable .* \(0.1, 0\)"):
        Mechanism(kind, (0.1,))
    with pytest.raises(ValueError, match="origin is not reachable"):
        World(Mechanism(kind, (0.1,)))
    with pytest.raises(ValueError, match="origin is not reachable"):
        GridFilter([Mechanism(kind, (0.1,))], cells={0: np.zeros((1, 1))})

    class Lifted(MechanismType):
        """A hand-written subclass that is not anchored (handle 2 cm above the origin)."""

        def start(self, theta):
            return jnp.zeros((0,))

        def handle(self, theta, x):
            return jnp.array([0.0, 0.02])

    with pytest.raises(ValueError, match=r"origin is not reachable .* \(0, 0.02\)"):
        Mechanism(Lifted(), ())


def test_particle_bank_checks_a_user_prior_for_anchoring():
    # issue #8 item 5: a type anchored only at c = 0 passes its own check (example θ = 0),
    # but a user prior handed to the bank puts every θ off the origin: refused at once
    import numpyro.distributions as dist

    from mechppl.inference.smc import ParticleBank

    kind = custom_type(
        "anchored-at-zero",
        param_names=("c",),
        config_names=("s",),
        start=lambda t: jnp.zeros(1),
        handle=lambda t, x: jnp.stack([x[0] + t[0], 0.0]),
        step=_offset_step,
        example_theta=(0.0,),
    )
    bad = dist.Uniform(jnp.array([0.05]), jnp.array([0.2])).to_event(1)
    with pytest.raises(ValueError, match="origin is not reachable"):
        ParticleBank(types=(kind,), n_particles=8, priors=(bad,))
    good = dist.Uniform(jnp.array([0.0]), jnp.array([1e-12])).to_event(1)
    ParticleBank(types=(kind,), n_particles=8, priors=(good,))


def test_get_type_imports_a_user_type_as_module_attr(tmp_path, monkeypatch):
    from mechppl.models import registry
    from mechppl.studies.config import PriorDraw

    (tmp_path / "user_types_mod.py").write_text(
        "import jax.numpy as jnp\n"
        "from mechppl.models.custom import custom_type\n"
        "KW = dict(config_names=('x', 'y'), start=lambda th: jnp.zeros(2),\n"
        "    handle=lambda th, x: x, step=lambda th, x, tg: tg)\n"
        "HINGE = custom_type('user-hinge', **KW)\n"
        "OTHER_FREE = custom_type('free', **KW)\n"
        "NOT_A_TYPE = 3\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        kind = get_type("user_types_mod:HINGE")
        assert kind.name == "user-hinge" and get_type("user-hinge") is kind  # registered
        assert get_type("user_types_mod:HINGE") is kind  # again: the same type, no clash
        assert PriorDraw(types=["user_types_mod:HINGE"]).types == ["user_types_mod:HINGE"]
        for name, match in (
            ("no_such_module_xyz:T", "cannot import module 'no_such_module_xyz'"),
            ("user_types_mod:MISSING", "has no attribute 'MISSING'"),
            ("user_types_mod:NOT_A_TYPE", "is a int, not a MechanismType"),
            ("user_types_mod:OTHER_FREE", "'free' is already registered"),
            (":HINGE", "'module:attr'"),
        ):
            with pytest.raises(ValueError, match=match):
                get_type(name)
        with pytest.raises(ValueError, match="cannot import module"):
            PriorDraw(types=["no_such_module_xyz:T"])
    finally:
        registry._TYPES.pop("user-hinge", None)


def test_the_name_lists_are_deprecated_aliases():
    from mechppl.inference import collapsed, marginal

    with pytest.warns(DeprecationWarning, match="has_marginal"):
        assert marginal.MARGINAL_TYPES == ("free", "fixed", "prismatic", "revolute")
    with pytest.warns(DeprecationWarning, match="has_quadrature"):
        assert collapsed.COLLAPSIBLE == ("free", "fixed", "revolute", "prismatic")
