"""Docs that run: every ``mechppl ...`` command of README.md and docs/*.md is executed.

* Collected: every command of a fenced block (split as the shell splits ``a; b`` and
  ``a && b``, comments cut; ``.venv/bin/mechppl`` counts) and every `` `mechppl ...` ``
  in the prose. Every one is parsed by ``build_parser`` (default suite, instant); a prose
  synopsis (``[--seed N]``, ``...``, ``a|b``) has each of its options checked instead.
* Executed: every distinct fenced command, in a temporary folder (the working folder of
  ``cli.main``), at a small size: :data:`SMALL` appends size-reducing options per command
  family (argparse keeps the last value), a config study runs its file with ``[run]``
  shrunk (:func:`_shrink`), the inputs the docs refer to are made first (``latch.csv`` by
  the docs' own ``simulate --log`` line, ``door.csv`` by ``simulate --log`` of a Table 3.3
  door, ``my-study.toml`` from docs/studies.md's example, ``thesis-3.6.toml`` from the
  bundled one). Each exits 0 and writes what the docs say it writes; a study's folder is
  found, not named (the one folder it created). The cheap families (``--version``,
  ``--help``, ``study --list``, ``instances``, ``simulate``) run in the default suite;
  the rest are ``slow``.
* Every TOML block of the docs is a valid config; every log block (CSV with the
  ``target_x`` header, JSON with ``"rows"``) is a valid log.
* docs/studies.md's example config runs as written to ``summary.json`` (slow: it crashed at
  ``summarise`` with the old 1 + 1e-9 probability slack).
"""

import contextlib
import json
import re
import shlex
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mechppl.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([a-z]*)\n(.*?)^```", re.S | re.M)


def _shell_commands(line: str) -> list[list[str]]:
    """The simple commands of one shell line: split at ``;``, ``&&``, ``||`` and ``|``
    outside quotes, ``# ...`` comments cut (as ``sh`` reads it)."""
    lex = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lex.whitespace_split = True
    out, cur = [], []
    for tok in lex:
        if tok and set(tok) <= set(";&|"):
            out.append(cur)
            cur = []
        else:
            cur.append(tok)
    out.append(cur)
    return [c for c in out if c]


def _fenced_commands():
    """(file, argv) for every ``mechppl`` command of a fenced block (argv without the
    program name)."""
    out = []
    for path in DOCS:
        for lang, block in FENCE.findall(path.read_text()):
            if lang not in ("", "sh", "bash", "shell", "console"):
                continue
            for line in block.splitlines():
                if not line.strip() or line.lstrip().startswith("#"):
                    continue
                for cmd in _shell_commands(line):
                    if cmd[0] == "mechppl" or cmd[0].endswith("/mechppl"):
                        out.append((path.name, tuple(cmd[1:])))
    return out


def _prose_commands():
    """(file, text) for every `` `mechppl ...` `` outside the fenced blocks (a span may
    wrap a line)."""
    out = []
    for path in DOCS:
        text = FENCE.sub("", path.read_text())
        for m in re.finditer(r"(?<!`)`(mechppl [^`]+)`(?!`)", text):
            for part in " ".join(m.group(1).split()).split("; "):  # `a; b`: two commands
                out.append((path.name, part))
    return out


FENCED = _fenced_commands()
PROSE = _prose_commands()


def _subcommands(parser) -> dict:
    import argparse

    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    raise AssertionError("no subcommands")


def test_the_docs_have_commands():
    names = {f for f, _ in FENCED}
    assert {"README.md", "studies.md", "logs.md", "physics.md"} <= names, names
    assert len(FENCED) >= 36 and len(PROSE) >= 20
    # the README's install line ends in `.venv/bin/mechppl demo`, after `&&`
    assert ("README.md", ("demo",)) in FENCED
    # `;` inside quotes is one argument: physics.md's three targets are one --targets
    assert any(a[:2] == ("simulate", "table-3.2/latch-2") and "physics" in a for _, a in FENCED)


@pytest.mark.parametrize("where, argv", FENCED, ids=[f"{f}:{' '.join(a)}" for f, a in FENCED])
def test_every_documented_command_parses(where, argv):
    argv = list(argv)
    parser = build_parser()
    if argv == ["--version"] or "--help" in argv:
        with pytest.raises(SystemExit) as e:
            parser.parse_args(argv)
        assert e.value.code == 0
        return
    args = parser.parse_args(argv)  # SystemExit(2) on an unknown option or choice
    assert args.command is not None


def _is_synopsis(text: str) -> bool:
    return any(s in text for s in ("...", "…", "[", "|"))


@pytest.mark.parametrize("where, text", PROSE, ids=[f"{f}:{t}" for f, t in PROSE])
def test_every_command_in_the_prose_parses(where, text):
    """A concrete command parses; a bare ``mechppl NAME`` names a subcommand; a synopsis
    (``mechppl study thesis-3.5|thesis-3.6 [--seed N] ...``) names only its options."""
    parser = build_parser()
    subs = _subcommands(parser)
    words = text.split()[1:]
    assert words[0] in subs or words[0].startswith("--"), text
    if _is_synopsis(text):
        options = {s for a in subs[words[0]]._actions for s in a.option_strings}
        flags = {w.strip("[]").split("=")[0] for w in words if w.strip("[]").startswith("--")}
        assert flags <= options, (text, flags - options)
        return
    if len(words) == 1:
        return  # the subcommand's name, in a sentence
    args = parser.parse_args(shlex.split(" ".join(words)))
    assert args.command == words[0]


# --------------------------------------------------------------------------- execution

#: size-reducing options appended per command family (the last value of an option wins);
#: the documented sizes are the thesis's (10,000 particles, 50 runs per type, ...)
SMALL = {
    "demo": ["--steps", "2"],
    "study thesis-3.5": ["--trials", "1", "--steps", "2", "--k", "1"],
    "study thesis-3.6": ["--trials", "1", "--steps", "2", "--k", "1"],
    "study thesis-5.4": ["--trials", "1", "--steps", "2", "--k", "1", "--particles", "100"],
    "study thesis-5.4-robot": ["--trials", "1", "--steps", "2", "--particles", "100"],
    "identify particle": ["--particles", "100", "--replicates", "2", "--check-top", "1"],
    "study config": ["--workers", "1"],  # --dask local: one worker process, not four
}
#: the cheap families, run in the default suite (the rest are slow)
CHEAP = ("version", "help", "study --list", "instances", "simulate")


def _family(argv) -> str:
    if "--version" in argv:
        return "version"
    if "--help" in argv:
        return "help"
    cmd = argv[0]
    if cmd == "study":
        if "--list" in argv:
            return "study --list"
        name = argv[1]
        return "study config" if name.endswith(".toml") else f"study {name}"
    if cmd == "identify":
        f = argv[argv.index("--filter") + 1] if "--filter" in argv else "particle"
        return f"identify {f}"
    return cmd


def _unique(commands):
    seen = {}
    for where, argv in commands:
        seen.setdefault(argv, []).append(where)
    return [(argv, tuple(w)) for argv, w in seen.items()]


RUNS = _unique(FENCED)


def _param(argv, where):
    marks = () if _family(argv) in CHEAP else (pytest.mark.slow,)
    return pytest.param(argv, id=f"{','.join(where)}:{' '.join(argv)}", marks=marks)


def _shrink(text: str, trials: int = 2, steps: int = 2, batch: int = 1) -> str:
    """A config's text with ``[run]``'s trials, steps and batch_trials small (the rest as
    written); checked by parsing it back."""
    text = re.sub(r"(?m)^trials = \d+", f"trials = {trials}", text)
    text = re.sub(r"(?m)^steps = \d+", f"steps = {steps}", text)
    text = re.sub(r"(?m)^batch_trials = \d+", f"batch_trials = {batch}", text)
    run = tomllib.loads(text)["run"]
    assert (run["trials"], run["steps"], run.get("batch_trials", batch)) == (trials, steps, batch)
    return text


def _example_toml():
    doc = (ROOT / "docs" / "studies.md").read_text()
    return re.search(r"```toml\n(.*?)```", doc, re.S).group(1)


def _simulate_log_line(log: str = "latch.csv"):
    """The docs' own ``simulate ... --log latch.csv`` line (README and docs/logs.md), or
    that of another log (``drawer3d.csv``: docs/logs.md's 3-D log)."""
    (argv,) = {a for _, a in FENCED if a[0] == "simulate" and log in a}
    return list(argv)


def _inputs(argv, folder: Path):
    """Make the files ``argv`` reads, in ``folder``."""
    for log in ("latch.csv", "drawer3d.csv"):
        if log in argv and argv[0] != "simulate":
            assert main(_simulate_log_line(log)) == 0
    if "door.csv" in argv:
        door = ["simulate", "table-3.3/revolute-1", "--targets", "eval24", "--noise"]
        assert main([*door, "thesis-ch5", "--log", "door.csv"]) == 0
    if "my-study.toml" in argv:
        (folder / "my-study.toml").write_text(_shrink(_example_toml()))
    if "thesis-3.6.toml" in argv:  # docs/studies.md: "a file of that name here wins"
        from mechppl.studies.config import bundled_configs

        text = bundled_configs()["thesis-3.6"].read_text()
        (folder / "thesis-3.6.toml").write_text(_shrink(text, trials=1, steps=2))


@contextlib.contextmanager
def _scheduler():
    """A running Dask scheduler (one worker process) for ``--dask tcp://HOST:PORT``."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True) as cluster:
        yield cluster.scheduler_address


def _outputs(argv, before: set, folder: Path, out: str):
    """Check that ``argv`` wrote what the docs say; ``out`` is its standard output."""
    fam = _family(argv)
    opt = {argv[i]: argv[i + 1] for i in range(len(argv) - 1) if argv[i].startswith("--")}
    new = {p.relative_to(folder) for p in folder.rglob("*")} - before
    if fam == "version":
        from mechppl import __version__

        assert out.strip() == f"mechppl {__version__}"
    elif fam == "help":
        assert out.startswith(f"usage: mechppl {argv[0]}")
    elif fam == "study --list":
        for name in ("thesis-3.5.toml", "thesis-3.6.toml", "thesis-5.4.toml", "thesis-5.4-robot"):
            assert name in out
    elif fam == "instances":
        assert "table-3.3/latch-2-1" in out and "table-3.2/latch-2" in out
    elif fam == "simulate":
        assert "step" in out and "target x" in out
        if "--json" in opt:
            d = json.loads((folder / opt["--json"]).read_text())
            assert isinstance(d, dict) and d
        if "--plot" in opt:
            assert (folder / opt["--plot"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        if "--log" in opt:
            from mechppl.logs import read_log

            log = read_log(folder / opt["--log"])
            assert log.n_steps == (24 if opt.get("--targets") == "eval24" else log.n_steps)
            assert np.isfinite(log.observations).all()
    elif fam == "demo":
        png = folder / opt.get("--out", "demo.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    elif fam.startswith("identify"):
        kind = fam.split()[1]
        log = argv[1]
        if "--json" in argv:  # "only JSON, on standard output"
            d = json.loads(out)
            assert d["filter"]["kind"] == kind and d["log"]["n_steps"] == 24
            if kind == "particle":  # "particle bank, six types"
                assert len(d["types"]) == 6
            assert sum(v["p"] for v in d["posterior"].values()) == pytest.approx(1.0, abs=1e-5)
        else:  # the report, its verdict last, and the figure
            assert out.startswith(f"log: {log}, 24 pushes") and "posterior over types" in out
            assert re.search(r"^wrote \S*identify\.png$", out, re.M) or "--quiet" in argv
            assert (folder / "identify.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        if "--types" in opt:
            types = opt["--types"].split(",")
            assert all(t in out for t in types)
    elif fam.startswith("study"):
        if "--out" in opt:
            study = folder / opt["--out"]
        else:  # the default folder: the one folder the study created
            (study,) = {folder / p.parts[0] for p in new if (folder / p.parts[0]).is_dir()}
        names = {
            "study thesis-5.4-robot": {"summary.json", "table.md"},
            "study config": {"summary.json", "results.nc", "strategies.png"},
        }.get(fam, {"summary.json", "results.nc", "table.md"})
        summary = json.loads((study / "summary.json").read_text())
        names |= set(summary.get("files", []) if isinstance(summary, dict) else [])
        for f in sorted(names):
            assert (study / f).is_file() and (study / f).stat().st_size > 0, (study, f)
        if "--quiet" in argv:
            assert out == ""  # "no progress bar, nothing printed"
    else:  # pragma: no cover - a new family: give it a check here
        raise AssertionError(f"no output check for {fam}: {argv}")


@pytest.mark.parametrize("argv", [_param(a, w) for a, w in RUNS])
def test_every_documented_command_runs_at_a_small_size(argv, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = list(argv)
    _inputs(argv, tmp_path)
    fam = _family(argv)
    with contextlib.ExitStack() as stack:
        if "--dask" in argv and argv[argv.index("--dask") + 1].startswith("tcp://"):
            address = stack.enter_context(_scheduler())
            argv[argv.index("--dask") + 1] = address
        if fam != "study config" or "--workers" in argv:
            argv = argv + SMALL.get(fam, [])
        capsys.readouterr()
        before = {p.relative_to(tmp_path) for p in tmp_path.rglob("*")}
        code = main(argv)
        out, err = capsys.readouterr()
    assert code == 0, (argv, err[-2000:])
    _outputs(argv, before, tmp_path, out)


def test_the_bundled_config_resolves_by_its_file_name(tmp_path, monkeypatch):
    """``mechppl study thesis-3.6.toml`` with no such file here: the bundled one, checked
    and ready (not run: 300 runs; the test above runs a shrunk copy of that name)."""
    from mechppl.studies.runner import prepare_config_study

    monkeypatch.chdir(tmp_path)
    work = prepare_config_study("thesis-3.6.toml", str(tmp_path / "s36"), quiet=True)
    assert callable(work) and not (tmp_path / "s36" / "summary.json").exists()


def _blocks(lang: str):
    for path in DOCS:
        for lg, block in FENCE.findall(path.read_text()):
            if lg == lang:
                yield path.name, block


def test_every_toml_block_of_the_docs_is_a_valid_config():
    from mechppl.studies.config import parse_config

    blocks = list(_blocks("toml"))
    assert blocks
    for where, block in blocks:
        cfg = parse_config(block, source=where)  # ValueError: one line naming the key
        assert cfg.run.trials >= 1


def test_every_log_block_of_the_docs_is_a_valid_log():
    from mechppl.logs import parse_csv, parse_json

    found = 0
    for where, block in list(_blocks("")) + list(_blocks("json")):
        if block.lstrip().startswith("{") and '"rows"' in block:
            log = parse_json(block, where)
        elif re.search(r"(?m)^target_x,target_y,obs_x,obs_y$", block):
            log = parse_csv(block, where)
        else:
            continue
        found += 1
        assert log.n_steps >= 1 and np.isfinite(log.observations).all()
        assert np.allclose(log.targets[0], [0.12, 0.0])
    assert found >= 2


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
