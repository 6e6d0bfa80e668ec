"""What the bundled 3-D study's misclassifications depend on (issue #23's must-show,
``docs/spatial.md``, "The bundled 3-D study"): the bundled ``spatial-3d.toml`` at a reduced
size, against variants that change one thing each.

    PYTHONPATH=. MECHPPL_NO_CACHE=1 python benchmarks/spatial_study_ablation.py \
        [--count 3] [--strategies racing,infogain] [--variants base,pose,...] [--out DIR]

Variants (each the bundled config with ``truth.draw.count = --count`` and the strategies
given, everything else as bundled):

* ``base`` — spatial-3d.toml as it is (2,000 particles per type, filter noise thesis-ch5:
  σ_trans 0.10 m against the world's 0.025 m);
* ``pose`` — spatial-3d-pose.toml (the grasp's orientation observed at 5°);
* ``vertical`` — spatial-3d-vertical.toml (prior and truths vertical ± 10°);
* ``particles-10k`` — 10,000 particles per type;
* ``matched-noise`` — the filter's σ_trans 0.025 m, the world's (the chapter-5 filter's
  0.10 m is four times the world's, SPEC §4);
* ``bootstrap`` — the transition as the proposal, no rejuvenation (the thesis's bank).

Prints one row per variant and strategy (misclassified, type ECE, the true type's axis,
radius and pivot errors) and the wall time of each variant, with the machine's load.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "mechppl" / "studies" / "configs"

VARIANTS = {
    "base": ("spatial-3d.toml", []),
    "pose": ("spatial-3d-pose.toml", []),
    "vertical": ("spatial-3d-vertical.toml", []),
    "particles-10k": ("spatial-3d.toml", [("n_particles = 2000", "n_particles = 10000")]),
    "matched-noise": (
        "spatial-3d.toml",
        [('rejuvenation = "mh"\n', 'rejuvenation = "mh"\nsigma_trans = 0.025\n')],
    ),
    "bootstrap": (
        "spatial-3d.toml",
        [
            ('proposal = "adapted"', 'proposal = "bootstrap"'),
            ('rejuvenation = "mh"', 'rejuvenation = "none"'),
        ],
    ),
}


def variant_text(name: str, count: int, strategies: list[str]) -> str:
    """The TOML text of one variant (module docstring)."""
    file, edits = VARIANTS[name]
    text = (CONFIGS / file).read_text()
    text = text.replace("count = 50", f"count = {count}")
    old = 'strategies = ["random", "entropy", "racing", "infogain"]'
    assert old in text
    text = text.replace(old, "strategies = " + json.dumps(strategies))
    for a, b in edits:
        assert a in text, (name, a)
        text = text.replace(a, b)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=3, help="truths drawn per type (bundled: 50)")
    ap.add_argument("--strategies", default="racing,infogain")
    ap.add_argument("--variants", default="base,pose,matched-noise,particles-10k")
    ap.add_argument("--out", default=None, help="keep the study folders here")
    ap.add_argument("--json", default=None, help="write every variant's summary rows here")
    a = ap.parse_args(argv)
    strategies = a.strategies.split(",")
    names = a.variants.split(",")
    for n in names:
        if n not in VARIANTS:
            ap.error(f"unknown variant {n!r}; choose from {', '.join(VARIANTS)}")
    base = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="spatial-ablation-"))
    base.mkdir(parents=True, exist_ok=True)
    print(
        f"{platform.machine()}, {os.cpu_count()} CPU cores, python {platform.python_version()}; "
        f"{dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC; load {os.getloadavg()[0]:.1f}; "
        f"{a.count} truths per type x 6 types, strategies {','.join(strategies)}",
        flush=True,
    )
    rows = []
    for n in names:
        cfg = base / f"{n}.toml"
        cfg.write_text(variant_text(n, a.count, strategies))
        out = base / n
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "mechppl", "study", str(cfg), "--out", str(out), "--quiet"],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            print(f"{n}: failed (rc {r.returncode})\n{r.stderr[-2000:]}", flush=True)
            continue
        s = json.loads((out / "summary.json").read_text())
        for st, v in s["strategies"].items():
            sp = v["spatial"]

            def med(k, sp=sp):
                x = sp.get(k)
                return None if x is None else round(x["median"], 2)

            row = {
                "variant": n,
                "strategy": st,
                "misclassified": f"{v['type_errors']}/{v['runs']}",
                "type_ece": round(v.get("type_ece", float("nan")), 3),
                "axis_error_deg_median": med("axis_error_deg"),
                "radius_error_cm_median": med("radius_error_cm"),
                "pivot_error_cm_median": med("pivot_error_cm"),
                "p_true_type_final": round(v["p_true_type_final"], 3),
                "by_type": {t: f"{w}/{m}" for t, (w, m) in sp["misclassified"].items()},
                "axis_error_deg_median_by_type": {
                    t: round(x["median"], 2)
                    for t, x in sp.get("axis_error_deg_by_type", {}).items()
                },
                "wall_s": round(wall, 1),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
