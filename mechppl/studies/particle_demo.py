"""``mechppl demo --filter particle``: the particle bank choosing its pushes (thesis §5.4.2).

A true mechanism (a random Table 3.3 instance of a type in the bank, or ``instance``) is
pushed in the thesis's chapter-5 noise setting (world σ_trans 0.025 m, σ_obs 0.01 m;
filter 0.10 / 0.01). The actions come from the strategy that won the thesis-5.4 study
(:data:`DEMO_STRATEGY`, :data:`DEMO_ACTIONS`; ``docs/smc.md``), ``strategy="random"`` is
the thesis's own. Replicate 0 chooses the actions in the closed loop
(:func:`mechppl.simulation.loop.make_loop_step`); ``replicates − 1`` further independent banks
filter the same pushes and observations (one ``vmap``), so each step prints the pooled type
posterior with its interval over the replicates. The run ends with the MAP particle, the
posterior mean within the MAP type, their actuation errors (thesis §5.4.1), the evidence
table (with its reliability flags), and a figure.
"""

from __future__ import annotations

import numpy as np

from mechppl.models.base import Mechanism
from mechppl.models.instances import TABLE_3_3, get_instance
from mechppl.models.noise import get_noise
from mechppl.models.world import World
from mechppl.simulation.loop import make_loop_step

#: the demo's defaults: the combination that won ``mechppl study thesis-5.4`` (docs/smc.md:
#: racing with the adapted proposal and MH rejuvenation — 0 of 250 misclassified, the
#: smallest actuation errors for revolute and prismatic, and the cheapest active selection)
DEMO_STRATEGY = "racing"
DEMO_ACTIONS = "absolute"
DEMO_PROPOSAL = "adapted"
DEMO_REJUVENATION = "mh"


def run_particle_demo(
    instance=None,
    seed: int = 0,
    steps: int = 10,
    out: str | None = "demo.png",
    n_particles: int = 10_000,
    *,
    replicates: int = 4,
    actions: str = DEMO_ACTIONS,
    types=None,
    resampling: str = "systematic",
    verbose: bool = True,
    strategy: str = DEMO_STRATEGY,
    proposal: str = DEMO_PROPOSAL,
    rejuvenation: str | None = DEMO_REJUVENATION,
    k: int = 10,
) -> int:
    """Run the particle-filter demo; returns the exit code 0.

    Args:
        instance: thesis instance name, a ``Mechanism``, or None (random by ``seed``).
        seed: seed of everything (instance, world noise, actions, filter).
        steps: number of actions.
        out: figure path (None: no figure).
        n_particles: particles per type per replicate.
        replicates: independent banks for the error bars (≥ 2).
        actions: ``"relative"`` (8 moves of 0.12 m, valid ones only) or ``"absolute"``
            (the 3×3 grid).
        types: mechanism types of the bank (default: free, fixed, revolute, prismatic,
            latch-1).
        resampling: resampling scheme.
        verbose: print each step.
        strategy: action selection (:data:`mechppl.actions.STRATEGIES`; default the study's
            winner, :data:`DEMO_STRATEGY`).
        proposal, rejuvenation: the bank's (:class:`~mechppl.inference.smc.ParticleBank`).
        k: samples per action (and type) for entropy / infogain.
    """
    import jax
    import jax.numpy as jnp

    from mechppl.inference.evidence import evidence_from_replicates, evidence_table
    from mechppl.inference.smc import DEFAULT_TYPES, ParticleBank
    from mechppl.metric import actuation_error

    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps}")
    r = int(replicates)
    if r < 2:
        raise ValueError(f"replicates must be at least 2 for error bars; got {replicates}")
    if actions not in ("relative", "absolute"):
        raise ValueError(f"unknown action set {actions!r}; choose 'relative' or 'absolute'")
    if out is not None:
        from mechppl.plotting import check_figure_path

        check_figure_path(out)
    from mechppl.actions import check_strategy

    check_strategy(strategy)
    noise = get_noise("thesis-ch5")
    bank = ParticleBank(
        types=types if types is not None else DEFAULT_TYPES,
        n_particles=n_particles,
        noise=noise.filter,
        resampling=resampling,
        proposal=proposal,
        rejuvenation=rejuvenation,
        history=max(steps, 1),
    )
    rng = np.random.default_rng(int(seed))
    if instance is None:
        pool = [m for m in TABLE_3_3 if m.kind.name in bank.hypothesis_names]
        if not pool:
            raise ValueError("no Table 3.3 instance has a type in this bank; give instance=")
        true = pool[int(rng.integers(len(pool)))]
    elif isinstance(instance, Mechanism):
        true = instance
    else:
        true = get_instance(str(instance))
    world = World(true, noise=noise.world)

    # the closed loop's own step (mechppl.simulation.loop), one action at a time so the
    # posterior prints as it goes; replicate 0 chooses the pushes, the other r − 1 banks
    # (their own filter keys) filter the same pushes and observations, vmapped
    init, step = make_loop_step(bank, [world], strategy=strategy, action_set=actions, k=k)
    key = jax.random.key(int(seed))
    k_loop, k_filt = jax.random.split(key)
    filter_keys = jax.random.split(k_filt, r)
    carry = jax.jit(init)(filter_keys[0], 0)
    others = jax.jit(jax.vmap(bank.init))(filter_keys[1:])
    step = jax.jit(step)
    follow = jax.jit(
        jax.vmap(lambda kk, st, tg, ob: bank.update(kk, st, tg, ob), in_axes=(0, 0, None, None))
    )
    names = bank.hypothesis_names
    if verbose:
        print(f"true mechanism: {true.describe()}")
        print(
            f"particle bank: {', '.join(names)}; {n_particles} particles per type, "
            f"{r} replicates; {actions} actions chosen by {strategy}"
            + (f"; proposal {proposal}" if proposal != "bootstrap" else "")
            + (f"; rejuvenation {rejuvenation}" if rejuvenation else "")
        )
    tgs, obs_all, post_rows = [], [], []
    step_keys = jax.random.split(k_loop, steps)
    filter_step_keys = jax.vmap(lambda k: jax.random.split(k, steps))(filter_keys)  # (r, T)
    for t in range(steps):
        carry, rec = step(step_keys[t], carry, 0, 0, None, filter_step_keys[0, t])
        others = follow(filter_step_keys[1:, t], others, rec.target, rec.observation)
        states = jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([a[None], b]), carry.state, others
        )
        target = np.asarray(rec.target, dtype=float)
        o = np.asarray(rec.observation, dtype=float)
        lz = np.asarray(bank.log_evidence(states), dtype=float).T  # (r, H)
        unexplained = int(np.max(np.asarray(states.n_unexplained)))
        est = evidence_from_replicates(
            bank,
            lz,
            n_unexplained=unexplained,
            unreliable=np.any(bank.unreliable(states), axis=0),
        )
        post_rows.append((est.posterior, est.posterior_lo, est.posterior_hi))
        tgs.append(target)
        obs_all.append(o)
        if verbose:
            top = np.argsort(-est.posterior)[:3]
            cells = "  ".join(
                f"{names[h]} {est.posterior[h]:.3f} "
                f"[{est.posterior_lo[h]:.3f}, {est.posterior_hi[h]:.3f}]"
                for h in top
            )
            print(
                f"step {t + 1:2d}: target ({target[0]:+.3f}, {target[1]:+.3f})  obs "
                f"({o[0]:+.3f}, {o[1]:+.3f})  p(type): {cells}"
            )
    # estimates from the first replicate's bank
    first = jax.tree_util.tree_map(lambda a: a[0], states)
    mech, _, w = bank.map_particle(first)
    mean = bank.posterior_mean(first)
    err_map = actuation_error(mech, true)
    err_mean = actuation_error(mean, true)
    if verbose:
        print(evidence_table(est))
        print(
            f"MAP particle: {mech.describe()}  (bank-wide weight {w:.3g}); "
            f"actuation error {100 * err_map:.2f} cm"
        )
        print(
            f"posterior mean in MAP type: {mean.describe()}; actuation error "
            f"{100 * err_mean:.2f} cm"
        )
        verdict = "correct" if mean.kind.name == true.kind.name else "WRONG"
        print(f"identified type: {mean.kind.name} ({verdict}; true {true.kind.name})")
        if not bank.explains_data(first):
            print(f"warning: {bank.diagnosis(first)}")
    if out is not None:
        _figure(out, true, mean, names, post_rows, np.asarray(tgs), np.asarray(obs_all))
        if verbose:
            print(f"figure saved to {out}")
    return 0


def particle_demo_figure(true, estimate, names, post_rows, targets, observations):
    """The particle demo's figure: the pooled type posterior with its interval over the
    replicates (left), and the estimate's actuation against the truth with the
    observations (right); legends outside the axes, each label once. Returns a
    pyplot-free ``Figure``."""
    from matplotlib.ticker import MaxNLocator

    from mechppl.metric import plot_actuation
    from mechppl.plotting import new_figure, outside_legend

    fig = new_figure((13.0, 5.0))
    a0, a1 = fig.subplots(1, 2, width_ratios=(1.0, 1.1))
    t = np.arange(1, len(post_rows) + 1)
    for h, name in enumerate(names):
        p = np.array([row[0][h] for row in post_rows])
        lo = np.array([row[1][h] for row in post_rows])
        hi = np.array([row[2][h] for row in post_rows])
        a0.errorbar(
            t + 0.05 * (h - len(names) / 2),
            p,
            yerr=[np.clip(p - lo, 0, None), np.clip(hi - p, 0, None)],
            marker="o",
            ms=3,
            capsize=2,
            label=name,
        )
    a0.set_xlabel("actions taken")
    a0.set_ylabel("p(type | observations)")
    a0.set_ylim(-0.02, 1.02)
    a0.xaxis.set_major_locator(MaxNLocator(integer=True))
    a0.set_title("type posterior (90% interval over replicates)", fontsize=10)
    outside_legend(a0, fontsize=8)
    plot_actuation(estimate, true, ax=a1)
    observations = np.asarray(observations)
    a1.plot(observations[:, 0], observations[:, 1], "k.-", lw=0.6, ms=4, label="observations")
    outside_legend(a1)
    return fig


def _figure(path, true, estimate, names, post_rows, targets, observations):
    from mechppl.plotting import save_figure

    fig = particle_demo_figure(true, estimate, names, post_rows, targets, observations)
    return save_figure(fig, path, dpi=110)
