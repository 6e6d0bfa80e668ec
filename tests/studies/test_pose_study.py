"""A study's orientation keys (issue #23, the pose wiring): ``filter.orientation_sigma_deg``
and ``world.orientation_sigma_deg`` build a bank that observes the grasp's orientation and
worlds that report it; one without the other is a ConfigError naming both keys; neither
(the default) is the position-only study."""

from __future__ import annotations

import pytest

TEXT = """strategies = ["random"]
[study]
name = "pose"
[hypotheses]
types = ["mechppl.models.spatial:FIXED_3D", "mechppl.models.spatial:REVOLUTE_3D"]
[filter]
kind = "particle"
n_particles = 10
FILTER
[world]
WORLD
[actions]
set = "relative-3d"
[truth]
mechanisms = [{type = "mechppl.models.spatial:REVOLUTE_3D", explicit = {pivot = [0.0, 0.2, 0.0], axis = [1.0, 0.0, 0.0]}}]
[run]
trials = 1
steps = 2
"""  # noqa: E501


def _write(tmp_path, f, w):
    path = tmp_path / "s.toml"
    path.write_text(TEXT.replace("FILTER", f).replace("WORLD", w))
    return path


def test_orientation_keys_build_and_refuse(tmp_path):
    from mechppl.models.pose import Pose
    from mechppl.studies.build import validate
    from mechppl.studies.config import ConfigError

    key = "orientation_sigma_deg = 5.0"
    _, _, built = validate(_write(tmp_path, key, key))
    assert built.filt.orientation_sigma_deg == pytest.approx(5.0)
    assert built.filt.obs_dim == 7
    obs = built.worlds[0].observation
    assert isinstance(obs, Pose) and obs.sigma_deg == pytest.approx(5.0)
    _, _, plain = validate(_write(tmp_path, "", ""))
    assert plain.filt.orientation_sigma_deg is None and plain.filt.obs_dim == 3
    assert not isinstance(plain.worlds[0].observation, Pose)
    for f, w in ((key, ""), ("", key)):
        with pytest.raises(ConfigError, match="world.orientation_sigma_deg and filter"):
            validate(_write(tmp_path, f, w))


def test_a_pose_study_writes_the_orientation_to_its_dataset(tmp_path):
    """A study that observes the orientation runs to results.nc: ``observation`` keeps the
    positions (…, 3) and ``observed_orientation`` the unit quaternions (…, 4) (wxyz) — a
    30-minute study used to fail here, after its last batch, on the (…, 7) observations."""
    import numpy as np
    import xarray as xr

    from mechppl.cli import main

    key = "orientation_sigma_deg = 5.0"
    path = _write(tmp_path, key, key)
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--quiet"]) == 0
    with xr.open_dataset(out / "results.nc") as ds:
        assert ds["observation"].sizes["xy"] == 3
        q = ds["observed_orientation"].transpose(..., "wxyz").values
        assert q.shape[-1] == 4 and list(ds["wxyz"].values) == ["w", "x", "y", "z"]
        np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-5)
        assert ds["observed_orientation"].attrs["units"] == "1"


def test_dataset_splits_positions_and_quaternions(tmp_path):
    """``to_dataset`` on batch results whose observations are (…, 3 + 4), made up here
    (no run): ``observation`` the positions, ``observed_orientation`` the quaternions with
    their own ``wxyz`` dimension; a position-only study has neither extra."""
    import numpy as np

    from mechppl.studies.build import validate
    from mechppl.studies.dataset import to_dataset
    from mechppl.studies.runner import Batch

    key = "orientation_sigma_deg = 5.0"
    cfg, text, built = validate(_write(tmp_path, key, key))
    rng = np.random.default_rng(0)
    T, H, A = 2, 2, 18
    q = rng.normal(size=(1, 1, T, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    pos = rng.normal(size=(1, 1, T, 3))

    def results(obs):
        return {
            Batch(0, 0, 1): {
                "posterior": np.full((1, 1, T + 1, H), 0.5),
                "log_evidence": np.zeros((1, 1, T + 1, H)),
                "targets": pos,
                "action": np.zeros((1, 1, T), np.int32),
                "valid": np.ones((1, 1, T, A), bool),
                "observations": obs,
                "true_handles": pos,
            }
        }

    ds = to_dataset(
        cfg, built, results(np.concatenate([pos, q], -1)), config_text=text, version="t"
    )
    np.testing.assert_array_equal(ds["observation"].values[0], pos)
    np.testing.assert_array_equal(ds["observed_orientation"].values[0], q)
    assert list(ds["wxyz"].values) == ["w", "x", "y", "z"]
    plain = to_dataset(cfg, built, results(pos), config_text=text, version="t")
    assert "observed_orientation" not in plain and "wxyz" not in plain.dims
