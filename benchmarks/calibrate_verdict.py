"""The model-quality verdict's false-alarm rate and power (issue #24 item 3).

Run:  python benchmarks/calibrate_verdict.py [--part calibrate,power,particles]
      [--logs 200] [--power-logs 100] [--steps 12] [--particles 2000] [--batch 50]
      [--seed 0] [--out docs/figures/calibrate_verdict.json]
      [--noise thesis-ch5|learned] [--sigma-trans S] [--types a,b] [--cases a,b]
      [--worlds 0.1,0.025] [--right-type N]

**The logs.** Each log is simulated in the kinematic world (the world's own step,
``models.world._run_impl``, vmapped over logs): ``--steps`` absolute targets drawn uniformly
from the thesis's 3 × 3 grid (±0.12 m; the targets of ``calibrate_learned_noise.py``),
σ_obs 0.01 m, the world's σ_trans per row of the table.

**The check.** Every log gets the model-quality check ``identify`` runs on a leading type:
:func:`mechppl.analysis.model_quality.sampled_check` of identify's default bank
(``make_filter(proposal=DEFAULT_PROPOSAL)``: ``--particles`` per type, 2,000 by default,
the filter noise thesis-ch5, σ_trans 0.10 m, σ_obs 0.01 m) restricted to the checked type
(``_single_type_filter``, what ``model_check`` does), with its 256 predictive draws per
step. One compiled program per checked type: the check's own jitted scan
(``_check_chunk``) vmapped over a batch of ``--batch`` logs (the same shapes); the
six-type filter's posterior is not run (the check of one type does not read it).

**Calibration** (``--part calibrate``): logs from correct models — each of the six planar
types with θ from its default prior — checked against their TRUE type, in three worlds:
σ_trans 0.10 m (the filter's own noise: the filter's model describes the logs exactly),
0.025 m (the thesis's ch. 5 world) and 0 (ideal physics), the last two the "real robot"
worlds where the filter's default is conservative. Every flag is a false alarm; the table
gives the rate of the old rule (χ² upper tail, the PIT's two-sided KS; ``ModelCheck.flagged``)
and the new (:func:`mechppl.app.verdict.assess` not ``"misfit"``) with Clopper–Pearson
95 % upper bounds. ``--retable FILE`` prints a saved run's tables under the current rule
(from its stored p-values, no filter run).

**Power** (``--part power``): logs of mechanisms outside the plain types, checked against
each plain type the filter would pick (revolute and prismatic; the free body too for the
2-DoF object). "picked" is the candidate with the larger log score (its log evidence);
the table gives the fraction of logs where the picked candidate fails
(``assess(check) == "misfit"``) and where every candidate fails (what makes identify say
"no hypothesis explains the log" when those are the checked leading types).

**Particles** (``--part particles``): the calibration's false alarms at a tenth of the
particles on the same logs (is the rate a property of the particle count?).

**The filter's noise** (issue #24 item 4): ``--noise learned`` builds the bank as
``identify --noise learned`` does (``make_filter(learned=True)``: σ_trans × σ_obs over the
3 × 9 levels of ``mechppl.noise_presets``, marginalised; ``--particles`` per type and
level) and checks each type with its own learned-noise marginal (``_single_type_filter``),
each row then holding the checked type's posterior over σ_trans and σ_obs after the log;
``--sigma-trans S`` fixes the filter's σ_trans at S m (σ_obs 0.01 m; with ``--noise
learned``, σ_obs learned at that σ_trans). The logs do not depend on the filter: the same
seed, cells and ``--batch`` give the same logs under any noise. ``--types``, ``--cases``
and ``--worlds`` restrict the cells; ``--right-type N`` also runs the whole six-type bank
(no predictive draws) on the first N logs of each calibration cell and tabulates the
right-type rate (its arg-max). Measured: ``docs/logs.md``, "Learned noise as identify's
default?".

Prints the tables (markdown) and writes every log's row as JSON (``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
import zlib

import jax
import jax.numpy as jnp
import numpy as np

GRID = np.array([[x, y] for x in (-0.12, 0.0, 0.12) for y in (-0.12, 0.0, 0.12)])
SIGMA_OBS = 0.01
CAL_WORLDS = (0.10, 0.025, 0.0)
POWER_WORLDS = (0.025, 0.0)


# ------------------------------------------------------------------------ the 2-DoF object
def _tether_type():
    """A free body on a tether: it follows the gripper inside a disc of radius R about an
    anchor a (θ = (a_x, a_y, R) [m], configuration = the handle (x, y) [m]) and is held on
    the circle where the gripper pulls beyond it (the quasi-static end of a taut tether:
    the closest point of the disc). Two degrees of freedom inside, one on the rim: no
    thesis type."""
    from mechppl.models.base import clip_norm
    from mechppl.models.custom import custom_type

    def project(th, x):
        a, r = th[:2], th[2]
        d = x - a
        n = jnp.linalg.norm(d)
        return a + d * jnp.minimum(1.0, r / jnp.maximum(n, 1e-12))

    def step(th, x, target):
        return project(th, x + clip_norm(target - x, 0.5))

    return custom_type(
        "tethered-free-body",
        param_names=("anchor_x", "anchor_y", "length"),
        config_names=("x", "y"),
        start=lambda th: jnp.zeros(2, th.dtype),
        handle=lambda th, x: x,
        step=step,
        project=project,
        example_theta=(0.03, 0.0, 0.08),
    )


# ------------------------------------------------------------------------ the cases
def _prior_theta(kind):
    def draw(key):
        return kind.default_prior().sample(key) if kind.n_params else jnp.zeros((0,))

    return draw


def power_cases():
    """name -> (kind, θ sampler key -> (n_params,), world bias, candidate types)."""
    from mechppl.models import get_type

    rev_spring = get_type("revolute-spring")
    pri_spring = get_type("prismatic-spring")
    rev_stops = get_type("revolute-stops")
    pri_stops = get_type("prismatic-stops")
    rev_fric = get_type("revolute-friction")
    rev = get_type("revolute")
    plain = ("revolute", "prismatic")

    def with_last(kind, value):
        def draw(key):
            return kind.default_prior().sample(key).at[-1].set(value)

        return draw

    def door_closed_stop(key):  # a door stopped at its start on one side, 90° open on the other
        th = rev_stops.default_prior().sample(key)
        return th.at[2].set(0.0).at[3].set(jnp.pi / 2)

    def drawer_short(key):  # closed at the start, 5 cm of travel
        th = pri_stops.default_prior().sample(key)
        return th.at[1].set(0.0).at[2].set(0.05)

    def tether(key):
        ang = jax.random.uniform(key, (), minval=-jnp.pi, maxval=jnp.pi)
        return jnp.array([0.03 * jnp.cos(ang), 0.03 * jnp.sin(ang), 0.08])

    return {
        "door, return spring 300 N/m": (
            rev_spring,
            with_last(rev_spring, math.log(300.0)),
            1.0,
            plain,
        ),
        "drawer, return spring 300 N/m": (
            pri_spring,
            with_last(pri_spring, math.log(300.0)),
            1.0,
            plain,
        ),
        "door against its closed stop (δ ∈ [0, 90°])": (rev_stops, door_closed_stop, 1.0, plain),
        "drawer against its stops (β ∈ [0, 5 cm])": (pri_stops, drawer_short, 1.0, plain),
        "stiff hinge, dry friction 10 N": (rev_fric, with_last(rev_fric, 10.0), 1.0, plain),
        "damped hinge (moves half the way: world bias 0.5)": (rev, _prior_theta(rev), 0.5, plain),
        "2-DoF: free body on a 8 cm tether": (_tether_type(), tether, 1.0, plain + ("free",)),
    }


# ------------------------------------------------------------------------ simulate and check
def simulator(kind, draw_theta, steps):
    """jit(vmap) of one log: key, σ_trans, bias -> (targets (T, 2), observations (T, 2))."""
    from mechppl.models.base import DEFAULT_CONTROLLER
    from mechppl.models.observation import Gaussian
    from mechppl.models.world import _run_impl

    grid = jnp.asarray(GRID, jnp.float32)

    def one(key, s_trans, bias):
        kt, kg, kr = jax.random.split(key, 3)
        th = draw_theta(kt)
        tg = grid[jax.random.randint(kg, (steps,), 0, grid.shape[0])]
        _, obs = _run_impl(kind, DEFAULT_CONTROLLER, kr, th, tg, s_trans, Gaussian(SIGMA_OBS), bias)
        return tg, obs

    return jax.jit(jax.vmap(one, in_axes=(0, None, None)))


def checker(bank, type_name, steps):
    """jit(vmap) of identify's model-quality check of one type over logs: key, targets,
    observations -> (residuals (T, 2), PIT (T, 2), log-score steps (T,), noise posterior
    (K,)), per log — the key stream of ``sampled_check`` on an unchunked log
    (``split(key)``, ``init``, the check's scan over every step). The last output is the
    checked type's posterior over the noise levels after the log under learned noise
    (``NoiseMarginal.noise_posterior``), (0,) for a fixed-noise bank."""
    from mechppl.analysis.model_quality import CHECK_SAMPLES, _check_chunk, _single_type_filter

    filt = _single_type_filter(bank, type_name)
    learned = hasattr(filt, "noise_posterior")

    def one(key, tg, ob):
        key, k0 = jax.random.split(key)
        carry = (key, filt.init(k0))
        (_, st), (r, p, s) = _check_chunk(filt, CHECK_SAMPLES, carry, tg, ob, jnp.ones(steps, bool))
        return r, p, s, (filt.noise_posterior(st) if learned else jnp.zeros((0,)))

    return jax.jit(jax.vmap(one))


def classifier(bank, steps):
    """jit(vmap) of the whole six-type bank's filter over logs (no predictive draws): key,
    targets, observations -> the posterior over its types (H,) after the log (the right
    type: its arg-max; ``--right-type``)."""

    def one(key, tg, ob):
        key, k0 = jax.random.split(key)

        def body(c, inp):
            k, s = c
            k, ku = jax.random.split(k)
            return (k, bank.update(ku, s, *inp)), None

        (_, st), _ = jax.lax.scan(body, (key, bank.init(k0)), (tg, ob))
        return bank.posterior(st)

    return jax.jit(jax.vmap(one))


def checks_of(res, pit, steps):
    """``ModelCheck``s of the batch's rows (the fields ``sampled_check`` computes)."""
    from scipy import stats

    from mechppl.analysis.model_quality import ModelCheck

    out = []
    arrays = (np.asarray(res, float), np.asarray(pit, float), np.asarray(steps, float))
    for r, p, s in zip(*arrays, strict=True):
        chi2 = float(np.sum(r**2))
        pv = float(stats.chi2.sf(chi2, r.size)) if np.isfinite(chi2) else 0.0
        pk = float(stats.kstest(p.reshape(-1), "uniform").pvalue)
        out.append(
            ModelCheck(r, p, chi2, r.size, pv, pk, float(s.sum()), s, pv < 0.01 or pk < 0.01)
        )
    return out


def _res_bias_p(check) -> float:
    """P(χ²(D) ≥ ‖Σ_t r_t‖² / T) of the standardised residuals (a Gaussian bias test)."""
    from scipy import stats

    r = np.asarray(check.residuals, float)
    z = r.sum(0) / np.sqrt(r.shape[0])
    return float(stats.chi2.sf(float(z @ z), r.shape[-1]))


def _max_step_p(check) -> float:
    """P(the largest step's ‖r_t‖² ≥ the observed) for T independent χ²(D) steps."""
    from scipy import stats

    r = np.asarray(check.residuals, float)
    m = float(np.max(np.sum(r**2, -1)))
    return float(-np.expm1(r.shape[0] * stats.chi2.logcdf(m, r.shape[-1])))


def _old_assess(check) -> str:
    """The rule before this benchmark (χ² upper tail, χ² lower tail, two-sided PIT KS)."""
    if check.p_value < 0.01:
        return "misfit"
    if row_p_lower(check) < 0.01:
        return "overdispersed"
    return "misfit" if check.pit_p_value < 0.01 else "fits"


def row_p_lower(check) -> float:
    from mechppl.app import verdict

    return verdict.chi2_lower_p(check)


def reread(rows) -> None:
    """Each check's reading by :func:`mechppl.app.verdict.reading` on its stored p-values
    (``--retable``: the tables of a saved run under the current rule)."""
    from mechppl.app import verdict

    def one(r):
        ps = (r["p_pit_tails"], r["p_pit_bias"], r["p_pit_sign"], r["p_chi2_lower"])
        r["reading"] = verdict.reading(*ps)

    for r in rows:
        if r["part"] == "calibrate":
            one(r)
        else:
            for v in r.values():
                if isinstance(v, dict):
                    one(v)


def row_of(check) -> dict:
    from mechppl.app import verdict

    return {
        "chi2": round(check.chi2, 3),
        "dof": check.dof,
        "p_chi2_upper": check.p_value,
        "p_chi2_lower": verdict.chi2_lower_p(check),
        "p_pit_ks": check.pit_p_value,
        "p_pit_tails": verdict.pit_tail_p(check),
        "p_pit_bias": verdict.pit_bias_p(check),
        "p_pit_sign": verdict.pit_sign_p(check),
        "pit": np.round(check.pit, 4).tolist(),
        "p_res_bias": _res_bias_p(check),
        "n_beyond": int(np.sum(np.any((check.pit <= 0) | (check.pit >= 1), -1))),
        "log_score": round(check.log_score, 3),
        "old_flagged": bool(check.p_value < 0.01 or check.pit_p_value < 0.01),
        "old_reading": _old_assess(check),
        "p_max_step": _max_step_p(check),
        "reading": verdict.assess(check),
    }


def run_batches(sim, chk, key, n, batch, s_trans, bias=1.0, cls=None, n_cls=0):
    """``n`` logs in batches of ``batch`` (the last padded: one shape, one program):
    their checks, the noise posteriors of the checked type (n, K) and, with ``cls``
    (:func:`classifier`), the six-type posteriors (≥ n_cls, H) of the first ``n_cls``
    logs rounded up to whole batches (else ``None``)."""
    checks, noise, post = [], [], []
    for b0 in range(0, n, batch):
        kb = jax.random.fold_in(key, b0)
        ks, kc = jax.random.split(kb)
        tg, ob = sim(jax.random.split(ks, batch), jnp.float32(s_trans), jnp.float32(bias))
        r, p, s, nz = chk(jax.random.split(kc, batch), tg, ob)
        checks += checks_of(r, p, s)[: n - b0]
        noise += np.asarray(nz, float).tolist()[: n - b0]
        if cls is not None and b0 < n_cls:  # own keys: the checks' keys are those of before
            kp = jax.random.split(jax.random.fold_in(kb, 7), batch)
            post += np.asarray(cls(kp, tg, ob), float).tolist()[: n - b0]
    return checks, noise, (post if cls is not None else None)


def noise_fields(bank, p_noise) -> dict:
    """A row's learned-noise fields from the checked type's (K,) noise posterior: its
    margins over σ_trans and σ_obs [m] and the most probable level (``{}`` for a
    fixed-noise bank)."""
    if not p_noise:
        return {}
    marg = bank.level_posteriors(p_noise)
    lv = bank.levels[int(np.argmax(p_noise))]
    return {
        "p_sigma_trans": {f"{k:g}": round(v, 4) for k, v in marg["sigma_trans"].items()},
        "p_sigma_obs": {f"{k:g}": round(v, 4) for k, v in marg["sigma_obs"].items()},
        "map_noise": [float(lv.sigma_trans), float(lv.sigma_obs)],
    }


def _tag(name: str, w: float) -> int:
    """A cell's key tag, the same in every process (``hash`` of a str is not)."""
    return zlib.crc32(f"{name}|{w:g}".encode()) % 2**31


def clopper_pearson_upper(k: int, n: int, level: float = 0.95) -> float:
    """Two-sided Clopper–Pearson interval's upper end (level 95 %)."""
    from scipy import stats

    if k >= n:
        return 1.0
    return float(stats.beta.ppf(1 - (1 - level) / 2, k + 1, n - k))


# ------------------------------------------------------------------------ the parts
def calibrate(a, bank, rows, n_particles):
    from mechppl.models import get_type
    from mechppl.models.registry import THESIS_TYPES

    cls = classifier(bank, a.steps) if a.right_type > 0 else None
    names = bank.hypothesis_names
    for kind in THESIS_TYPES:
        kind = get_type(kind.name)
        if a.types and kind.name not in a.types.split(","):
            continue
        sim = simulator(kind, _prior_theta(kind), a.steps)
        chk = checker(bank, kind.name, a.steps)
        for w in worlds_of(a, CAL_WORLDS):
            t = time.perf_counter()
            key = jax.random.fold_in(jax.random.key(a.seed), _tag(kind.name, w))
            checks, noise, post = run_batches(
                sim, chk, key, a.logs, a.batch, w, cls=cls, n_cls=a.right_type
            )
            dt = time.perf_counter() - t
            for i, c in enumerate(checks):
                extra = noise_fields(bank, noise[i])
                if post is not None and i < len(post):
                    extra |= {
                        "best": names[int(np.argmax(post[i]))],
                        "p_true": round(post[i][names.index(kind.name)], 4),
                    }
                rows.append(
                    {
                        "part": "calibrate",
                        "particles": n_particles,
                        "type": kind.name,
                        "world_sigma_trans": w,
                        "i": i,
                    }
                    | row_of(c)
                    | extra
                )
            fa = sum(not r["reading"] != "misfit" for r in rows[-len(checks) :])
            fo = sum(r["old_flagged"] for r in rows[-len(checks) :])
            print(
                f"# {kind.name} σ_trans {w}: old {fo}/{len(checks)}, "
                f"new {fa}/{len(checks)} ({dt:.0f} s)",
                flush=True,
            )


def worlds_of(a, default):
    """The world σ_trans levels [m] of ``--worlds`` (default: the part's own)."""
    return tuple(float(v) for v in a.worlds.split(",")) if a.worlds else default


def power(a, bank, rows):
    for name, (kind, draw, bias, cands) in power_cases().items():
        if a.cases and not any(c in name for c in a.cases.split(",")):
            continue
        sim = simulator(kind, draw, a.steps)
        chks = {c: checker(bank, c, a.steps) for c in cands}
        for w in worlds_of(a, POWER_WORLDS):
            t = time.perf_counter()
            key = jax.random.fold_in(jax.random.key(a.seed + 1), _tag(name, w))
            per = {c: [] for c in cands}
            pnz = {c: [] for c in cands}
            for b0 in range(0, a.power_logs, a.batch):
                kb = jax.random.fold_in(key, b0)
                ks, kc = jax.random.split(kb)
                tg, ob = sim(jax.random.split(ks, a.batch), jnp.float32(w), jnp.float32(bias))
                for j, c in enumerate(cands):  # the same logs for every candidate
                    kj = jax.random.split(jax.random.fold_in(kc, j), a.batch)
                    r, p, s, nz = chks[c](kj, tg, ob)
                    per[c] += checks_of(r, p, s)[: a.power_logs - b0]
                    pnz[c] += np.asarray(nz, float).tolist()[: a.power_logs - b0]
            for i in range(a.power_logs):
                cs = {c: per[c][i] for c in cands}
                pick = max(cands, key=lambda c: cs[c].log_score)
                rows.append(
                    {"part": "power", "case": name, "world_sigma_trans": w, "i": i, "picked": pick}
                    | {f"{c}": row_of(cs[c]) | noise_fields(bank, pnz[c][i]) for c in cands}
                )
            print(f"# {name} σ_trans {w}: {time.perf_counter() - t:.0f} s", flush=True)


def _table_calibration(rows, particles):
    from mechppl.models.registry import THESIS_TYPES

    print(f"\nFalse alarms on logs from correct models ({particles} particles per type):\n")
    print(
        "| true type | world σ_trans [m] | logs | old rule: flagged | old: CP 95 % upper | "
        "new rule: fails | new: CP 95 % upper | median χ²/dof | old flags from χ² / PIT only |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    cal = [r for r in rows if r["part"] == "calibrate" and r["particles"] == particles]
    for kind in THESIS_TYPES:
        for w in sorted({r["world_sigma_trans"] for r in cal}, reverse=True):
            rs = [
                r
                for r in rows
                if r["part"] == "calibrate"
                and r["particles"] == particles
                and r["type"] == kind.name
                and r["world_sigma_trans"] == w
            ]
            if not rs:
                continue
            n = len(rs)
            fo = sum(r["old_flagged"] for r in rs)
            fn = sum(not r["reading"] != "misfit" for r in rs)
            by_chi2 = sum(r["p_chi2_upper"] < 0.01 for r in rs)
            by_pit = sum(r["old_flagged"] and r["p_chi2_upper"] >= 0.01 for r in rs)
            med = np.median([r["chi2"] / r["dof"] for r in rs])
            print(
                f"| {kind.name} | {w:g} | {n} | {fo} ({100 * fo / n:.1f} %) | "
                f"{100 * clopper_pearson_upper(fo, n):.1f} % | {fn} ({100 * fn / n:.1f} %) | "
                f"{100 * clopper_pearson_upper(fn, n):.1f} % | {med:.2f} | {by_chi2} / {by_pit} |"
            )


def _table_power(rows):
    print(
        "\nPower on mismatches (picked: the plain type of the larger log score; all: "
        "every candidate fails):\n"
    )
    print(
        "| case | world σ_trans [m] | logs | picked (most often) | old rule: picked flagged | "
        "new rule: picked fails | new rule: all candidates fail | median χ²/dof (picked) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    names = list(dict.fromkeys(r["case"] for r in rows if r["part"] == "power"))
    pw = sorted({r["world_sigma_trans"] for r in rows if r["part"] == "power"}, reverse=True)
    for name in names:
        for w in pw:
            rs = [
                r
                for r in rows
                if r["part"] == "power" and r["case"] == name and r["world_sigma_trans"] == w
            ]
            if not rs:
                continue
            n = len(rs)
            cands = [k for k in rs[0] if isinstance(rs[0][k], dict)]
            picks = [r["picked"] for r in rs]
            most = max(set(picks), key=picks.count)
            po = sum(r[r["picked"]]["old_flagged"] for r in rs)
            pn = sum(r[r["picked"]]["reading"] == "misfit" for r in rs)
            al = sum(all(r[c]["reading"] == "misfit" for c in cands) for r in rs)
            med = np.median([r[r["picked"]]["chi2"] / r[r["picked"]]["dof"] for r in rs])
            print(
                f"| {name} | {w:g} | {n} | {most} ({picks.count(most)}/{n}) | "
                f"{100 * po / n:.0f} % | {100 * pn / n:.0f} % | {100 * al / n:.0f} % | {med:.2f} |"
            )


def _table_extra(rows, particles):
    """The right-type rate (``--right-type``) and the checked type's learned noise (the
    mean posterior of each σ_trans level), where the rows have them; nothing otherwise."""
    from mechppl.models.registry import THESIS_TYPES

    cal = [r for r in rows if r["part"] == "calibrate" and r["particles"] == particles]
    has_best = any("best" in r for r in cal)
    levels = sorted({k for r in cal for k in r.get("p_sigma_trans", {})}, key=float)
    if not (has_best or levels):
        return
    print(f"\nRight type and learned σ_trans on the same logs ({particles} particles per type):\n")
    head = ["true type", "world σ_trans [m]", "logs"]
    head += ["right type (six-type posterior's arg-max)", "mean P(true type)"] if has_best else []
    head += [f"mean P(σ_trans {v} m \\| log, true type)" for v in levels]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for kind in THESIS_TYPES:
        for w in sorted({r["world_sigma_trans"] for r in cal}, reverse=True):
            rs = [r for r in cal if r["type"] == kind.name and r["world_sigma_trans"] == w]
            if not rs:
                continue
            cells = [kind.name, f"{w:g}", str(len(rs))]
            if has_best:
                rb = [r for r in rs if "best" in r]
                right = sum(r["best"] == kind.name for r in rb)
                cells += [f"{right}/{len(rb)} ({100 * right / max(len(rb), 1):.0f} %)"]
                cells += [f"{np.mean([r['p_true'] for r in rb]):.2f}" if rb else "—"]
            cells += [f"{np.mean([r['p_sigma_trans'][v] for r in rs]):.2f}" for v in levels]
            print("| " + " | ".join(cells) + " |")


def tables(rows) -> None:
    for n_p in sorted({r["particles"] for r in rows if r["part"] == "calibrate"}, reverse=True):
        _table_calibration(rows, n_p)
        _table_extra(rows, n_p)
    if any(r["part"] == "power" for r in rows):
        _table_power(rows)


def build_bank(a, n_particles: int):
    """Identify's bank (``make_filter``, adapted proposal) with ``n_particles`` per type and
    the filter noise of ``--noise`` / ``--sigma-trans``."""
    from mechppl.app.identify import DEFAULT_PROPOSAL, make_filter
    from mechppl.noise_presets import DEFAULT_SIGMA_OBS

    opts = dict(n_particles=n_particles, proposal=DEFAULT_PROPOSAL)
    if a.noise == "learned":
        st = a.sigma_trans
        return make_filter(**opts, learned=True if st is None else (DEFAULT_SIGMA_OBS, (st,)))
    if a.sigma_trans is not None:
        return make_filter(**opts, noise=(a.sigma_trans, SIGMA_OBS))
    return make_filter(**opts)


def noise_label(a) -> str:
    """The filter noise in words (the default's words unchanged: ``thesis-ch5 noise``)."""
    if a.noise == "learned":
        st = (
            "σ_trans × σ_obs 3 × 9"
            if a.sigma_trans is None
            else f"σ_obs 9 at σ_trans {a.sigma_trans:g} m"
        )
        return f"learned noise, {st} levels"
    if a.sigma_trans is not None:
        return f"σ_trans {a.sigma_trans:g} m, σ_obs {SIGMA_OBS:g} m"
    return "thesis-ch5 noise"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="calibrate,power,particles")
    ap.add_argument("--logs", type=int, default=200, help="logs per (type, world)")
    ap.add_argument("--power-logs", type=int, default=100, help="logs per (case, world)")
    ap.add_argument(
        "--particle-logs",
        type=int,
        default=100,
        help="logs per (type, world) of the reduced-particle rerun",
    )
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--noise",
        choices=("thesis-ch5", "learned"),
        default="thesis-ch5",
        help="the filter's noise: identify's default (σ_trans 0.10 m, σ_obs 0.01 m) or "
        "learned (identify --noise learned: the 3 × 9 σ_trans × σ_obs levels marginalised)",
    )
    ap.add_argument(
        "--sigma-trans",
        type=float,
        default=None,
        help="the filter's σ_trans [m] instead (σ_obs 0.01 m; with --noise learned: σ_obs "
        "learned at this σ_trans, as identify --noise learned --sigma-trans)",
    )
    ap.add_argument("--types", default=None, help="calibrate only these types (a, b, ...)")
    ap.add_argument("--cases", default=None, help="power: only cases whose name holds one")
    ap.add_argument("--worlds", default=None, help="only these world σ_trans [m] (a, b, ...)")
    ap.add_argument(
        "--right-type",
        type=int,
        default=0,
        help="calibrate: the six-type bank's posterior on the first N logs of each cell "
        "(whole batches; the right-type rate)",
    )
    ap.add_argument("--out", default=None, help="every log's row as JSON")
    ap.add_argument(
        "--retable", default=None, help="a saved --out JSON: its tables under the current rule"
    )
    a = ap.parse_args(argv)
    parts = set(a.part.split(","))
    if a.retable:
        with open(a.retable) as f:
            saved = json.load(f)
        rows = saved["rows"]
        reread(rows)
        print(f"{a.retable}: {saved['machine']}, {saved['wall_s']:.0f} s, {saved['args']}")
        tables(rows)
        return

    t0 = time.perf_counter()
    rows: list[dict] = []
    bank = build_bank(a, a.particles)
    if "calibrate" in parts:
        calibrate(a, bank, rows, a.particles)
    if "particles" in parts:
        small = build_bank(a, a.particles // 10)
        b = argparse.Namespace(**(vars(a) | {"logs": a.particle_logs}))
        calibrate(b, small, rows, a.particles // 10)
    if "power" in parts:
        power(a, bank, rows)
    wall = time.perf_counter() - t0
    print(
        f"\n{platform.node()} ({os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}), "
        f"{wall:.0f} s; {a.steps} pushes from the 3 × 3 grid; identify's bank "
        f"({noise_label(a)}, adapted proposal), {a.particles} particles per type; seed {a.seed}"
    )
    tables(rows)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(
                {"args": vars(a), "wall_s": wall, "machine": platform.node(), "rows": rows},
                f,
                indent=None,
            )


if __name__ == "__main__":
    main()
