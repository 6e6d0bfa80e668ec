"""The σ_obs sweep of thesis §3.6.3: how the filter's observation-noise
width sets P(true), P(MAP) and the calibration of the chapter-3 study.

``sigma_obs_sweep`` runs :func:`mechppl.studies.thesis.run_study` once per filter σ_obs
(world and everything else unchanged) and collects, per strategy, P(true), P(MAP) and
P(true type) after 5 and 10 actions, the misclassified runs, the ECE and the log score in
an ``xarray.Dataset``; ``sweep_figure`` plots P(true) and P(MAP) against σ_obs with the
thesis's Table 3.4 values marked at the σ_obs where our P(MAP) curve meets them.

Command (the figure of ``docs/grid.md``, "The observation-noise finding")::

    python -m mechppl.studies.noise_sweep --out docs/figures/sigma_obs_sweep.png
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from mechppl.studies.thesis import THESIS_3_6, run_study

#: σ_obs values [m] of the sweep in docs/grid.md: the world's 0.01 to the thesis's 0.10
DEFAULT_SWEEP = (0.01, 0.02, 0.03, 0.04, 0.055, 0.07, 0.1, 0.15)
QUANTITIES = (
    "p_true_after_5",
    "p_true_after_10",
    "p_map_after_5",
    "p_map_after_10",
    "p_true_type_after_5",
    "p_true_type_after_10",
    "errors",
    "ece",
    "log_score",
)


def sigma_obs_sweep(
    sigmas: Sequence[float] = DEFAULT_SWEEP,
    *,
    study: str = "thesis-3.6",
    seed: int = 0,
    trials: int = 10,
    k: int = 10,
    noise: str = "thesis-ch3",
    world_sigma_obs: float | None = None,
    progress: bool = True,
):
    """Run ``study`` at each filter σ_obs [m]; returns an ``xarray.Dataset`` with dims
    (sigma_obs, strategy) and one variable per entry of :data:`QUANTITIES`."""
    import xarray as xr
    from tqdm.auto import tqdm

    sig = [float(s) for s in sigmas]
    if not sig or any(not np.isfinite(s) or s <= 0 for s in sig):
        raise ValueError(f"sigma_obs values must be positive and finite; got {sigmas!r}")
    rows = []
    for s in tqdm(sig, desc="sigma_obs sweep", unit="study", disable=not progress):
        summ = run_study(
            study,
            seed=seed,
            trials=trials,
            k=k,
            out=None,
            progress=False,
            verbose=False,
            noise=noise,
            sigma_obs=s,
            world_sigma_obs=world_sigma_obs,
        )
        rows.append(summ)
    strategies = list(rows[0]["strategies"])
    data = {
        q: (
            ("sigma_obs", "strategy"),
            np.array([[r["strategies"][st][q] for st in strategies] for r in rows], float),
        )
        for q in QUANTITIES
    }
    ds = xr.Dataset(data, coords={"sigma_obs": sig, "strategy": strategies})
    ds["sigma_obs"].attrs.update(long_name="filter observation noise", units="m")
    ds.attrs.update(
        study=study,
        seed=int(seed),
        trials=int(trials),
        k=int(k),
        noise=noise,
        world_sigma_obs_m=float(rows[0]["noise"]["world"]["sigma_obs_m"]),
    )
    return ds


def _crossing(x, y, level):
    """Smallest x where the piecewise-linear y(x) reaches ``level`` (None if never)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    for i in range(len(x) - 1):
        a, b = y[i] - level, y[i + 1] - level
        if a == 0:
            return float(x[i])
        if a * b < 0:
            return float(x[i] + (x[i + 1] - x[i]) * a / (a - b))
    return float(x[-1]) if y[-1] == level else None


def sweep_figure(ds):
    """P(MAP) (solid) and P(true) (dashed) after 5 and 10 actions against σ_obs, one
    panel each, one colour per strategy; the thesis's Table 3.4 values (which are
    P(MAP)) as stars where our P(MAP) curve meets them and as dotted levels. A
    pyplot-free ``Figure``."""
    from mechppl.plotting import new_figure, outside_legend

    fig = new_figure((12.0, 4.6))
    axes = fig.subplots(1, 2, sharey=True)
    x = ds.sigma_obs.values
    for ax, after in zip(axes, (5, 10), strict=True):
        for i, st in enumerate(ds.strategy.values):
            c = f"C{i}"
            pm = ds[f"p_map_after_{after}"].sel(strategy=st).values
            pt = ds[f"p_true_after_{after}"].sel(strategy=st).values
            ax.plot(x, pm, "o-", color=c, ms=4, label=f"{st}: P(MAP)")
            ax.plot(x, pt, "s--", color=c, ms=3, lw=1, label=f"{st}: P(true)")
            th = THESIS_3_6.get(str(st), {}).get(f"p_true_after_{after}")
            if th is not None:
                ax.axhline(th, color=c, ls=":", lw=0.8)
                xc = _crossing(x, pm, th)
                if xc is not None:
                    ax.plot([xc], [th], "*", color=c, ms=13, mec="k", mew=0.6)
        ax.axvline(0.10, color="0.5", lw=0.8)
        ax.text(0.10, 0.02, " thesis's stated σ_obs", rotation=90, fontsize=7, color="0.4")
        ax.set_xscale("log")
        ax.set_xlabel(f"filter σ_obs [m] (world: {ds.attrs['world_sigma_obs_m']:.3g} m)")
        ax.set_title(f"after {after} actions", fontsize=10)
        ax.set_ylim(0, 1.02)
    axes[0].set_ylabel("mean posterior probability")
    axes[1].plot([], [], "*", color="0.3", ms=11, mec="k", label="thesis Table 3.4 (P(MAP))")
    outside_legend(axes[1], fontsize=7)
    fig.suptitle(
        f"{ds.attrs['study']}: {ds.attrs['trials']} trials per true pair, seed "
        f"{ds.attrs['seed']}; dotted: the thesis's values",
        fontsize=10,
    )
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="sigma_obs_sweep.png", help="figure path")
    ap.add_argument("--json", default=None, help="also write the numbers as JSON here")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--sigmas", type=float, nargs="+", default=list(DEFAULT_SWEEP))
    args = ap.parse_args(argv)
    from mechppl.io import check_output_file, write_text
    from mechppl.plotting import check_figure_path, save_figure

    check_figure_path(args.out)
    if args.json:
        check_output_file(args.json, "--json")
    ds = sigma_obs_sweep(args.sigmas, seed=args.seed, trials=args.trials)
    print(ds.to_dataframe().round(3).to_string())
    print(f"wrote {save_figure(sweep_figure(ds), args.out, dpi=110)}")
    if args.json:
        payload = {
            "attrs": dict(ds.attrs),
            "sigma_obs": [float(v) for v in ds.sigma_obs.values],
            "strategies": [str(s) for s in ds.strategy.values],
            **{q: ds[q].values.tolist() for q in QUANTITIES},
        }
        print(f"wrote {write_text(args.json, json.dumps(payload, indent=2) + chr(10))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
