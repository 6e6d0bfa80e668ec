"""An independent NumPy implementation of the five bank types' transition and observation
models, and a NumPy bootstrap filter — the oracle for the latch tests and the model code
of the ``particles`` benchmark (``benchmarks/bench_smc.py``).

Imports only NumPy (it runs in the benchmark's NumPy < 2 virtualenv, loaded by path), so
it is written from SPEC §2–§4 and ``docs/decisions.md`` rather than from the JAX code.
Batched over a leading particle axis: θ (N, p), x (N, c), targets (2,). Metres, radians.
"""

from __future__ import annotations

import math

import numpy as np

DELTA = 0.005  # controller sub-step [m]
SUBSTEPS = 100
REACH = DELTA * SUBSTEPS
CATCH_W = 0.02
CATCH_D = 0.04
_EPS = 1e-7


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
