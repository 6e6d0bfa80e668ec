"""``mechppl.Identifier`` (issue #12 item 5): the online loop (``examples/robot_loop.py``,
run small, is the fixture), explicit keys, save/load that continues bit-identically,
Hypothesis-fuzzed saved files (one ``ValueError``, never another exception). One small bank
(free, revolute; 100 particles) serves every test, so its update, selector and predictive
compile once."""

import dataclasses
import io
import json
import runpy
import warnings
import zipfile
from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mechppl as mp
from mechppl.app.identifier import FORMAT, filter_config, filter_from_config

#: the flag's floor at 1 % of 100 = 1 particle: at 100 the default minimum (20 particles)
#: flags every bootstrap run at the chapter-5 noise, and these tests are of the
#: identifier, not of the flag's calibration
OPTS = {"types": ("free", "revolute"), "n_particles": 100, "reliable_min_ess": 0}
ROOT = Path(__file__).resolve().parents[1]


def _leaves(ident):
    return [np.asarray(a) for a in jax.tree_util.tree_leaves(ident.state)]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """examples/robot_loop.py, small: 5 pushes on a simulated door, the identifier saved
    after 2 and loaded; the copy sees the last 3 pushes too (the example asserts that its
    proposals equal the original's). Then the original is saved again for the fuzz tests."""
    d = tmp_path_factory.mktemp("identifier")
    mod = runpy.run_path(str(ROOT / "examples" / "robot_loop.py"), run_name="robot_loop")
    out = mod["main"](
        ["--types", "free,revolute", "--particles", "100", "--steps", "5", "--seed", "5"]
    )
    ident = out["ident"]
    path = ident.save(d / "ident.npz")
    pred = ident.predict([[0.12, 0.0], [0.0, 0.12], [-0.06, 0.06]])
    return {**out, "path": path, "pred": pred}


def test_loaded_identifier_continues_bit_identically(run):
    ident, copy = run["ident"], run["copy"]
    assert run["identical"] is True and run["half"] == 2
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(ident), _leaves(copy), strict=True))
    assert np.array_equal(ident.key, copy.key) and ident.posterior() == copy.posterior()
    assert ident.n_steps == copy.n_steps == 5
    assert np.array_equal(ident.log().observations, copy.log().observations)
    assert sum(run["posterior"].values()) == pytest.approx(1, abs=1e-6)


def test_posterior_estimate_and_state(run):
    ident = run["ident"]
    post = ident.posterior()
    assert list(post) == ["free", "revolute"] and sum(post.values()) == pytest.approx(1, abs=1e-6)
    assert ident.hypothesis_posterior() == post  # the bank's hypotheses are its types
    est = ident.estimate()
    assert est.type == max(post, key=post.get) and est.probability == post[est.type]
    assert est.mechanism.kind.name == est.type
    assert int(ident.state.t) == 5 and np.array_equal(ident.position, ident.log().observations[-1])
    assert ident.explains_data() and ident.diagnosis().startswith("every observation")


def test_summary_carries_intervals_flags_and_the_claim_rule(run, monkeypatch):
    """The summary a user reads: p inside its interval, the leading type's parameters with
    the MAP inside its HDI, no "identified" without the model-quality check, and the
    bank's unreliable flag in the table, the flags and the verdict (stubbed to fire)."""
    from mechppl.inference import ParticleBank

    ident = run["ident"]
    s = ident.summary()
    assert list(s.posterior) == ["free", "revolute"] and s.level == 0.9
    for t, p in s.posterior.items():
        assert s.lo[t] - 1e-12 <= p <= s.hi[t] + 1e-12, t
    assert p == pytest.approx(ident.posterior()[t], abs=1e-6)
    assert not s.identified and s.verdict.startswith("leading: ")
    assert "no model-quality check run" in s.verdict and s.text.endswith(s.verdict)
    best = max(s.posterior, key=s.posterior.get)
    if best == "revolute":
        a = s.parameters["alpha0"]
        assert a["unit"] == "rad" and a["period"] == pytest.approx(2 * np.pi)
        assert a["hdi_lo"] <= a["map"] <= a["hdi_hi"] and "alpha0 [rad]" in s.text

    def flag(self, state):
        return np.array([False, True])

    monkeypatch.setattr(ParticleBank, "unreliable", flag)
    s = ident.summary()
    assert s.unreliable == {"free": False, "revolute": True} and not s.identified
    assert "revolute" in s.text and "[unreliable]" in s.text
    assert "the evidence of revolute is unreliable" in s.verdict


class _Check:
    """What ``verdict_of`` reads of a ``ModelCheck``: χ², its p-values and the PIT values
    (T, 2) its rule tests."""

    def __init__(self, chi2, dof, p_value, pit_p_value, pit):
        self.chi2, self.dof, self.p_value, self.pit_p_value = chi2, dof, p_value, pit_p_value
        self.pit = np.asarray(pit, float)
        self.residuals = np.zeros_like(self.pit)


def test_summary_follows_identifys_rule_on_a_constructed_state(run, monkeypatch):
    """No compile, nothing stubbed in the bank: the identifier's own state with every
    cloud's smallest reweighting ESS set to n, then the revolute cloud's to 0.5 of 100
    particles (a collapse) —
    ``ParticleBank.unreliable`` flags it in the table, the flags and the verdict; and with
    the model-quality check replaced by a passing one and by a failing one (the sinusoid
    of test_identify: χ² = 0.8 on 64 dof, PIT p = 4.3e-12, its PIT on one side: a misfit
    by the one-sided rule of issue #24 item 3, where the old rule said "does not pass")
    the claim follows identify's rule: "identified" only when the lower bound clears 0.95,
    the check passes and no evidence is unreliable; a failing check of the one checked
    type: "no hypothesis explains the log"."""
    import jax.numpy as jnp

    import mechppl.app.identifier_readout as mr
    import mechppl.app.identify as mi

    ident = run["ident"]
    # every cloud healthy to begin with (a 100-particle run's ESS sits below the default
    # floor of 20 at the chapter-5 noise): the smallest reweighting ESS set to n
    full = [tp._replace(min_ess=jnp.asarray(100.0, tp.min_ess.dtype)) for tp in ident._state.types]
    st = ident._state._replace(types=tuple(full))
    monkeypatch.setattr(ident, "_state", st)
    n = ident.n_steps
    good = _Check(10.0, 2 * n, 0.5, 0.5, np.linspace(0.03, 0.97, 2 * n).reshape(n, 2))
    monkeypatch.setattr(mr, "model_check", lambda *a, **kw: good)
    s = ident.summary(check=True)
    best = max(s.posterior, key=s.posterior.get)
    assert s.checks == {best: good} and not any(s.unreliable.values())
    assert s.identified is (s.lo[best] >= mi.IDENTIFIED_LEVEL)
    assert s.verdict.startswith("identified:" if s.identified else "leading:")
    # the sinusoid's PIT on one side (x in [0.2, 0.4]): a misfit by the one-sided rule
    side = np.stack([np.linspace(0.2, 0.4, 32), np.linspace(0.45, 0.55, 32)], 1)
    flagged = _Check(0.8, 64, 1.0, 4.3e-12, side)
    monkeypatch.setattr(mr, "model_check", lambda *a, **kw: flagged)
    s = ident.summary(check=True)
    assert not s.explained and not s.identified
    assert s.verdict.startswith("no hypothesis explains the log: the one checked type fails")
    k = ident.filter.hypothesis_names.index("revolute")
    tp = st.types[k]
    types = list(st.types)
    types[k] = tp._replace(min_ess=jnp.asarray(0.5, tp.min_ess.dtype))
    monkeypatch.setattr(ident, "_state", st._replace(types=tuple(types)))
    monkeypatch.setattr(mr, "model_check", lambda *a, **kw: good)
    s = ident.summary(check=True)
    assert s.unreliable == {"free": False, "revolute": True} and not s.identified
    row = next(ln for ln in s.text.splitlines() if ln.startswith("revolute"))
    assert row.endswith("[unreliable]") and "the evidence of revolute is unreliable" in s.verdict


@pytest.mark.slow  # the model-quality check's scan: one more compile
def test_summary_with_the_check_follows_identifys_rule(run):
    from mechppl.app.identify import IDENTIFIED_LEVEL, check_passes

    ident = run["ident"]
    key = ident.key
    s = ident.summary(check=True)
    assert np.array_equal(ident.key, key)  # a folded key: nothing that follows changes
    best = max(s.posterior, key=s.posterior.get)
    assert list(s.checks) == [best]
    claim = (
        s.lo[best] >= IDENTIFIED_LEVEL
        and check_passes(s.checks[best])
        and not any(s.unreliable.values())
    )
    assert s.identified is claim and s.verdict.startswith("identified:") is claim
    assert s.checks[best].dof == 2 * ident.n_steps


def test_predict_is_a_pure_read_out(run):
    pred = run["pred"]
    assert pred.mean.shape == (3, 2) and pred.cov.shape == (3, 2, 2)
    assert pred.nominal.shape == (3, 2, 2) and pred.hypotheses == ("free", "revolute")
    assert np.all(np.linalg.eigvalsh(pred.cov) > 0)
    # predicting does not advance the key, and the same key gives the same draws
    ident = mp.Identifier.load(run["path"])
    again = ident.predict([[0.12, 0.0], [0.0, 0.12], [-0.06, 0.06]])
    assert np.array_equal(ident.key, run["ident"].key)
    assert np.array_equal(again.mean, pred.mean) and np.array_equal(again.cov, pred.cov)
    # the nominal predictions are the filter's own
    nom = ident.filter.nominal_observations(ident.state, np.array([0.12, 0.0], np.float32))
    np.testing.assert_array_equal(pred.nominal[0], np.asarray(nom, float))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda i: i.update([0.2, 0.0], [0.1, 0.0]), "outside the workspace"),
        (lambda i: i.update([0.1, 0.0], [np.nan, 0.0]), "NaN"),
        (lambda i: i.update([0.1, 0.0, 0.0], [0.1, 0.0]), "shape"),
        (lambda i: i.update("a", [0.1, 0.0]), "two numbers"),
        (lambda i: i.propose_action([np.inf, 0]), "NaN or infinite"),
        (lambda i: i.predict(np.zeros((0, 2))), "shape"),
        (lambda i: i.predict([[0.1, np.nan]]), "NaN"),
        (lambda i: i.predict([0.1, 0.0], num_samples=1), "at least 2"),
        (lambda i: i.save("/proc/x.npz"), "cannot write"),
    ],
)
def test_bad_calls_are_value_errors(run, call, match):
    with pytest.raises(ValueError, match=match):
        call(run["copy"])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"seed": -1}, "seed"),
        ({"seed": 2**32}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"strategy": "nope"}, "unknown strategy"),
        ({"filter": "nope"}, "unknown filter"),
        ({"action_set": "diagonal"}, "unknown action set"),
        ({"k": 0}, "k must be"),
        ({"key": np.zeros(3, np.uint32)}, "key must be"),
    ],
)
def test_bad_construction_is_a_value_error(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        mp.Identifier(**{"filter": "particle", **kwargs})


def test_filter_configs_round_trip_and_refuse_what_they_cannot_record():
    from mechppl.app.identify import make_filter
    from mechppl.inference import QuadratureFilter
    from mechppl.models import Controller

    bank = make_filter("particle", **OPTS)
    assert filter_from_config(json.loads(json.dumps(filter_config(bank)))) == bank
    quad = QuadratureFilter(("free", "prismatic"), nodes=16)
    assert filter_from_config(json.loads(json.dumps(filter_config(quad)))) == quad
    with pytest.raises(ValueError, match="cannot record"):
        filter_config(dataclasses.replace(bank, controller=Controller(0.01, 50)))
    with pytest.raises(ValueError, match="can save a ParticleBank"):
        filter_config(object())


def test_key_argument_is_the_seed(run):
    a = mp.Identifier("particle", seed=9, **OPTS)
    b = mp.Identifier("particle", key=jax.random.PRNGKey(9), **OPTS)
    c = mp.Identifier("particle", key=jax.random.key(9), **OPTS)
    assert np.array_equal(a.key, b.key) and np.array_equal(a.key, c.key)
    assert all(np.array_equal(x, y) for x, y in zip(_leaves(a), _leaves(c), strict=True))


# --- fuzzing the saved file ------------------------------------------------------------

SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _members(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _write(path, members):
    with zipfile.ZipFile(path, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)


def _load_or_value_error(path):
    try:
        return mp.Identifier.load(path)
    except ValueError as err:
        msg = str(err)
        assert msg.startswith("identifier file ") and "\n" not in msg, msg
        return None


@SETTINGS
@given(data=st.data())
def test_fuzz_corrupt_bytes(run, tmp_path_factory, data):
    raw = bytearray(Path(run["path"]).read_bytes())
    how = data.draw(st.sampled_from(["flip", "truncate", "garbage"]))
    if how == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] ^= data.draw(st.integers(1, 255))
    elif how == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    else:
        raw = bytearray(data.draw(st.binary(max_size=300)))
    path = tmp_path_factory.mktemp("fz") / "x.npz"
    path.write_bytes(bytes(raw))
    _load_or_value_error(path)


JSON_VALUES = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(10**12), 10**12),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
    ),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
    max_leaves=6,
)
META_PATHS = [
    ("format",),
    ("format_version",),
    ("mechppl_version",),
    ("strategy",),
    ("action_set",),
    ("k",),
    ("over",),
    ("n_steps",),
    ("filter",),
    ("filter", "kind"),
    ("filter", "types"),
    ("filter", "n_particles"),
    ("filter", "noise"),
    ("filter", "resampling"),
    ("filter", "ess_threshold"),
    ("filter", "type_prior"),
    ("filter", "observation"),
    ("filter", "dtype"),
]


@SETTINGS
@given(where=st.sampled_from(META_PATHS), value=JSON_VALUES, delete=st.booleans())
def test_fuzz_meta_json(run, tmp_path_factory, where, value, delete):
    members = _members(run["path"])
    meta = json.loads(members["meta.json"])
    node = meta
    for k in where[:-1]:
        node = node[k]
    if delete:
        node.pop(where[-1], None)
    else:
        node[where[-1]] = value
    members["meta.json"] = json.dumps(meta).encode()
    path = tmp_path_factory.mktemp("fz") / "x.npz"
    _write(path, members)
    with warnings.catch_warnings():  # another mechppl_version string only warns
        warnings.simplefilter("ignore", UserWarning)
        got = _load_or_value_error(path)
    if got is not None:  # a harmless change: the saved state, exactly
        assert got.n_steps == 5 and np.array_equal(got.key, _saved_key(run))


def _saved_key(run):
    return np.lib.format.read_array(io.BytesIO(_members(run["path"])["key.npy"]))


ARRAYS = st.one_of(
    st.sampled_from(
        [
            np.zeros(3),
            np.full((2,), np.nan),
            np.zeros((2, 2), np.int64),
            np.array([-1, 5], np.int32),
            np.zeros((), np.float32),
            np.array(["a", "b"]),
            np.full((100, 2), np.inf, np.float32),
        ]
    ),
    st.integers(0, 3).flatmap(
        lambda nd: st.lists(st.integers(0, 4), min_size=nd, max_size=nd).map(
            lambda shape: np.zeros(tuple(shape), np.float32)
        )
    ),
)


@SETTINGS
@given(data=st.data(), value=ARRAYS)
def test_fuzz_array_members(run, tmp_path_factory, data, value):
    members = _members(run["path"])
    names = sorted(n for n in members if n.endswith(".npy"))
    name = data.draw(st.sampled_from(names + ["extra.npy", "drop"]))
    if name == "drop":
        del members[data.draw(st.sampled_from(names))]
    else:
        buf = io.BytesIO()
        np.lib.format.write_array(buf, value, allow_pickle=False)
        members[name] = buf.getvalue()
    path = tmp_path_factory.mktemp("fz") / "x.npz"
    _write(path, members)
    got = _load_or_value_error(path)
    assert got is None or name != "drop"


def test_a_pickled_member_is_refused(run, tmp_path):
    members = _members(run["path"])
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    members["position.npy"] = buf.getvalue()
    _write(tmp_path / "p.npz", members)
    with pytest.raises(ValueError, match="identifier file"):
        mp.Identifier.load(tmp_path / "p.npz")
    meta = json.loads(_members(run["path"])["meta.json"])
    assert meta["format"] == FORMAT and meta["mechppl_version"] == mp.__version__
    assert meta["filter"]["types"] == ["free", "revolute"]


def test_a_force_filter_is_refused_by_name():
    """The Identifier does not take forces yet (issue #24 item 2): refused at construction,
    naming what does, rather than failing at the first push or saving without the force
    (filter_config refuses it too)."""
    from mechppl.app.identify import make_filter
    from mechppl.models.force import GripperForce

    filt = make_filter(
        types=("fixed", "prismatic"), n_particles=10, force=GripperForce(2000.0, 20.0, 0.5)
    )
    with pytest.raises(ValueError, match="does not take the gripper's force yet.*--force-sigma"):
        mp.Identifier(filt, cache=False)
    with pytest.raises(ValueError, match="cannot record"):
        filter_config(filt)
