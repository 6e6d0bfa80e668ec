"""Model quality where the models are wrong (thesis §5.3.1, ch. 4; docs/physics.md, "Model
quality where it matters: the mismatch sweep").

:func:`mismatch_sweep` is the §5.3.1 bias study with a physical cause: the true worlds are
:class:`~mechppl.physics.PhysicsWorld` s along a ladder of settings from near-ideal to
sticky and compliant (joint and table friction up, gripper stiffness down), the filter
is the particle bank with the kinematic models, and for each filter σ_trans it measures

* **misclassification** — the bank's MAP type is not the true type;
* **actuation error** — of the posterior mean in the MAP type against the true mechanism
  (:func:`mechppl.metric.actuation_error`, EVAL24, thesis §5.4.1) [m];
* **the model-quality check** — :func:`mechppl.analysis.model_quality.predictive_check`
  (exact quadrature one-step predictives of the *true* type's model: χ² of the
  standardised residuals against χ²(2T), PIT, log score); ``flagged`` at α = 0.01 by the
  verdict's rule (``mechppl.analysis.pit_tests.misfit_p``).

Actions are random absolute targets (the 3×3 grid), shared across settings and filters
for a (trial, true type) (common random numbers), as in
:func:`mechppl.analysis.model_quality.bias_sweep`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.models.instances import INSTANCES
from mechppl.models.noise import Noise
from mechppl.physics.mjcf import PhysicsParams

#: the ladder of settings: name -> params (static error scale f / k in the docs)
MISMATCH_LADDER: dict[str, PhysicsParams] = {
    "ideal": PhysicsParams(),
    "light": PhysicsParams(
        joint_friction=0.5, table_friction=0.1, gripper_stiffness=1000.0, joint_damping=10.0
    ),
    "realistic": PhysicsParams(
        joint_friction=1.0, table_friction=0.3, gripper_stiffness=300.0, joint_damping=10.0
    ),
    "sticky": PhysicsParams(
        joint_friction=2.0, table_friction=0.5, gripper_stiffness=150.0, joint_damping=10.0
    ),
    "very sticky": PhysicsParams(
        joint_friction=4.0, table_friction=0.8, gripper_stiffness=100.0, joint_damping=10.0
    ),
}


def static_error_scale(p: PhysicsParams) -> float:
    """The mismatch's scale [m]: the largest dry-friction force over the gripper's
    stiffness, max(f_joint, μ m g) / k — how far short of the kinematic prediction a
    quasi-static push stops."""
    return max(p.joint_friction, p.table_friction * p.handle_mass * 9.81) / p.gripper_stiffness


def mismatch_sweep(
    key,
    settings: dict | None = None,
    sigma_trans=(0.01, 0.05, 0.10),
    *,
    types=("free", "fixed", "revolute", "prismatic"),
    n_trials: int = 4,
    n_actions: int = 10,
    sigma_obs: float = 0.01,
    n_particles: int = 2000,
    check_sigma_trans: float | None = None,
    progress=None,
):
    """Misclassification, actuation error and the model check versus the physics mismatch.

    Args:
        key: PRNG key (same key, same result).
        settings: name -> :class:`PhysicsParams` (default :data:`MISMATCH_LADDER`).
        sigma_trans: the bank's transition noises to compare [m] (inflating σ_trans is what
            §5.3.1 offers against a wrong transition model).
        types: the bank's types, also the true types (their Table 3.2 instances).
        n_trials, n_actions: runs per cell, random absolute actions per run.
        sigma_obs: the world's and the filter's observation noise [m].
        n_particles: particles per type.
        check_sigma_trans: unused placeholder for a fixed check noise (the check runs with
            each σ_trans of the sweep).
        progress: optional ``callback(message)``.

    Returns:
        ``xarray.Dataset`` with dims (setting, sigma_trans, true_type, trial):
        ``misclassified``, ``p_true``, ``actuation_error`` [m], ``chi2_per_dof``,
        ``check_p_value``, ``flagged``, ``log_score`` [nats]; and ``static_error`` (setting,)
        [m], ``world_error`` (setting, true_type, trial): the mean distance between the
        physical and the kinematic handle along each run's targets [m].
    """
    import xarray as xr

    from mechppl.analysis.model_quality import predictive_check
    from mechppl.inference.smc import ParticleBank
    from mechppl.metric import actuation_error
    from mechppl.models.registry import get_type
    from mechppl.physics.world import PhysicsWorld

    settings = dict(MISMATCH_LADDER if settings is None else settings)
    names = tuple(get_type(t).name for t in types)
    s = np.asarray(sigma_trans, float)
    truths = {n: INSTANCES[f"table-3.2/{n}"] for n in names}
    nt, na = int(n_trials), int(n_actions)
    grid = np.array([(x, y) for x in (-0.12, 0.0, 0.12) for y in (-0.12, 0.0, 0.12)])
    k_act, k_world, k_filt = jax.random.split(key, 3)
    idx = np.asarray(jax.random.randint(k_act, (nt, len(names), na), 0, len(grid)))
    targets = grid[idx]  # (trial, type, T, 2)
    wkeys = jax.random.split(k_world, nt * len(names)).reshape(nt, len(names), -1)
    # the physics runs: (setting, trial, type, T, 2)
    obs = np.zeros((len(settings), nt, len(names), na, 2))
    werr = np.zeros((len(settings), len(names), nt))
    for i, (label, p) in enumerate(settings.items()):
        if progress:
            progress(f"physics runs: {label}")
        for j, n in enumerate(names):
            w = PhysicsWorld(truths[n], noise=Noise(0.0, sigma_obs), physics=p)
            for t in range(nt):
                run = w.run(wkeys[t, j], targets[t, j], check_workspace=False)
                obs[i, t, j] = run.observations
                kin = _kinematic_path(truths[n], targets[t, j])
                werr[i, j, t] = np.linalg.norm(run.handles[1:] - kin, axis=1).mean()
    shape = (len(settings), s.size, len(names), nt)
    mis = np.zeros(shape, bool)
    ptrue = np.zeros(shape)
    act = np.zeros(shape)
    chi = np.zeros(shape)
    pval = np.zeros(shape)
    flag = np.zeros(shape, bool)
    lscore = np.zeros(shape)
    flat_tg = jnp.asarray(np.broadcast_to(targets, obs.shape).reshape(-1, na, 2), jnp.float32)
    flat_ob = jnp.asarray(obs.reshape(-1, na, 2), jnp.float32)
    fkeys = jax.random.split(k_filt, flat_tg.shape[0])
    for b, st_ in enumerate(s):
        if progress:
            progress(f"particle bank, sigma_trans {st_:g} m")
        bank = ParticleBank(types=names, n_particles=int(n_particles), noise=(st_, sigma_obs))
        states = _run_bank(bank, fkeys, flat_tg, flat_ob)
        post = np.asarray(jax.vmap(bank.posterior)(states), float).reshape(
            len(settings), nt, len(names), len(names)
        )
        for i in range(len(settings)):
            for t in range(nt):
                for j, n in enumerate(names):
                    r = (i * nt + t) * len(names) + j
                    st = jax.tree_util.tree_map(lambda a, r=r: a[r], states)
                    mis[i, b, j, t] = int(np.argmax(post[i, t, j])) != j
                    ptrue[i, b, j, t] = post[i, t, j, j]
                    act[i, b, j, t] = actuation_error(bank.posterior_mean(st), truths[n])
                    chk = predictive_check(
                        [n], targets[t, j], obs[i, t, j], Noise(float(st_), sigma_obs)
                    )[n]
                    chi[i, b, j, t] = chk.chi2 / chk.dof
                    pval[i, b, j, t] = chk.p_value
                    flag[i, b, j, t] = chk.flagged
                    lscore[i, b, j, t] = chk.log_score
    dims = ("setting", "sigma_trans", "true_type", "trial")
    coords = {
        "setting": list(settings),
        "sigma_trans": s,
        "true_type": list(names),
        "trial": np.arange(nt),
    }
    ds = xr.Dataset(
        {
            "misclassified": (dims, mis),
            "p_true": (dims, ptrue),
            "actuation_error": (dims, act),
            "chi2_per_dof": (dims, chi),
            "check_p_value": (dims, pval),
            "flagged": (dims, flag),
            "log_score": (dims, lscore),
            "world_error": (("setting", "true_type", "trial"), werr),
            "static_error": (("setting",), [static_error_scale(p) for p in settings.values()]),
        },
        coords=coords,
    )
    ds.attrs.update(sigma_obs=sigma_obs, n_actions=na, n_particles=int(n_particles))
    return ds


def _kinematic_path(mech, targets) -> np.ndarray:
    from mechppl.metric import noise_free_handles

    return noise_free_handles(mech, targets)


def _run_bank(bank, keys, targets, observations):
    """Final bank states of R recorded runs, one jitted vmap of a scan of ``update``."""

    def one(k, tg, ob):
        k0, ks = jax.random.split(k)
        st = bank.init(k0)

        def body(s, inp):
            kk, t, o = inp
            return bank.update(kk, s, t, o), None

        st, _ = jax.lax.scan(body, st, (jax.random.split(ks, tg.shape[0]), tg, ob))
        return st

    return jax.jit(jax.vmap(one))(keys, targets, observations)


def sweep_table(ds) -> str:
    """Markdown: per setting and σ_trans, the misclassification rate, the actuation error
    [cm], the flagged fraction, mean χ²/dof and the world's own mismatch [cm]."""
    lines = [
        "| setting | f/k [mm] | physics − kinematics [cm] | σ_trans [m] | misclassified | "
        "actuation error [cm] | check flagged | χ²/dof | log score [nats] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for label in ds.setting.values:
        sub = ds.sel(setting=label)
        we = 100 * float(sub.world_error.mean())
        for st in ds.sigma_trans.values:
            c = sub.sel(sigma_trans=st)
            lines.append(
                f"| {label} | {1000 * float(sub.static_error):.1f} | {we:.2f} | {st:g} | "
                f"{float(c.misclassified.mean()):.2f} | "
                f"{100 * float(c.actuation_error.mean()):.2f} | "
                f"{float(c.flagged.mean()):.2f} | {float(c.chi2_per_dof.mean()):.2f} | "
                f"{float(c.log_score.mean()):.1f} |"
            )
    return "\n".join(lines)


def plot_sweep(ds, path):
    """Three panels versus the mismatch scale f/k: misclassification rate, actuation
    error, flagged fraction (one line per σ_trans); saved atomically to ``path``."""
    from mechppl.plotting import new_figure, outside_legend, save_figure

    fig = new_figure((13.0, 4.0))
    axes = fig.subplots(1, 3)
    x = 1000 * np.asarray(ds.static_error)
    for st in ds.sigma_trans.values:
        c = ds.sel(sigma_trans=st)
        lab = f"filter σ_trans {st:g} m"
        axes[0].plot(x, c.misclassified.mean(("true_type", "trial")), "o-", label=lab)
        axes[1].plot(x, 100 * c.actuation_error.mean(("true_type", "trial")), "o-", label=lab)
        axes[2].plot(x, c.flagged.mean(("true_type", "trial")), "o-", label=lab)
    for ax, yl in zip(
        axes,
        ("misclassification rate", "actuation error [cm]", "model check flagged (α = 0.01)"),
        strict=True,
    ):
        ax.set_xlabel("mismatch scale max(f, μmg) / k [mm]")
        ax.set_ylabel(yl)
    axes[0].set_ylim(-0.02, 1.02)
    axes[2].set_ylim(-0.02, 1.02)
    outside_legend(axes[2])
    return save_figure(fig, path, dpi=110)
