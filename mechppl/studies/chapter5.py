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

Runs are ``vmap``-ped in batches of ``batch`` over one compiled closed loop
(:func:`mechppl.simulation.loop.make_loop_step`, strategies behind a ``lax.switch``); run r of
strategy s uses ``fold_in(fold_in(PRNGKey(seed), strategy_key_id(s)), r)`` — independent
of batch size and order, and of which other strategies run beside it. Outputs (``out``):
``results.nc``, ``summary.json``, ``table.md`` and figures.
"""

from __future__ import annotations

import datetime
import json
import math
import time
import zlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.actions import check_strategy
from mechppl.inference.bank_readout import map_particles
from mechppl.inference.smc import ParticleBank
from mechppl.io import check_output_dir, owns_out_folder, write_netcdf, write_text
from mechppl.metric import actuation_error
from mechppl.models.base import Mechanism
from mechppl.models.instances import TABLE_3_2
from mechppl.models.noise import get_noise
from mechppl.models.registry import FIXED, FREE, LATCH1, LATCH2, PRISMATIC, REVOLUTE
from mechppl.simulation.loop import make_loop_step
from mechppl.studies.chapter5_figures import estimate_of

#: The strategies of the study (random is the thesis's setting).
CH5_STRATEGIES: tuple[str, ...] = ("random", "entropy", "racing", "infogain")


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
    """The study's bank: chapter-5 filter noise, the five (six) types, ``history=steps``."""
    return ParticleBank(
        types=CH5_TYPES_BOTH_LATCHES if both_latches else CH5_TYPES,
        n_particles=int(n_particles),
        noise=get_noise("thesis-ch5").filter,
        rejuvenation=rejuvenation,
        proposal=proposal,
        history=max(int(steps), 1),
        **kwargs,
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
        _, theta, lw = map_particles(bank, carry.state)  # each type's highest-weight particle
        return {
            "posterior": jnp.concatenate([post0[None], recs.posterior]),
            "log_evidence": jnp.concatenate(
                [bank.log_evidence(carry0.state)[None], recs.log_evidence]
            ),
            "action": recs.action,
            "target": recs.target,
            "observation": recs.observation,
            "true_handle": recs.true_handle,
            "map_theta": theta.astype(jnp.float32),
            "map_log_weight": lw,
            "min_ess": jnp.stack([tp.min_ess for tp in carry.state.types]).astype(jnp.float32),
            "n_accepted": jnp.stack([tp.n_accepted for tp in carry.state.types]),
            "n_proposed": jnp.stack([tp.n_proposed for tp in carry.state.types]),
        }

    return run


@owns_out_folder
def run_chapter5_study(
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
    out: str | Path | None = None,
    progress: bool = True,
    figures: bool = True,
    verbose: bool = True,
    world_noise=None,
) -> dict:
    """Run the chapter-5 study and write its outputs (module docstring).

    Args:
        seed: PRNG seed (same seed, same results, whatever ``batch``).
        runs: runs per true type (thesis: 50); steps: actions per run (thesis: 10).
        n_particles: particles per type (thesis: 10,000).
        k: sampled observations per action (entropy) / per action and type (infogain).
        strategies: a subset of :data:`CH5_STRATEGIES` (or any registered strategy).
        rejuvenation: ``None`` (the thesis's setting), ``"mh"`` or ``"jitter"``
            (:class:`~mechppl.inference.smc.ParticleBank`).
        proposal: ``"bootstrap"`` (the thesis's) or ``"adapted"``.
        both_latches: six types (Latch 2 in the bank and among the truths).
        batch: runs vmapped at once (memory: ~2 MB per run at 10⁴ particles per type).
        out: output folder (``None``: write nothing).
        world_noise: the simulated world's ``Noise(sigma_trans, sigma_obs)`` [m] (default
            SPEC §4's chapter-5 world, 0.025 / 0.01; for ablations, ``docs/smc.md``).

    Returns:
        The summary dict (also ``out/summary.json``).
    """
    strategies = tuple(
        check_strategy(s) for s in ([strategies] if isinstance(strategies, str) else strategies)
    )
    if not strategies:
        raise ValueError("no strategy given")
    for name, v, lo in (
        ("runs", runs, 1),
        ("steps", steps, 1),
        ("n_particles", n_particles, 1),
        ("k", k, 1),
        ("batch", batch, 1),
    ):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be a positive integer; got {v!r}")
    runs, steps, k, batch = int(runs), int(steps), int(k), int(batch)
    if out is not None:
        out = check_output_dir(out, "study output folder")
    created = datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat()
    t_start = time.perf_counter()
    bank = make_ch5_bank(
        n_particles,
        rejuvenation=rejuvenation,
        proposal=proposal,
        both_latches=both_latches,
        steps=steps,
    )
    truths = ch5_truths(bank.types)
    if world_noise is None:
        world_noise = get_noise("thesis-ch5").world
    else:
        from mechppl.models.noise import Noise, check_noise

        world_noise = check_noise(Noise(*world_noise))
    run = make_ch5_run(bank, truths, strategies, steps=steps, k=k, world_noise=world_noise)
    n_true = len(truths)
    total = n_true * runs
    world_index = np.repeat(np.arange(n_true), runs).astype(np.int32)
    batch = min(batch, total)
    n_batches = math.ceil(total / batch)
    base = jax.random.PRNGKey(int(seed))
    from tqdm.auto import tqdm

    bar = tqdm(total=total * len(strategies), unit="run", desc="thesis-5.4", disable=not progress)
    bar.set_postfix_str("compiling")
    batched = jax.jit(jax.vmap(run, in_axes=(0, 0, None)))

    def keys_for(si):  # si: strategy_key_id, not the position in `strategies`
        ks = jax.random.fold_in(base, si)
        return jax.vmap(lambda r: jax.random.fold_in(ks, r))(jnp.arange(total))

    t0 = time.perf_counter()
    k0 = keys_for(0)[:batch]
    compiled = batched.lower(k0, jnp.asarray(world_index[:batch]), jnp.int32(0)).compile()
    compile_seconds = time.perf_counter() - t0
    results, timing = {}, {}
    for si, strategy in enumerate(strategies):
        bar.set_postfix_str(f"{strategy}")
        keys = keys_for(strategy_key_id(strategy))
        t1 = time.perf_counter()
        parts = []
        for b in range(n_batches):
            lo, hi = b * batch, min((b + 1) * batch, total)
            idx = np.arange(lo, lo + batch) % total  # pad the last batch by wrapping
            outb = compiled(keys[idx], jnp.asarray(world_index[idx]), jnp.int32(si))
            outb = jax.tree_util.tree_map(lambda a, m=hi - lo: np.asarray(a)[:m], outb)
            parts.append(outb)
            bar.update(hi - lo)
        res = {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        t2 = time.perf_counter()
        results[strategy] = res
        timing[strategy] = {
            "compile_seconds": compile_seconds,
            "run_seconds": t2 - t1,
            "seconds_per_step": (t2 - t1) / (total * steps),
        }
    bar.set_postfix_str("actuation errors")
    for strategy in strategies:
        results[strategy].update(_actuation(bank, truths, world_index, results[strategy]))
    bar.set_postfix_str("done")
    bar.close()
    summary = summarise_ch5(
        bank,
        truths,
        world_index,
        results,
        timing,
        config={
            "seed": int(seed),
            "runs": runs,
            "steps": steps,
            "n_particles": int(n_particles),
            "k": k,
            "strategies": list(strategies),
            "rejuvenation": rejuvenation,
            "proposal": proposal,
            "both_latches": bool(both_latches),
            "batch": batch,
            "action_set": "absolute",
            "filter_noise": dict(bank.noise._asdict()),
            "world_noise": dict(world_noise._asdict()),
        },
    )
    summary["total_seconds"] = time.perf_counter() - t_start
    from mechppl.io import package_version

    summary["mechppl_version"] = package_version()
    summary["created"] = created
    if out is not None:
        ds = to_dataset_ch5(bank, truths, world_index, results, summary)
        summary["files"] = write_ch5_outputs(
            out, ds, summary, bank, truths, results, world_index, figures=figures
        )
    if verbose:
        print(format_ch5_table(summary))
    return summary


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


#: The prepare phase's check of ``out`` (:func:`mechppl.io.check_folder_free`).
check_ch5_out = run_chapter5_study.check_out


def summarise_ch5(bank, truths, world_index, results, timing, *, config) -> dict:
    """The summary dict (module docstring)."""
    from mechppl.analysis.calibration import log_score, reliability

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


def to_dataset_ch5(bank, truths, world_index, results, summary):
    """The study as an xarray Dataset, dims (strategy, run, step, type, param, xy)."""
    import xarray as xr

    strategies = list(results)
    names = list(bank.hypothesis_names)

    def stack(key):
        return np.stack([results[s][key] for s in strategies])

    ds = xr.Dataset(
        {
            "posterior": (
                ("strategy", "run", "step", "type"),
                stack("posterior"),
                {"long_name": "p(type | o_1:t)", "units": "1"},
            ),
            "log_evidence": (
                ("strategy", "run", "step", "type"),
                stack("log_evidence"),
                {"long_name": "log Z-hat per type", "units": "nat"},
            ),
            "action": (
                ("strategy", "run", "action_step"),
                stack("action"),
                {"long_name": "chosen action index (absolute set)"},
            ),
            "target": (("strategy", "run", "action_step", "xy"), stack("target"), {"units": "m"}),
            "observation": (
                ("strategy", "run", "action_step", "xy"),
                stack("observation"),
                {"units": "m"},
            ),
            "true_handle": (
                ("strategy", "run", "action_step", "xy"),
                stack("true_handle"),
                {"units": "m"},
            ),
            "map_theta": (
                ("strategy", "run", "type", "param"),
                stack("map_theta"),
                {"long_name": "highest-weight particle's theta per type (padded)"},
            ),
            "min_ess": (
                ("strategy", "run", "type"),
                stack("min_ess"),
                {"long_name": "smallest reweighting ESS"},
            ),
            "estimated_type": (
                ("strategy", "run"),
                stack("estimated_type"),
                {"long_name": "argmax posterior type index"},
            ),
            "actuation_error": (
                ("strategy", "run"),
                stack("actuation_error_cm"),
                {"units": "cm", "long_name": "actuation error (thesis 5.4.1)"},
            ),
            "true_type": (
                ("run",),
                np.asarray([names.index(truths[w].kind.name) for w in world_index], np.int32),
            ),
        },
        coords={
            "strategy": strategies,
            "type": names,
            "step": np.arange(results[strategies[0]]["posterior"].shape[1]),
            "action_step": np.arange(1, results[strategies[0]]["action"].shape[1] + 1),
            "xy": ["x", "y"],
        },
        attrs={
            "title": "mechppl thesis-5.4 study",
            "config": json.dumps(summary["config"]),
            "mechppl_version": summary.get("mechppl_version", ""),
            "created": summary.get("created", ""),
            "Conventions": "CF-1.8",
        },
    )
    return ds


def write_ch5_outputs(
    out, ds, summary, bank, truths, results, world_index, *, figures=True
) -> list[str]:
    """``results.nc``, ``summary.json``, ``table.md`` and the figures, each atomically."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_netcdf(ds, out / "results.nc")
    written = ["results.nc", "summary.json", "table.md"]
    if figures:
        from mechppl.studies import chapter5_figures as F

        written += F.write_figures(out, bank, truths, results, world_index, summary)
    summary["files"] = sorted(written)
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    write_text(out / "table.md", format_ch5_table(summary) + "\n")
    return sorted(written)


__all__ = [
    "CH5_STRATEGIES",
    "CH5_TYPES",
    "CH5_TYPES_BOTH_LATCHES",
    "THESIS_CH5",
    "ch5_truths",
    "format_ch5_table",
    "make_ch5_bank",
    "make_ch5_run",
    "run_chapter5_study",
    "summarise_ch5",
]
