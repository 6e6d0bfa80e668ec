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

The study is :data:`ROBOT_CONFIG` with the options as overrides (:func:`robot_config`),
run by the one study engine (:mod:`mechppl.studies.runner`) with this module's reporter:
all experiments of a strategy run side by side in the host loop
(:func:`mechppl.simulation.host_loop.run_host_loops`: one vmapped bank update per step for
all of them; the worlds stepped on the host), every strategy on the same keys.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from mechppl.domain import EVAL24
from mechppl.io import write_text
from mechppl.metric import actuation_error, confusion_matrix, noise_free_handles
from mechppl.models.base import Mechanism
from mechppl.models.registry import get_type
from mechppl.physics import PhysicsWorld
from mechppl.studies.overrides import config_with
from mechppl.studies.reporters import Reporter, StudyRun
from mechppl.studies.runner import check_study_folder, run_config_study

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


#: the robot study's config before its options (:func:`robot_config`): the bank over the
#: five types with the chapter-5 noise, the chapter-5 world noise, paired keys
ROBOT_CONFIG = """
strategies = ["random", "racing"]

[study]
name = "thesis-5.4-robot"
title = "Thesis section 5.4.3: the robot experiments in the physics world"
reporter = "thesis-5.4-robot"

[hypotheses]
types = ["free", "fixed", "revolute", "prismatic", "latch-1"]

[filter]
kind = "particle"
noise = "thesis-ch5"
n_particles = 10000

[truth]
instances = []

[world]
kind = "physics"
physics = "realistic"
noise = "thesis-ch5"

[run]
trials = 1
steps = 10
seed = 0
batch_trials = 1
keys = "robot"
"""


def robot_config(
    *,
    seed: int = 0,
    experiments: int = 10,
    steps: int = 10,
    n_particles: int = 10_000,
    strategies=("random", "racing"),
    world: str = "physics",
    physics="realistic",
    action_set: str = "relative",
):
    """(config, TOML text) of the robot study (:func:`run_robot_study`'s options): the true
    mechanisms drawn from ``split(PRNGKey(seed))[0]`` (:func:`draw_true_mechanisms`, written
    into the config), one trial each, every strategy on the same keys (``"robot"``)."""
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; choose 'physics' or 'kinematic'")
    for name, v in (("experiments", experiments), ("steps", steps), ("n_particles", n_particles)):
        if int(v) < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    if not isinstance(physics, str):
        raise ValueError("physics: give a preset name (mechppl.physics.PHYSICS_PRESETS)")
    k_true = jax.random.split(jax.random.PRNGKey(int(seed)))[0]
    truths = draw_true_mechanisms(k_true, ROBOT_TYPES, int(experiments))
    changes = {
        "strategies": [str(s) for s in strategies],
        "filter": {"n_particles": int(n_particles)},
        "actions": {"set": action_set},
        "truth": {
            "instances": [],
            "mechanisms": [
                {"type": m.kind.name, "name": m.label, "theta": [float(v) for v in m.theta]}
                for m in truths
            ],
        },
        "world": {"kind": world, "physics": physics if world == "physics" else None},
        "run": {"steps": int(steps), "seed": int(seed)},
    }
    comment = "mechppl study thesis-5.4-robot (robot_config)"
    return config_with("thesis-5.4-robot", changes, comment=comment, text=ROBOT_CONFIG)


def run_robot_study(*, out=None, verbose: bool = True, progress: bool = False, **options) -> dict:
    """Run (or resume) the study; returns the summary (also written to ``out`` if given).

    Args:
        out: output folder (``table.md``, ``summary.json``, ``results.nc``), or None.
        verbose: print the tables; progress: a progress bar over batches.
        options: :func:`robot_config`'s: ``seed`` (of the true parameters, the worlds'
            noise, the actions and the banks), ``experiments`` (per type; thesis 10),
            ``steps`` (per experiment; thesis 10), ``n_particles`` (per type; thesis
            10,000), ``strategies`` (each a full run of the study on the same keys; thesis:
            random, then racing, the cheapest active one), ``world`` (``"physics"``,
            MuJoCo with the ``physics`` preset, or ``"kinematic"``, the chapter-5 world),
            ``action_set`` (``"relative"``, the particle demo's, or ``"absolute"``).
    """
    cfg, text = robot_config(**options)
    summary = run_config_study(cfg, out, config_text=text, progress=progress)
    if verbose:
        print(_text(summary))
    return summary


def check_robot_out(*, out=None, **options) -> None:
    """The prepare phase's check of ``out``: new, empty, or a folder of the same settings."""
    if out is not None:
        check_study_folder(out, robot_config(**options)[0])


def _final(bank, state) -> dict:
    """A run's estimates, on the host: the MAP particle (the thesis's) and the posterior
    mean in the MAP type, each as its type's index and θ (padded)."""
    p_max = max(k.n_params for k in bank.types)
    out = {}
    for label, m in (("map", bank.map_particle(state)[0]), ("mean", bank.posterior_mean(state))):
        out[f"{label}_type"] = np.int32(bank.hypothesis_names.index(m.kind.name))
        out[f"{label}_theta"] = np.pad(np.asarray(m.theta, float), (0, p_max - len(m.theta)))
    return out


def _estimate(bank, h, theta) -> Mechanism:
    kind = bank.types[int(h)]
    return Mechanism(kind, tuple(float(v) for v in theta[: kind.n_params]))


def _summary(run: StudyRun) -> dict:
    cfg, bank, truths = run.cfg, run.built.filt, run.built.truths
    physical = cfg.world.kind == "physics"
    key = jax.random.PRNGKey(int(cfg.run.seed))
    if physical:  # the physical truth's EVAL24 path, noise-free (what the robot meets)
        quiet = [PhysicsWorld(m, noise=(0.0, 0.0), physics=cfg.world.physics) for m in truths]
        phys_paths = [q.run(key, EVAL24).handles[1:] for q in quiet]
    else:
        phys_paths = [noise_free_handles(m, EVAL24) for m in truths]
    summary = {
        "study": "thesis-5.4-robot",
        "seed": int(cfg.run.seed),
        "experiments": len(truths) // len(ROBOT_TYPES),
        "steps": int(cfg.run.steps),
        "n_particles": int(cfg.filter.n_particles),
        "world": cfg.world.kind,
        "physics": run.built.worlds[0].physics.__dict__ if physical else None,
        "action_set": cfg.actions.set,
        "strategies": {},
        "thesis": THESIS_ROBOT,
    }
    f = {n: run.stacked(n, runs=True) for n in ("posterior", *REPORTER_FIELDS)}
    for si, strategy in enumerate(cfg.strategies):
        rows = []
        for i, truth in enumerate(truths):
            mp = _estimate(bank, f["map_type"][si, i], f["map_theta"][si, i])
            mean = _estimate(bank, f["mean_type"][si, i], f["mean_theta"][si, i])
            est_path = noise_free_handles(mp, EVAL24)
            p_true = f["posterior"][si, i, -1][ROBOT_TYPES.index(truth.kind.name)]
            rows.append(
                {
                    "true_type": truth.kind.name,
                    "true_theta": list(truth.theta),
                    "map_type": mp.kind.name,
                    "map_theta": list(mp.theta),
                    "mean_type": mean.kind.name,
                    "p_true_type": float(p_true),
                    "error_map": actuation_error(mp, truth),
                    "error_mean": actuation_error(mean, truth),
                    "error_map_physical": float(
                        np.linalg.norm(est_path - phys_paths[i], axis=1).mean()
                    ),
                }
            )
        s = _summarise(rows, [m.kind.name for m in truths], confusion_matrix)
        s["seconds"] = sum(run.seconds(si))
        s["runs"] = rows
        summary["strategies"][strategy] = s
    return summary


def _text(summary: dict) -> str:
    return _header_md(summary) + "\n".join(
        _tables_md(strategy, s, summary) for strategy, s in summary["strategies"].items()
    )


def _write(out, run: StudyRun, summary: dict, figures: bool) -> list[str]:
    write_text(Path(out) / "table.md", _text(summary))
    return ["table.md"]


#: the fields of :func:`_final` kept in every batch
REPORTER_FIELDS = ("map_type", "map_theta", "mean_type", "mean_theta")
#: the robot study's reporter (``study.reporter = "thesis-5.4-robot"``): the runs go
#: through the host loop on either world, the estimates read from each final bank state
REPORTER = Reporter(
    summary=_summary,
    write=_write,
    text=_text,
    final=_final,
    fields=REPORTER_FIELDS,
    host_loop=True,
)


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
