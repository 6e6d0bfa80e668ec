"""What the sub-stepped latch flow costs to trace and compile, against its throughput.

Run:  python benchmarks/bench_latch_compile.py [--variants today,current] [--loop/--no-loop]

For latch-1 and latch-2 and each flow variant, three programs, each timed cold
(``jax.clear_caches()`` first): trace (``jax.jit(f).trace``), lower (``.lower()``), XLA
compile (``.compile()``), the recursive jaxpr equation count and the lowered StableHLO
text size (cheap proxies of compile cost), and the steady run time (best of 5 after a
warm-up):

* ``step``: ``step_all`` (the batched nominal step the filters call: ``lax.map`` over
  chunks of 256 vmapped states) on 10^4 states from the prior, latched, random targets
  within ±0.15 m — reported as state-steps/s;
* ``bank``: one update of a one-type ``ParticleBank`` of 10^4 particles;
* ``loop`` (both latches together): the closed loop of a small study — a bank over
  revolute, latch-1 and latch-2 (1000 particles per type), true worlds latch-1, latch-2
  and revolute, random/entropy/racing behind the loop's ``lax.switch``, 3 absolute
  actions, vmapped over 3 runs as the study runner does.

Variants (``--variants``): ``today`` is the flow before 2026-12-23 (latch-1: a
``while_loop`` whose body unrolls 10 sub-steps in Python; latch-2: ``fori_loop(...,
unroll=10)``; both traced in place at every step), kept here as the baseline; ``current``
is the package as it is (today's flows behind one ``jax.jit`` per type and controller,
``latch._traced_flow``, = ``shared``); the others are the candidates measured for that
change (``benchmarks/RESULTS.md``); ``none`` has no sub-steps at all (the flows' share of
a program). Each variant's step and loop results are compared bit for bit with the first
variant's in the same run.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference import bank_core
from mechppl.inference.smc import ParticleBank
from mechppl.models import INSTANCES, get_type
from mechppl.models import latch as latch_mod
from mechppl.models.simulate import step_all
from mechppl.simulation.loop import make_closed_loop

N = 10_000


# ----------------------------------------------------------------------------- variants
def _l1_today(self, k, z, controller):
    block = 10

    def body(c):
        i, z, _ = c
        z0 = z
        for _ in range(block):
            z = self._local_substep(k, z, controller.delta)
        moved = jnp.maximum(jnp.abs(z[0] - z0[0]), jnp.abs(z[1] - z0[1])) > latch_mod._STILL
        return i + block, z, moved

    _, z, _ = jax.lax.while_loop(
        lambda c: (c[0] < controller.substeps) & c[2], body, (0, z, jnp.array(True))
    )
    return z


def _l1_inner(unroll):
    """The same 10-sub-step blocks and check, the block an inner ``fori_loop``."""

    def flow(self, k, z, controller):
        block = 10

        def body(c):
            i, z, _ = c
            z1 = jax.lax.fori_loop(
                0,
                block,
                lambda _, z: self._local_substep(k, z, controller.delta),
                z,
                unroll=unroll,
            )
            moved = jnp.maximum(jnp.abs(z1[0] - z[0]), jnp.abs(z1[1] - z[1])) > latch_mod._STILL
            return i + block, z1, moved

        _, z, _ = jax.lax.while_loop(
            lambda c: (c[0] < controller.substeps) & c[2], body, (0, z, jnp.array(True))
        )
        return z

    return flow


def _l1_python(block_unroll):
    """The 10-sub-step check kept, the body unrolling ``block_unroll`` sub-steps in Python;
    the check runs when ``i`` reaches a multiple of 10."""

    def flow(self, k, z, controller):
        block = 10

        def body(c):
            i, z, zref, _ = c
            for _ in range(block_unroll):
                z = self._local_substep(k, z, controller.delta)
            i = i + block_unroll
            due = i % block == 0
            moved = jnp.maximum(jnp.abs(z[0] - zref[0]), jnp.abs(z[1] - zref[1])) > latch_mod._STILL
            zref = jax.tree.map(lambda a, b: jnp.where(due, a, b), z, zref)
            return i, z, zref, moved | ~due

        _, z, _, _ = jax.lax.while_loop(
            lambda c: (c[0] < controller.substeps) & c[3], body, (0, z, z, jnp.array(True))
        )
        return z

    return flow


def _l2_unroll(unroll):
    def flow(self, k, s, controller):
        return jax.lax.fori_loop(
            0,
            controller.substeps,
            lambda _, s: self._local_substep(k, s, controller.delta),
            s,
            unroll=unroll,
        )

    return flow


VARIANTS = {
    "today": {"latch-1": _l1_today, "latch-2": _l2_unroll(10)},
    "current": {},  # the package as it is
    "inner1": {"latch-1": _l1_inner(1), "latch-2": _l2_unroll(1)},
    "inner2": {"latch-1": _l1_inner(2), "latch-2": _l2_unroll(2)},
    "inner5": {"latch-1": _l1_inner(5), "latch-2": _l2_unroll(5)},
    "py5": {"latch-1": _l1_python(5), "latch-2": _l2_unroll(5)},
    "py2": {"latch-1": _l1_python(2)},
    "py1": {"latch-1": _l1_python(1)},
    # today's flows, each traced once per program (``latch._traced_flow``: one jax.jit)
    "shared": {"latch-1": _l1_today, "latch-2": _l2_unroll(10), "shared": True},
    "shared5": {"latch-1": _l1_python(5), "latch-2": _l2_unroll(5), "shared": True},
    # not a flow: no sub-steps at all, to attribute the programs' cost to the flow
    "none": {"latch-1": lambda self, k, z, c: z, "latch-2": lambda self, k, s, c: s},
}


_TRACED_FLOW = latch_mod._traced_flow


def _inline(kind, controller):
    """Today's call: the flow traced in place at every step (no shared ``jax.jit``)."""
    return lambda k, s: kind._flow(k, s, controller)


class _use:
    """Install a variant's flows on the latch classes for the duration of a ``with``."""

    def __init__(self, variant):
        self.v = VARIANTS[variant]

    def __enter__(self):
        self.saved = (latch_mod.Latch1.__dict__["_flow"], latch_mod.Latch2.__dict__.get("_flow"))
        if not self.v:
            return
        latch_mod._traced_flow = _TRACED_FLOW if self.v.get("shared") else _inline
        if "latch-1" in self.v:
            latch_mod.Latch1._flow = self.v["latch-1"]
        if "latch-2" in self.v:
            latch_mod.Latch2._flow = self.v["latch-2"]

    def __exit__(self, *exc):
        latch_mod._traced_flow = _TRACED_FLOW
        latch_mod.Latch1._flow = self.saved[0]
        if self.saved[1] is None:
            if "_flow" in latch_mod.Latch2.__dict__:
                del latch_mod.Latch2._flow
        else:
            latch_mod.Latch2._flow = self.saved[1]


# ------------------------------------------------------------------------------ metrics
def count_eqns(jaxpr) -> int:
    """Equations of a jaxpr, counting those of every sub-jaxpr (loops, conds, pjit)."""
    n = 0
    for eqn in jaxpr.eqns:
        n += 1
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    n += count_eqns(inner)
    return n


def measure(fn, args, repeats=5):
    """Cold trace / lower / compile seconds, sizes, and the best steady run time."""
    jax.clear_caches()
    f = jax.jit(fn)
    t0 = time.perf_counter()
    traced = f.trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    eqns = count_eqns(traced.jaxpr.jaxpr)
    hlo = len(lowered.as_text())
    out = compiled(*args)
    jax.block_until_ready(out)
    best = np.inf
    for _ in range(repeats):
        s = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - s)
    return dict(trace=t1 - t0, lower=t2 - t1, compile=t3 - t2, eqns=eqns, hlo=hlo, run=best), out


# ----------------------------------------------------------------------------- programs
@functools.cache
def step_inputs(name):
    kind = get_type(name)
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    theta = kind.default_prior().sample(k1, (N,))
    x = jax.vmap(kind.start)(theta)
    targets = jax.random.uniform(k2, (N, 2), minval=-0.15, maxval=0.15)
    return theta, x, targets


def step_program(name):
    kind = get_type(name)
    return functools.partial(step_all, kind, latch_mod.DEFAULT_CONTROLLER), step_inputs(name)


def bank_program(name):
    bank = ParticleBank(types=(name,), n_particles=N)
    state = bank.init(jax.random.PRNGKey(1))
    args = (jax.random.PRNGKey(2), state, jnp.array([0.1, -0.05]), jnp.array([0.02, -0.01]))
    return functools.partial(bank_core._update_impl, bank), args


def loop_program():
    bank = ParticleBank(types=("revolute", "latch-1", "latch-2"), n_particles=1000)
    worlds = [INSTANCES[f"table-3.2/{t}"] for t in ("latch-1", "latch-2", "revolute")]
    run = make_closed_loop(
        bank, worlds, strategy=("random", "entropy", "racing"), action_set="absolute", steps=3
    )
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    return jax.vmap(run, in_axes=(0, 0, None)), (keys, jnp.arange(3), jnp.int32(1))


def _row(label, variant, m, unit_rate=None):
    rate = f"{N / m['run']:>10.3e}/s" if unit_rate else f"{m['run'] * 1e3:>9.2f} ms"
    print(
        f"{label:<10} {variant:<8} {m['trace']:>7.2f} {m['lower']:>7.2f} {m['compile']:>8.2f} "
        f"{m['trace'] + m['lower'] + m['compile']:>7.2f} {m['eqns']:>7d} {m['hlo'] / 1e3:>8.0f} "
        f"{rate}",
        flush=True,
    )


def main(argv=None):
    global N
    ap = argparse.ArgumentParser()
    ap.add_argument("--variants", default="today,current")
    ap.add_argument("--types", default="latch-1,latch-2")
    ap.add_argument("--programs", default="step,bank,loop")
    ap.add_argument("--n", type=int, default=10_000, help="states / particles of step, bank")
    args = ap.parse_args(argv)
    N = args.n
    variants = args.variants.split(",")
    programs = args.programs.split(",")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"jax {jax.__version__} on {jax.default_backend()}; load {os.getloadavg()[0]:.2f}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(
        f"{'program':<10} {'variant':<8} {'trace s':>7} {'lower s':>7} {'compile':>8} "
        f"{'total':>7} {'eqns':>7} {'HLO kB':>8} {'run'}"
    )
    ref = {}
    for name in args.types.split(","):
        for v in variants:
            if VARIANTS[v] and name not in VARIANTS[v]:
                continue
            with _use(v):
                if "step" in programs:
                    m, out = measure(*step_program(name))
                    out = np.asarray(out)
                    ref.setdefault(name, out)
                    same = np.array_equal(out, ref[name])
                    _row(f"step {name[-1]}", v, m, unit_rate=True)
                    if not same:
                        d = np.abs(out - ref[name]).max()
                        print(f"    NOT bit-identical to {variants[0]}: max |Δx| {d:.3g}")
                if "bank" in programs:
                    m, _ = measure(*bank_program(name))
                    _row(f"bank {name[-1]}", v, m)
    if "loop" in programs:
        refl = None
        for v in variants:
            with _use(v):
                m, out = measure(*loop_program(), repeats=2)
                _row("loop", v, m)
                leaves = [np.asarray(a) for a in jax.tree.leaves(out)]
                if refl is None:
                    refl = leaves
                elif not all(np.array_equal(a, b) for a, b in zip(leaves, refl, strict=True)):
                    print(f"    loop record NOT bit-identical to {variants[0]}")


if __name__ == "__main__":
    main()
