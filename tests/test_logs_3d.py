"""3-D robot logs (issue #23 item 7, docs/logs.md "3-D logs"): ``target_z``/``obs_z``, the
optional orientation quaternion ``obs_qw..obs_qz``, their checks and the round trip. NumPy
only (no program is compiled); planar logs are tests/test_logs.py's."""

import json

import numpy as np
import pytest

from mechppl.domain import parse_targets
from mechppl.logs import (
    COLUMNS_3D,
    QUAT_TOL,
    QUATERNION_COLUMNS,
    START_TOLERANCE,
    RobotLog,
    check_log,
    check_quaternion,
    format_log,
    parse_csv,
    parse_json,
    read_log,
    write_log,
)

RNG = np.random.default_rng(7)
TG = np.round(RNG.uniform(-0.12, 0.12, (6, 3)), 3)
OB = TG * 0.5 + RNG.normal(0, 0.01, (6, 3))
#: random unit quaternions (w, x, y, z), w ≥ 0
_Q = RNG.normal(size=(6, 4))
Q = _Q / np.linalg.norm(_Q, axis=1, keepdims=True) * np.sign(_Q[:, :1])


def _csv(cols, rows) -> str:
    return ",".join(cols) + "\n" + "".join(",".join(repr(float(v)) for v in r) + "\n" for r in rows)


def test_a_3d_log_reads_round_trips_and_keeps_its_numbers(tmp_path):
    text = _csv(COLUMNS_3D, np.hstack([TG, OB]))
    log = parse_csv(text, "a.csv")
    assert log.dim == 3 and log.orientations is None and log.times is None
    np.testing.assert_array_equal(log.targets, TG)
    np.testing.assert_array_equal(log.observations, OB)
    for name in ("b.csv", "b.json"):
        back = read_log(write_log(tmp_path / name, log, comments=["made here"]))
        np.testing.assert_array_equal(back.targets, TG)  # repr: the floats exactly
        np.testing.assert_array_equal(back.observations, OB)
        assert back.dim == 3 and back.orientations is None
    # the columns in any order and case; the header written is the documented one
    shuffled = parse_csv(_csv([c.upper() for c in COLUMNS_3D[::-1]], np.hstack([TG, OB])[:, ::-1]))
    np.testing.assert_array_equal(shuffled.targets, TG)
    assert format_log(log).splitlines()[0] == "target_x,target_y,target_z,obs_x,obs_y,obs_z"


def test_orientations_are_read_checked_carried_and_written_back(tmp_path):
    cols = (*COLUMNS_3D, *QUATERNION_COLUMNS, "t")
    rows = np.hstack([TG, OB, Q, np.arange(6.0)[:, None]])
    log = parse_csv(_csv(cols, rows))
    np.testing.assert_array_equal(log.orientations, Q)
    np.testing.assert_array_equal(log.times, np.arange(6.0))
    assert format_log(log).splitlines()[0] == ",".join(cols)
    for name in ("q.csv", "q.json"):
        back = read_log(write_log(tmp_path / name, log))
        np.testing.assert_array_equal(back.orientations, Q)
        fmt = name.split(".")[1]
        assert format_log(back, fmt) == format_log(log, fmt)  # byte for byte
    # a planar log may carry them too (obs_x, obs_y, then the quaternion)
    flat = parse_csv(
        _csv(
            ("target_x", "target_y", "obs_x", "obs_y", *QUATERNION_COLUMNS),
            rows[:, [0, 1, 3, 4, 6, 7, 8, 9]],
        )
    )
    assert flat.dim == 2 and flat.orientations.shape == (6, 4)
    # within QUAT_TOL a quaternion is kept as given (not renormalised)
    q = np.array([1.0 + 0.9 * QUAT_TOL, 0.0, 0.0, 0.0])
    kept = parse_csv(_csv(cols[:10], np.hstack([TG[:1], OB[:1], q[None]])))
    assert kept.orientations[0, 0] == q[0]


def test_the_tolerance_is_the_pose_models():
    from mechppl.models.pose import QUAT_TOL as POSE_TOL

    assert QUAT_TOL == POSE_TOL == 1e-3


H3 = ",".join(COLUMNS_3D)
GOOD3 = "0.1,0,0.05,0.05,0,0.02"
HQ = H3 + "," + ",".join(QUATERNION_COLUMNS)


@pytest.mark.parametrize(
    "text, needles",
    [
        (
            "target_x,target_y,target_z,obs_x,obs_y\n0.1,0,0,0.05,0\n",
            ["line 1", "target_z without obs_z", "both"],
        ),
        ("target_x,target_y,obs_x,obs_y,obs_z\n0.1,0,0.05,0,0\n", ["obs_z without target_z"]),
        (H3 + ",obs_qw,obs_qx,obs_qy\n" + GOOD3 + ",1,0,0\n", ["all four", "missing obs_qz"]),
        (H3 + ",obs_qx\n" + GOOD3 + ",0\n", ["missing obs_qw, obs_qy, obs_qz"]),
        (
            HQ + "\n" + GOOD3 + ",1,0,0,0\n" + GOOD3 + ",1,nan,0,0\n",
            ["line 3 (row 2)", "obs_qx", "not finite"],
        ),
        (
            HQ + "\n" + GOOD3 + ",1.01,0,0,0\n",
            ["line 2 (row 1)", "obs_qw, obs_qx", "length 1.01", "0.001"],
        ),
        (HQ + "\n" + GOOD3 + ",0,0,0,0\n", ["row 1", "length 0", "unit quaternion"]),
        (
            H3 + "\n" + "0.1,0,0.2,0.05,0,0.02\n",
            ["row 1", "column target_z", "(0.1, 0, 0.2)", "box [-0.15, 0.15]^2 x [-0.15, 0.15]"],
        ),
        (H3 + "\n" + GOOD3 + "\n" + "0,0,0,0,0,-12\n", ["row 2", "column obs_z", "beyond ±10 m"]),
        (
            H3 + "\n" + "0.1,0,0.1,0.05,0,0.5\n",
            ["row 1", "columns obs_x, obs_y, obs_z", "start frame", "(0.05, 0, 0.5)"],
        ),
        (H3 + "\n" + GOOD3 + ",1\n", ["row 1", "7 field(s)"]),
        (
            "target_x,target_y,target_z,obs_x,obs_y,obs_z,obs_w\n",
            ["unknown column 'obs_w'", "obs_qw"],
        ),
    ],
)
def test_bad_3d_csv_is_one_line_naming_row_and_column(text, needles):
    with pytest.raises(ValueError) as e:
        parse_csv(text, "r.csv")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("r.csv")
    for n in needles:
        assert n in msg, msg


ROW3 = dict(zip(COLUMNS_3D, (0.1, 0.0, 0.05, 0.05, 0.0, 0.02), strict=True))
ROWQ = ROW3 | dict(zip(QUATERNION_COLUMNS, (1.0, 0.0, 0.0, 0.0), strict=True))


@pytest.mark.parametrize(
    "rows, needles",
    [
        (
            [ROW3, {k: v for k, v in ROW3.items() if "_z" not in k}],
            ["row 2", "target_z, obs_z", "every row or in none"],
        ),
        ([ROW3, ROWQ], ["row 2", "obs_qw, obs_qx", "every row or in none"]),
        ([ROWQ, {k: v for k, v in ROWQ.items() if k != "obs_qy"}], ["row 2", "missing obs_qy"]),
        ([ROWQ | {"obs_qz": "0"}], ["row 1", "obs_qz", "the string"]),
        ([ROWQ | {"obs_qw": 0.5}], ["row 1", "length 0.5"]),
    ],
)
def test_bad_3d_json_is_one_line_naming_the_row(rows, needles):
    with pytest.raises(ValueError) as e:
        parse_json(json.dumps(rows), "r.json")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("r.json")
    for n in needles:
        assert n in msg, msg


def test_start_frame_in_3d_allows_noise_up_to_the_tolerance():
    tg = np.array([[0.0, 0.0, 0.12]])
    edge = 0.12 + START_TOLERANCE  # ‖o − t‖ ≤ ‖t‖ + tol, along z
    ok, bad = (np.array([[0.0, 0.0, 0.12 - edge + s]]) for s in (1e-6, -1e-6))
    check_log(RobotLog(tg, ok))
    with pytest.raises(ValueError, match="start frame"):
        check_log(RobotLog(tg, bad))


def test_check_log_refuses_mismatched_arrays():
    for tg, ob, q, needle in [
        (TG, OB[:, :2], None, "(T, 3) in 3-D"),
        (TG[:, :1], OB[:, :1], None, "(T, 2)"),
        (TG, OB, Q[:, :3], "orientations must have shape (6, 4)"),
    ]:
        with pytest.raises(ValueError, match=needle.replace("(", r"\(").replace(")", r"\)")):
            check_log(RobotLog(tg, ob, None, "x", q))


def test_check_quaternion_and_3d_targets():
    np.testing.assert_array_equal(check_quaternion([1, 0, 0, 0]), [1.0, 0, 0, 0])
    for q, needle in [
        ((1, 0, 0), r"shape \(4,\)"),
        ((1, 0, 0, np.nan), "NaN"),
        ((2, 0, 0, 0), "length 2"),
    ]:
        with pytest.raises(ValueError, match=needle):
            check_quaternion(q)
    np.testing.assert_array_equal(
        parse_targets("0.1,0,-0.1; 0,0.05,0.12", 3), [[0.1, 0, -0.1], [0, 0.05, 0.12]]
    )
    e24 = parse_targets("eval24", 3)
    assert e24.shape == (24, 3) and not e24[:, 2].any()
    np.testing.assert_array_equal(e24[:, :2], parse_targets("eval24"))
    for text, needle in [("0.1,0", "three numbers"), ("0,0,0.2", "outside the workspace")]:
        with pytest.raises(ValueError, match=needle):
            parse_targets(text, 3)
