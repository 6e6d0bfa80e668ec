"""Bad study configs, fuzzed (issue #12, "Bad input"): any TOML text, and valid configs with
one key changed, removed or added. Each is either a usable config or one line
``mechppl: error: ...`` with exit code 2 — never a traceback — and nothing is written.

Only the prepare phase runs (the runner's work is replaced by a sentinel), so no loop is
compiled.
"""

import json
import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechppl.cli import main

VALID = {
    "strategies": ["random", "racing"],
    "study": {"name": "fuzz"},
    "hypotheses": {"instances": ["table-3.2/fixed", "table-3.2/prismatic"]},
    "filter": {"kind": "grid", "resolution": 0.05},
    "actions": {"set": "relative", "k": 4},
    "truth": {
        "instances": ["table-3.2/prismatic"],
        "mechanisms": [{"type": "revolute", "explicit": {"pivot": [0.3, 0.0], "radius": 0.3}}],
    },
    "world": {"noise": "thesis-ch3", "bias": 0.9},
    "run": {"trials": 3, "steps": 2, "batch_trials": 2, "seed": 1},
}
#: the same study in the MuJoCo world (a physics world has no bias)
VALID_PHYSICS = {
    **VALID,
    "world": {"kind": "physics", "physics": "realistic", "noise": "thesis-ch5"},
}


def toml_value(v) -> str:
    """A value as TOML (inline tables and arrays)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in d.items())


def test_the_serialiser_round_trips():
    assert tomllib.loads(to_toml(VALID)) == VALID


class _Valid(Exception):
    """Raised instead of running a study: the config passed every check."""


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    import mechppl.studies.runner as runner

    mp = pytest.MonkeyPatch()

    def valid(*a, **k):
        raise _Valid

    mp.setattr(runner, "run_config_study", valid)
    yield tmp_path_factory.mktemp("fuzz")
    mp.undo()


def _check(text: str, sandbox, capsys) -> bool:
    """True if ``text`` is a usable config; else assert one clear line and exit 2."""
    path = sandbox / "c.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    out = sandbox / "out"
    capsys.readouterr()
    try:
        rc = main(["study", str(path), "--out", str(out), "--quiet"])
    except _Valid:
        assert not out.exists()  # checked, nothing written before the work
        return True
    o, err = capsys.readouterr()
    assert rc == 2, (rc, err, text)
    assert err.startswith("mechppl: error: ") and err.count("\n") == 1, (err, text)
    assert "Traceback" not in err and o == ""
    assert len(err) < 2000
    assert not out.exists()
    return False


def test_the_valid_config_is_valid(sandbox, capsys):
    assert _check(to_toml(VALID), sandbox, capsys)
    assert _check(to_toml(VALID_PHYSICS), sandbox, capsys)


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    text=st.one_of(
        st.text(max_size=200), st.binary(max_size=120).map(lambda b: b.decode("latin-1"))
    )
)
def test_any_text_is_a_config_or_one_clear_error(text, sandbox, capsys):
    _check(text, sandbox, capsys)


SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(
        ["grid", "particle", "quadrature", "random", "revolute", "table-3.2/free"]
        + ["kinematic", "physics", "ideal", "realistic"]
    ),
)
VALUES = st.recursive(
    SCALARS.filter(lambda v: v is not None),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=6,
)


def _paths(d, prefix=()):
    for k, v in d.items():
        yield (*prefix, k)
        if isinstance(v, dict):
            yield from _paths(v, (*prefix, k))


PATHS = list(_paths(VALID))
PHYSICS_PATHS = [p for p in _paths(VALID_PHYSICS) if p[0] == "world"]


def _mutate(base: dict, path, action, value, new_key) -> dict:
    d = json.loads(json.dumps(base))
    node = d
    for k in path[:-1]:
        node = node[k]
    if action == "set":
        node[path[-1]] = value
    elif action == "delete":
        del node[path[-1]]
    else:
        target = node[path[-1]] if isinstance(node[path[-1]], dict) else node
        target[new_key] = value
    return d


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    path=st.sampled_from(PATHS),
    action=st.sampled_from(["set", "delete", "add"]),
    value=VALUES,
    new_key=st.text(min_size=1, max_size=8),
)
def test_a_valid_config_with_one_key_changed(path, action, value, new_key, sandbox, capsys):
    _check(to_toml(_mutate(VALID, path, action, value, new_key)), sandbox, capsys)


@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    path=st.sampled_from(PHYSICS_PATHS),
    action=st.sampled_from(["set", "delete", "add"]),
    value=st.one_of(VALUES, st.sampled_from(["kinematic", "physics", "ideal", "realistic"])),
    new_key=st.one_of(st.text(min_size=1, max_size=8), st.just("bias")),
)
def test_a_valid_physics_world_with_one_key_changed(path, action, value, new_key, sandbox, capsys):
    """The world table of a physics config: bad kinds, presets, a bias, a physics key
    on a kinematic world — each a usable config or one clear line."""
    _check(to_toml(_mutate(VALID_PHYSICS, path, action, value, new_key)), sandbox, capsys)
