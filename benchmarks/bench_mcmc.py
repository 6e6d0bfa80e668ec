"""Time to a converged NUTS posterior and to a nested-sampling evidence, per closed-form
type, beside the particle bank's evidence at 10⁴ particles (issue #14's benchmark).

    python benchmarks/bench_mcmc.py [--data revolute-1] [--types free,fixed,revolute,prismatic]
                                    [--num-samples 1000] [--n-live 200] [--particles 10000]

Data: the issue's 8 pushes of ``table-3.3/<data>`` through ``World`` (seed 3),
``Noise(0.02, 0.01)``. Per type, three jobs each timed cold (first call: tracing and XLA
compile included) and warm (a second call with a new key, same shapes):

* ``sample_posterior`` — 4 vectorised chains, 500 warm-up + ``--num-samples`` draws (the
  defaults), sampling-importance-resampling start; reports r_hat max / bulk ESS min and
  whether the result is converged (r_hat ≤ 1.01, ESS ≥ 400) — the time *to a converged
  posterior* is the time of a call that returned converged chains;
* ``log_evidence`` — nested sampling (``--n-live`` live points), log Z ± se;
* the baseline: ``ParticleBank(types=(type,), n_particles=--particles,
  proposal="adapted").run`` — one filter pass, log Ẑ.

The exact log Z of the quadrature filter is printed beside the three for reference.

Latches (``--types ...,latch-1``): ``sample_posterior`` runs PMMH (1024-particle fixed-θ
filter, pilot + independence moves) and nested sampling uses the same filter (``--latch-live``
live points, 2 keys); each is run once (cold: compile included — a latch run is long
enough that compile is a small part), and the bank baseline is the bootstrap bank (the
adapted proposal has no latch form). No exact log Z: "—".
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
import warnings

import jax
import numpy as np

from mechppl.inference import ParticleBank, QuadratureFilter, run_filter
from mechppl.inference.mcmc import sample_posterior
from mechppl.inference.nested import log_evidence
from mechppl.models import Noise, World, get_instance

TARGETS = np.array(
    [(0.12, 0), (0.12, 0.12), (0, 0.12), (-0.12, 0.12), (-0.12, 0), (0, -0.12), (0.12, -0.12)]
    + [(0.06, 0)]
)
NOISE = Noise(0.02, 0.01)


def _timed(f, *a, **k):
    t0 = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t0


def _bank_run(bank, key, obs):
    return jax.block_until_ready(bank.run(key, TARGETS, obs))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="revolute-1")
    ap.add_argument("--types", default="free,fixed,revolute,prismatic")
    ap.add_argument("--num-samples", type=int, default=1000)
    ap.add_argument("--num-warmup", type=int, default=500)
    ap.add_argument("--n-live", type=int, default=200)
    ap.add_argument("--particles", type=int, default=10_000)
    ap.add_argument("--latch-live", type=int, default=50)
    args = ap.parse_args(argv)
    types = tuple(args.types.split(","))
    obs = np.asarray(
        World(get_instance(f"table-3.3/{args.data}"), noise=NOISE)
        .run(jax.random.PRNGKey(3), TARGETS)
        .observations
    )
    print(
        f"# bench_mcmc {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, jax {jax.__version__}"
    )
    print(f"# data table-3.3/{args.data}, {len(TARGETS)} pushes, {NOISE}")
    closed = tuple(t for t in types if not t.startswith("latch"))
    lz_q = dict.fromkeys(types, np.nan)
    if closed:
        qf = QuadratureFilter(closed, noise=NOISE)
        st, _ = run_filter(qf, jax.random.PRNGKey(0), TARGETS, obs)
        lz_q.update(zip(closed, np.asarray(qf.log_evidence(st), float), strict=True))
    rows = []
    for kind in types:
        latch = kind.startswith("latch")
        nuts, ns, bank = [], [], []
        for rep in range(1 if latch else 2):  # cold, warm
            key = jax.random.PRNGKey(rep)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                idata, t_n = _timed(
                    sample_posterior,
                    kind,
                    TARGETS,
                    obs,
                    NOISE,
                    key=key,
                    num_warmup=args.num_warmup,
                    num_samples=args.num_samples,
                )
            a = idata.log_likelihood.attrs
            nuts.append((t_n, a["method"], a["r_hat_max"], a["ess_bulk_min"], a["converged"]))
            n_live = args.latch_live if latch else args.n_live
            res, t_s = _timed(log_evidence, kind, TARGETS, obs, NOISE, key=key, n_live=n_live)
            ns.append((t_s, res.log_z, res.se, res.method))
            proposal = "bootstrap" if latch else "adapted"
            b = ParticleBank(
                types=(kind,), n_particles=args.particles, noise=NOISE, proposal=proposal
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                (bst, _), t_b = _timed(_bank_run, b, key, obs)
            bank.append((t_b, float(np.asarray(b.log_evidence(bst))[0])))
        rows.append((kind, lz_q[kind], nuts, ns, bank))
        n, s, b = nuts[-1], ns[-1], bank[-1]
        print(
            f"{kind}: {n[1]} cold {nuts[0][0]:.2f} s warm {n[0] if not latch else np.nan:.2f} s "
            f"r_hat {n[2]:.3f} ESS {n[3]:.0f} converged {bool(n[4])} | nested ({s[3]}) cold "
            f"{ns[0][0]:.2f} s warm {s[0]:.2f} s log Z {s[1]:.2f} ± {s[2]:.2f} | bank "
            f"(baseline) cold {bank[0][0]:.2f} s warm {b[0] * 1e3:.0f} ms log Z {b[1]:.2f} "
            f"| exact {lz_q[kind]:.2f}",
            flush=True,
        )
    print(
        "\n| type | NUTS cold / warm [s] | r_hat, ESS | nested cold / warm [s] | nested log Z "
        "| bank 10⁴ cold / warm [s] | bank log Z | exact log Z | NUTS warm / bank warm |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, q, nuts, ns, bank in rows:
        n, s, b = nuts[-1], ns[-1], bank[-1]
        conv = "" if n[4] else " (not converged)"
        warm = (lambda v: "—") if len(nuts) == 1 else (lambda v: f"{v:.1f}")
        exact = "—" if np.isnan(q) else f"{q:.2f}"
        print(
            f"| {kind} ({n[1]}) | {nuts[0][0]:.1f} / {warm(n[0])} | {n[2]:.3f}, {n[3]:.0f}{conv} "
            f"| {ns[0][0]:.1f} / {warm(s[0])} | {s[1]:.2f} ± {s[2]:.2f} | "
            f"{bank[0][0]:.1f} / {b[0]:.2f} | {b[1]:.2f} | {exact} | {n[0] / b[0]:.0f}× |"
        )


if __name__ == "__main__":
    main()
