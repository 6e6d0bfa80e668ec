"""``mechppl demo``: identify a simulated mechanism with the grid filter and racing.

A true mechanism (a random Table 3.3 instance, or ``instance``) is pushed by the robot; the
grid filter over Table 3.3's ten model-parameter pairs picks each action by statistical
racing (relative actions, the workspace rule), and each step's action, observation and top
hypotheses are printed. The run ends with the identified type and parameters and saves a
figure (the mechanism with the trajectory, and the posterior over steps).
"""

from __future__ import annotations

import numpy as np

from mechppl.actions import get_action_set
from mechppl.models.base import Mechanism
from mechppl.models.instances import TABLE_3_2, TABLE_3_3, get_instance
from mechppl.models.world import World
from mechppl.simulation.loop import make_loop_step

FILTERS = ("grid", "particle")
WORLDS = ("kinematic", "physics")


def run_demo(
    instance=None,
    seed: int = 0,
    steps: int = 10,
    filter: str = "grid",
    out: str | None = "demo.png",
    strategy: str = "racing",
    actions: str = "relative",
    top: int = 3,
    verbose: bool = True,
    hypotheses="table-3.3",
    k: int = 10,
    noise=None,
    world: str = "kinematic",
    physics="ideal",
    **kwargs,
) -> dict:
    """Run the demo.

    Args:
        instance: a thesis instance name (e.g. ``"table-3.3/latch-2-1"``), a ``Mechanism``,
            or ``None`` for a random Table 3.3 instance chosen by ``seed``.
        seed: seed of everything (instance choice, world noise, action ties).
        steps: number of actions.
        filter: ``"grid"`` (this module) or ``"particle"`` (dispatches to
            ``mechppl.studies.particle_demo.run_particle_demo(**kwargs)``).
        out: figure path (``None``: no figure).
        strategy: ``"racing"``, ``"entropy"`` or ``"random"``.
        actions: ``"relative"`` or ``"absolute"``.
        top: hypotheses printed per step.
        hypotheses: the filter's pairs: ``"table-3.3"``, ``"table-3.2"`` or a sequence of
            ``Mechanism``.
        k: samples per action for entropy selection.
        noise: the grid filter's ``Noise(sigma_trans, sigma_obs)`` [m] (default: thesis
            ch. 3, 0.01 / 0.10).
        world: ``"kinematic"`` (the filters' own kinematics plus noise, one ``jit``) or
            ``"physics"`` (the MuJoCo world of :mod:`mechppl.physics`, stepped on the host
            by :mod:`mechppl.simulation.host_loop`).
        physics: the physics world's settings (a preset name or ``PhysicsParams``).

    Returns:
        dict with ``true``, ``identified``, ``correct``, ``posterior`` (H,),
        ``hypotheses``, ``targets`` (T, 2), ``observations`` (T, 2), ``configs`` (T+1, c)
        (true configurations), ``posteriors`` (T+1, H), ``figure``.
    """
    if filter not in FILTERS:
        raise ValueError(f"unknown filter {filter!r}; choose 'grid' or 'particle'")
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; choose 'kinematic' or 'physics'")
    if world == "physics" and filter == "particle":
        raise ValueError("the physics world runs with the grid filter demo (filter='grid')")
    if filter == "particle":
        from mechppl.studies.particle_demo import run_particle_demo

        return run_particle_demo(instance=instance, seed=seed, steps=steps, out=out, **kwargs)
    if kwargs:
        raise ValueError(f"unexpected options for the grid demo: {', '.join(sorted(kwargs))}")
    if out is not None:
        from mechppl.plotting import check_figure_path

        check_figure_path(out)
    steps = int(steps)
    if steps < 1:
        raise ValueError(f"steps must be a positive integer; got {steps}")
    import jax

    from mechppl.inference.grid import GridFilter

    rng = np.random.default_rng(int(seed))
    if instance is None:
        true = TABLE_3_3[int(rng.integers(len(TABLE_3_3)))]
    elif isinstance(instance, Mechanism):
        true = instance
    else:
        true = get_instance(str(instance))
    aset = get_action_set(actions)
    if isinstance(hypotheses, str):
        tables = {"table-3.3": TABLE_3_3, "table-3.2": TABLE_3_2}
        if hypotheses not in tables:
            raise ValueError(
                f"unknown hypothesis space {hypotheses!r}; "
                "choose 'table-3.3' or 'table-3.2' or give mechanisms"
            )
        hypotheses = tables[hypotheses]
    filt = GridFilter(hypotheses) if noise is None else GridFilter(hypotheses, noise=noise)
    if world == "physics":
        from mechppl.physics import PhysicsWorld
        from mechppl.simulation.host_loop import make_host_step

        world = PhysicsWorld(true, physics=physics)
        h_init, h_step = make_host_step(filt, world, strategy=strategy, action_set=aset, k=k)
        step = lambda key_t, carry, _: h_step(key_t, carry)  # noqa: E731
        key = jax.random.PRNGKey(int(seed))
        carry = h_init(key)
    else:
        world = World(true)
        init, step = make_loop_step(filt, [world], strategy=strategy, action_set=aset, k=int(k))
        step = jax.jit(step)
        key = jax.random.PRNGKey(int(seed))
        carry = jax.jit(init)(key, 0)
    names = [n.split("/")[-1] for n in filt.hypothesis_names]
    say = print if verbose else (lambda *a, **k: None)
    say(f"true mechanism (hidden from the filter): {true.describe()}")
    if not isinstance(world, World):
        say(world.describe())
    say(
        f"grid filter: {filt.n_hypotheses} pairs, {filt.n_cells} cells; {strategy} selection, "
        f"{aset.mode} actions"
    )
    x0 = np.asarray(world.start())
    targets, observations, handles = [], [], [np.zeros(2)]
    posts, configs = [np.asarray(filt.posterior(carry.state))], [x0]
    # the closed loop's own step, one action at a time so the posterior prints as it goes
    # (the same keys as mechppl.simulation.loop.make_closed_loop: same seed, same run)
    for t, key_t in enumerate(jax.random.split(key, steps)):
        carry, rec = step(key_t, carry, 0)
        target, obs = np.asarray(rec.target, float), np.asarray(rec.observation, float)
        p = np.asarray(rec.posterior, float)
        order = np.argsort(-p)[:top]
        tops = ", ".join(f"{names[i]} {p[i]:.2f}" for i in order)
        say(
            f"step {t + 1:2d}: target ({target[0]:+.3f}, {target[1]:+.3f}) -> "
            f"observed ({obs[0]:+.3f}, {obs[1]:+.3f}) | {tops}"
        )
        targets.append(target)
        observations.append(obs)
        handles.append(np.asarray(rec.true_handle, float))
        configs.append(np.asarray(rec.true_config)[: x0.shape[0]])
        posts.append(p)
    state = carry.state
    post = posts[-1]
    best = int(np.argmax(post))
    ident = filt.hypotheses[best]
    correct = ident.kind == true.kind and np.allclose(ident.theta, true.theta, atol=1e-9)
    say(
        f"identified: {ident.describe()} with P = {post[best]:.3f} "
        f"({'correct' if correct else 'WRONG'}; type {ident.kind.name})"
    )
    if int(state.n_underflow) or int(state.n_impossible):
        say(
            f"note: {int(state.n_underflow)} observation(s) underflowed, "
            f"{int(state.n_impossible)} impossible"
        )
    explained = bool(filt.explains_data(state))
    if not explained:  # the posterior above only ranks models that all fail
        say(f"warning: {filt.diagnosis(state)}")
    fig_path = None
    if out is not None:
        fig_path = _figure(
            true,
            np.array(targets),
            np.array(observations),
            np.array(handles),
            np.array(posts),
            names,
            out,
        )
        say(f"figure: {fig_path}")
    return {
        "true": true.name,
        "true_type": true.kind.name,
        "identified": ident.name,
        "identified_type": ident.kind.name,
        "identified_params": ident.params,
        "correct": bool(correct),
        "posterior": post,
        "hypotheses": filt.hypothesis_names,
        "targets": np.array(targets),
        "observations": np.array(observations),
        "configs": np.array(configs),
        "posteriors": np.array(posts),
        "figure": fig_path,
        "explained": explained,
    }


def demo_figure(true, targets, observations, handles, posteriors, names):
    """The demo's figure: the true mechanism with the commanded targets, the true handle
    path and the observations (left), and the posterior of every pair over the actions
    (right); legends outside the axes. Returns a pyplot-free ``Figure``."""
    from matplotlib.ticker import MaxNLocator

    from mechppl.plotting import draw_mechanism, new_figure, outside_legend

    fig = new_figure((12.5, 4.8))
    ax0, ax1 = fig.subplots(1, 2)
    draw_mechanism(
        ax0, true, trajectory=handles, observations=observations, targets=targets, label="true"
    )
    params = ", ".join(f"{k}={v:.3g}" for k, v in true.params.items())
    ax0.set_title(f"true (hidden): {true.name}" + (f"\n{params}" if params else ""), fontsize=9)
    outside_legend(ax0)
    posteriors = np.asarray(posteriors)
    steps = np.arange(len(posteriors))
    for h, n in enumerate(names):
        ax1.plot(
            steps,
            posteriors[:, h],
            marker="o",
            ms=3,
            color=f"C{h % 10}",
            ls="-" if h < 10 else "--",
            label=n,
        )
    ax1.set_xlabel("actions taken (0 = prior)")
    ax1.set_ylabel("P(pair | observations)")
    ax1.set_ylim(-0.02, 1.02)
    ax1.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax1.set_title("posterior over model-parameter pairs", fontsize=9)
    outside_legend(ax1)
    return fig


def _figure(true, targets, observations, handles, posts, names, out):
    from mechppl.plotting import save_figure

    fig = demo_figure(true, targets, observations, handles, posts, names)
    return str(save_figure(fig, out, dpi=110))
