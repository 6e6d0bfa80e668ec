"""What a user sees, as numbers: the snapshot that a refactoring must keep bit-identical.

Every numeric value of ``summary.json`` and every data variable of ``results.nc`` of each
bundled study at a small size (every strategy), of ``mechppl identify --json`` on three
logs (particle bank, grid, quadrature), of ``mechppl simulate --json`` and of the README's
``Identifier`` tour. Values are taken through the command line (``mechppl.cli.main``) in a
temporary folder, as a user runs them.

``python -m tests.snapshot.collect --write`` (from the repository root) writes
``tests/snapshot/values.json``; ``tests/test_snapshot.py`` (slow) collects again and
compares, bit for bit (floats as their hexadecimal form; arrays also by the SHA-256 of
their bytes). Keys that hold time, dates, versions, paths or host details are left out
(:data:`SKIP_WORDS`): they change between runs without the numbers changing.

Taken on one machine: XLA CPU results are deterministic for one build of jax/jaxlib on
one host, but another CPU (other vector units) or another jaxlib may round differently,
so the snapshot is retaken (``--write``) when either changes, before the refactoring it
guards begins.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import math
import os
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
VALUES = HERE / "values.json"

#: words of keys whose values are not results (time, host, provenance): a key is left out
#: when one of its ``_``/``-``/``.``-separated words is one of these, or it ends in ``_s``
SKIP_WORDS = frozenset(
    "time times seconds wall elapsed eta date version versions path paths host machine "
    "platform created argv command cwd load file files folder git python jax jaxlib numpy "
    "numpyro out".split()
)


def _skip(key: str) -> bool:
    k = key.lower()
    return k.endswith("_s") or any(w in SKIP_WORDS for w in re.split(r"[_\-. ]", k))


#: data variables of results.nc that are timings, not results
TIMING = re.compile(r"(time|seconds|wall|elapsed)", re.I)
#: the small size of every study (argparse keeps the last value of an option)
SMALL_STUDY = {
    "thesis-3.5": ["--trials", "1", "--steps", "2", "--k", "1"],
    "thesis-3.6": ["--trials", "1", "--steps", "2", "--k", "1"],
    "thesis-5.4": ["--trials", "1", "--steps", "2", "--k", "1", "--particles", "100"],
    "thesis-5.4-robot": ["--trials", "1", "--steps", "2", "--particles", "100"],
}
#: ``mechppl study thesis-3.5|3.6|5.4|5.4-robot`` run through the one study engine
#: (mechppl.studies.runner), so their ``results.nc`` has the one schema
#: (mechppl.studies.dataset). The snapshot holds the variables of their old datasets: each
#: is read from the new file by its new name (this table; a name not in it is unchanged),
#: cast to the old dtype (the old files held the posteriors as float32, ``valid`` as bool,
#: the MAP index as int64; the cast is checked to give back the new values exactly, else
#: the new array is kept and differs) and reshaped to the old shape (thesis-5.4's
#: (strategy, run) with run = true mechanism x trials + trial is the one schema's
#: (strategy, true_mechanism, trial) in the same order). So the values compared are the
#: new file's, bit for bit; variables only in the one schema are not compared.
LEGACY_NAMES = {
    "thesis-3.5": {"var.map_pair": "map_hypothesis", "coord.true_pair": "true_mechanism"},
    "thesis-3.6": {"var.map_pair": "map_hypothesis", "coord.true_pair": "true_mechanism"},
    # the true type's index into ``type`` per run (one run per true mechanism at this size)
    "thesis-5.4": {"var.true_type": "true_hypothesis", "coord.action_step": "push"},
}
#: the studies whose results.nc the snapshot reads through :data:`LEGACY_NAMES`; the robot
#: study had no results.nc, so a new one is not compared
LEGACY_STUDIES = ("thesis-3.5", "thesis-3.6", "thesis-5.4", "thesis-5.4-robot")
SMALL_IDENTIFY = ["--particles", "100", "--replicates", "2", "--check-top", "1"]


def _hexf(x) -> str | int | bool | None:
    if isinstance(x, bool) or x is None:
        return x
    if isinstance(x, int):
        return x
    x = float(x)
    return "nan" if math.isnan(x) else x.hex()


def _flatten(obj, prefix="") -> dict:
    """Every number (and string-free leaf) of a JSON object, by its dotted path."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if _skip(str(k)):
                continue
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(_flatten(v, f"{prefix}[{i}]"))
    elif isinstance(obj, (int, float, bool)) or obj is None:
        out[prefix] = _hexf(obj)
    elif isinstance(obj, str):
        out[prefix] = obj  # names, verdicts: what a user reads is also kept
    return out


def _array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    rec = {"dtype": str(a.dtype), "shape": list(a.shape)}
    if a.dtype.kind in "fciub":
        rec["sha256"] = hashlib.sha256(a.tobytes()).hexdigest()
        if a.size <= 256:
            rec["values"] = [_hexf(v) for v in a.ravel().tolist()]
    else:
        rec["values"] = [str(v) for v in a.ravel().tolist()][:256]
    return rec


def _netcdf(path: Path, legacy: dict | None = None, study: str = "") -> dict:
    """Every data variable and coordinate of a netCDF file; ``legacy``: {old key: old
    record} of a dedicated study's old dataset, read as :data:`LEGACY_NAMES` says."""
    import xarray as xr

    with xr.open_dataset(path) as ds:
        ds = ds.load()
        if legacy is not None:
            names = LEGACY_NAMES.get(study, {})
            return {key: _legacy(ds, key, old, names) for key, old in legacy.items()}
        out = {
            f"var.{k}": _array(v.values)
            for k, v in ds.data_vars.items()
            if not TIMING.search(str(k))
        }
        out.update({f"coord.{k}": _array(v.values) for k, v in ds.coords.items()})
    return out


def _legacy(ds, key: str, old: dict, names: dict | None = None) -> dict:
    """An old variable ``key`` read from the one schema's dataset (:data:`LEGACY_NAMES`)."""
    name = (names or {}).get(key, key.split(".", 1)[1])
    if name not in ds.variables:
        return {"missing": name}
    a = np.asarray(ds[name].values)
    if a.dtype.kind in "fciub":
        b = a.astype(old["dtype"])
        if np.array_equal(b.astype(a.dtype), a, equal_nan=a.dtype.kind == "f"):
            a = b
        if a.size == int(np.prod(old["shape"])):
            a = a.reshape(old["shape"])
    return _array(a)


def _cli(argv, cwd: Path) -> str:
    """Run ``mechppl argv`` in ``cwd``; return its standard output (exit 0 asserted)."""
    from mechppl.cli import main

    buf = io.StringIO()
    old = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
            code = main(list(argv))
    finally:
        os.chdir(old)
    if code != 0:
        raise RuntimeError(f"mechppl {' '.join(argv)} exited {code}")
    return buf.getvalue()


def _study(argv, cwd: Path, folder: str, legacy: dict | None = None) -> dict:
    _cli([*argv, "--out", folder, "--quiet"], cwd)
    out = {}
    d = cwd / folder
    if (d / "summary.json").is_file():
        out["summary"] = _flatten(json.loads((d / "summary.json").read_text()))
    if (d / "results.nc").is_file() and (legacy is None or legacy.get("results")):
        old = None if legacy is None else legacy["results"]
        out["results"] = _netcdf(d / "results.nc", old, argv[1])
    return out


def _shrunk_config(name: str, cwd: Path) -> Path:
    """A bundled config with ``[run]``'s trials, steps and batch small."""
    from importlib.resources import files

    text = (files("mechppl.studies") / "configs" / name).read_text()
    text = re.sub(r"(?m)^trials = \d+", "trials = 1", text)
    text = re.sub(r"(?m)^steps = \d+", "steps = 2", text)
    text = re.sub(r"(?m)^batch_trials = \d+", "batch_trials = 1", text)
    text = re.sub(r"(?m)^n_particles = \d+", "n_particles = 100", text)
    path = cwd / f"small-{name}"
    path.write_text(text)
    return path


def _identifier_tour() -> dict:
    """The README's online-identifier tour: posterior and proposals after each push."""
    import jax

    import mechppl as mp
    from mechppl.models import World, get_instance, get_noise

    ident = mp.Identifier(filter="grid", strategy="racing", seed=0)
    world = World(get_instance("table-3.3/prismatic-2"), noise=get_noise("thesis-ch3").world)
    x, key = world.start(), jax.random.PRNGKey(2)
    out = {}
    for t in range(5):
        target = np.asarray(ident.propose_action())
        key, k = jax.random.split(key)
        x, obs = world.step(k, x, target)
        ident.update(target, obs)
        out[f"target[{t}]"] = _array(target)
        out[f"obs[{t}]"] = _array(np.asarray(obs))
        out[f"posterior[{t}]"] = _flatten({k: float(v) for k, v in dict(ident.posterior()).items()})
    out["estimate"] = ident.estimate().mechanism.name
    return out


def collect(parts=None, progress=None) -> dict:
    """The snapshot: {part: {name: value}} for the parts of :data:`PARTS` (``parts``: a
    subset; ``identify`` also collects ``simulate``, whose logs it reads)."""
    snap = {}
    with tempfile.TemporaryDirectory(prefix="mechppl-snapshot-") as tmp:
        cwd = Path(tmp)

        def want(name):
            return parts is None or name in parts

        def note(name):
            if progress:
                progress(name)

        if want("simulate") or want("identify"):
            note("simulate")
            out = _cli(
                [
                    "simulate",
                    "table-3.3/revolute-1",
                    "--targets",
                    "eval24",
                    "--noise",
                    "thesis-ch3",
                    "--json",
                    "-",
                ],
                cwd,
            )
            snap["simulate"] = _flatten(json.loads(out))
            for inst, log in [
                ("table-3.3/revolute-1", "door.csv"),
                ("table-3.3/prismatic-1", "drawer.csv"),
                ("table-3.3/latch-2-1", "latch.csv"),
            ]:
                _cli(
                    ["simulate", inst, "--targets", "eval24", "--noise", "thesis-ch5"]
                    + ["--log", log],
                    cwd,
                )
        if want("identify"):
            for label, argv in [
                ("particle latch.csv", ["identify", "latch.csv", *SMALL_IDENTIFY]),
                ("grid door.csv", ["identify", "door.csv", "--filter", "grid"]),
                (
                    "quadrature drawer.csv",
                    ["identify", "drawer.csv", "--filter", "quadrature"]
                    + ["--types", "free,revolute,prismatic"],
                ),
            ]:
                note(f"identify {label}")
                out = _cli([*argv, "--json", "--quiet"], cwd)
                snap.setdefault("identify", {})[label] = _flatten(json.loads(out))
        old = json.loads(VALUES.read_text()) if VALUES.is_file() else {}
        for name, small in SMALL_STUDY.items():
            if want(name):
                note(f"study {name}")
                legacy = old.get(name, {}) if name in LEGACY_STUDIES else None
                snap[name] = _study(["study", name, *small], cwd, f"s-{name}", legacy)
        for name in ("thesis-3.5.toml", "thesis-3.6.toml", "thesis-5.4.toml"):
            if want(name):
                note(f"study {name}")
                cfg = _shrunk_config(name, cwd)
                snap[name] = _study(["study", str(cfg)], cwd, f"c-{name}")
        if want("identifier"):
            note("identifier tour")
            snap["identifier"] = _identifier_tour()
    return snap


PARTS = (
    "simulate",
    "identify",
    *SMALL_STUDY,
    "thesis-3.5.toml",
    "thesis-3.6.toml",
    "thesis-5.4.toml",
    "identifier",
)


def diff(old: dict, new: dict, limit: int = 20) -> list[str]:
    """Paths whose values differ between two snapshots (at most ``limit``)."""
    out = []

    def walk(a, b, path):
        if len(out) >= limit:
            return
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                if k not in a or k not in b:
                    out.append(f"{path}/{k}: {'added' if k not in a else 'removed'}")
                else:
                    walk(a[k], b[k], f"{path}/{k}")
        elif a != b:
            out.append(f"{path}: {a!r} -> {b!r}"[:300])

    walk(old, new, "")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {VALUES.name}")
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated parts")
    args = ap.parse_args(argv)
    parts = args.parts.split(",")
    snap = collect(parts, progress=lambda s: print(f"  {s}", file=sys.stderr, flush=True))
    if args.write:
        old = json.loads(VALUES.read_text()) if VALUES.is_file() else {}
        old.update(snap)
        VALUES.write_text(json.dumps(old, indent=0, sort_keys=True) + "\n")
        print(f"wrote {VALUES} ({', '.join(snap)})")
    else:
        old = json.loads(VALUES.read_text())
        bad = diff({k: old.get(k) for k in parts}, {k: snap[k] for k in parts})
        print("\n".join(bad) or "identical")
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
