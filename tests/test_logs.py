"""Recorded robot logs (mechppl.logs): the format, its checks, exact round trips, and
Hypothesis fuzzing — every malformed CSV or JSON log is one ``ValueError`` naming the row
and column, never another exception. Pure NumPy (no JAX): fast."""

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechppl.logs import (
    COLUMNS,
    START_TOLERANCE,
    RobotLog,
    format_log,
    parse_csv,
    parse_json,
    read_log,
    write_log,
)

SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
HEADER = ",".join(COLUMNS)
GOOD = np.array([[0.12, 0.0, 0.05, -0.03], [0.12, 0.12, 0.1, 0.02], [-0.06, 0.06, -0.01, 0.04]])


def _csv(rows, header=HEADER):
    return header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n"


def test_csv_reads_columns_in_any_order_with_comments_and_time():
    text = "# from the robot\n\nobs_y, obs_x ,TARGET_X,target_y,t\n-0.03,0.05,0.12,0,0.5\n"
    log = parse_csv(text, "r.csv")
    assert log.targets.tolist() == [[0.12, 0.0]]
    assert log.observations.tolist() == [[0.05, -0.03]]
    assert log.times.tolist() == [0.5]
    assert log.n_steps == 1


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_write_then_read_is_exact(tmp_path, fmt):
    rng = np.random.default_rng(0)
    tg = rng.uniform(-0.15, 0.15, (7, 2))
    ob = tg * rng.uniform(0.2, 0.9, (7, 1)) + rng.normal(0, 0.01, (7, 2))
    times = np.cumsum(rng.uniform(0.1, 1.0, 7))
    for t in (None, times):
        path = tmp_path / f"log.{fmt}"
        write_log(path, RobotLog(tg, ob, t), comments=["a note", "two\nlines"])
        back = read_log(path)
        assert np.array_equal(back.targets, tg) and np.array_equal(back.observations, ob)
        assert (back.times is None) == (t is None)
        if t is not None:
            assert np.array_equal(back.times, t)
        assert not list(tmp_path.glob(".*tmp*"))  # atomic: no temporary left


@pytest.mark.parametrize(
    "text, needles",
    [
        ("", ["no header row"]),
        ("target_x,target_y,obs_x\n0.1,0,0.1\n", ["missing column obs_y"]),
        (HEADER + ",force\n0.1,0,0.05,0,1\n", ["unknown column 'force'"]),
        (HEADER + ",obs_x\n0.1,0,0.05,0,1\n", ["column obs_x appears twice"]),
        (HEADER + "\n", ["no rows"]),
        (_csv([[0.1, 0, "abc", 0]]), ["line 2 (row 1)", "column obs_x", "'abc' is not a number"]),
        (_csv([[0.1, 0, 0.05, 0], [0.1, 0, 0.05, "nan"]]), ["line 3 (row 2)", "column obs_y"]),
        (_csv([[0.1, 0, 0.05, 0], [0.1, "inf", 0.05, 0]]), ["row 2", "column target_y"]),
        (_csv([[0.1, 0, 0.05, 0], [0.1, "", 0.05, 0]]), ["row 2", "target_y", "empty cell"]),
        (_csv([[0.1, 0, 0.05, 0], [0.2, 0, 0.05, 0]]), ["row 2", "target_x", "workspace"]),
        (_csv([[120, 0, 50, 0]]), ["row 1", "target_x", "workspace"]),
        (_csv([[0.1, 0, 0.6, 0.4]]), ["row 1", "first observed position", "start frame"]),
        (_csv([[0.1, 0, 0.05, 0], [0.1, 0, 0.05]]), ["row 2", "3 field(s)"]),
        (
            "t," + HEADER + "\n1,0.1,0,0.05,0\n0.5,0.1,0,0.05,0\n",
            ["row 2", "column t", "time goes backwards"],
        ),
        ('target_x,target_y,obs_x,obs_y\n"0.1,0,0,0\n', ["malformed CSV"]),
        ("\x00" + HEADER, ["not a text file"]),
    ],
)
def test_bad_csv_is_one_line_naming_row_and_column(text, needles):
    with pytest.raises(ValueError) as e:
        parse_csv(text, "r.csv")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("r.csv")
    for n in needles:
        assert n in msg, msg


ROW = {"target_x": 0.1, "target_y": 0.0, "obs_x": 0.05, "obs_y": 0.0}


@pytest.mark.parametrize(
    "text, needles",
    [
        ("[", ["not valid JSON"]),
        ("[" * 100_000, ["nested too deeply"]),
        ("{}", ['no "rows"']),
        ("3", ["list of row objects"]),
        ("[]", ["no rows"]),
        ("[1]", ["row 1", "got a JSON int"]),
        (json.dumps([ROW, {**ROW, "obs_x": "0.1"}]), ["row 2", "obs_x", "the string"]),
        (json.dumps([ROW, {**ROW, "obs_x": True}]), ["row 2", "obs_x", "expected a number"]),
        (json.dumps([ROW, {**ROW, "obs_x": None}]), ["row 2", "obs_x"]),
        (json.dumps([ROW, {**ROW, "obs_x": [1]}]), ["row 2", "obs_x", "JSON list"]),
        (json.dumps([{**ROW, "obs_x": math.nan}]), ["row 1", "obs_x", "not finite"]),
        ('[{"target_x": 1' + "0" * 400 + ', "target_y":0,"obs_x":0,"obs_y":0}]', ["row 1"]),
        ('[{"target_x": 1' + "0" * 5000 + ', "target_y":0,"obs_x":0,"obs_y":0}]', ["JSON"]),
        (json.dumps([{k: v for k, v in ROW.items() if k != "obs_y"}]), ["row 1", "missing"]),
        (json.dumps([ROW, {**ROW, "t": 1.0}]), ["row 2", "every row or in none"]),
        (json.dumps({"rows": [{**ROW, "target_x": -0.3}]}), ["row 1", "target_x", "workspace"]),
    ],
)
def test_bad_json_is_one_line_naming_the_row(text, needles):
    with pytest.raises(ValueError) as e:
        parse_json(text, "r.json")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("r.json")
    for n in needles:
        assert n in msg, msg


def test_read_log_file_errors(tmp_path):
    (tmp_path / "a.txt").write_text(_csv(GOOD))
    (tmp_path / "d.csv").mkdir()
    (tmp_path / "b.csv").write_bytes(b"\xff\xfe" + b"\x81" * 10)
    for name, needle in [
        ("a.txt", "unknown format '.txt'"),
        ("none.csv", "no such file"),
        ("d.csv", "a folder"),
        ("b.csv", "not UTF-8"),
    ]:
        with pytest.raises(ValueError, match=needle):
            read_log(tmp_path / name)


def test_start_frame_check_allows_noise_up_to_the_tolerance():
    """The handle starts at the origin and moves toward the target: the first
    observation may be at most |target| + START_TOLERANCE from the first target."""
    tg = np.array([[0.12, 0.0]])
    reach = 0.12
    ok = np.array([[0.12 - (reach + START_TOLERANCE) + 1e-6, 0.0]])
    bad = np.array([[0.12 - (reach + START_TOLERANCE) - 1e-6, 0.0]])
    parse_csv(_csv(np.hstack([tg, ok])))
    with pytest.raises(ValueError, match="start frame"):
        parse_csv(_csv(np.hstack([tg, bad])))


# --- fuzzing -------------------------------------------------------------------------------

CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", " ", "abc", "1e999", "-", "0x1", "1,2", '"', "#", "nan", "0.1.2"]),
    st.text(max_size=6),
)


def _check(fn, text, source):
    """Either a valid log (every value finite, targets in the workspace) or one clean
    ValueError line starting with the source's name."""
    try:
        log = fn(text, source)
    except ValueError as err:
        msg = str(err)
        assert msg.startswith(source) and "\n" not in msg, msg
        return None
    assert np.all(np.isfinite(log.targets)) and np.all(np.isfinite(log.observations))
    assert np.all(np.abs(log.targets) <= 0.15 + 1e-6)
    return log


@SETTINGS
@given(text=st.text(max_size=200))
def test_fuzz_any_text_as_csv_or_json(text):
    _check(parse_csv, text, "f.csv")
    _check(parse_json, text, "f.json")


@SETTINGS
@given(row=st.integers(0, GOOD.shape[0] - 1), col=st.integers(0, 3), cell=CELL)
def test_fuzz_one_bad_cell_in_a_good_csv(row, col, cell):
    rows = [[repr(float(v)) for v in r] for r in GOOD]
    rows[row][col] = cell
    log = _check(parse_csv, _csv(rows), "f.csv")
    if log is None:
        return
    if col == 0 and cell.lstrip().startswith("#"):  # the row became a comment line
        assert log.n_steps == GOOD.shape[0] - 1
        return
    values = np.hstack([log.targets, log.observations])  # a cell that is a valid number
    assert log.n_steps == GOOD.shape[0] and values[row, col] == float(cell)


@SETTINGS
@given(
    row=st.integers(0, GOOD.shape[0] - 1),
    col=st.sampled_from(COLUMNS),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(10**30), 10**30),
        st.booleans(),
        st.none(),
        st.text(max_size=5),
        st.lists(st.integers(), max_size=2),
        st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
    ),
    drop=st.booleans(),
    wrap=st.booleans(),
)
def test_fuzz_one_bad_value_in_a_good_json(row, col, value, drop, wrap):
    rows = [dict(zip(COLUMNS, map(float, r), strict=True)) for r in GOOD]
    if drop:
        del rows[row][col]
    else:
        rows[row][col] = value
    text = json.dumps({"rows": rows} if wrap else rows)
    log = _check(parse_json, text, "f.json")
    if drop:
        assert log is None
    if log is not None:  # a value that happens to be valid is read exactly
        assert isinstance(value, (int, float)) and not isinstance(value, bool)


def test_format_log_is_what_parse_reads():
    log = RobotLog(GOOD[:, :2], GOOD[:, 2:])
    text = format_log(log, "csv", comments=["x"])
    assert text.splitlines()[:2] == ["# x", HEADER]
    assert np.array_equal(parse_csv(text).observations, GOOD[:, 2:])
    assert np.array_equal(parse_json(format_log(log, "json")).targets, GOOD[:, :2])


# ---- values checked as data: a physical bound, and no silently dropped JSON key ----------
@pytest.mark.parametrize("value", ["1e300", "1e39", "-12.5", "10.000001"])
@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_a_position_beyond_10_m_is_refused_naming_row_and_column(fmt, value):
    """1e300 / 1e39 in row 2 passed the reader (then float32 overflow: every log Z -inf);
    docs/logs.md states the bound |x| <= 10 m (MAX_ABS_POSITION)."""
    from mechppl.logs import MAX_ABS_POSITION

    assert MAX_ABS_POSITION == 10.0
    rows = GOOD.tolist()
    if fmt == "csv":
        text = _csv(rows).replace("0.1,0.02", f"{value},0.02")  # row 2, obs_x
        assert value in text
        parse = parse_csv
    else:
        items = [dict(zip(COLUMNS, r, strict=True)) for r in rows]
        items[1]["obs_x"] = float(value)
        text = json.dumps(items)
        parse = parse_json
    with pytest.raises(ValueError, match=r"row 2\)?, column obs_x: .* beyond ±10 m") as e:
        parse(text)
    assert "\n" not in str(e.value)


def test_positions_inside_the_bound_still_read():
    rows = GOOD.copy()
    rows[1, 2:] = [9.999, -9.999]  # far, but a number a robot could report
    log = parse_csv(_csv(rows))
    assert log.observations[1].tolist() == [9.999, -9.999]


def test_a_json_row_with_a_duplicate_key_is_refused_naming_the_row():
    """json.loads keeps the last of two equal keys silently; the CSV reader already
    refuses a repeated column."""
    good = ", ".join(f'"{c}": {v}' for c, v in zip(COLUMNS, GOOD[0], strict=True))
    dup = good + ', "obs_x": 0.9'
    text = f"[{{{good}}}, {{{dup}}}]"
    assert json.loads(text)[1]["obs_x"] == 0.9  # what the old reader used
    with pytest.raises(ValueError, match=r"row 2: key 'obs_x' appears twice"):
        parse_json(text, "d.json")
    with pytest.raises(ValueError, match=r"key 'rows' appears twice"):
        parse_json(f'{{"rows": [{{{good}}}], "rows": [{{{good}}}]}}', "d.json")
    with pytest.raises(ValueError, match=r"row 1: key 'OBS_X' appears twice"):
        parse_json(f'[{{{good}, "OBS_X": 1, "OBS_X": 2}}]', "d.json")
    assert parse_json(f"[{{{good}}}]").n_steps == 1


def test_logs_read_and_check_without_jax():
    """``mechppl.logs`` (reading and checking a robot's log) imports no JAX, as
    ``docs/logs.md`` says (a robot-side script needs NumPy only): run in a subprocess
    where importing jax, jaxlib or numpyro raises."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import sys

        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("jax", "jaxlib", "numpyro"):
                    raise ImportError(name + " is hidden")

        sys.meta_path.insert(0, Block())
        import mechppl
        from mechppl.logs import parse_csv
        log = parse_csv("target_x,target_y,obs_x,obs_y\\n0.1,0,0.09,0.01\\n0,0.1,0.01,0.1\\n")
        assert log.n_steps == 2, log
        assert not [m for m in sys.modules if m.split(".")[0] in ("jax", "numpyro")]
        print("ok", mechppl.__version__)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr
