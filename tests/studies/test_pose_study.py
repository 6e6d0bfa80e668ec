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
