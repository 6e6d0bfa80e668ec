"""A user-defined mechanism: a drawer (prismatic joint with travel limits).

Run:  python examples/drawer.py
Adds a `drawer` type in a few dozen lines (docs/custom_mechanisms.md), simulates it on
the 24-target evaluation sequence (thesis §5.4.1, Fig. 5-3), compares it step by step with
the unlimited prismatic joint on the same axis (the drawer follows it until a stop holds
it back), and saves a figure `drawer.png` with both trajectories.
"""

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from mechppl.domain import EVAL24
from mechppl.models import PRISMATIC, Mechanism, Noise, World, register_type
from mechppl.models.base import toward
from mechppl.models.custom import custom_type

# θ = (phi [rad], closed [m], open [m]): axis angle, travel available behind and in front
# of the start pose. Configuration: β [m] along the axis, β ∈ [-closed, open].


def _axis(theta):
    return jnp.stack([jnp.cos(theta[0]), jnp.sin(theta[0])])


def _project(theta, x):
    return jnp.clip(x, -theta[1], theta[2])


def _substep(theta, x, target, delta):
    # move along the axis toward the target's projection, at most delta, then the stops
    return _project(theta, toward(x, jnp.dot(_axis(theta), target), delta))


def _validate(theta):
    if theta[1] < 0 or theta[2] < 0:
        raise ValueError("drawer: travel limits must be non-negative")


DRAWER = register_type(
    custom_type(
        "drawer",
        param_names=("phi", "closed", "open"),
        param_units=("rad", "m", "m"),
        config_names=("beta",),
        config_units=("m",),
        start=lambda theta: jnp.zeros((1,)),
        handle=lambda theta, x: x[0] * _axis(theta),
        substep=_substep,
        project=_project,
        prior=lambda: dist.Uniform(
            jnp.array([0.0, 0.0, 0.05]), jnp.array([jnp.pi, 0.02, 0.4])
        ).to_event(1),
        validate=_validate,
        example_theta=(0.5, 0.0, 0.1),
    ),
    overwrite=True,
)


def main(out="drawer.png"):
    drawer = Mechanism(DRAWER, (np.pi / 2, 0.01, 0.08), label="drawer")
    joint = Mechanism(PRISMATIC, (np.pi / 2,), label="prismatic (no stops)")
    run = World(drawer, noise=Noise(0.0, 0.0)).run(jax.random.PRNGKey(0), EVAL24)
    ref = World(joint, noise=Noise(0.0, 0.0)).run(jax.random.PRNGKey(0), EVAL24)
    print(f"{drawer.describe()}")
    print(f"{joint.describe()}")
    y, y_ref = run.handles[1:, 1], ref.handles[1:, 1]
    print("handle y along the 24 evaluation targets [m]:")
    print(f"  drawer:    {np.round(y, 3) + 0.0}")
    print(f"  prismatic: {np.round(y_ref, 3) + 0.0}")
    held = np.flatnonzero(np.abs(y - y_ref) > 1e-6)
    print(
        f"the stops hold the drawer back at {held.size} of 24 targets (steps "
        f"{', '.join(str(i + 1) for i in held)}); by up to "
        f"{100 * np.abs(y - y_ref).max():.1f} cm"
    )
    assert run.handles[:, 1].max() <= 0.08 + 1e-6 and run.handles[:, 1].min() >= -0.01 - 1e-6
    # within its travel the drawer moves exactly like the unlimited joint
    inside = (y_ref > -0.01 + 1e-6) & (y_ref < 0.08 - 1e-6)
    assert np.allclose(y[inside], y_ref[inside], atol=1e-6)

    from mechppl.plotting import draw_mechanism, new_axes, outside_legend, save_figure

    fig, ax = new_axes((7, 5))
    draw_mechanism(ax, joint, trajectory=ref.handles, color="tab:gray", workspace=False)
    draw_mechanism(ax, drawer, trajectory=run.handles, targets=EVAL24)
    ax.set_title("drawer (stops at -0.01 and +0.08 m) vs the unlimited prismatic joint")
    outside_legend(ax)
    print(f"wrote {save_figure(fig, out)}")
    return run


if __name__ == "__main__":
    main()
