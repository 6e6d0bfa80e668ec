"""Docs that run: every ``mechppl ...`` command in README.md and docs/*.md is a command the
CLI accepts (parsed by ``build_parser``: default suite, instant), and docs/studies.md's
example config runs, as written, to ``summary.json`` (slow: ~12 s on 2 cores; it crashed
at ``summarise`` with the old 1 + 1e-9 probability slack)."""

import json
import re
import shlex
from pathlib import Path

import pytest

from mechppl.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _commands():
    """(file, command) for every line of a fenced block that starts with ``mechppl ``,
    comments cut, ``a; b`` split."""
    out = []
    for path in DOCS:
        for block in re.findall(r"```[a-z]*\n(.*?)```", path.read_text(), re.S):
            for line in block.splitlines():
                line = line.split("  #")[0].strip()
                for part in line.split(";"):
                    part = part.strip()
                    if part.startswith("mechppl "):
                        out.append((path.name, part))
                    elif ".venv/bin/mechppl " in part:
                        out.append((path.name, "mechppl " + part.split(".venv/bin/mechppl ")[1]))
    return out


COMMANDS = _commands()


def test_the_docs_have_commands():
    names = {f for f, _ in COMMANDS}
    assert {"README.md", "studies.md", "logs.md"} <= names, names
    assert len(COMMANDS) >= 25


@pytest.mark.parametrize("where, command", COMMANDS, ids=[f"{f}:{c}" for f, c in COMMANDS])
def test_every_documented_command_parses(where, command):
    argv = shlex.split(command)[1:]
    parser = build_parser()
    if argv in (["--version"],) or "--help" in argv:
        with pytest.raises(SystemExit) as e:
            parser.parse_args(argv)
        assert e.value.code == 0
        return
    args = parser.parse_args(argv)  # SystemExit(2) on an unknown option or choice
    assert args is not None


def _example_toml():
    doc = (ROOT / "docs" / "studies.md").read_text()
    return re.search(r"```toml\n(.*?)```", doc, re.S).group(1)


@pytest.mark.slow
def test_the_studies_docs_example_runs_to_summary_json(tmp_path, capsys):
    """``mechppl study my-study.toml --out runs/a`` with docs/studies.md's config, as
    written (20 trials x 10 steps, 2 strategies, 5 true mechanisms): exit 0 and a
    summary. Old code: ValueError 'probs must be finite probabilities' at summarise."""
    (tmp_path / "my-study.toml").write_text(_example_toml())
    out = tmp_path / "runs" / "a"
    assert main(["study", str(tmp_path / "my-study.toml"), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert (out / "results.nc").exists()
    assert set(s["strategies"]) == {"random", "racing"}
    for v in s["strategies"].values():
        assert v["runs"] == 5 * 20
        assert 0.0 <= v["type_ece"] <= 1.0 and v["type_log_score"] >= 0.0
        assert 0.0 < v["p_true_type_final"] <= 1.0
    # the run again rebuilds the outputs from the batches (resume), to the same summary
    assert main(["study", str(tmp_path / "my-study.toml"), "--out", str(out), "--quiet"]) == 0
    again = json.loads((out / "summary.json").read_text())
    for k in ("random", "racing"):
        assert again["strategies"][k]["type_ece"] == s["strategies"][k]["type_ece"]
