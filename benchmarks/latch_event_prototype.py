"""How far an event-driven latch-2 flow would be from today's sub-stepped one (measured, not
used by the package).

Run:  python benchmarks/latch_event_prototype.py [--n 10000]

``event_step`` is the quasi-static push of Latch 2 as straight segments between contact
events, in the chain's orthonormal coordinates (β1, β2), float64, one push at a time: the
handle moves at unit speed straight toward the target while both joints are free; on
contact it slides along the constraint toward the target's projection (along β1 at a β2
stop or the top of the catch; along β2 at a β1 stop, at a wall of the catch seen from
outside, and inside the catch), for a path length of at most ``substeps · delta``. Events:
the joint stops, the catch's walls (c1 = β1_L ± w for c2 > mouth, from outside) and its
mouth (c2 = mouth, from inside the band). It is compared with ``Latch2.step`` (float32,
the package's flow) on random pushes — θ from the prior, targets uniform in the disc of
radius 0.5 m about the start handle — from the latched start and from random
configurations in the joint box: the distance between the two end configurations [m]
(the coordinates are orthonormal, so it is the handle distance).
"""

from __future__ import annotations

import argparse
import math
import time

import jax
import numpy as np

from mechppl.models import get_type
from mechppl.models.base import DEFAULT_CONTROLLER
from mechppl.models.simulate import batch_step

KIND = get_type("latch-2")
_EPS = 1e-12


def event_step(theta, x, target, controller=DEFAULT_CONTROLLER, kind=KIND, max_events=32):
    """End configuration (β1, β2) of one push, event-driven (float64, NumPy).

    Args:
        theta: (α_axis, β1_L, β2_L); x: start (β1, β2); target: (2,) world [m].

    Returns:
        ((2,) end configuration, the path: "wall" if it slid along a wall of the catch from
        outside, else "mouth" if it entered or left the catch through its mouth, else
        "stops" — free segments, joint stops and moves inside the catch only).
    """
    a, b1L, b2L = (float(v) for v in theta)
    u = np.array([math.cos(a), math.sin(a)])
    v = np.array([-math.sin(a), math.cos(a)])
    q = -(b1L * u + b2L * v)
    d = np.asarray(target, float) - q
    t1, t2 = float(u @ d), float(v @ d)
    w, mouth = kind.catch_width, b2L - kind.catch_depth
    lo, hi = b1L - kind.travel, b1L + kind.travel
    c1 = float(np.clip(x[0], lo, hi))
    c2 = float(np.clip(x[1], 0.0, b2L))
    budget = controller.substeps * controller.delta
    seen = set()  # contact events met on the way

    def in_band(c):
        return abs(c - b1L) < w

    for _ in range(max_events):
        if budget <= _EPS:
            break
        if in_band(c1) and c2 > mouth:  # inside the catch: only β2 moves
            goal = min(max(t2, 0.0), b2L)
            if goal >= c2:
                step = min(goal - c2, budget)
                c2 += step
                break
            stop_at = max(goal, mouth)
            step = min(c2 - stop_at, budget)
            c2 -= step
            budget -= step
            if c2 > mouth or goal >= mouth:
                break
            seen.add("mouth")
            continue  # left through the mouth: free below it
        e1, e2 = t1 - c1, t2 - c2
        dist = math.hypot(e1, e2)
        if dist <= _EPS:
            break
        d1, d2 = e1 / dist, e2 / dist
        lam = min(dist, budget)
        event = None
        # joint stops
        for bound, comp, cur, upper, name in (
            (0.0, d2, c2, False, "c2-stop"),
            (b2L, d2, c2, True, "c2-stop"),
            (lo, d1, c1, False, "c1-stop"),
            (hi, d1, c1, True, "c1-stop"),
        ):
            if (comp > 0) if upper else (comp < 0):  # moving toward this stop
                s = max((bound - cur) / comp, 0.0)
                if s < lam:
                    lam, event = s, name
        # the walls, from outside, above the mouth
        if not in_band(c1) and d1 != 0.0:
            wall = b1L + (w if c1 > b1L else -w)
            s = (wall - c1) / d1
            if 0.0 <= s < lam:
                lam, event = s, "wall" if c2 + s * d2 > mouth else "band"
        # the mouth, from inside the band below it
        if in_band(c1) and c2 <= mouth and d2 > 0:
            s = (mouth - c2) / d2
            if 0.0 <= s < lam and in_band(c1 + s * d1):
                lam, event = s, "mouth"
        c1 += lam * d1
        c2 += lam * d2
        budget -= lam
        if event is None:
            break
        if event == "band":  # into the band below the mouth: free, re-check the events
            c1 = b1L + math.copysign(w * (1 - 1e-12), c1 - b1L)
            continue
        seen.add(event)
        if event == "mouth":
            c2 = mouth + 1e-15  # now inside: only β2 moves
            continue
        # slide along the constraint toward the target's projection, at unit speed
        if event == "c2-stop":
            c2 = 0.0 if abs(c2) < abs(c2 - b2L) else b2L
            if (c2 == 0.0 and t2 >= 0.0) or (c2 == b2L and t2 <= b2L):
                continue  # the target is back inside: free again
            goal = min(max(t1, lo), hi)
            if c2 > mouth and not in_band(c1) and (goal - b1L) * (c1 - b1L) < w * abs(c1 - b1L):
                goal = b1L + (w if c1 > b1L else -w)  # the top's walls block the slide
            step = min(abs(goal - c1), budget)
            c1 += math.copysign(step, goal - c1)
            budget -= step
            break
        if event == "c1-stop":
            c1 = lo if abs(c1 - lo) < abs(c1 - hi) else hi
            if lo <= t1 <= hi:
                continue
            goal = min(max(t2, 0.0), b2L)
            step = min(abs(goal - c2), budget)
            c2 += math.copysign(step, goal - c2)
            budget -= step
            break
        if event == "wall":
            c1 = b1L + (w if c1 > b1L else -w)
            goal = min(max(t2, 0.0), b2L)
            if goal > mouth:
                step = min(abs(goal - c2), budget)
                c2 += math.copysign(step, goal - c2)
                budget -= step
                break
            step = min(c2 - mouth, budget)  # slide down the wall and round its end
            c2 -= step
            budget -= step
            continue
    path = "wall" if "wall" in seen else "mouth" if "mouth" in seen else "stops"
    return np.array([c1, c2]), path


def pushes(n, key, latched):
    """n random pushes: θ from the prior, x latched or uniform in the joint box, targets in
    the 0.5 m disc about the start handle."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    theta = np.asarray(KIND.default_prior().sample(k1, (n,)), np.float64)
    if latched:
        x = theta[:, 1:3].copy()
    else:
        f = np.asarray(jax.random.uniform(k2, (n, 2)), np.float64)
        x = np.stack(
            [theta[:, 1] - KIND.travel + 2 * KIND.travel * f[:, 0], theta[:, 2] * f[:, 1]], 1
        )
    a = theta[:, 0]
    u = np.stack([np.cos(a), np.sin(a)], 1)
    v = np.stack([-np.sin(a), np.cos(a)], 1)
    h = -(theta[:, 1:2] * u + theta[:, 2:3] * v) + x[:, :1] * u + x[:, 1:2] * v
    r = 0.5 * np.sqrt(np.asarray(jax.random.uniform(k3, (n,)), np.float64))
    phi = 2 * np.pi * np.asarray(jax.random.uniform(k4, (n,)), np.float64)
    return theta, x, h + np.stack([r * np.cos(phi), r * np.sin(phi)], 1)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10_000)
    args = ap.parse_args(argv)
    step = batch_step(KIND)
    print(f"latch-2, {args.n} pushes per start; distance |event_step − Latch2.step| [m]")
    head = ("start", "path", "pushes", "max", "p99", "p50", "> 0.1 mm")
    print(f"{head[0]:<8} {head[1]:<8} " + " ".join(f"{h:>10}" for h in head[2:]))
    for latched in (True, False):
        theta, x, tg = pushes(args.n, jax.random.PRNGKey(7 + latched), latched)
        sub = np.asarray(
            step(theta.astype(np.float32), x.astype(np.float32), tg.astype(np.float32))
        )
        t0 = time.perf_counter()
        ev, modes = zip(*(event_step(theta[i], x[i], tg[i]) for i in range(args.n)), strict=True)
        rate = args.n / (time.perf_counter() - t0)
        dist = np.linalg.norm(np.asarray(ev) - sub, axis=1)
        modes = np.asarray(modes)
        label = "latched" if latched else "random"
        for m in ("all", "stops", "mouth", "wall"):
            sel = np.ones(args.n, bool) if m == "all" else modes == m
            if not sel.any():
                continue
            dd = dist[sel]
            q99, q50 = np.quantile(dd, [0.99, 0.5])
            print(
                f"{label:<8} {m:<8} {sel.sum():>10d} {dd.max():>10.2e} {q99:>10.2e} "
                f"{q50:>10.2e} {(dd > 1e-4).mean():>10.1%}"
            )
        print(f"{label:<8} event_step (NumPy, one push at a time): {rate:.3g} pushes/s")


if __name__ == "__main__":
    main()
