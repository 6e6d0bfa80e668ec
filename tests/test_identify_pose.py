"""Observed orientation through ``identify``, ``mechppl identify`` and the ``Identifier``
(issue #23; docs/spatial.md, "Orientation through identify and the Identifier"). One small
pose bank (fixed-3d, prismatic-3d, revolute-3d; 150 particles, 2 replicates) on a 6-push
lid log, compiled once for the module."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

import mechppl
from mechppl.app.identify import (
    ORIENTATION_NOTE,
    format_report,
    identify,
    make_filter,
    to_json,
)
from mechppl.app.report import ORIENTATION_USED_NOTE
from mechppl.cli import main
from mechppl.logs import RobotLog, write_log
from mechppl.models.instances_3d import get_spatial_instance
from mechppl.models.noise import Noise
from mechppl.models.pose import Pose
from mechppl.models.world import World

TYPES = ("fixed-3d", "prismatic-3d", "revolute-3d")
OPTS = dict(types=TYPES, n_particles=150, noise=(0.01, 0.01), dim=3)


@pytest.fixture(scope="module")
def lid_log():
    """6 pushes on 3d/lid from the kinematic world with Pose(1 cm, 5°), σ_t = 1 cm."""
    tg = np.random.default_rng(2).uniform(-0.12, 0.12, (6, 3))
    world = World(get_spatial_instance("3d/lid"), Noise(0.01, 0.01), observation=Pose(0.01, 5))
    ob = np.asarray(world.run(jax.random.key(4), tg).observations, float)
    return RobotLog(tg, ob[:, :3], None, "lid3d", ob[:, 3:])


@pytest.fixture(scope="module")
def ident(lid_log):
    filt = make_filter(**OPTS, orientation_sigma_deg=5)
    return identify(lid_log, filt, seed=0, replicates=2, check_top=1)


def test_identify_with_orientation_uses_it_and_says_so(ident):
    """The pose bank takes (T, 7) observations; revolute-3d leads; the report and JSON
    name σ_rot; the check runs in tangent coordinates: 6 coordinates per push."""
    assert ident.filt.orientation_sigma_deg == 5.0
    assert ident.estimates[0].type == "revolute-3d"
    c = ident.checks["revolute-3d"]
    assert c.dof == 6 * 6 and c.residuals.shape == (6, 6)
    rep = format_report(ident)
    assert ORIENTATION_USED_NOTE.format(n=6, sigma=5.0) in rep
    assert "orientation sigma_rot 5°" in rep
    out = json.loads(json.dumps(to_json(ident)))
    assert out["filter"]["orientation_sigma_deg"] == 5.0
    assert "used, sigma_rot = 5°" in out["log"]["orientation"]


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(filter="grid", dim=2, types=None), "grid filter observes handle positions only"),
        (dict(filter="quadrature", dim=2, types=None), "quadrature filter observes handle"),
        (dict(dim=2, types=None), "is for 3-D logs"),
        (dict(noise=None, learned=True), "learned noise .* not built"),
        (dict(orientation_sigma_deg=-1), "positive, finite"),
        (dict(orientation_sigma_deg=float("nan")), "positive, finite"),
        (dict(orientation_sigma_deg=45), "above 30"),
    ],
)
def test_make_filter_refuses_what_cannot_observe_the_orientation(kw, match):
    opts = {**OPTS, "orientation_sigma_deg": 5, **kw}
    if opts.get("filter") in ("grid", "quadrature"):
        opts.pop("n_particles")
    with pytest.raises(ValueError, match=match):
        make_filter(**opts)


def test_a_pose_filter_on_a_log_without_orientations_is_refused(lid_log, ident):
    bare = RobotLog(lid_log.targets, lid_log.observations, None, "bare")
    with pytest.raises(ValueError, match="has no orientations"):
        identify(bare, ident.filt, replicates=2, check_top=0)
    with pytest.raises(ValueError, match="not both"):
        identify(lid_log, ident.filt, orientation_sigma_deg=5)


def test_the_command_line_option_and_its_refusals(lid_log, tmp_path, capsys):
    """Without the option the report says the orientation is not used; with it, that it
    is used with σ_rot; the option on a log without orientations, a planar log, the grid
    filter and learned noise is refused before anything runs."""
    path = write_log(tmp_path / "lid.csv", lid_log)
    base = [
        "identify", str(path), "--types", ",".join(TYPES), "--particles", "150",
        "--replicates", "2", "--check-top", "1", "--no-plot", "--no-cache",
        "--sigma-trans", "0.01", "--sigma-obs", "0.01",
    ]  # fmt: skip
    assert main([*base, "--orientation-sigma-deg", "5"]) == 0
    out = capsys.readouterr().out
    assert ORIENTATION_USED_NOTE.format(n=6, sigma=5.0) in out
    bare = write_log(tmp_path / "bare.csv", RobotLog(lid_log.targets, lid_log.observations))
    planar = write_log(
        tmp_path / "flat.csv",
        RobotLog(lid_log.targets[:, :2] * 0 + 0.05, lid_log.observations[:, :2] * 0 + 0.05),
    )
    for argv, msg in (
        ([*base[:1], str(bare), *base[2:]], "a 3-D log without orientations"),
        (["identify", str(planar), "--no-plot"], "a planar log"),
        ([*base[:1], str(path), "--filter", "grid", "--no-plot"], "grid filter observes"),
        ([*base[:1], str(path), "--noise", "learned", "--no-plot"], "learned noise"),
        ([*base, "--orientation-sigma-deg", "nan"], "positive, finite"),
    ):
        assert main([*argv, "--orientation-sigma-deg", "5"] if "nan" not in argv else argv) == 2
        assert msg in capsys.readouterr().err, argv


def test_without_the_option_the_orientation_is_carried_not_used():
    """A position-only bank's report line says the orientations are not used and how to
    use them; a pose bank's, that they are, with σ_rot; a log without them has none."""
    from mechppl.app.report import orientation_note

    tg = np.full((3, 3), 0.05)
    log = RobotLog(tg, tg, None, "tiny", np.tile([1.0, 0, 0, 0], (3, 1)))

    class _Ident:  # the note reads only the log and the filter
        filt = make_filter(**OPTS)

    _Ident.log = log
    assert orientation_note(_Ident) == ORIENTATION_NOTE.format(n=3)
    _Ident.filt = make_filter(**OPTS, orientation_sigma_deg=5)
    assert orientation_note(_Ident) == ORIENTATION_USED_NOTE.format(n=3, sigma=5.0)
    _Ident.log = RobotLog(tg, tg, None, "tiny")
    assert orientation_note(_Ident) is None
    assert "pass --orientation-sigma-deg" in ORIENTATION_NOTE


def test_a_pose_identifier_round_trips_and_refuses_a_push_without_orientation(lid_log, tmp_path):
    """Identifier(orientation_sigma_deg=5): the pushes' orientations feed the bank (its
    posterior differs from the position-only identifier's on the same key); save/load
    gives the same posterior bit for bit and a filter with σ_rot; a push without an
    orientation is refused."""
    opts = dict(types=TYPES, n_particles=150, noise=(0.01, 0.01), cache=False)
    pose = mechppl.Identifier("particle", "random", seed=1, orientation_sigma_deg=5, **opts)
    flat = mechppl.Identifier("particle", "random", seed=1, **opts)
    for t, o, q in zip(lid_log.targets, lid_log.observations, lid_log.orientations, strict=True):
        pose.update(t, o, orientation=q)
        flat.update(t, o, orientation=q)
    assert pose.filter.orientation_sigma_deg == 5.0 and flat.filter.orientation_sigma_deg is None
    assert pose.posterior() != flat.posterior()
    back = mechppl.Identifier.load(pose.save(tmp_path / "pose.mechppl"), cache=False)
    assert back.filter == pose.filter and back.posterior() == pose.posterior()
    with pytest.raises(ValueError, match="observes the gripper's orientation"):
        pose.update(lid_log.targets[0], lid_log.observations[0])


def test_the_saved_configuration_records_sigma_rot():
    """filter_config of a pose bank records σ_rot (so the state digest covers it) and
    rebuilds the same bank; a position-only bank's configuration has no such key."""
    from mechppl.app.identifier_config import filter_config, filter_from_config

    pose, flat = make_filter(**OPTS, orientation_sigma_deg=5), make_filter(**OPTS)
    cfg = filter_config(pose)
    assert cfg["observation"] == {"model": "gaussian", "sigma": 0.01, "orientation_sigma_deg": 5.0}
    assert filter_from_config(cfg) == pose
    assert "orientation_sigma_deg" not in filter_config(flat)["observation"]


def test_filter_observations_packs_poses_for_a_pose_filter_only():
    from mechppl.app.identify_reads import filter_observations

    pos, q = np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1))
    pose, flat = make_filter(**OPTS, orientation_sigma_deg=5), make_filter(**OPTS)
    assert filter_observations(flat, pos, q) is pos
    np.testing.assert_array_equal(filter_observations(pose, pos, q), np.hstack([pos, q]))
    np.testing.assert_array_equal(filter_observations(pose, pos[0], q[0]), [0, 0, 0, 1, 0, 0, 0])
    with pytest.raises(ValueError, match="the log has none"):
        filter_observations(pose, pos, None)
