"""An independent reference for the latch posterior and evidence: importance sampling over θ
from the prior with an unbiased particle-filter likelihood per draw (IS², Tran et al. 2013).

Each of M prior draws θ_i gets one fresh ``fixed_theta_log_lik`` estimate ℓ̂_i (1024
particles: the estimate spreads about 1 nat at the posterior); w_i ∝ exp ℓ̂_i are consistent
posterior weights and mean_i exp ℓ̂_i is an unbiased estimate of p(o | latch-1). It shares
no code with ``sample_posterior``'s pilot, proposal or chains — only the model's filter.

The data: 5 pushes of ``table-3.3/latch-1-2`` (``World`` seed 5, ``Noise(0.02, 0.01)``),
the case where the random-walk PMMH of the first try reached r_hat 1.91.

    python tests/inference/latch_oracle.py            # ~4 min on 2 cores: prints REFERENCE
    python tests/inference/latch_oracle.py --spread   # the estimate's SD per particle count

REFERENCE below is two such runs pooled (prior keys 7 and 11; 16,384 + 32,768 draws);
the standard errors are from 8 random blocks of the pooled draws (2026-12-17).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.inference.collapsed import fixed_theta_log_lik, prior_box
from mechppl.models import Noise, World, get_instance

TARGETS = np.array([(0.12, -0.12), (0.12, 0.12), (-0.12, 0.12), (0.0, 0.12), (0.06, 0.06)])
NOISE = Noise(0.02, 0.01)

#: posterior mean, SD and se of the mean of (r, alpha_L, beta_L); log Z ± se [nats]
REFERENCE = {
    "mean": (0.4460, 0.0781, 0.1144),
    "sd": (0.2168, 0.1052, 0.0212),
    "se": (0.0063, 0.0035, 0.00044),
    "log_z": 17.584,
    "log_z_se": 0.023,
    "ess": 769,
}


def latch_data():
    mech = get_instance("table-3.3/latch-1-2")
    run = World(mech, noise=NOISE).run(jax.random.PRNGKey(5), TARGETS)
    return np.asarray(run.observations, float)


def is2(seed: int, m: int, n_particles: int = 1024):
    """(θ (m, 3), ℓ̂ (m,)): prior draws and one likelihood estimate each."""
    obs = latch_data()
    lo, hi = prior_box("latch-1")
    th = lo + (hi - lo) * np.asarray(jax.random.uniform(jax.random.PRNGKey(seed), (m, 3)))
    f = jax.jit(
        lambda ks, ts: jax.lax.map(
            lambda kt: fixed_theta_log_lik(
                "latch-1", kt[0], kt[1], TARGETS, obs, NOISE, n_particles=n_particles
            ).sum(),
            (ks, ts),
            batch_size=128,
        )
    )
    ll = np.asarray(f(jax.random.split(jax.random.PRNGKey(seed + 100), m), jnp.asarray(th)))
    return th, np.where(np.isfinite(ll), ll, -np.inf)


def defensive_kde_is(
    kind,
    targets,
    obs,
    noise,
    particles,
    weights,
    seed: int,
    m: int = 2048,
    n_particles: int = 1024,
    mix: float = 0.8,
    rounds: int = 3,
):
    """log p(o | kind) by importance sampling with a defensive kernel-density proposal.

    q = ``mix`` · KDE + (1 − ``mix``) · prior: the KDE is a Gaussian mixture on weighted
    centres (at most 2000, drawn by weight; Scott's bandwidth from their weighted SD and
    effective number per parameter), wrapped on the full-period angles (its density sums
    the ±1-period images), the prior uniform on the type's box. Each of the ``m`` draws
    gets one fresh unbiased fixed-θ filter likelihood p̂(o | θ) (``n_particles``);
    Ẑ = mean p(θ) p̂ / q is unbiased for *any* proposal with q > 0 where p > 0 (the prior
    component guarantees it, and bounds the weights by p/q ≤ 1/(1 − mix)).

    Round 1 centres the KDE on ``particles`` (P, d) with ``weights`` (e.g. a particle bank's
    θ cloud); each later round refits it on the previous round's weighted draws (adaptive
    importance sampling: the proposal of a round depends only on earlier rounds, so each
    round's estimate is unbiased given it). The estimate is the last round's. Measured
    (latch-1 on latch-1 data, a 4000-particle bootstrap bank collapsed onto 2 distinct θ
    off the posterior mode), 2048 draws a round: ESS 5.9, 85, 471 in rounds 1–3, log Ẑ
    17.21 ± 0.41 after one round, 17.575 ± 0.040 after three, against the prior-draw IS²
    reference 17.584 ± 0.023 (``tests/inference/test_latch_oracle.py``).

    Returns:
        dict: ``log_z``, ``log_z_se`` (delta method), ``ess`` (1/Σ w̄², of m), ``m``, and
        ``ess_rounds`` (each round's ESS).
    """
    from mechppl.inference.collapsed import param_specs

    lo, hi = prior_box(kind)
    per = np.array([s.period if s.period is not None else 0.0 for s in param_specs(kind)])
    rng = np.random.default_rng(seed)
    log_prior = -np.sum(np.log(hi - lo))
    f = jax.jit(
        lambda ks, ts: jax.lax.map(
            lambda kt: fixed_theta_log_lik(
                kind, kt[0], kt[1], targets, obs, noise, n_particles=n_particles
            ).sum(),
            (ks, ts),
            batch_size=128,
        )
    )
    th, w = np.asarray(particles, float), np.asarray(weights, float)
    ess_rounds = []
    for rnd in range(int(rounds)):
        draw, log_q = _defensive_kde_draws(th, w, m, rng, lo, hi, per, mix, log_prior)
        inside = np.all((draw >= lo) & (draw <= hi), axis=1)
        keys = jax.random.split(jax.random.PRNGKey(seed + 1 + 7919 * rnd), m)
        ll = np.asarray(f(keys, jnp.asarray(np.clip(draw, lo, hi))), float)
        lw = np.where(inside & np.isfinite(ll), ll + log_prior - log_q, -np.inf)
        mx = lw.max()
        r = np.exp(lw - mx)
        wn = r / r.sum()
        ess_rounds.append(float(1.0 / np.sum(wn**2)))
        th, w = draw[wn > 0], wn[wn > 0]
    return {
        "log_z": float(np.log(r.mean()) + mx),
        "log_z_se": float(r.std() / r.mean() / np.sqrt(m)),
        "ess": ess_rounds[-1],
        "m": int(m),
        "ess_rounds": ess_rounds,
    }


def _defensive_kde_draws(th, w, m, rng, lo, hi, per, mix, log_prior):
    """m draws from mix · KDE(th, w) + (1 − mix) · prior and their log q."""
    d = len(lo)
    w = w / w.sum()
    if len(w) > 2000:  # the kernel centres: 2000 draws by weight (q is whatever they give)
        keep = rng.choice(len(w), size=2000, p=w)
        th, w = th[keep], np.full(2000, 1 / 2000)
    # duplicates (a resampled cloud) are one centre each, their weights summed, so the
    # effective number (hence the bandwidth) counts distinct values
    th, inv = np.unique(th, axis=0, return_inverse=True)
    w = np.bincount(inv.ravel(), weights=w, minlength=len(th))
    mean = w @ th
    sd = np.sqrt(w @ (th - mean) ** 2)
    n_eff = 1.0 / np.sum(w**2)
    bw = np.maximum(sd * n_eff ** (-1.0 / (d + 4)), 1e-4 * (hi - lo))
    from_kde = rng.random(m) < mix
    idx = rng.choice(len(w), size=m, p=w)
    draw = np.where(
        from_kde[:, None],
        th[idx] + bw * rng.standard_normal((m, d)),
        lo + (hi - lo) * rng.random((m, d)),
    )
    draw = np.where(per > 0, lo + np.mod(draw - lo, np.where(per > 0, per, 1.0)), draw)

    # q density: KDE (images for the periodic parameters) + prior, chunked over draws
    out = np.empty(m)
    for a in range(0, m, 256):
        dx = draw[a : a + 256, None, :] - th[None]  # (b, P, d)
        lk = np.zeros(dx.shape[:2])
        for j in range(d):
            z = dx[..., j]
            if per[j] > 0:
                img = np.stack([z - per[j], z, z + per[j]], -1)
                lk += logsumexp_np(-0.5 * (img / bw[j]) ** 2, -1)
            else:
                lk += -0.5 * (z / bw[j]) ** 2
            lk -= 0.5 * np.log(2 * np.pi) + np.log(bw[j])
        out[a : a + 256] = logsumexp_np(lk + np.log(w)[None], -1)
    return draw, np.logaddexp(np.log(mix) + out, np.log1p(-mix) + log_prior)


def logsumexp_np(a, axis):
    mx = np.max(a, axis=axis, keepdims=True)
    return np.squeeze(mx, axis) + np.log(np.sum(np.exp(a - mx), axis=axis))


def summary(th, ll):
    w = np.exp(ll - ll.max())
    w /= w.sum()
    m = w @ th
    log_z = float(np.log(np.mean(np.exp(ll - ll.max()))) + ll.max())
    return m, np.sqrt(w @ (th - m) ** 2), float(1 / np.sum(w**2)), log_z


def spread(theta, n_particles: int, repeats: int = 64) -> float:
    """SD [nats] of Σ_t log p̂(o_t | o_<t, θ) over ``repeats`` independent filter runs."""
    obs = latch_data()
    f = jax.jit(
        jax.vmap(
            lambda k: fixed_theta_log_lik(
                "latch-1", k, jnp.asarray(theta), TARGETS, obs, NOISE, n_particles=n_particles
            ).sum()
        )
    )
    return float(np.std(np.asarray(f(jax.random.split(jax.random.PRNGKey(2), repeats)))))


if __name__ == "__main__":
    import sys

    if "--spread" in sys.argv:  # at the reference's posterior mean
        for n in (128, 512, 1024, 2048):
            print(n, "particles: SD", round(spread(REFERENCE["mean"], n), 2), "nats")
        raise SystemExit
    parts = [is2(7, 16_384), is2(11, 32_768)]
    th = np.concatenate([p[0] for p in parts])
    ll = np.concatenate([p[1] for p in parts])
    m, s, ess, lz = summary(th, ll)
    blocks = np.array_split(np.random.default_rng(0).permutation(len(ll)), 8)
    bm = np.array([summary(th[b], ll[b])[0] for b in blocks])
    bz = np.array([summary(th[b], ll[b])[3] for b in blocks])
    print(
        {
            "mean": m.round(4).tolist(),
            "sd": s.round(4).tolist(),
            "se": (bm.std(0, ddof=1) / np.sqrt(8)).round(5).tolist(),
            "log_z": round(lz, 3),
            "log_z_se": round(float(bz.std(ddof=1) / np.sqrt(8)), 3),
            "ess": round(ess),
        }
    )
