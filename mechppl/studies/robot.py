"""``mechppl study thesis-5.4-robot``: the thesis's robot experiments (§5.4.3) in the
physics world (``docs/physics.md``).

For each of the five bank types (free, fixed, revolute, prismatic, latch — Latch 1, the
bank's latch), ``experiments`` experiments, each with its own true parameters drawn from
the type's prior (anchored by construction); each experiment pushes a
:class:`~mechppl.physics.PhysicsWorld` with ``steps`` actions chosen by a strategy
(thesis: 10 random relative actions), watched by a
:class:`~mechppl.inference.smc.ParticleBank` with the chapter-5 noise
(``get_noise("thesis-ch5").filter``: σ_trans 0.10 m, σ_obs 0.01 m). The robot's world
noise is the chapter-5 world's (observation 0.01 m; its σ_trans 0.025 m perturbs the
commanded target, :mod:`mechppl.physics.world`). Estimates: the MAP particle (the
thesis's) and the posterior mean in the MAP type; each scored by the actuation error of
:mod:`mechppl.metric` (EVAL24 on the estimate and on the true mechanism's kinematics,
thesis §5.4.1) and, beside it, against the *physical* truth (EVAL24 run in the physics
world, noise-free). Tables 5.5–5.8 are printed beside the thesis's robot numbers.

All experiments of a strategy run side by side (:func:`mechppl.simulation.host_loop.run_host_loops`:
one vmapped bank update per step for all of them; the worlds stepped on the host).
"""

from __future__ import annotations

import json
import time

import jax
import numpy as np

from mechppl.io import owns_out_folder
from mechppl.models.base import Mechanism
from mechppl.models.noise import get_noise
from mechppl.models.registry import get_type

#: the bank's five types (thesis §5.4.2/§5.4.3; the latch is Latch 1)
ROBOT_TYPES = ("free", "fixed", "revolute", "prismatic", "latch-1")

#: The thesis's robot numbers (§5.4.3): Table 5.5 misclassifications of 10 experiments per
#: type, Table 5.6 the confusion (true -> estimated: count), Tables 5.7 / 5.8 the actuation
#: error mean (SD) [cm] without / with misclassified runs.
THESIS_ROBOT = {
    "misclassified": {"free": 2, "fixed": 0, "revolute": 4, "prismatic": 0, "latch-1": 0},
    "confusion": {"free": {"latch-1": 2}, "revolute": {"prismatic": 4}},
    "error_correct": {
        "free": (0.0, 0.0),
        "fixed": (0.0, 0.0),
        "revolute": (13.2, 10.2),
        "prismatic": (0.9, 1.0),
        "latch-1": (8.0, 5.2),
    },
    "error_all": {
        "free": (2.3, 4.6),
        "fixed": (0.0, 0.0),
        "revolute": (14.3, 8.2),
        "prismatic": (0.9, 1.0),
        "latch-1": (8.0, 5.2),
    },
}

WORLDS = ("physics", "kinematic")


def draw_true_mechanisms(key, types=ROBOT_TYPES, n: int = 10) -> list[Mechanism]:
    """``n`` mechanisms per type, θ drawn from each type's prior (type-major order)."""
    out = []
    for i, name in enumerate(types):
        kind = get_type(name)
        prior = kind.default_prior()
        if kind.n_params == 0 or prior is None:
            out += [Mechanism(kind, (), label=f"{kind.name}") for _ in range(n)]
            continue
        draws = np.asarray(prior.sample(jax.random.fold_in(key, i), (int(n),)), float)
        out += [Mechanism(kind, tuple(th), label=f"{kind.name} #{j}") for j, th in enumerate(draws)]
    return out


@owns_out_folder
def run_robot_study(
    *,
    seed: int = 0,
    experiments: int = 10,
    steps: int = 10,
    n_particles: int = 10_000,
    strategies=("random", "racing"),
    world: str = "physics",
    physics="realistic",
    action_set: str = "relative",
    workers: int = 1,
    out=None,
    verbose: bool = True,
) -> dict:
    """Run the study; returns the summary (also written to ``out`` if given).

    Args:
        seed: seed of the true parameters, the worlds' noise, the actions and the banks.
        experiments: experiments per type (thesis: 10).
        steps: actions per experiment (thesis: 10).
        n_particles: particles per type (thesis: 10,000).
        strategies: action selections, each a full run of the study (thesis: random; then
            the best active strategy — racing, the cheapest of the active ones).
        world: ``"physics"`` (MuJoCo, ``physics`` settings) or ``"kinematic"`` (the
            chapter-5 simulated world, for comparison).
        physics: the physics world's settings (preset name or ``PhysicsParams``).
        action_set: ``"relative"`` (the particle demo's) or ``"absolute"``.
        workers: threads stepping the physics worlds.
        out: output folder (``table.md``, ``summary.json``), or None.
        verbose: print the tables.
    """
    from mechppl.domain import EVAL24
    from mechppl.inference.smc import ParticleBank
    from mechppl.metric import actuation_error, confusion_matrix, noise_free_handles
    from mechppl.models.world import World
    from mechppl.physics import PhysicsWorld
    from mechppl.simulation.host_loop import run_host_loops

    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; choose 'physics' or 'kinematic'")
    for name, v in (("experiments", experiments), ("steps", steps), ("n_particles", n_particles)):
        if int(v) < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    noise = get_noise("thesis-ch5")
    bank = ParticleBank(types=ROBOT_TYPES, n_particles=int(n_particles), noise=noise.filter)
    key = jax.random.PRNGKey(int(seed))
    k_true, k_runs = jax.random.split(key)
    truths = draw_true_mechanisms(k_true, ROBOT_TYPES, int(experiments))
    if world == "physics":
        worlds = [PhysicsWorld(m, noise=noise.world, physics=physics) for m in truths]
    else:
        worlds = [World(m, noise=noise.world) for m in truths]
    # the physical truth's EVAL24 path, noise-free (the metric against what the robot meets)
    if world == "physics":
        quiet = [PhysicsWorld(m, noise=(0.0, 0.0), physics=physics) for m in truths]
        phys_paths = [q.run(key, EVAL24).handles[1:] for q in quiet]
    else:
        phys_paths = [noise_free_handles(m, EVAL24) for m in truths]
    true_types = [m.kind.name for m in truths]
    run_keys = jax.random.split(k_runs, len(truths))
    summary = {
        "study": "thesis-5.4-robot",
        "seed": int(seed),
        "experiments": int(experiments),
        "steps": int(steps),
        "n_particles": int(n_particles),
        "world": world,
        "physics": None if world != "physics" else worlds[0].physics.__dict__,
        "action_set": action_set,
        "strategies": {},
        "thesis": THESIS_ROBOT,
    }
    tables = []
    for strategy in strategies:
        t0 = time.perf_counter()
        states, rec = run_host_loops(
            bank,
            worlds,
            run_keys,
            steps=int(steps),
            strategy=strategy,
            action_set=action_set,
            workers=workers,
        )
        seconds = time.perf_counter() - t0
        rows = []
        for i, truth in enumerate(truths):
            st = jax.tree_util.tree_map(lambda a, i=i: a[i], states)
            mp, _, _ = bank.map_particle(st)
            mean = bank.posterior_mean(st)
            est_path = noise_free_handles(mp, EVAL24)
            rows.append(
                {
                    "true_type": truth.kind.name,
                    "true_theta": list(truth.theta),
                    "map_type": mp.kind.name,
                    "map_theta": list(mp.theta),
                    "mean_type": mean.kind.name,
                    "p_true_type": float(rec.posterior[i, -1][ROBOT_TYPES.index(truth.kind.name)]),
                    "error_map": actuation_error(mp, truth),
                    "error_mean": actuation_error(mean, truth),
                    "error_map_physical": float(
                        np.linalg.norm(est_path - phys_paths[i], axis=1).mean()
                    ),
                }
            )
        s = _summarise(rows, true_types, confusion_matrix)
        s["seconds"] = seconds
        s["runs"] = rows
        summary["strategies"][strategy] = s
        tables.append(_tables_md(strategy, s, summary))
    text = _header_md(summary) + "\n".join(tables)
    if verbose:
        print(text)
    if out is not None:
        from pathlib import Path

        from mechppl.io import write_text

        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        summary["files"] = ["table.md", "summary.json"]
        write_text(d / "table.md", text)
        write_text(d / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    return summary


#: The prepare phase's check of ``out`` (:func:`mechppl.io.check_folder_free`).
check_robot_out = run_robot_study.check_out


def _summarise(rows, true_types, confusion_matrix) -> dict:
    est = [r["map_type"] for r in rows]
    mat, labels = confusion_matrix(true_types, est, labels=ROBOT_TYPES)
    out = {"confusion": mat.tolist(), "labels": list(labels), "by_type": {}}
    for name in ROBOT_TYPES:
        sel = [r for r in rows if r["true_type"] == name]
        ok = [r for r in sel if r["map_type"] == name]

        def ms(vals):
            v = 100.0 * np.asarray(vals, float)
            return (float(v.mean()), float(v.std())) if v.size else (float("nan"),) * 2

        out["by_type"][name] = {
            "n": len(sel),
            "misclassified": len(sel) - len(ok),
            "error_correct_cm": ms([r["error_map"] for r in ok]),
            "error_all_cm": ms([r["error_map"] for r in sel]),
            "error_mean_estimate_all_cm": ms([r["error_mean"] for r in sel]),
            "error_physical_all_cm": ms([r["error_map_physical"] for r in sel]),
        }
    return out


def _header_md(summary) -> str:
    p = summary["physics"]
    phys = (
        f"physics: gripper {p['gripper_stiffness']:g} N/m, joint damping "
        f"{p['joint_damping']:g} N s/m, joint friction {p['joint_friction']:g} N, table "
        f"friction {p['table_friction']:g}"
        if p
        else "kinematic chapter-5 world"
    )
    return (
        f"# thesis-5.4-robot ({summary['world']} world)\n\n"
        f"{summary['experiments']} experiments per type, true θ from each type's prior, "
        f"{summary['steps']} {summary['action_set']} actions, particle bank "
        f"{summary['n_particles']} particles per type, chapter-5 noise; {phys}; "
        f"seed {summary['seed']}.\n"
        "Estimate: the MAP particle (thesis). Actuation error [cm] by mechppl.metric "
        "(EVAL24, kinematic truth); `physical`: against the physics world's own EVAL24 path.\n\n"
    )


def _tables_md(strategy, s, summary) -> str:
    th = THESIS_ROBOT
    lines = [f"## strategy: {strategy} ({s['seconds']:.1f} s)\n"]
    lines.append(
        "| type | Table 5.5 misclassified (ours / thesis) | Table 5.7 error correct [cm] "
        "(ours / thesis) | Table 5.8 error all [cm] (ours / thesis) | all, posterior mean "
        "[cm] | all, physical [cm] |"
    )
    lines.append("|---|---|---|---|---|---|")
    for name in ROBOT_TYPES:
        b = s["by_type"][name]
        ec, ea = b["error_correct_cm"], b["error_all_cm"]
        tc, ta = th["error_correct"][name], th["error_all"][name]
        em, ep = b["error_mean_estimate_all_cm"], b["error_physical_all_cm"]
        lines.append(
            f"| {name} | {b['misclassified']}/{b['n']} / {th['misclassified'][name]}/10 | "
            f"{ec[0]:.1f} ({ec[1]:.1f}) / {tc[0]:.1f} ({tc[1]:.1f}) | "
            f"{ea[0]:.1f} ({ea[1]:.1f}) / {ta[0]:.1f} ({ta[1]:.1f}) | "
            f"{em[0]:.1f} ({em[1]:.1f}) | {ep[0]:.1f} ({ep[1]:.1f}) |"
        )
    lines.append("\nTable 5.6, confusion (rows true, columns estimated; thesis in brackets):\n")
    lines.append("| true \\ est | " + " | ".join(ROBOT_TYPES) + " |")
    lines.append("|---" * (len(ROBOT_TYPES) + 1) + "|")
    for i, name in enumerate(ROBOT_TYPES):
        cells = []
        for j, est in enumerate(ROBOT_TYPES):
            ours = s["confusion"][i][j]
            if i == j:
                cells.append(f"{ours}")
            else:
                cells.append(f"{ours} [{th['confusion'].get(name, {}).get(est, 0)}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
