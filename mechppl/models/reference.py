"""A plain-NumPy, one-state-at-a-time implementation of the sub-stepped controller.

Written independently of the JAX code (scalars and Python control flow, no shared helpers)
as the oracle for ``tests/models/test_reference.py`` and the baseline of
``benchmarks/bench_simulator.py``. Slow by design: do not use it in hot paths.

``reference_step(name, theta, x, target, delta=0.005, substeps=100)`` returns the nominal
next configuration for types ``free, fixed, revolute, prismatic, latch-1, latch-2``.
"""

from __future__ import annotations

import math

import numpy as np

W, D, TRAVEL, EPS = 0.02, 0.04, 0.3, 1e-7


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _toward(c, g, m):
    return c + min(max(g - c, -m), m)


def _free(theta, x, t, delta):
    dx, dy = t[0] - x[0], t[1] - x[1]
    n = math.hypot(dx, dy)
    s = min(1.0, delta / n) if n > 0 else 0.0
    return [x[0] + s * dx, x[1] + s * dy]


def _revolute(theta, x, t, delta):
    r, a0 = theta
    px, py = -r * math.cos(a0), -r * math.sin(a0)
    goal = math.atan2(t[1] - py, t[0] - px)
    err = _wrap(goal - x[0])
    return [_wrap(x[0] + min(max(err, -delta / r), delta / r))]


def _prismatic(theta, x, t, delta):
    u = (math.cos(theta[0]), math.sin(theta[0]))
    return [_toward(x[0], u[0] * t[0] + u[1] * t[1], delta)]


class _L1:
    angular = True

    def __init__(self, theta):
        self.r, self.aL, self.bL = theta
        k = self.r + self.bL
        self.p = (-k * math.cos(self.aL), -k * math.sin(self.aL))
        self.w1 = W / k
        self.c1L, self.c2L = self.aL, self.bL

    def d1(self, c1):
        return _wrap(c1 - self.aL)

    def handle(self, c1, c2):
        rho = self.r + c2
        return (self.p[0] + rho * math.cos(c1), self.p[1] + rho * math.sin(c1))

    def ik(self, h):
        dx, dy = h[0] - self.p[0], h[1] - self.p[1]
        return math.atan2(dy, dx), math.hypot(dx, dy) - self.r

    def slide1(self, c1, c2, t, delta):
        goal = math.atan2(t[1] - self.p[1], t[0] - self.p[0])
        lim = delta / (self.r + c2)
        return c1 + min(max(_wrap(goal - c1), -lim), lim)

    def slide2(self, c1, c2, t, delta):
        goal = math.cos(c1) * (t[0] - self.p[0]) + math.sin(c1) * (t[1] - self.p[1]) - self.r
        return _toward(c2, goal, delta)

    def clamp1(self, c1):
        return c1


class _L2:
    angular = False

    def __init__(self, theta):
        a, self.b1, self.b2 = theta
        self.u = (math.cos(a), math.sin(a))
        self.v = (-math.sin(a), math.cos(a))
        self.q = (
            -(self.b1 * self.u[0] + self.b2 * self.v[0]),
            -(self.b1 * self.u[1] + self.b2 * self.v[1]),
        )
        self.w1 = W
        self.c1L, self.c2L = self.b1, self.b2

    def d1(self, c1):
        return c1 - self.b1

    def handle(self, c1, c2):
        return (
            self.q[0] + c1 * self.u[0] + c2 * self.v[0],
            self.q[1] + c1 * self.u[1] + c2 * self.v[1],
        )

    def ik(self, h):
        dx, dy = h[0] - self.q[0], h[1] - self.q[1]
        return self.u[0] * dx + self.u[1] * dy, self.v[0] * dx + self.v[1] * dy

    def slide1(self, c1, c2, t, delta):
        return _toward(c1, self.u[0] * (t[0] - self.q[0]) + self.u[1] * (t[1] - self.q[1]), delta)

    def slide2(self, c1, c2, t, delta):
        return _toward(c2, self.v[0] * (t[0] - self.q[0]) + self.v[1] * (t[1] - self.q[1]), delta)

    def clamp1(self, c1):
        return min(max(c1, self.b1 - TRAVEL), self.b1 + TRAVEL)


def _latch_substep(m, x, t, delta):
    c1, c2 = x
    mouth = m.c2L - D
    if abs(m.d1(c1)) < m.w1 and c2 > mouth:  # inside the catch: only c2, only below c2_L
        return [c1, min(max(m.slide2(c1, c2, t, delta), 0.0), m.c2L)]
    h = m.handle(c1, c2)
    dx, dy = t[0] - h[0], t[1] - h[1]
    n = math.hypot(dx, dy)
    s = min(1.0, delta / n) if n > 0 else 0.0
    c1n, c2n = m.ik((h[0] + s * dx, h[1] + s * dy))
    if c2n < 0.0 or c2n > m.c2L:
        c2n = min(max(c2n, 0.0), m.c2L)
        c1n = m.slide1(c1, c2n, t, delta)
    c1c = m.clamp1(c1n)
    if c1c != c1n:
        c2n = min(max(m.slide2(c1c, c2, t, delta), 0.0), m.c2L)
        c1n = c1c
    d_old = m.d1(c1)
    step = _wrap(c1n - c1) if m.angular else c1n - c1
    d_new = d_old + step
    if c2n > mouth:
        if abs(d_old) >= m.w1:
            if abs(d_new) < m.w1 or d_old * d_new < 0:
                c1n = m.c1L + math.copysign(m.w1 + EPS, d_old)
        elif abs(d_new) >= m.w1:
            c1n = m.c1L + math.copysign(m.w1 - EPS, d_new)
    if m.angular:
        c1n = _wrap(c1n)
    return [c1n, c2n]


def reference_step(name, theta, x, target, delta: float = 0.005, substeps: int = 100):
    """Nominal next configuration of one compliant push, one state, plain NumPy.

    Args:
        name: type name.
        theta: (n_params,) parameters; x: (n_config,) configuration; target: (2,) [m].
    """
    theta = [float(v) for v in np.ravel(theta)]
    x = [float(v) for v in np.ravel(x)]
    t = [float(v) for v in np.ravel(target)]
    if name == "fixed":
        return np.array(x)
    if name in ("latch-1", "latch-2"):
        m = _L1(theta) if name == "latch-1" else _L2(theta)
        x = [_wrap(x[0]) if m.angular else m.clamp1(x[0]), min(max(x[1], 0.0), m.c2L)]

        def fn(th, xx, tt, dd):
            return _latch_substep(m, xx, tt, dd)
    else:
        fn = {"free": _free, "revolute": _revolute, "prismatic": _prismatic}[name]
        if name == "revolute":
            x = [_wrap(x[0])]
    for _ in range(substeps):
        x = fn(theta, x, t, delta)
    return np.array(x)
