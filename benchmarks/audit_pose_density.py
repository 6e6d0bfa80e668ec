"""The orientation density of :class:`mechppl.models.pose.Pose`: what it drops, and what
the tangent-space ("wrapped") approximation without the Jacobian would err by.

    PYTHONPATH=. python benchmarks/audit_pose_density.py [--sigmas 5,20,30] [--n 1048576]

For each σ_rot, in float64, with the package's ``Pose.log_prob_rotation``:

* ``wrap``: the mass P(σχ₃ > π) the density drops (tangent vectors beyond the ball ‖ε‖ ≤ π
  that reach a rotation again), SciPy's χ law;
* ``mass (quad)``: ∫ p dVol = 4π ∫₀^π 2(1 − cos θ) p(θ) dθ (SciPy quad), which is 1 − wrap;
* ``mass (MC)``: 8π² E_Haar[p] from n Haar-uniform rotations, ± its standard error;
* ``no-J mass``: the same integral of the density without the Jacobian, N(Log R; 0, σ²I₃)
  taken per unit Riemannian volume, ≈ 1 − σ²/4;
* ``E[log J]``: the mean per-observation error of the no-Jacobian density, in nats, over
  residuals drawn from the model (θ = σχ₃), ≈ −σ²/4, and ``|log J| q99`` at the 99th
  percentile of θ: what it adds to a log Bayes factor between two hypotheses per
  observation when one of them explains the orientations and the other misses them by θ.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import platform

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats
from scipy.integrate import quad

from mechppl.models import rotation as rot
from mechppl.models.pose import Pose

_AXIS = np.array([1.0, 1.0, 1.0]) / math.sqrt(3)


def _vol(t: float) -> float:
    """The Riemannian volume of SO(3) per unit angle (all axes): 4π · 2(1 − cos θ)."""
    return 4 * math.pi * 2 * (1 - math.cos(t))


def _logj(t: float) -> float:
    return float(rot.log_det_jacobian(jnp.asarray(_AXIS * t)))


def _row(deg: float, q_haar) -> str:
    s = math.radians(deg)
    model = Pose(0.01, sigma_deg=deg)

    def lp(t):
        return float(model.log_prob_rotation(rot.quat_exp(jnp.asarray(_AXIS * t)), jnp.eye(3)))

    kw = {"points": [s, 3 * s], "limit": 200}
    mass = quad(lambda t: _vol(t) * math.exp(lp(t)), 0, math.pi, **kw)[0]
    no_j = quad(lambda t: _vol(t) * math.exp(lp(t) + _logj(t)), 0, math.pi, **kw)[0]
    w = 8 * math.pi**2 * np.exp(np.asarray(model.log_prob_rotation(q_haar, jnp.eye(3))))
    mc, se = float(w.mean()), float(w.std() / math.sqrt(len(w)))
    chi = stats.chi(3, scale=s)
    e_logj = quad(lambda t: chi.pdf(t) * _logj(t), 0, math.pi, **kw)[0]
    q99 = abs(_logj(float(chi.ppf(0.99))))
    return (
        f"| {deg:g}° | {chi.sf(math.pi):.2g} | {mass:.12f} | {mc:.4f} ± {se:.4f} | "
        f"{no_j:.6f} | {1 - s * s / 4:.6f} | {e_logj:.3g} | {q99:.3g} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sigmas", default="5,20,30", help="σ_rot values [°]")
    ap.add_argument("--n", type=int, default=2**20, help="Haar draws for the MC mass")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    print(f"# {dt.date.today()} {platform.node()} {platform.processor() or platform.machine()}")
    print(
        "| σ_rot | wrap P(σχ₃>π) | mass (quad) | mass (MC, ±se) | no-J mass | 1 − σ²/4 "
        "| E[log J] nats | |log J| q99 nats |"
    )
    print("|---|---|---|---|---|---|---|---|")
    g = jax.random.normal(jax.random.key(11), (args.n, 4))
    q_haar = g / jnp.linalg.norm(g, axis=1, keepdims=True)
    for deg in (float(v) for v in args.sigmas.split(",")):
        print(_row(deg, q_haar))


if __name__ == "__main__":
    main()
