"""``Identifier.load`` checks the saved state as data (docs/logs.md "Saved identifiers"):
every leaf finite where it must be and inside its physical bound, log evidences finite
under a Gaussian observation model, the posterior a distribution, and the state tied by a
digest to the filter configuration in meta.json (σ, prior, hypotheses). Fresh identifiers
(no update: nothing to compile but the posterior) keep the file cheap."""

import io
import json
import zipfile

import numpy as np
import pytest

import mechppl as mp


def _members(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def _write(path, members):
    with zipfile.ZipFile(path, "w") as z:
        for n, b in members.items():
            z.writestr(n, b)


def _npy(a):
    buf = io.BytesIO()
    np.lib.format.write_array(buf, a, allow_pickle=False)
    return buf.getvalue()


def _leaf_index(meta_path, ident, wanted):
    import jax

    for i, (p, _) in enumerate(jax.tree_util.tree_flatten_with_path(ident.state)[0]):
        if jax.tree_util.keystr(p) == wanted:
            return i
    raise AssertionError(wanted)


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    ident = mp.Identifier("particle", types=("free", "revolute"), n_particles=20, seed=1)
    path = ident.save(tmp_path_factory.mktemp("state") / "b.npz")
    return ident, path


def test_every_filter_kind_saves_and_loads(tmp_path):
    for f, kw in (("grid", {}), ("quadrature", {}), ("particle", {"n_particles": 8})):
        ident = mp.Identifier(f, seed=0, **kw)
        again = mp.Identifier.load(ident.save(tmp_path / f"{f}.npz"))
        assert again.posterior() == ident.posterior()
        meta = json.loads(_members(tmp_path / f"{f}.npz")["meta.json"])
        assert len(meta["digest"]) == 64


@pytest.mark.parametrize(
    "leaf, value, words",
    [
        (".types[1].theta", -np.inf, "beyond ±10"),  # accepted today
        (".types[1].theta", 1e30, "beyond ±10"),  # accepted today
        (".types[0].x", 11.0, "beyond ±10"),
        (".types[1].log_z", -np.inf, "log evidence -inf"),  # accepted today: 0.5/0.5 forever
        (".types[0].log_w", 0.5, "above 0"),
        (".types[0].ess", -1.0, "effective sample size"),
    ],
)
def test_a_state_leaf_outside_its_bound_is_refused(bank, tmp_path, leaf, value, words):
    ident, path = bank
    i = _leaf_index(None, ident, leaf)
    members = _members(path)
    a = np.lib.format.read_array(io.BytesIO(members[f"state_{i}.npy"])).copy()
    a.flat[0] = value
    members[f"state_{i}.npy"] = _npy(a)
    _write(tmp_path / "t.npz", members)
    with pytest.raises(ValueError, match=f"identifier file .*{leaf[1:6]}") as e:
        mp.Identifier.load(tmp_path / "t.npz")
    assert words in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "edit",
    [
        # another sigma_obs, consistently in both places (accepted today)
        lambda f: (f["noise"].__setitem__(1, 0.05), f["observation"].__setitem__("sigma", 0.05)),
        lambda f: f["noise"].__setitem__(0, 0.2),  # another sigma_trans
        lambda f: f.__setitem__("type_prior", [0.9, 0.1]),
    ],
)
def test_a_meta_json_of_another_filter_is_refused(bank, tmp_path, edit):
    """The meta rebuilds a valid filter, but not the one that computed the state."""
    _, path = bank
    members = _members(path)
    meta = json.loads(members["meta.json"])
    edit(meta["filter"])
    members["meta.json"] = json.dumps(meta).encode()
    _write(tmp_path / "m.npz", members)
    with pytest.raises(ValueError, match="does not match meta.json's filter"):
        mp.Identifier.load(tmp_path / "m.npz")


def test_the_saved_file_itself_loads_and_the_harmless_edits_still_do(bank, tmp_path):
    ident, path = bank
    assert mp.Identifier.load(path).posterior() == ident.posterior()
    members = _members(path)
    meta = json.loads(members["meta.json"])
    meta["strategy"], meta["k"] = "entropy", 3  # how to continue, not what was computed
    members["meta.json"] = json.dumps(meta).encode()
    _write(tmp_path / "h.npz", members)
    again = mp.Identifier.load(tmp_path / "h.npz")
    assert again.strategy == "entropy" and again.k == 3
