"""Third-party MuJoCo object models, driven in 3-D and identified by ``mechppl identify``
(issue #23 item 6; ``docs/spatial.md``, "Third-party object models").

Run:  PYTHONPATH=. python benchmarks/bench_third_party.py [--objects a,b] [--pushes 20]
          [--particles 2000] [--replicates 8] [--out DIR]

Needs the optional extra's asset packages (``pip install --no-deps gymnasium-robotics
metaworld``; ``pyproject.toml``'s ``objects``).

For each object of :data:`mechppl.physics.external.OBJECTS` (its own joint, damping,
friction, range and geometry; the robot and the other joints removed; our compliant
gripper on the handle; gravity on):

1. **Drive.** ``--pushes`` pushes of the ``relative-3d`` set (18 displacements of 0.12 m
   on a Fibonacci set of directions), each drawn uniformly among those whose target stays
   in the workspace box, from the *last observation* (as the robot knows its gripper),
   ``numpy.random.default_rng(1000 + k)``, k the object's index in ``OBJECTS``; the
   object starts mid-range (``start="mid"``) unless its spec says otherwise
   (``kitchen-microwave-closed``: the scene's closed door, at its stop).
2. **Log.** The handle after each push, relative to its start, in the world frame's axes,
   plus isotropic Gaussian noise σ_obs = 1 cm from the same generator (positions only;
   ``target_x..z, obs_x..z``).
3. **Identify.** ``python -m mechppl identify LOG --json --no-plot --quiet --sigma-obs
   0.01 --sigma-trans S`` in a fresh process (the six 3-D types, the adapted bank, the
   default checks; ``--particles``/``--replicates`` as given).
4. **Compare** with the compiled model's ground truth (``ObjectScene.truth``): the
   expected type (a hinge: revolute-3d; a slide: prismatic-3d), the leading type and its P
   with the interval, the axis error [°] (a line: sign ignored), for a hinge the radius
   error and the pivot error (the circle's centre) [cm], whether the drive reached a stop
   (the joint within 1 mm of handle travel of its range's end: "at a stop") and how many
   pushes ended more than 1 cm from where the joint alone would take the handle (the
   point of its circle or line nearest the target: "blocked" — by a range stop or by
   the object's own geometry), the verdict.

``--twin`` adds the baseline in the same run: each object's kinematic twin — the same
targets and the same noise draws on the unobstructed joint (the point of the true circle
or line nearest each target: revolute-3d or prismatic-3d with the ground truth's
parameters, no stop, friction or contact) — identified with the same settings, so a miss
is told apart as the object's physics (stops, contact, friction) or the filter's.

Prints one table (markdown) and the seconds of each identify; writes the logs and the
JSON under ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mechppl.domain import RELATIVE_DISPLACEMENTS_3D, in_workspace, workspace_bounds  # noqa: E402
from mechppl.logs import RobotLog, write_log  # noqa: E402
from mechppl.physics.external import OBJECTS, ObjectScene, axis_error_deg  # noqa: E402

#: the travel within this of a range's end counts as "at the stop" [m]
STOP_TOL = 1e-3
#: a push ending farther than this from the unobstructed joint's prediction is "blocked" [m]
BLOCK_TOL = 0.01


def drive(scene: ObjectScene, n: int, seed: int, sigma_obs: float = 0.01):
    """Drive ``scene`` with ``n`` relative-3d pushes (module docstring).

    Returns:
        dict of ``targets`` (n, 3), ``obs`` (n, 3), ``handle`` (n, 3), the observation
        noise drawn ``noise`` (n, 3) [m] and the joint ``q`` (n,).
    """
    rng = np.random.default_rng(seed)
    lo, hi = workspace_bounds(3)
    scene.reset()
    last = np.zeros(3)
    tg, ob, hs, qs, noise = [], [], [], [], []
    for _ in range(n):
        here = np.clip(last, lo, hi)
        cand = here + RELATIVE_DISPLACEMENTS_3D
        ok = np.flatnonzero(in_workspace(cand))
        t = cand[rng.choice(ok)]
        h = scene.push(t)
        eps = sigma_obs * rng.standard_normal(3)
        o = h + eps
        noise.append(eps)
        tg.append(t)
        hs.append(h)
        ob.append(o)
        qs.append(scene.joint_q())
        last = o
    return {
        "targets": np.array(tg),
        "obs": np.array(ob),
        "handle": np.array(hs),
        "q": np.array(qs),
        "noise": np.array(noise),
    }


def at_stop(scene: ObjectScene, q) -> int:
    """How many pushes ended with the joint at a stop (within :data:`STOP_TOL` of travel)."""
    t = scene.truth
    if t.range is None:
        return 0
    scale = t.radius if t.kind == "hinge" else 1.0
    q = np.asarray(q, float)
    tol = STOP_TOL / scale  # a soft limit lets the joint past its range a little: count it
    return int(np.sum((q <= t.range[0] + tol) | (q >= t.range[1] - tol)))


def unobstructed(scene: ObjectScene, targets) -> np.ndarray:
    """Where the joint alone would take the handle (T, 3) [m]: the point of its circle (a
    hinge) or its line (a slide) nearest each target — the kinematic revolute-3d or
    prismatic-3d with the ground truth's parameters, no stop, no friction, no contact."""
    t = scene.truth
    out = []
    for tg in np.asarray(targets, float):
        if t.kind == "hinge":
            d = tg - t.pivot
            d = d - np.dot(d, t.axis) * t.axis
            out.append(t.pivot + t.radius * d / np.linalg.norm(d))
        else:
            out.append(np.dot(tg, t.axis) * t.axis)
    return np.array(out)


def blocked(scene: ObjectScene, targets, handles, tol: float = BLOCK_TOL) -> int:
    """How many pushes ended more than ``tol`` from :func:`unobstructed`'s point: pushes
    held back by a stop, by the object's geometry, or by its dry friction against the
    gripper's capped force."""
    err = np.linalg.norm(np.asarray(handles) - unobstructed(scene, targets), axis=1)
    return int(np.sum(err > tol))


def identify(log: Path, args, env) -> tuple[dict, float]:
    out = log.with_suffix(".json")
    cmd = [
        sys.executable,
        "-m",
        "mechppl",
        "identify",
        str(log),
        "--json",
        str(out),
        "--no-plot",
        "--quiet",
        "--sigma-obs",
        "0.01",
        "--sigma-trans",
        str(args.sigma_trans),
        "--particles",
        str(args.particles),
        "--replicates",
        str(args.replicates),
        "--seed",
        str(args.seed),
        "--rejuvenation",
        args.rejuvenation,
    ]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    secs = time.perf_counter() - t0
    if res.returncode not in (0, 1) or not out.exists():
        raise RuntimeError(f"identify failed ({res.returncode}): {res.stderr[-2000:]}")
    return json.loads(out.read_text()), secs


def compare(scene: ObjectScene, ident: dict) -> dict:
    """The identified type and the parameter errors against the ground truth."""
    import jax.numpy as jnp

    from mechppl.models.spatial import PRISMATIC_3D, REVOLUTE_3D

    t = scene.truth
    want = "revolute-3d" if t.kind == "hinge" else "prismatic-3d"
    best = ident["best"]
    post = ident["posterior"]
    row = {
        "want": want,
        "best": best,
        "p": post[best]["p"],
        "lo": post[best]["lo"],
        "hi": post[best]["hi"],
        "p_want": post[want]["p"],
        "axis_deg": None,
        "radius_cm": None,
        "pivot_cm": None,
        "verdict": ident["verdict"],
        "identified": ident["identified"],
        "explained": ident["explained"],
    }
    est = {e["type"]: e for e in ident["estimates"]}
    if want in est:  # the true type's own estimate, whether or not it leads
        th = est[want]["map"]["theta"]
        if want == "revolute-3d":
            v = jnp.asarray([th["tilt"], th["azimuth"], th["r"], th["alpha0"]])
            _, _, n = (np.asarray(a, float) for a in REVOLUTE_3D.axes(v))
            piv = np.asarray(REVOLUTE_3D.pivot(v), float)
            row["axis_deg"] = axis_error_deg(n, t.axis)
            row["radius_cm"] = 100 * abs(float(th["r"]) - t.radius)
            row["pivot_cm"] = 100 * float(np.linalg.norm(piv - t.pivot))
        else:
            v = jnp.asarray([th["tilt"], th["azimuth"]])
            u = np.asarray(PRISMATIC_3D.direction(v), float)
            row["axis_deg"] = axis_error_deg(u, t.axis)
    return row


def short_verdict(v: str) -> str:
    if v.startswith("identified"):
        return "identified"
    if v.startswith("no hypothesis"):
        return "no hypothesis explains"
    return "not yet identified"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", default=",".join(OBJECTS))
    ap.add_argument("--pushes", type=int, default=20)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--replicates", type=int, default=8)
    ap.add_argument("--sigma-trans", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rejuvenation", default="none", choices=("none", "mh", "jitter"))
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--twin",
        action="store_true",
        help="also identify each object's kinematic twin (the baseline: the same targets "
        "and noise on the unobstructed joint)",
    )
    args = ap.parse_args(argv)
    out = Path(args.out or tempfile.mkdtemp(prefix="third_party_"))
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    rows = []
    for name in args.objects.split(","):
        k = list(OBJECTS).index(name)  # the object's own seed, whichever others run
        scene = ObjectScene(name)
        t0 = time.perf_counter()
        run = drive(scene, args.pushes, seed=1000 + k)
        t_drive = time.perf_counter() - t0
        log = out / f"{name}.csv"
        comment = f"{scene.describe()}; relative-3d pushes, sigma_obs 0.01 m, seed {1000 + k}"
        write_log(log, RobotLog(run["targets"], run["obs"], source=str(log)), comments=[comment])
        ident, secs = identify(log, args, env)
        row = compare(scene, ident)
        t = scene.truth
        row.update(
            name=name,
            kind=t.kind,
            stops=at_stop(scene, run["q"]),
            blocked=blocked(scene, run["targets"], run["handle"]),
            travel=float(np.ptp(run["q"]) * (t.radius if t.kind == "hinge" else 1.0)),
            secs=secs,
            drive_s=t_drive,
        )
        if args.twin:
            twin = out / f"{name}-twin.csv"
            obs = unobstructed(scene, run["targets"]) + run["noise"]
            write_log(twin, RobotLog(run["targets"], obs, source=str(twin)), comments=[comment])
            tid, tsecs = identify(twin, args, env)
            row["twin"] = dict(compare(scene, tid), secs=tsecs)
        rows.append(row)
        print(f"{name}: {scene.describe()}", flush=True)
        print(f"  drive {t_drive:.1f} s, identify {secs:.1f} s: {row['verdict']}", flush=True)
    (out / "results.json").write_text(json.dumps(rows, indent=1))

    def f(v, fmt):
        return "—" if v is None else format(v, fmt)

    print(
        f"\n{args.pushes} pushes (relative-3d), σ_obs = 1 cm, identify --sigma-obs 0.01 "
        f"--sigma-trans {args.sigma_trans:g} --particles {args.particles} --replicates "
        f"{args.replicates} --seed {args.seed} --rejuvenation {args.rejuvenation}; logs in {out}\n"
    )
    print(
        "| object | truth | travel [cm] | at a stop | blocked | leading type | P [interval] | "
        "P(true type) | axis err [°] | radius err [cm] | pivot err [cm] | verdict | identify [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['name']} | {r['want']} | {100 * r['travel']:.1f} | {r['stops']}/{args.pushes} "
            f"| {r['blocked']}/{args.pushes} "
            f"| {r['best']} | {r['p']:.3f} [{r['lo']:.3f}, {r['hi']:.3f}] | {r['p_want']:.3f} | "
            f"{f(r['axis_deg'], '.1f')} | {f(r['radius_cm'], '.2f')} | {f(r['pivot_cm'], '.2f')} | "
            f"{short_verdict(r['verdict'])} | {r['secs']:.0f} |"
        )
    if args.twin:
        print(
            "\nBaseline, the same run: each object's kinematic twin (the same targets and "
            "noise on the unobstructed joint)\n"
        )
        print(
            "| object | twin: leading type | P [interval] | P(true type) | axis err [°] | "
            "radius err [cm] | pivot err [cm] | verdict |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            w = r["twin"]
            print(
                f"| {r['name']} | {w['best']} | {w['p']:.3f} [{w['lo']:.3f}, {w['hi']:.3f}] | "
                f"{w['p_want']:.3f} | {f(w['axis_deg'], '.1f')} | {f(w['radius_cm'], '.2f')} | "
                f"{f(w['pivot_cm'], '.2f')} | {short_verdict(w['verdict'])} |"
            )
    print()
    for r in rows:
        print(f"{r['name']}: {r['verdict']}")
        if args.twin:
            print(f"{r['name']} (twin): {r['twin']['verdict']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
