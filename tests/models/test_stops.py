"""The door and the drawer with end stops (``mechppl/models/stops.py``; issue #24 item 1).

References: the plain types (stops out of reach give their numbers), the sub-stepped
compliant flow with the stops applied at every sub-step, in float64 NumPy (the closed
form's claim: the flow's end is the plain step clipped), evidence comparisons at fixed
seeds, and MuJoCo's joint ranges in the physics world.
"""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.inference.smc import ParticleBank
from mechppl.models import PRISMATIC, REVOLUTE, Mechanism, Noise, World, get_type
from mechppl.models.base import DEFAULT_CONTROLLER, check_anchored
from mechppl.models.stops import PRISMATIC_STOPS, REVOLUTE_STOPS

N = 64
DELTA, SUBSTEPS = DEFAULT_CONTROLLER.delta, DEFAULT_CONTROLLER.substeps


@partial(jax.jit, static_argnums=0)
def _pushes(kind, theta, targets):
    """Two pushes per row (targets (N, 2, 2)) from the start: configurations (N, 2, c),
    handles (N, 2, 2)."""

    def one(th, tg):
        def body(x, q):
            x = kind.step(th, x, q)
            return x, (x, kind.handle(th, x))

        return jax.lax.scan(body, kind.start(th), tg)[1]

    return jax.vmap(one)(theta, targets)


def _targets(seed):
    return np.random.default_rng(seed).uniform(-0.15, 0.15, (N, 2, 2)).astype(np.float32)


def _draws(kind, seed):
    return jnp.asarray(kind.default_prior().sample(jax.random.key(seed), (N,)), jnp.float32)


def test_stops_out_of_reach_are_the_plain_types():
    tg = _targets(1)
    phi = _draws(PRISMATIC, 2)
    wide = jnp.concatenate([phi, jnp.full((N, 1), -5.0), jnp.full((N, 1), 5.0)], 1)
    (_, h_s), (_, h_p) = _pushes(PRISMATIC_STOPS, wide, tg), _pushes(PRISMATIC, phi, tg)
    np.testing.assert_array_equal(np.asarray(h_s), np.asarray(h_p))  # clip is the identity
    th = _draws(REVOLUTE, 3)
    wide = jnp.concatenate([th, jnp.full((N, 1), -math.pi), jnp.full((N, 1), math.pi)], 1)
    (d, h_s), (_, h_p) = _pushes(REVOLUTE_STOPS, wide, tg), _pushes(REVOLUTE, th, tg)
    # one push turns at most π (the short way); two may reach the ±π stop: compare before it
    err = np.linalg.norm(np.asarray(h_s) - np.asarray(h_p), axis=-1)
    inside = np.abs(np.asarray(d)[:, :, 0]) < math.pi - 1e-3
    assert inside[:, 0].all() and inside.mean() > 0.9
    assert err[inside].max() < 2e-6, err[inside].max()


def _flow_prismatic(th, x, q):
    u = np.array([math.cos(th[0]), math.sin(th[0])])
    for _ in range(SUBSTEPS):
        g = u @ q
        x = min(max(x + min(max(g - x, -DELTA), DELTA), th[1]), th[2])
    return x, x * u


def _flow_revolute(th, x, q):
    r, a0 = th[0], th[1]
    p = -r * np.array([math.cos(a0), math.sin(a0)])
    goal = math.atan2(q[1] - p[1], q[0] - p[0]) - a0
    lim = DELTA / r
    for _ in range(SUBSTEPS):
        e = (goal - x + math.pi) % (2 * math.pi) - math.pi
        x = min(max(x + min(max(e, -lim), lim), th[2]), th[3])
    return x, p + r * np.array([math.cos(a0 + x), math.sin(a0 + x)])


@pytest.mark.parametrize(
    ("kind", "flow"),
    [(PRISMATIC_STOPS, _flow_prismatic), (REVOLUTE_STOPS, _flow_revolute)],
    ids=["prismatic-stops", "revolute-stops"],
)
def test_the_closed_form_is_the_substepped_flow_with_its_stops(kind, flow):
    th, tg = _draws(kind, 4), _targets(5)
    _, h = _pushes(kind, th, tg)
    ref, at_stop = [], 0
    for t, q in zip(np.asarray(th, float), tg.astype(float), strict=True):
        x, rows = 0.0, []
        for qq in q:
            x, hh = flow(t, x, qq)
            rows.append(hh)
            at_stop += min(abs(x - t[-2]), abs(x - t[-1])) < 1e-9
        ref.append(rows)
    err = np.linalg.norm(np.asarray(h, float) - np.array(ref), axis=-1)
    assert err.max() < 2e-5, np.sort(err.ravel())[-5:]  # float32 against float64
    assert at_stop >= 8  # the stops were hit, not only approached (measured 19 and 12 of 128)


def test_prior_anchoring_refusals_and_the_explicit_round_trip():
    for kind in (PRISMATIC_STOPS, REVOLUTE_STOPS):
        assert get_type(kind.name) is kind
        th = np.asarray(_draws(kind, 6))
        assert np.all(th[:, -2] <= 0) and np.all(th[:, -1] >= 0)
        check_anchored(kind, th[0])
        h0 = jax.jit(jax.vmap(lambda t, k=kind: k.handle(t, k.start(t))))(jnp.asarray(th))
        assert float(jnp.max(jnp.abs(h0))) < 1e-6
    with pytest.raises(ValueError, match="must enclose the start"):
        PRISMATIC_STOPS.validate([0.3, 0.02, 0.1])
    with pytest.raises(ValueError, match="within ±3.142 rad"):
        REVOLUTE_STOPS.validate([0.3, 0.0, -4.0, 1.0])
    with pytest.raises(ValueError, match="not reachable"):
        REVOLUTE_STOPS.from_explicit((0.3, 0.0), 0.2, -0.5, 1.5)
    th = REVOLUTE_STOPS.from_explicit((0.0, 0.3), 0.3, 0.0, math.pi / 2)  # 90° door
    np.testing.assert_allclose(th, [0.3, -math.pi / 2, 0.0, math.pi / 2], atol=1e-12)
    assert REVOLUTE_STOPS.explicit(th)["delta_max_deg"] == pytest.approx(90.0)
    # an axis angle past π is folded into [0, π) with the stops mirrored: the same drawer
    a = PRISMATIC_STOPS.from_explicit(math.pi + 0.4, 0.0, 0.1)
    b = PRISMATIC_STOPS.from_explicit(0.4, -0.1, 0.0)
    np.testing.assert_allclose(a, b, atol=1e-12)
    ex = PRISMATIC_STOPS.explicit(a)
    np.testing.assert_allclose(ex["stop_min"], -0.1 * np.array([math.cos(0.4), math.sin(0.4)]))


NOISE = Noise(0.02, 0.01)
#: out along the drawer's line and back, then across (T = 8) [m]
TARGETS = np.array(
    [
        (0.05, 0.0),
        (0.1, 0.0),
        (0.15, 0.0),
        (0.15, 0.05),
        (0.0, 0.0),
        (0.12, -0.05),
        (0.15, 0.0),
        (-0.05, 0.0),
    ]
)


@pytest.fixture(scope="module")
def drawer_bank():
    return ParticleBank(types=(PRISMATIC, PRISMATIC_STOPS, REVOLUTE), n_particles=2000, noise=NOISE)


# slow: an evidence reproduction at fixed seeds (a bank's compile):
# `pytest -m slow tests/models/test_stops.py`
@pytest.mark.slow
@pytest.mark.parametrize(
    ("truth", "theta", "want"),
    [(PRISMATIC_STOPS, (0.0, 0.0, 0.06), 1), (PRISMATIC, (0.0,), None)],
    ids=["stopped-at-6cm", "no-stop"],
)
def test_evidence_sees_the_stop_and_pays_occams_price_without_one(drawer_bank, truth, theta, want):
    """A drawer that stops 6 cm out is named prismatic-stops; a drawer with no stop in
    reach is explained by both, and Occam's razor favours the plain type (measured at
    these seeds, P for prismatic / prismatic-stops / revolute: 0.000 / 1.000 / 0.000, log Ẑ
    −8.9 / 35.7 / 25.5, on the first; 0.59 / 0.15 / 0.26 on the second — the stops'
    prior puts mass on stops inside the pushes' reach, which the data rule out, and a
    large-radius door mimics a straight run)."""
    run = World(Mechanism(truth, np.asarray(theta)), noise=NOISE).run(jax.random.key(7), TARGETS)
    state, _ = drawer_bank.run(jax.random.key(8), TARGETS, run.observations)
    p = np.asarray(drawer_bank.posterior(state), float)
    if want is not None:
        assert p[want] > 0.99, p
    else:
        assert p[0] > 0.5 and p[0] > 3 * p[1] > 0.15, p


def test_the_physics_world_holds_the_drawer_at_its_stop():
    pytest.importorskip("mujoco")
    from mechppl.physics import PhysicsWorld

    th = PRISMATIC_STOPS.from_explicit(0.3, 0.0, 0.06)
    mech = Mechanism(PRISMATIC_STOPS, th)
    world = PhysicsWorld(mech, noise=Noise(0.0, 0.0), physics="ideal")
    u = np.array([math.cos(0.3), math.sin(0.3)])
    x = world.start()
    for q in (0.12 * u, 0.15 * u + 0.03 * np.array([-u[1], u[0]])):
        x, obs = world.step(jax.random.key(0), x, q)
        kin = np.asarray(PRISMATIC_STOPS.handle(jnp.asarray(th), jnp.zeros(1) + 0.06))
        assert np.linalg.norm(np.asarray(obs) - kin) < 2e-3, (obs, kin)


def test_opt_in_types_resolve_by_plain_name_and_unknown_names_list_them():
    from mechppl.models.registry import _OPT_IN

    for name in _OPT_IN:
        assert get_type(name).name == name
    with pytest.raises(ValueError, match=r"did you mean 'revolute-stops'") as err:
        get_type("revolute-stop")
    assert str(err.value).count("'revolute-stops'") == 1  # once, registered or opt-in
