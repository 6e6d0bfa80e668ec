"""Registries as extension points (issue #9 item 5; STYLE lesson 13).

Runs the code blocks of ``docs/custom_mechanisms.md`` as written — a user-defined type
through the grid filter (with a registered grid rule) and the particle bank, and a
user-registered strategy, with no edit of the package — and checks the numbers the page
states; then the registries' own contracts (strategies, grid rules, the CLI's choices).
"""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechppl.actions import (
    STRATEGIES,
    candidate_targets,
    entropy_scores,
    make_selector,
    racing_scores,
    random_scores,
    register_strategy,
    select_action,
)
from mechppl.inference.grid import GridFilter, build_cells, candidate_configs
from mechppl.inference.grid_rules import (
    GRID_RULES,
    get_grid_rule,
    grid_rule_names,
    register_grid_rule,
    regular_grid_rule,
)
from mechppl.models import FIXED, FREE, TABLE_3_2, TABLE_3_3, Mechanism
from mechppl.models import registry as type_registry
from mechppl.models.custom import custom_type
from mechppl.physics import BUILDERS

PAGE = Path(__file__).resolve().parents[1] / "docs" / "custom_mechanisms.md"
BUILTIN_STRATEGIES = ("random", "entropy", "racing")
BUILTIN_RULES = ("free", "fixed", "revolute", "prismatic", "latch-1", "latch-2")


#: the page's last section (a closed form through the adapted bank, the quadrature filter,
#: NUTS and MuJoCo: ~25 s of compiling) runs in the slow set; the rest in the default one
CLOSED_FORMS = "## Closed forms"


def _blocks(part: str = "all") -> list[str]:
    text = PAGE.read_text(encoding="utf-8")
    head, _, tail = text.partition(CLOSED_FORMS)
    text = {"all": text, "base": head, "closed": tail}[part]
    return re.findall(r"```python\n(.*?)```", text, re.S)


@pytest.fixture(scope="module")
def page():
    """The page's namespace after running its blocks in order; its registrations are
    removed afterwards so other tests in this process see the built-in registries."""
    ns: dict = {"__name__": "custom_mechanisms_md"}
    try:
        for block in _blocks("base"):
            exec(compile(block, str(PAGE), "exec"), ns)
        yield ns
    finally:
        STRATEGIES.pop("spread", None)
        GRID_RULES.pop("slider", None)
        BUILDERS.pop("slider", None)
        type_registry._TYPES.pop("slider", None)


def test_page_has_the_blocks_it_describes():
    text = "\n".join(_blocks())
    for needle in (
        "register_grid_rule(",
        "GridFilter(",
        "ParticleBank(",
        "register_strategy(",
        'select_action(filt, k1, state, targets, valid, "spread")',
        "Marginal(slider_log_lik, slider_adapted)",
        "QuadratureFilter(",
        "sample_posterior(",
        "register_builder(",
    ):
        assert needle in text


def test_user_type_through_the_grid_filter(page):
    assert get_grid_rule("slider") is page["slider_cells"]
    np.testing.assert_allclose(
        build_cells(Mechanism(page["SLIDER"], (np.pi / 2, 0.08))).ravel(), [0, 0.03, 0.06, 0.08]
    )
    assert page["filt"].sizes.tolist() == [3, 4, 4, 13, 169, 1]
    post = page["post_grid"]
    assert post.sum() == pytest.approx(1.0, abs=1e-5)
    assert post[0] > 0.95  # the page states 0.99 for the true slider after four pushes


def test_user_type_through_the_particle_bank(page):
    post = page["post_bank"]
    assert page["bank"].hypothesis_names[0] == "slider"
    assert post[0] > 0.9  # the page states 0.99


@pytest.fixture(scope="module")
def closed_page(page):
    """The page's namespace after its last section too (on a copy of ``page``)."""
    ns = dict(page)
    for block in _blocks("closed"):
        exec(compile(block, str(PAGE), "exec"), ns)
    return ns


@pytest.mark.slow
def test_user_type_with_closed_forms_through_the_adapted_bank_quadrature_nuts_physics(
    closed_page,
):
    page = closed_page
    # the type's Marginal alone admits it everywhere: no edit of the package
    assert page["bank"].proposals == ("adapted", "adapted")
    assert page["quad"].hypothesis_names == ("slider", "prismatic")
    np.testing.assert_allclose(page["le_bank"], page["le_quad"], atol=0.3)
    assert page["idata"].posterior.attrs["method"] == "nuts-collapsed"
    assert abs(page["open_mean"] - 0.04) < 0.01
    np.testing.assert_allclose(page["sim"].handles[:, 1], [0, 0.04, 0, 0.04, 0.04], atol=2e-3)
    # the closed form is the quadrature rule's integral, at the page's noise
    from mechppl.inference.marginal import step_log_lik
    from mechppl.inference.quadrature import log_lik_observations
    from mechppl.models.observation import Gaussian

    kind, th = page["SLIDER_CF"], jnp.array([np.pi / 2, 0.04])
    obs = np.random.default_rng(0).normal(0.02, 0.03, (6, 2))
    for target in ((0.0, 0.12), (0.0, -0.12), (0.0, 0.02), (0.1, 0.03)):
        quad = log_lik_observations(kind, th, target, obs, page["nz"], nodes=2001)
        closed = [step_log_lik(kind, th, jnp.asarray(target), o, 0.01, Gaussian(0.02)) for o in obs]
        np.testing.assert_allclose(np.asarray(closed), np.asarray(quad), atol=1e-4)
    # without the pieces: the bank says so (bootstrap, jitter)
    bare = page["ParticleBank"]((page["SLIDER"],), proposal="adapted", rejuvenation="mh")
    assert bare.proposals == ("bootstrap",) and bare.rejuvenation_moves == ("jitter",)


def test_user_strategy_identifies_the_slider(page):
    assert STRATEGIES["spread"] is page["spread_scores"]
    assert page["post_spread"][0] > 0.9  # the page states 0.998 after five pushes


def test_registered_strategy_is_called_and_picks_what_its_score_says(page):
    filt, spread = page["filt"], page["spread_scores"]
    state = filt.init()
    targets, valid = candidate_targets("relative", jnp.array([0.0, 0.1]))
    key = jax.random.PRNGKey(3)
    a, scores = select_action(filt, key, state, targets, valid, "spread")
    # the scores are the function's own, and the choice is their best valid action
    np.testing.assert_allclose(
        np.asarray(scores), np.asarray(spread(filt, key, state, targets)), rtol=1e-6
    )
    s = np.where(np.asarray(valid), np.asarray(scores), -np.inf)
    assert int(a) == int(np.argmax(s)) and bool(valid[a])
    assert np.sum(s >= s.max() - 1e-6 * max(1.0, abs(s.max()))) == 1  # no tie: a real pick
    # jitted selector: same pick
    a2, _ = make_selector(filt, "spread")(key, state, targets, valid)
    assert int(a2) == int(a)


def test_strategy_options_are_passed_to_functions_that_take_them():
    filt = GridFilter([Mechanism(FREE, (), "free"), Mechanism(FIXED, (), "fixed")])
    state = filt.init()
    seen = []
    goal = jnp.array([0.0, -0.12])

    def nearest_goal(filt, key, state, targets, k, over):
        seen.append((k, over))
        return -jnp.linalg.norm(targets - goal, axis=-1)

    def no_options(filt, key, state, targets):
        seen.append("none")
        return jnp.arange(targets.shape[0], dtype=jnp.float32)  # the last valid action

    register_strategy("test-nearest-goal", nearest_goal)
    register_strategy("test-last", no_options)
    try:
        targets, valid = candidate_targets("absolute", jnp.zeros(2))
        a, _ = select_action(filt, jax.random.PRNGKey(0), state, targets, valid,
                             "test-nearest-goal", k=3, over="state")  # fmt: skip
        assert seen == [(3, "state")]
        np.testing.assert_allclose(np.asarray(targets[a]), goal, atol=1e-7)
        a, _ = select_action(filt, jax.random.PRNGKey(0), state, targets, valid, "test-last")
        assert seen[-1] == "none" and int(a) == int(np.flatnonzero(np.asarray(valid))[-1])
        # a score of the wrong shape is refused
        register_strategy("test-last", lambda f, s, k, t: jnp.zeros(2), overwrite=True)
        with pytest.raises(ValueError, match="one score per action"):
            select_action(filt, jax.random.PRNGKey(0), state, targets, valid, "test-last")
    finally:
        STRATEGIES.pop("test-nearest-goal", None)
        STRATEGIES.pop("test-last", None)


def test_strategy_registry_contract():
    # the built-ins are entries, in their old order; tuple-style uses still work
    assert tuple(STRATEGIES)[:3] == BUILTIN_STRATEGIES
    assert STRATEGIES["random"] is random_scores
    assert STRATEGIES["entropy"] is entropy_scores
    assert STRATEGIES["racing"] is racing_scores
    assert "racing" in STRATEGIES and "greedy" not in STRATEGIES
    with pytest.raises(ValueError, match="already registered"):
        register_strategy("racing", random_scores)
    with pytest.raises(ValueError, match=r"\(filt, key, state, targets\)"):
        register_strategy("test-bad", lambda filt: None)
    with pytest.raises(ValueError, match="non-empty name"):
        register_strategy("", random_scores)
    assert "test-bad" not in STRATEGIES
    filt = GridFilter([Mechanism(FREE, (), "free"), Mechanism(FIXED, (), "fixed")])
    targets, valid = candidate_targets("absolute", jnp.zeros(2))
    with pytest.raises(ValueError, match=r"did you mean 'racing'\?.*known: random, entropy"):
        select_action(filt, jax.random.PRNGKey(0), filt.init(), targets, valid, "racin")
    with pytest.raises(ValueError, match="unknown strategy 'zzz' \\(known: random"):
        make_selector(filt, "zzz")
    # decorator form
    try:

        @register_strategy("test-decorated")
        def decorated(filt, key, state, targets):
            return jnp.zeros(targets.shape[:1])

        assert STRATEGIES["test-decorated"] is decorated
    finally:
        STRATEGIES.pop("test-decorated", None)


def test_cli_strategy_choices_come_from_the_registry():
    from mechppl.cli import build_parser

    register_strategy("test-cli", random_scores)
    try:
        args = build_parser().parse_args(["demo", "--strategy", "test-cli"])
        assert args.strategy == "test-cli"
    finally:
        STRATEGIES.pop("test-cli", None)
    with pytest.raises(SystemExit):
        build_parser().parse_args(["demo", "--strategy", "test-cli"])


def test_builtin_grid_rules_keep_the_thesis_cells():
    assert set(BUILTIN_RULES) <= set(grid_rule_names())
    assert GridFilter(TABLE_3_2).n_cells == 311
    f = GridFilter(TABLE_3_3)
    assert f.n_cells == 448
    assert list(f.sizes) == [169, 1, 16, 16, 17, 13, 55, 55, 53, 53]
    with pytest.raises(ValueError, match="already has a grid rule"):
        register_grid_rule("free", GRID_RULES["free"])
    with pytest.raises(ValueError, match=r"\(mech, resolution\)"):
        register_grid_rule("test-bad", lambda mech: None)


def _slider(name, n_config=1):
    def axis(t):
        return jnp.stack([jnp.cos(t[0]), jnp.sin(t[0])])

    return custom_type(
        name,
        param_names=("phi", "open"),
        config_names=tuple(f"b{i}" for i in range(n_config)),
        start=lambda t: jnp.zeros((n_config,)),
        handle=lambda t, x: jnp.sum(x) * axis(t),
        step=lambda t, x, g: x,
        project=lambda t, x: jnp.clip(x, 0.0, t[1]),
        example_theta=(0.0, 0.1),
    )


def test_default_grid_rule_for_a_type_without_one():
    kind = _slider("test-unruled")
    assert kind.name not in GRID_RULES and get_grid_rule(kind) is regular_grid_rule
    mech = Mechanism(kind, (np.pi / 2, 0.08))
    # a regular grid through x0, projected onto the stops [0, 0.08] and de-duplicated
    np.testing.assert_allclose(candidate_configs(mech, 0.03).ravel(), [0, 0.03, 0.06, 0.08])
    np.testing.assert_allclose(build_cells(mech).ravel(), [0, 0.03, 0.06, 0.08])
    filt = GridFilter([mech, Mechanism(FIXED, ())])
    assert filt.sizes.tolist() == [4, 1]
    # four configuration variables: too many candidates, so it asks for a rule
    big = Mechanism(_slider("test-unruled-4d", n_config=4), (0.0, 0.08))
    with pytest.raises(ValueError, match="register a grid rule"):
        build_cells(big)
    # a rule of the wrong shape is refused by name
    register_grid_rule("test-unruled", lambda mech, h: np.zeros((3, 2)))
    try:
        with pytest.raises(ValueError, match=r"must return configurations of shape \(n, 1\)"):
            build_cells(mech)
    finally:
        GRID_RULES.pop("test-unruled", None)
