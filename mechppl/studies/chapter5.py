"""The thesis's chapter-5 simulation study (§5.4.2), reproduced and beaten: ``mechppl study
thesis-5.4``.

A particle bank (:class:`~mechppl.inference.smc.ParticleBank`) over five types — free,
fixed, revolute, prismatic, Latch 1 (six with ``both_latches``) — with 10,000 particles per
type and the chapter-5 filter noise (σ_trans 0.10 m, σ_obs 0.01 m) watches the Table 3.2
true instance of each type in a world with noise 0.025 / 0.01 m (SPEC §4), 50 runs × 10
actions per true type, actions from the absolute set (Fig. 3-2a). For each strategy
(random — the thesis's —, entropy, racing, infogain) and true type it reports:

* misclassifications (Table 5.1) and the confusion matrix (Table 5.2) — the identified
  type is the one with the largest posterior p(m | o) after the last action;
* the actuation error (SPEC §7, thesis §5.4.1) of the estimate — the particle with the
  largest weight within the identified type, run from the anchored start along EVAL24 —
  over correctly classified runs (Table 5.3) and over all runs (Table 5.4), mean and SD
  in cm;
* calibration: every step's probability of the leading type against how often it is the
  true one (reliability table and ECE);
* the evidence reliability flags of the bank (:meth:`ParticleBank.unreliable`): how many
  runs ended with the true type's (or any type's) evidence flagged.

The study is the bundled ``thesis-5.4.toml`` with the options as overrides
(:func:`ch5_config`), run by the one study engine (:mod:`mechppl.studies.runner`:
batches written as they finish, resumed from a folder of the same settings, the one
``results.nc``) with this module's reporter (``study.reporter = "thesis-5.4"``: the final
bank read-outs of each run, :func:`summarise_ch5`, ``table.md`` and the figures of
:mod:`.chapter5_figures`). Run r = m · runs + t of strategy s has key
``fold_in(fold_in(PRNGKey(seed), strategy_key_id(s)), r)`` — independent of batch size and
order, and of which other strategies run beside it.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.actions import check_strategy
from mechppl.analysis.calibration import log_score, reliability
from mechppl.domain import STRATEGY_NAMES
from mechppl.inference.bank_readout import map_particles
from mechppl.inference.smc import ParticleBank
from mechppl.inference.spec import FilterSpec, build_filter
from mechppl.io import package_version, write_text
from mechppl.metric import actuation_error
from mechppl.models.base import Mechanism
from mechppl.models.instances import INSTANCES, TABLE_3_2
from mechppl.models.noise import Noise, check_noise, get_noise
from mechppl.models.registry import FIXED, FREE, LATCH1, LATCH2, PRISMATIC, REVOLUTE
from mechppl.simulation.loop import make_loop_step
from mechppl.studies.chapter5_figures import estimate_of, write_figures
from mechppl.studies.overrides import config_with
from mechppl.studies.reporters import Reporter, StudyRun
from mechppl.studies.runner import check_study_folder, run_config_study

#: The strategies of the study (random is the thesis's setting).
CH5_STRATEGIES: tuple[str, ...] = STRATEGY_NAMES


def strategy_key_id(strategy: str) -> int:
    """The integer a strategy's run keys are folded from: its position in
    :data:`CH5_STRATEGIES` (so a study of any subset, in any order, repeats the full
    study's runs of that strategy), or for another registered strategy a stable number
    from its name (CRC-32, above the built-in ids)."""
    if strategy in CH5_STRATEGIES:
        return CH5_STRATEGIES.index(strategy)
    return len(CH5_STRATEGIES) + zlib.crc32(strategy.encode()) % (1 << 20)


#: The bank's types: thesis §5.4.2 (five) and with both latches (six).
CH5_TYPES = (FREE, FIXED, REVOLUTE, PRISMATIC, LATCH1)
CH5_TYPES_BOTH_LATCHES = (FREE, FIXED, REVOLUTE, PRISMATIC, LATCH1, LATCH2)

#: Thesis §5.4.2, Tables 5.1, 5.3, 5.4 (random actions, 50 runs per type); "latch" is Latch 1.
THESIS_CH5 = {
    "misclassified": {"free": 5, "fixed": 0, "revolute": 2, "prismatic": 0, "latch-1": 6},
    "actuation_error_cm_correct": {
        "free": (0.0, 0.0),
        "fixed": (0.0, 0.0),
        "revolute": (5.2, 6.8),
        "prismatic": (0.9, 0.6),
        "latch-1": (9.9, 5.9),
    },
    "actuation_error_cm_all": {
        "free": (1.4, 4.7),
        "fixed": (0.0, 0.0),
        "revolute": (5.3, 6.7),
        "prismatic": (0.9, 0.6),
        "latch-1": (10.0, 5.5),
    },
    # Table 5.2's off-diagonal entries (true, estimated): "the free model and latch are
    # frequently confused", "true revolute joints can be confused with prismatic joints"
    "confusion_offdiagonal": {
        ("free", "latch-1"): 5,
        ("revolute", "prismatic"): 2,
        ("latch-1", "free"): 6,
    },
}


def ch5_truths(types) -> tuple[Mechanism, ...]:
    """The Table 3.2 true instance of each of ``types`` (thesis §5.4.2: "a single true
    mechanism for each of the 5 mechanism types")."""
    by_type = {m.kind.name: m for m in TABLE_3_2}
    missing = [k.name for k in types if k.name not in by_type]
    if missing:
        raise ValueError(f"Table 3.2 has no instance of {missing}")
    return tuple(by_type[k.name] for k in types)


def make_ch5_bank(
    n_particles: int = 10_000,
    *,
    rejuvenation: str | None = None,
    proposal: str = "bootstrap",
    both_latches: bool = False,
    steps: int = 10,
    **kwargs,
) -> ParticleBank:
    """The study's bank: chapter-5 filter noise, the five (six) types, ``history=steps``
    (``kwargs``: other :class:`~mechppl.inference.spec.FilterSpec` fields)."""
    return build_filter(
        FilterSpec(
            "particle",
            CH5_TYPES_BOTH_LATCHES if both_latches else CH5_TYPES,
            noise=get_noise("thesis-ch5").filter,
            n_particles=int(n_particles),
            rejuvenation=rejuvenation,
            proposal=proposal,
            history=max(int(steps), 1),
            **kwargs,
        )
    )


def make_ch5_run(bank: ParticleBank, truths, strategies, *, steps: int, k: int, world_noise):
    """``run(key, world_index, strategy_index) -> dict`` of one closed-loop run (pure)."""
    init, step = make_loop_step(
        bank,
        truths,
        strategy=tuple(strategies),
        action_set="absolute",
        k=k,
        world_noise=world_noise,
    )

    def run(key, world_index, strategy_index):
        carry0 = init(key, world_index)
        keys = jax.random.split(key, steps)

        def body(c, kt):
            return step(kt, c, world_index, strategy_index)

        carry, recs = jax.lax.scan(body, carry0, keys)
        post0 = bank.posterior(carry0.state)
        return {
            "posterior": jnp.concatenate([post0[None], recs.posterior]),
            "log_evidence": jnp.concatenate(
                [bank.log_evidence(carry0.state)[None], recs.log_evidence]
            ),
            "action": recs.action,
            "target": recs.target,
            "observation": recs.observation,
            "true_handle": recs.true_handle,
            **_final(bank, carry.state),
        }

    return run


def ch5_config(
    *,
    seed: int = 0,
    runs: int = 50,
    steps: int = 10,
    n_particles: int = 10_000,
    k: int = 10,
    strategies=CH5_STRATEGIES,
    rejuvenation: str | None = None,
    proposal: str = "bootstrap",
    both_latches: bool = False,
    batch: int = 25,
    world_noise=None,
):
    """(config, TOML text) of the chapter-5 study: the bundled ``thesis-5.4.toml`` with the
    options of :func:`run_chapter5_study` as overrides, the bank's ``history`` the steps,
    ``batch // M`` trials per batch, keys ``"chapter5"`` with each strategy's key id
    :func:`strategy_key_id`, and this module's reporter."""
    strategies = tuple(
        check_strategy(s) for s in ([strategies] if isinstance(strategies, str) else strategies)
    )
    if not strategies:
        raise ValueError("no strategy given")
    for name, v in (("runs", runs), ("steps", steps), ("n_particles", n_particles), ("k", k)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be a positive integer; got {batch!r}")
    types = CH5_TYPES_BOTH_LATCHES if both_latches else CH5_TYPES
    names = {id(m): n for n, m in INSTANCES.items()}
    world = {}
    if world_noise is not None:
        wn = check_noise(Noise(*world_noise))
        world = {"sigma_trans": float(wn.sigma_trans), "sigma_obs": float(wn.sigma_obs)}
    changes = {
        "strategies": list(strategies),
        "study": {"reporter": "thesis-5.4"},
        "hypotheses": {"types": [t.name for t in types]},
        "filter": {
            "n_particles": int(n_particles),
            "proposal": proposal,
            "rejuvenation": "none" if rejuvenation is None else rejuvenation,
            "history": max(int(steps), 1),
        },
        "actions": {"k": int(k)},
        "truth": {"instances": [names[id(m)] for m in ch5_truths(types)]},
        "world": world,
        "run": {
            "trials": int(runs),
            "steps": int(steps),
            "seed": int(seed),
            "batch_trials": min(int(runs), max(1, int(batch) // len(types))),
            "strategy_keys": [strategy_key_id(s) for s in strategies],
        },
    }
    return config_with("thesis-5.4.toml", changes, comment="mechppl study thesis-5.4 (ch5_config)")


def run_chapter5_study(
    *,
    out: str | Path | None = None,
    progress: bool = True,
    figures: bool = True,
    verbose: bool = True,
    **options,
) -> dict:
    """Run (or resume) the chapter-5 study and write its outputs (module docstring).

    Args:
        out: output folder (``None``: write nothing); a folder of the same settings resumes
            from its finished batches.
        progress / figures / verbose: a progress bar; the figures; print ``table.md``.
        options: :func:`ch5_config`'s: ``seed`` (same seed, same results, whatever
            ``batch``), ``runs`` (per true type; thesis 50), ``steps`` (thesis 10),
            ``n_particles`` (per type; thesis 10,000), ``k`` (sampled observations per
            action (entropy) / per action and type (infogain)), ``strategies`` (a subset
            of :data:`CH5_STRATEGIES` or any registered strategy), ``rejuvenation``
            (``None``, the thesis's; ``"mh"`` or ``"jitter"``), ``proposal``
            (``"bootstrap"``, the thesis's, or ``"adapted"``), ``both_latches`` (six
            types), ``batch`` (runs vmapped at once, ~2 MB per run at 10⁴ particles per
            type), ``world_noise`` (the world's ``Noise(sigma_trans, sigma_obs)`` [m];
            default SPEC §4's chapter-5 world, 0.025 / 0.01).
    """
    cfg, text = ch5_config(**options)
    summary = run_config_study(cfg, out, config_text=text, progress=progress, figures=figures)
    if verbose:
        print(format_ch5_table(summary))
    return summary


def check_ch5_out(*, out=None, **options) -> None:
    """The prepare phase's check of ``out``: new, empty, or a folder of the same settings."""
    if out is not None:
        check_study_folder(out, ch5_config(**options)[0])


def _final(bank: ParticleBank, state) -> dict:
    """The reporter's read-outs of a run's final bank state: per type the highest-weight
    particle's θ (H, P_max) and log weight, the smallest ESS, the MH moves' counts."""
    _, theta, lw = map_particles(bank, state)  # each type's highest-weight particle
    return {
        "map_theta": theta.astype(jnp.float32),
        "map_log_weight": lw,
        "min_ess": jnp.stack([tp.min_ess for tp in state.types]).astype(jnp.float32),
        "n_accepted": jnp.stack([tp.n_accepted for tp in state.types]),
        "n_proposed": jnp.stack([tp.n_proposed for tp in state.types]),
    }


def _results(run: StudyRun) -> tuple[np.ndarray, dict]:
    """(world_index (R,), {strategy: per-run arrays (R, ...)}) of the runs, R = M * trials
    true-mechanism-major, as :func:`summarise_ch5` and the figures read them."""
    M, N = len(run.built.truths), run.cfg.run.trials
    world_index = np.repeat(np.arange(M), N).astype(np.int32)
    fields = {f: run.stacked(f, runs=True) for f in ("posterior", "log_evidence", *REPORTER_FIELDS)}
    ds = run.ds
    results = {}
    for si, s in enumerate(run.cfg.strategies):
        res = {f: a[si] for f, a in fields.items()}
        res["estimated_type"] = ds["estimated_type"].values[si].reshape(-1)
        res["actuation_error_cm"] = ds["actuation_error"].values[si].reshape(-1)
        results[s] = res
    return world_index, results


def _dataset(ds, run: StudyRun):
    """The one dataset with the MAP particle per type, the smallest ESS, the identified
    type and the actuation error of its MAP particle (per run)."""
    bank, truths = run.built.filt, run.built.truths
    M, N = len(truths), run.cfg.run.trials
    world_index = np.repeat(np.arange(M), N)
    post, theta = run.stacked("posterior", runs=True), run.stacked("map_theta", runs=True)
    acts = [
        _actuation(bank, truths, world_index, {"posterior": post[si], "map_theta": theta[si]})
        for si in range(post.shape[0])
    ]
    est = np.stack([a["estimated_type"] for a in acts])
    err = np.stack([a["actuation_error_cm"] for a in acts])
    run3 = ("strategy", "true_mechanism", "trial")
    shape = (post.shape[0], M, N)
    return ds.assign(
        map_theta=((*run3, "type", "param"), run.stacked("map_theta"), _ATTRS["map_theta"]),
        min_ess=((*run3, "type"), run.stacked("min_ess"), _ATTRS["min_ess"]),
        estimated_type=(run3, est.reshape(shape), _ATTRS["estimated_type"]),
        actuation_error=(run3, err.reshape(shape), _ATTRS["actuation_error"]),
    )


#: CF attributes of the reporter's variables
_ATTRS = {
    "map_theta": {"long_name": "highest-weight particle's theta per type (padded)", "units": "1"},
    "min_ess": {"long_name": "smallest reweighting ESS", "units": "1"},
    "estimated_type": {"long_name": "index (into type) of the identified type", "units": "1"},
    "actuation_error": {"long_name": "actuation error (thesis 5.4.1)", "units": "cm"},
}


def _summary(run: StudyRun) -> dict:
    cfg, bank = run.cfg, run.built.filt
    world_index, results = _results(run)
    total = len(world_index)
    timing = {}
    for si, s in enumerate(cfg.strategies):
        comp, secs = run.seconds(si)
        timing[s] = {
            "compile_seconds": comp,
            "run_seconds": secs,
            "seconds_per_step": secs / (total * cfg.run.steps),
        }
    f = cfg.filter
    summary = summarise_ch5(
        bank,
        run.built.truths,
        world_index,
        results,
        timing,
        config={
            "seed": int(cfg.run.seed),
            "runs": cfg.run.trials,
            "steps": cfg.run.steps,
            "n_particles": int(f.n_particles),
            "k": cfg.actions.k,
            "strategies": list(cfg.strategies),
            "rejuvenation": None if f.rejuvenation == "none" else f.rejuvenation,
            "proposal": f.proposal,
            "both_latches": "latch-2" in cfg.hypotheses.types,
            "batch": len(run.built.truths) * cfg.run.batch_trials,
            "action_set": cfg.actions.set,
            "filter_noise": dict(bank.noise._asdict()),
            "world_noise": dict(run.built.world_noise._asdict()),
        },
    )
    summary["total_seconds"] = run.session["run_seconds_this_session"]
    summary["mechppl_version"] = package_version()
    summary["created"] = run.session["created"]
    return summary


def _write(out, run: StudyRun, summary: dict, figures: bool) -> list[str]:
    """``table.md`` and (``figures``) the chapter-5 figures (:mod:`.chapter5_figures`)."""
    write_text(Path(out) / "table.md", format_ch5_table(summary) + "\n")
    if not figures:
        return ["table.md"]
    world_index, results = _results(run)
    bank, truths = run.built.filt, run.built.truths
    return ["table.md", *write_figures(out, bank, truths, results, world_index, summary)]


def _actuation(bank, truths, world_index, res) -> dict:
    """Identified type (argmax posterior after the last action) and the actuation error [cm]
    of its highest-weight particle, per run."""
    post = res["posterior"][:, -1]  # (R, H)
    est = np.argmax(post, axis=1)
    err = np.empty(len(est))
    for r, (h, w) in enumerate(zip(est, world_index, strict=True)):
        err[r] = 100.0 * actuation_error(
            estimate_of(bank, int(h), res["map_theta"][r, h]), truths[int(w)]
        )
    return {"estimated_type": est.astype(np.int32), "actuation_error_cm": err}


def _mean_sd(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"mean": None, "sd": None, "n": 0}
    return {
        "mean": float(x.mean()),
        "sd": float(x.std(ddof=1)) if x.size > 1 else 0.0,
        "n": int(x.size),
    }


def summarise_ch5(bank, truths, world_index, results, timing, *, config) -> dict:
    """The summary dict (module docstring)."""

    names = list(bank.hypothesis_names)
    true_names = [m.kind.name for m in truths]
    out = {
        "study": "thesis-5.4",
        "config": config,
        "types": names,
        "true_types": true_names,
        "true_instances": [m.label for m in truths],
        "thesis": {
            "misclassified": THESIS_CH5["misclassified"],
            "actuation_error_cm_correct": {
                t: {"mean": v[0], "sd": v[1]}
                for t, v in THESIS_CH5["actuation_error_cm_correct"].items()
            },
            "actuation_error_cm_all": {
                t: {"mean": v[0], "sd": v[1]}
                for t, v in THESIS_CH5["actuation_error_cm_all"].items()
            },
        },
        "strategies": {},
    }
    true_h = np.array([names.index(true_names[w]) for w in world_index])
    for strategy, res in results.items():
        est = res["estimated_type"]
        err = res["actuation_error_cm"]
        # the bank's own rule (ParticleBank.unreliable) on the recorded ESS; a latch under
        # rejuvenation counts as jittered (conservative: the run does not record whether
        # it resampled, and the bootstrap resamples within a push or two)
        flags = bank.flags_from(res["min_ess"], bank.rejuvenation is not None)  # (R, H)
        dead = ~np.isfinite(res["log_evidence"][:, -1])
        flags = flags & ~dead
        per_type = {}
        for w, tname in enumerate(true_names):
            sel = world_index == w
            ok = sel & (est == true_h)
            per_type[tname] = {
                "runs": int(sel.sum()),
                "misclassified": int((sel & (est != true_h)).sum()),
                "actuation_error_cm_correct": _mean_sd(err[ok]),
                "actuation_error_cm_all": _mean_sd(err[sel]),
                "p_true_type_final": float(np.mean(res["posterior"][sel, -1, names.index(tname)])),
                "true_type_evidence_flagged": int(flags[sel, names.index(tname)].sum()),
            }
        conf = np.zeros((len(true_names), len(names)), int)
        for w, h in zip(world_index, est, strict=True):
            conf[w, h] += 1
        post = res["posterior"]  # (R, T+1, H)
        T = post.shape[1] - 1
        pooled = post[:, 1:].reshape(-1, post.shape[-1])
        truth = np.repeat(true_h, T)
        rel = reliability(pooled, truth, top_label=True)
        acc = res["n_accepted"].sum(0) / np.maximum(res["n_proposed"].sum(0), 1)
        out["strategies"][strategy] = {
            "per_type": per_type,
            "misclassified_total": int((est != true_h).sum()),
            "runs_total": int(len(est)),
            "actuation_error_cm_all": _mean_sd(err),
            "confusion_matrix": {
                "rows_true": true_names,
                "columns_estimated": names,
                "counts": conf.tolist(),
            },
            "ece": float(rel.ece),
            "log_score": float(log_score(pooled, truth)),
            "reliability": {
                "edges": [float(v) for v in rel.edges],
                "forecast": [None if np.isnan(v) else float(v) for v in rel.forecast],
                "frequency": [None if np.isnan(v) else float(v) for v in rel.frequency],
                "count": [int(v) for v in rel.count],
            },
            "unreliable": {
                "runs_true_type_flagged": int(flags[np.arange(len(est)), true_h].sum()),
                "runs_any_type_flagged": int(flags.any(1).sum()),
                "flagged_by_type": {n: int(flags[:, h].sum()) for h, n in enumerate(names)},
            },
            "rejuvenation_acceptance": {
                n: (None if res["n_proposed"][:, h].sum() == 0 else float(acc[h]))
                for h, n in enumerate(names)
            },
            "timing": timing[strategy],
        }
    return out


def _fmt(ms) -> str:
    if ms is None or ms.get("mean") is None:
        return "—"
    return f"{ms['mean']:.1f} ({ms['sd']:.1f})"


def format_ch5_table(summary: dict) -> str:
    """Tables 5.1–5.4 beside the thesis's, one block per strategy (markdown)."""
    cfg = summary["config"]
    th = summary["thesis"]
    lines = [
        f"# thesis-5.4 — particle bank, {cfg['n_particles']} particles/type, {cfg['runs']} runs × "
        f"{cfg['steps']} actions per true type, rejuvenation={cfg['rejuvenation']}, "
        f"proposal={cfg['proposal']}, seed {cfg['seed']}",
        "",
        "Thesis column: §5.4.2 with random actions (Tables 5.1, 5.3, 5.4).",
        "",
    ]
    names = summary["types"]
    for strategy, s in summary["strategies"].items():
        lines += [
            f"## {strategy}: {s['misclassified_total']} of {s['runs_total']} misclassified; "
            f"ECE {s['ece']:.3f}; {s['timing']['seconds_per_step'] * 1e3:.1f} ms per step",
            "",
            "| true type | misclassified (thesis) | actuation error, correct [cm] (thesis) "
            "| actuation error, all [cm] (thesis) | runs with the true type's evidence "
            "flagged unreliable |",
            "|---|---|---|---|---|",
        ]
        for t, row in s["per_type"].items():
            tm = th["misclassified"].get(t)
            tc = th["actuation_error_cm_correct"].get(t)
            ta = th["actuation_error_cm_all"].get(t)
            flagged = row["true_type_evidence_flagged"]
            lines.append(
                f"| {t} | {row['misclassified']} / {row['runs']} ({'—' if tm is None else tm}) "
                f"| {_fmt(row['actuation_error_cm_correct'])} ({_fmt(tc) if tc else '—'}) "
                f"| {_fmt(row['actuation_error_cm_all'])} ({_fmt(ta) if ta else '—'}) | {flagged} |"
            )
        conf = s["confusion_matrix"]
        lines += ["", "Confusion (rows true, columns estimated): " + ", ".join(names), ""]
        lines += ["| true \\ est. | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for t, row in zip(conf["rows_true"], conf["counts"], strict=True):
            lines.append(f"| {t} | " + " | ".join(str(v) for v in row) + " |")
        lines.append("")
    return "\n".join(lines)


#: the fields of :func:`_final` kept in every batch
REPORTER_FIELDS = ("map_theta", "map_log_weight", "min_ess", "n_accepted", "n_proposed")
#: the chapter-5 study's reporter (``study.reporter = "thesis-5.4"``)
REPORTER = Reporter(
    summary=_summary,
    write=_write,
    text=format_ch5_table,
    dataset=_dataset,
    final=_final,
    fields=REPORTER_FIELDS,
)


__all__ = [
    "CH5_STRATEGIES",
    "CH5_TYPES",
    "CH5_TYPES_BOTH_LATCHES",
    "THESIS_CH5",
    "ch5_config",
    "ch5_truths",
    "format_ch5_table",
    "make_ch5_bank",
    "make_ch5_run",
    "run_chapter5_study",
    "summarise_ch5",
]
