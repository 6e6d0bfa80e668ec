"""The NumPy kinematics oracle: the six thesis types' controller, transition and
observation models written in plain NumPy, independently of the JAX code in ``mechppl``.

A test and benchmark oracle, not part of the package (nothing under ``mechppl/`` imports
it). Imports only NumPy: ``benchmarks/_bench_smc_particles.py`` loads it by file path in
the benchmark's NumPy < 2 virtualenv, which has no JAX. Written from SPEC §2–§4 and
``docs/decisions.md``. Metres, radians. Two forms of the same controller, side by side:

* **per state** — ``reference_step(name, theta, x, target)``: one state at a time, Python
  scalars and control flow, all six types (free, fixed, revolute, prismatic, latch-1,
  latch-2). The oracle of ``tests/models/test_reference.py`` and the NumPy baseline of
  ``benchmarks/bench_simulator.py``. Slow by design.
* **vectorised** — ``MODELS``, ``prior_sample``, ``transition``, ``log_lik``,
  ``importance_log_evidence``: the five bank types (no latch-2), batched over a leading
  particle axis: θ (N, p), x (N, c), targets (2,). The model code of the ``particles``
  benchmark (``benchmarks/bench_smc.py``) and the latch-1 importance sampler of
  ``tests/inference/test_smc.py``.

The two stay two implementations: the vectorised code run on one state is ~35× slower
than the scalar one (it would change the bench_simulator baseline), and the scalar one is
far too slow for 10⁵–10⁶ importance-sampling paths. Their latch-1 sub-steps are checked
against each other (``tests/models/test_reference.py::test_numpy_latch1_ports_agree``).
"""

from __future__ import annotations

import math

import numpy as np

DELTA = 0.005  # controller sub-step [m]
SUBSTEPS = 100
REACH = DELTA * SUBSTEPS
CATCH_W = 0.02
CATCH_D = 0.04
TRAVEL = 0.3  # latch-2's first-joint travel either side of the catch [m]
_EPS = 1e-7


# ============================== per state: Python scalars, one state at a time
# (_wrap and _toward are the scalar twins of wrap and toward below)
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
        self.w1 = CATCH_W / k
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
        self.w1 = CATCH_W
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
    mouth = m.c2L - CATCH_D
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
                c1n = m.c1L + math.copysign(m.w1 + _EPS, d_old)
        elif abs(d_new) >= m.w1:
            c1n = m.c1L + math.copysign(m.w1 - _EPS, d_new)
    if m.angular:
        c1n = _wrap(c1n)
    return [c1n, c2n]


def reference_step(name, theta, x, target, delta: float = DELTA, substeps: int = SUBSTEPS):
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


# ============================== vectorised over a leading particle axis


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def clip_norm(v, m):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, m / np.maximum(n, 1e-300))


def toward(c, g, s):
    return c + np.clip(g - c, -s, s)


# ------------------------------------------------------------------- free
def free_step(theta, x, target):
    return x + clip_norm(target - x, REACH)


def free_handle(theta, x):
    return x


# ----------------------------------------------------------------- revolute
def rev_pivot(theta):
    return -theta[:, :1] * np.stack([np.cos(theta[:, 1]), np.sin(theta[:, 1])], 1)


def rev_step(theta, x, target):
    p = rev_pivot(theta)
    d = target - p
    goal = np.arctan2(d[:, 1], d[:, 0])
    lim = REACH / theta[:, 0]
    return wrap(x + np.clip(wrap(goal - x[:, 0]), -lim, lim)[:, None])


def rev_handle(theta, x):
    return rev_pivot(theta) + theta[:, :1] * np.stack([np.cos(x[:, 0]), np.sin(x[:, 0])], 1)


def rev_scale(theta, x):
    return theta[:, :1]


# ---------------------------------------------------------------- prismatic
def pris_axis(theta):
    return np.stack([np.cos(theta[:, 0]), np.sin(theta[:, 0])], 1)


def pris_step(theta, x, target):
    g = pris_axis(theta) @ target
    return toward(x, g[:, None], REACH)


def pris_handle(theta, x):
    return x[:, :1] * pris_axis(theta)


# ------------------------------------------------------------------ latch 1
def l1_pivot(theta):
    r, al, bl = theta[:, 0], theta[:, 1], theta[:, 2]
    return -(r + bl)[:, None] * np.stack([np.cos(al), np.sin(al)], 1)


def l1_project(theta, x):
    return np.stack([wrap(x[:, 0]), np.clip(x[:, 1], 0.0, theta[:, 2])], 1)


def l1_handle(theta, x):
    x = l1_project(theta, x)
    rho = theta[:, 0] + x[:, 1]
    return l1_pivot(theta) + rho[:, None] * np.stack([np.cos(x[:, 0]), np.sin(x[:, 0])], 1)


def l1_substep(theta, x, target, p):
    r, al, bl = theta[:, 0], theta[:, 1], theta[:, 2]
    c1, c2 = x[:, 0], x[:, 1]
    mouth = bl - CATCH_D
    w1 = CATCH_W / (r + bl)
    # 1. both joints free: straight toward the target
    rho = r + np.clip(c2, 0.0, bl)
    h = p + rho[:, None] * np.stack([np.cos(wrap(c1)), np.sin(wrap(c1))], 1)
    hn = h + clip_norm(target - h, DELTA)
    d = hn - p
    c1f, c2f = np.arctan2(d[:, 1], d[:, 0]), np.linalg.norm(d, axis=1) - r
    # 2. second joint at a stop: slide along the first
    at_stop = (c2f < 0.0) | (c2f > bl)
    c2s = np.clip(c2f, 0.0, bl)
    dt = target - p
    goal1 = np.arctan2(dt[:, 1], dt[:, 0])
    lim = DELTA / (r + c2s)
    slide1 = c1 + np.clip(wrap(goal1 - c1), -lim, lim)
    c1n = np.where(at_stop, slide1, c1f)
    c2n = c2s
    # 3. (no first-joint stops for latch 1)
    # 4. the walls seen from outside
    d_old = wrap(c1 - al)
    d_new = d_old + wrap(c1n - c1)
    outside = np.abs(d_old) >= w1
    crosses = outside & ((np.abs(d_new) < w1) | (d_old * d_new < 0)) & (c2n > mouth)
    c1n = np.where(crosses, al + np.sign(d_old) * (w1 + _EPS), c1n)
    in_slot = (~outside) & (c2n > mouth) & (np.abs(d_new) >= w1)
    c1n = np.where(in_slot, al + np.sign(d_new) * (w1 - _EPS), c1n)
    # 5. inside the catch only c2 moves, below the closed end
    inside = (np.abs(d_old) < w1) & (c2 > mouth)
    e = np.stack([np.cos(c1), np.sin(c1)], 1)
    goal2 = np.sum(e * dt, axis=1) - r
    c2_in = np.clip(toward(c2, goal2, DELTA), 0.0, bl)
    c1n = np.where(inside, c1, c1n)
    c2n = np.where(inside, c2_in, c2n)
    return np.stack([wrap(c1n), c2n], 1)


def l1_step(theta, x, target):
    x = l1_project(theta, x)
    p = l1_pivot(theta)
    for _ in range(SUBSTEPS):
        x = l1_substep(theta, x, target, p)
    return x


def l1_scale(theta, x):
    return np.stack([theta[:, 0] + np.clip(x[:, 1], 0.0, theta[:, 2]), np.ones(len(x))], 1)


def l1_start(theta):
    return theta[:, 1:3].copy()


# -------------------------------------------------------------- the models
#: name -> (n_params, prior low, prior high, start, step, handle, scale, angular)
MODELS = {
    "free": (
        0,
        [],
        [],
        lambda th: np.zeros((len(th), 2)),
        free_step,
        free_handle,
        lambda th, x: np.ones_like(x),
        (False, False),
    ),
    "fixed": (
        0,
        [],
        [],
        lambda th: np.zeros((len(th), 0)),
        lambda th, x, t: x,
        lambda th, x: np.zeros((len(x), 2)),
        lambda th, x: np.ones_like(x),
        (),
    ),
    "revolute": (
        2,
        [0.05, -np.pi],
        [0.8, np.pi],
        lambda th: th[:, 1:2].copy(),
        rev_step,
        rev_handle,
        rev_scale,
        (True,),
    ),
    "prismatic": (
        1,
        [0.0],
        [np.pi],
        lambda th: np.zeros((len(th), 1)),
        pris_step,
        pris_handle,
        lambda th, x: np.ones_like(x),
        (False,),
    ),
    "latch-1": (
        3,
        [0.05, -np.pi, 0.05],
        [0.8, np.pi, 0.15],
        l1_start,
        l1_step,
        l1_handle,
        l1_scale,
        (True, False),
    ),
}


def prior_sample(rng, name, n):
    p, lo, hi = MODELS[name][:3]
    if p == 0:
        return np.zeros((n, 0))
    return rng.uniform(lo, hi, size=(n, p))


def transition(rng, name, theta, x, target, sigma_trans):
    """x' = step + N(0, (σ/scale)²), angles wrapped; (N, c)."""
    _, _, _, _, step, _, scale, ang = MODELS[name]
    nom = step(theta, x, target)
    if nom.shape[1] == 0:
        return nom
    out = nom + sigma_trans / scale(theta, nom) * rng.standard_normal(nom.shape)
    a = np.asarray(ang)
    out[:, a] = wrap(out[:, a])
    return out


def log_lik(name, theta, x, obs, sigma_obs):
    h = MODELS[name][5](theta, x)
    d2 = np.sum((h - obs) ** 2, axis=1)
    return -0.5 * d2 / sigma_obs**2 - math.log(2 * math.pi * sigma_obs**2)


def importance_log_evidence(
    rng, name, targets, observations, sigma_trans, sigma_obs, n, chunk=200_000
):
    """Plain importance sampling from the prior (no resampling): log Ẑ and its standard
    error from n iid weighted paths (unbiased Ẑ, exact error bar). Returns (log_z, se)."""
    sums, done = [], 0
    while done < n:
        m = min(chunk, n - done)
        th = prior_sample(rng, name, m)
        x = MODELS[name][3](th)
        lw = np.zeros(m)
        for tg, ob in zip(targets, observations, strict=True):
            x = transition(rng, name, th, x, np.asarray(tg, float), sigma_trans)
            lw += log_lik(name, th, x, np.asarray(ob, float), sigma_obs)
        sums.append(lw)
        done += m
    lw = np.concatenate(sums)
    mx = lw.max()
    w = np.exp(lw - mx)
    mean = w.mean()
    se = w.std(ddof=1) / math.sqrt(n) / mean
    return float(mx + math.log(mean)), float(se)
