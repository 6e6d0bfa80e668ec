"""The generic study runner: a config (:mod:`.config`) in, one dataset out (``docs/studies.md``).

A study is strategies x true mechanisms x trials closed-loop runs (:mod:`.loop`: one
jitted ``vmap`` of the closed loop; the strategy is a ``lax.switch`` branch, so one
compile serves them all). The runs go in *batches*: one batch is one strategy and a
range of ``run.batch_trials`` trials, over every true mechanism.

* **Keys.** Every run's key is a function of the seed, the strategy's index, the true
  mechanism's index and the trial's index alone (:func:`run_keys`), never of the order
  in which batches ran, so a resumed study, a Dask study and an uninterrupted one are the
  same numbers. Scheme ``"fold_in"`` (default): ``fold_in(fold_in(fold_in(PRNGKey(seed),
  s), m), t)`` — adding trials or true mechanisms leaves the existing runs as they were.
  Scheme ``"thesis"``: run ``r = m * trials + t`` of strategy ``s`` gets
  ``split(fold_in(PRNGKey(seed), s), M * trials)[r]``, exactly
  :func:`mechppl.studies.thesis.run_study`'s keys (the bundled thesis-3.x configs use it).
  Scheme ``"chapter5"``: run ``r = m * trials + t`` of strategy ``s`` gets
  ``fold_in(fold_in(PRNGKey(seed), s), r)``, exactly
  :func:`mechppl.studies.chapter5.run_chapter5_study`'s keys (``thesis-5.4.toml``).
* **Worlds.** ``world.kind = "kinematic"`` runs a batch as one jitted ``vmap`` of
  :func:`mechppl.simulation.loop.make_closed_loop`; ``"physics"`` (MuJoCo,
  :class:`~mechppl.physics.PhysicsWorld`) through
  :func:`mechppl.simulation.host_loop.run_host_loops` (selection and filter jitted and
  ``vmap``-ed over the batch's runs, the worlds stepped on the host) with the same keys and
  the same record fields, so resuming, Dask, the dataset and the figures are the same.
* **Nothing lost.** Each finished batch is written atomically to
  ``OUT/batches/sSS_tAAAAAA-BBBBBB.npz`` (temporary name, then rename; :mod:`mechppl.io`).
  ``OUT/manifest.json`` records the config's digest and the mechppl version; a run on an
  existing ``OUT`` continues from the finished batches, and a different config (or
  version) is refused (:class:`StudyFolderError`). ``results.nc`` and ``summary.json``
  are written only when every batch is there.
* **Dask.** ``dask="local"`` (a ``LocalCluster``) or ``"tcp://HOST:PORT"`` (a running
  scheduler): each batch is a task that returns its arrays; the client writes them as
  they arrive, so a study on a cluster resumes the same way.

Outputs in ``OUT``: ``results.nc`` (:func:`to_dataset`; ArviZ reads its posteriors through
:func:`to_inference_data`), ``summary.json`` (:func:`summarise`),
``strategies.png``, ``evidence.png`` and ``posterior_<strategy>.png``, and the bookkeeping
``config.toml``, ``manifest.json`` and ``batches/``.
"""

from __future__ import annotations

import datetime
import functools
import json
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mechppl.io import (
    LOCK_NAME,
    OutputPathError,
    atomic_write,
    check_folder_busy,
    check_output_dir,
    own_folder,
    write_netcdf,
    write_text,
)
from mechppl.studies.config import (
    BuiltStudy,
    ConfigError,
    StudyConfig,
    build_study,
    parse_config,
)

RESULTS = "results.nc"
SUMMARY = "summary.json"
MANIFEST = "manifest.json"
CONFIG_COPY = "config.toml"
BATCHES = "batches"
#: the fields of one batch file, (M, b, ...) each
FIELDS = ("action", "targets", "valid", "observations", "true_handles", "posterior", "log_evidence")
#: figures of posterior per true mechanism only up to this many true mechanisms
POSTERIOR_FIGURE_MAX = 24


class StudyFolderError(OutputPathError):
    """An output folder that holds something else (a user error: exit code 2)."""


@dataclass(frozen=True)
class Batch:
    """One strategy's trials ``t0 .. t1 - 1`` over every true mechanism."""

    strategy_index: int
    t0: int
    t1: int

    @property
    def name(self) -> str:
        return f"s{self.strategy_index:02d}_t{self.t0:06d}-{self.t1:06d}.npz"


def plan_batches(cfg: StudyConfig) -> list[Batch]:
    """Every batch of a study, strategy by strategy, trials in ``batch_trials`` slices."""
    n, b = cfg.run.trials, cfg.run.batch_trials
    return [
        Batch(si, t0, min(t0 + b, n)) for si in range(len(cfg.strategies)) for t0 in range(0, n, b)
    ]


def run_keys(cfg: StudyConfig, n_truths: int, strategy_index: int, t0: int, t1: int):
    """Keys (M, t1 - t0, 2) of the runs of trials ``t0..t1-1`` of one strategy, from the
    seed and the indices alone (the module docstring gives the two schemes)."""
    t = jnp.arange(t0, t1, dtype=jnp.uint32)
    return _keys(cfg.run.keys, int(n_truths), int(cfg.run.trials), cfg.run.seed, strategy_index, t)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _keys(scheme: str, n_truths: int, trials: int, seed, strategy_index, t):
    """The jitted body of :func:`run_keys` (one compile per scheme and sizes)."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), strategy_index)
    m = jnp.arange(n_truths, dtype=jnp.uint32)
    if scheme == "thesis":
        allk = jax.random.split(base, n_truths * trials)
        return allk[(m[:, None] * trials + t[None, :]).reshape(-1)].reshape(n_truths, t.size, -1)
    if scheme == "chapter5":
        r = m[:, None] * jnp.uint32(trials) + t[None, :]
        return jax.vmap(jax.vmap(lambda i: jax.random.fold_in(base, i)))(r)
    per_m = jax.vmap(lambda i: jax.random.fold_in(base, i))(m)
    return jax.vmap(lambda km: jax.vmap(lambda i: jax.random.fold_in(km, i))(t))(per_m)


# --- the engine: one compile per config and process ---------------------------------------

_ENGINES: dict[str, tuple[BuiltStudy, Callable]] = {}


def engine(cfg: StudyConfig, built: BuiltStudy | None = None) -> tuple[BuiltStudy, Callable]:
    """(built study, jitted ``vmap`` of the closed loop) of a config, cached per process
    by the config's digest (a Dask worker compiles once for all its batches)."""
    d = cfg.digest()
    if d not in _ENGINES:
        from mechppl.simulation.loop import make_closed_loop

        built = built or build_study(cfg)
        loop = make_closed_loop(
            built.filt,
            built.worlds,
            strategy=tuple(cfg.strategies),
            action_set=cfg.actions.set,
            steps=cfg.run.steps,
            k=cfg.actions.k,
            over=cfg.actions.over,
        )
        _ENGINES[d] = (built, jax.jit(jax.vmap(loop, in_axes=(0, 0, None))))
    return _ENGINES[d]


def run_batch(cfg: StudyConfig, batch: Batch, built: BuiltStudy | None = None) -> dict:
    """The arrays of one batch: each (M, t1 - t0, ...) (:data:`FIELDS`), plus ``seconds``
    (its wall time, the compile included on a process's first batch)."""
    if cfg.world.kind == "physics":
        built = built or _built(cfg)
        return run_host_batch(cfg, batch, built, built.worlds)
    t_start = time.perf_counter()
    built, fn = engine(cfg, built)
    M, B, n = len(built.worlds), cfg.run.batch_trials, batch.t1 - batch.t0
    keys = run_keys(cfg, M, batch.strategy_index, batch.t0, batch.t1)
    if n < B:  # one compiled shape: pad the last batch with copies, dropped below
        keys = jnp.concatenate([keys, jnp.repeat(keys[:, :1], B - n, axis=1)], axis=1)
    world_index = jnp.repeat(jnp.arange(M), B)
    rec = fn(keys.reshape(M * B, -1), world_index, jnp.int32(batch.strategy_index))
    rec = jax.block_until_ready(rec)
    out = {}
    for f in FIELDS:
        a = np.asarray(getattr(rec, f))
        out[f] = a.reshape((M, B) + a.shape[1:])[:, :n]
    out["seconds"] = np.float64(time.perf_counter() - t_start)
    return out


#: the built studies of physics configs, per process (a Dask worker builds once)
_BUILT: dict[str, BuiltStudy] = {}


def _built(cfg: StudyConfig) -> BuiltStudy:
    d = cfg.digest()
    if d not in _BUILT:
        _BUILT[d] = build_study(cfg)
    return _BUILT[d]


#: the dtypes of the jitted loop's record fields (the host loop's NumPy arrays are cast
#: to them, so a physics study's batches and dataset have the kinematic study's dtypes)
_FIELD_DTYPES = {"action": np.int32, "valid": np.bool_}


def run_host_batch(cfg: StudyConfig, batch: Batch, built: BuiltStudy, worlds) -> dict:
    """One batch through the host loop (:func:`mechppl.simulation.host_loop.run_host_loops`):
    ``worlds`` (M,) — the physics worlds of a physics config; the kinematic ``World``
    objects give :func:`run_batch`'s numbers (tested). Same keys (:func:`run_keys`), same
    fields and shapes (M, t1 - t0, ...) as :func:`run_batch`; no padding (a padded run
    would cost host steps), so a short last batch compiles its own shape."""
    from mechppl.simulation.host_loop import run_host_loops

    t_start = time.perf_counter()
    M, n = len(worlds), batch.t1 - batch.t0
    keys = run_keys(cfg, M, batch.strategy_index, batch.t0, batch.t1)
    _, rec = run_host_loops(
        built.filt,
        [w for w in worlds for _ in range(n)],
        keys.reshape(M * n, -1),
        steps=cfg.run.steps,
        strategy=cfg.strategies[batch.strategy_index],
        action_set=cfg.actions.set,
        k=cfg.actions.k,
        over=cfg.actions.over,
    )
    out = {}
    for f in FIELDS:
        a = np.asarray(getattr(rec, f))
        a = a.astype(_FIELD_DTYPES.get(f, np.float32))
        out[f] = a.reshape((M, n) + a.shape[1:])
    out["seconds"] = np.float64(time.perf_counter() - t_start)
    return out


def _dask_task(config_text: str, strategy_index: int, t0: int, t1: int) -> dict:
    """A batch as a Dask task (runs on a worker; the config travels as its text)."""
    cfg = parse_config(config_text)
    return run_batch(cfg, Batch(strategy_index, t0, t1))


# --- the folder ---------------------------------------------------------------------------


def _manifest(cfg: StudyConfig, version: str, created: str, n_batches: int) -> dict:
    return {
        "study": cfg.study.name,
        "config_digest": cfg.digest(),
        "mechppl_version": version,
        "created": created,
        "batches": n_batches,
        "note": "batches/ holds the finished batches; results.nc and summary.json are "
        "written once every batch is there (docs/studies.md)",
    }


def check_study_folder(out, cfg: StudyConfig) -> dict | None:
    """Check ``out`` can hold this study: new, empty, or a folder of *this* config.

    Returns the existing manifest (``None`` for a new study). Raises
    :class:`StudyFolderError` for a folder of another config, another mechppl version,
    or a non-empty folder that is no study folder; ``OutputPathError`` for a path that
    cannot be a folder.
    """
    from mechppl.io import package_version

    out = check_output_dir(out, "--out")
    if not out.exists():
        return None
    check_folder_busy(out, "--out")
    man = out / MANIFEST
    if not man.exists():
        if any(p.name != LOCK_NAME for p in out.iterdir()):
            raise StudyFolderError(
                f"--out {str(out)!r} exists, is not empty and is not a study folder (no "
                f"{MANIFEST}); choose a new or empty folder"
            )
        return None
    try:
        m = json.loads(man.read_text())
        digest, version = m["config_digest"], m["mechppl_version"]
    except (OSError, ValueError, KeyError, TypeError):
        raise StudyFolderError(
            f"--out {str(out)!r}: {MANIFEST} is unreadable; choose a new folder"
        ) from None
    if digest != cfg.digest():
        raise StudyFolderError(
            f"--out {str(out)!r} holds a study of a different config (digest {digest}, this "
            f"config {cfg.digest()}); use another --out, or the config in "
            f"{str(out / CONFIG_COPY)!r} to resume it"
        )
    if version != package_version():
        raise StudyFolderError(
            f"--out {str(out)!r} was started by mechppl {version}, this is "
            f"{package_version()}; batches of two versions are not mixed: use another --out"
        )
    for name in (RESULTS, SUMMARY, BATCHES):
        p = out / name
        if p.exists() and p.is_dir() != (name == BATCHES):
            raise StudyFolderError(f"--out {str(out)!r}: {name} is in the way")
    return m


def _load_batch(path: Path, cfg: StudyConfig, M: int, batch: Batch) -> dict | None:
    """A finished batch file's arrays, or ``None`` when missing or unusable."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["config_digest"]) != cfg.digest():
                return None
            d = {f: z[f] for f in FIELDS}
            d["seconds"] = z["seconds"]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # a damaged file: the batch runs again
    n = batch.t1 - batch.t0
    if any(d[f].shape[:2] != (M, n) for f in FIELDS):
        return None
    return d


def _save_batch(path: Path, cfg: StudyConfig, arrays: dict) -> None:
    with atomic_write(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, config_digest=np.array(cfg.digest()), **arrays)


def _clean_temporaries(folder: Path) -> None:
    """Remove the temporary files a killed run left (never a finished file)."""
    if folder.is_dir():
        for p in folder.glob(".*.tmp*"):
            p.unlink(missing_ok=True)


# --- running ------------------------------------------------------------------------------


def run_config_study(
    cfg: StudyConfig,
    out,
    *,
    config_text: str | None = None,
    dask: str | None = None,
    workers: int = 2,
    progress: bool = True,
    figures: bool = True,
    built: BuiltStudy | None = None,
    on_batch: Callable[[Batch], None] | None = None,
) -> dict:
    """Run (or resume) a study into folder ``out``; returns the summary.

    Args:
        cfg: the validated config.
        out: the output folder (new, empty, or a folder of this config: resumed).
        config_text: the TOML text (stored in ``config.toml`` and the dataset's
            attributes; default: the canonical JSON).
        dask: ``None`` (in-process), ``"local"`` (a ``LocalCluster`` of ``workers``
            processes) or a scheduler address ``"tcp://HOST:PORT"``.
        progress: a tqdm bar over batches with an ETA.
        figures: write the figures.
        on_batch: called after each batch is written (tests use it).
    """
    with own_folder(out, None, "--out"):  # one run at a time in a folder (flock)
        return _run_config_study(
            cfg,
            Path(out),
            config_text=config_text,
            dask=dask,
            workers=workers,
            progress=progress,
            figures=figures,
            built=built,
            on_batch=on_batch,
        )


def _run_config_study(
    cfg, out, *, config_text, dask, workers, progress, figures, built, on_batch
) -> dict:
    from tqdm.auto import tqdm

    from mechppl.io import package_version

    out = Path(out)
    manifest = check_study_folder(out, cfg)
    version = package_version()
    built = built or build_study(cfg)
    M = len(built.worlds)
    batches = plan_batches(cfg)
    bdir = out / BATCHES
    created = datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat()
    if manifest is None:
        text = config_text if config_text is not None else cfg.canonical() + "\n"
        write_text(out / CONFIG_COPY, text)  # first the config, then the manifest
        manifest = _manifest(cfg, version, created, len(batches))
        write_text(out / MANIFEST, json.dumps(manifest, indent=2) + "\n")
    bdir.mkdir(parents=True, exist_ok=True)
    _clean_temporaries(bdir)
    stored_text = (out / CONFIG_COPY).read_text()
    results: dict[Batch, dict] = {}
    for b in batches:
        d = _load_batch(bdir / b.name, cfg, M, b)
        if d is not None:
            results[b] = d
    todo = [b for b in batches if b not in results]
    resumed = len(results)
    bar = tqdm(
        total=len(batches),
        initial=resumed,
        unit="batch",
        desc=cfg.study.name,
        disable=not progress,
    )
    t0 = time.perf_counter()

    def finished(b: Batch, arrays: dict) -> None:
        _save_batch(bdir / b.name, cfg, arrays)
        results[b] = arrays
        bar.update(1)
        if on_batch is not None:
            on_batch(b)

    try:
        if todo and dask is None:
            first = cfg.digest() not in (_BUILT if cfg.world.kind == "physics" else _ENGINES)
            bar.set_postfix_str("compiling" if first else "")
            for b in todo:
                finished(b, run_batch(cfg, b, built))
                bar.set_postfix_str("")
        elif todo:
            _run_on_dask(cfg, stored_text, todo, dask, workers, finished, bar)
    finally:
        bar.close()
    run_seconds = time.perf_counter() - t0
    ds = to_dataset(cfg, built, results, config_text=stored_text, version=version)
    summary = summarise(ds, cfg, built, results)
    summary.update(
        {
            "created": manifest.get("created", created),
            "batches": len(batches),
            "batches_resumed": resumed,
            "batches_run": len(todo),
            "run_seconds_this_session": run_seconds,
            "dask": dask,
        }
    )
    summary["files"] = write_outputs(out, ds, summary, figures=figures)
    return summary


def _run_on_dask(cfg, text, todo, address, workers, finished, bar) -> None:
    """The batches as Dask tasks; each result written by the client as it arrives."""
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if address == "local":
        cluster = LocalCluster(
            n_workers=int(workers),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=50,
        )
        client = Client(cluster)
    else:
        client = Client(address, timeout=30)
    try:
        bar.set_postfix_str(f"dask: {len(client.scheduler_info()['workers'])} workers")
        futures = {
            client.submit(
                _dask_task,
                text,
                b.strategy_index,
                b.t0,
                b.t1,
                key=f"mechppl-{cfg.digest()}-{b.name}",
                pure=False,
            ): b
            for b in todo
        }
        for fut in as_completed(futures):
            finished(futures[fut], fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# --- the dataset --------------------------------------------------------------------------

VARIABLE_ATTRS = {
    "strategy": {"long_name": "action-selection strategy"},
    "true_mechanism": {"long_name": "true mechanism of the simulated world"},
    "true_type": {"long_name": "mechanism type of the true mechanism"},
    "true_hypothesis": {
        "long_name": "index (into hypothesis) of the hypothesis equal to the true mechanism, "
        "-1 if none",
        "units": "1",
    },
    "trial": {"long_name": "trial number per strategy and true mechanism", "units": "1"},
    "push": {
        "long_name": "action number (push t takes the belief from step t-1 to step t)",
        "units": "1",
    },
    "step": {"long_name": "number of actions taken (0 = prior)", "units": "1"},
    "hypothesis": {"long_name": "hypothesis of the filter (model-parameter pair or type)"},
    "hypothesis_type": {"long_name": "mechanism type of the hypothesis"},
    "type": {"long_name": "mechanism type among the hypotheses"},
    "xy": {"long_name": "workspace axis"},
    "action_index": {"long_name": "index of a candidate action", "units": "1"},
    "action": {"long_name": "index of the chosen candidate action", "units": "1"},
    "target": {"long_name": "commanded target of the gripper", "units": "m"},
    "valid": {
        "long_name": "candidate action keeps the target in the workspace (1) or not (0)",
        "units": "1",
    },
    "observation": {"long_name": "observed handle position", "units": "m"},
    "true_handle": {"long_name": "noise-free handle position of the true mechanism", "units": "m"},
    "posterior": {"long_name": "posterior probability of the hypothesis", "units": "1"},
    "log_evidence": {
        "long_name": "log evidence (natural log) of the hypothesis: log p(observations | "
        "hypothesis)",
        "units": "1",
    },
    "log_prior": {"long_name": "log prior probability of the hypothesis", "units": "1"},
    "type_posterior": {"long_name": "posterior probability of the type", "units": "1"},
    "log_type_evidence": {
        "long_name": "log evidence of the type: log p(observations | type), the prior "
        "over its hypotheses marginalised",
        "units": "1",
    },
    "p_true_type": {"long_name": "posterior probability of the true type", "units": "1"},
    "p_true": {
        "long_name": "posterior probability of the true hypothesis (NaN if the true "
        "mechanism is no hypothesis)",
        "units": "1",
    },
    "map_hypothesis": {
        "long_name": "index (into hypothesis) of the maximum a posteriori hypothesis",
        "units": "1",
    },
    "p_map": {
        "long_name": "posterior probability of the maximum a posteriori hypothesis",
        "units": "1",
    },
}


def _stack(cfg, results, field):
    """(S, M, trials, ...) of one field from the batch results."""
    per = []
    for si in range(len(cfg.strategies)):
        bs = sorted((b for b in results if b.strategy_index == si), key=lambda b: b.t0)
        per.append(np.concatenate([results[b][field] for b in bs], axis=1))
    return np.stack(per)


def _logsumexp(x, axis):
    from scipy.special import logsumexp

    with np.errstate(invalid="ignore", divide="ignore"):
        return logsumexp(x, axis=axis)


def to_dataset(cfg, built: BuiltStudy, results: dict, *, config_text: str, version: str):
    """All runs as a CF-1.10 ``xarray.Dataset``: dims (strategy, true_mechanism, trial)
    with ``step`` (0..T, 0 = prior) or ``push`` (1..T), plus hypothesis, type, xy,
    action_index. Deterministic: a resumed or Dask study gives an identical dataset (no
    wall times or dates in it; those are in ``summary.json``)."""
    import xarray as xr

    post = _stack(cfg, results, "posterior").astype(np.float64)  # (S, M, N, T+1, H)
    le = _stack(cfg, results, "log_evidence").astype(np.float64)
    S, M, N, T1, H = post.shape
    with np.errstate(divide="ignore"):
        log_prior = np.log(post[0, 0, 0, 0])  # every run starts from the filter's prior
    htypes = list(built.hypothesis_types)
    types = list(dict.fromkeys(htypes))
    member = np.array([[ht == t for ht in htypes] for t in types])  # (K, H)
    joint = le + log_prior  # log p(o, h)
    lte = np.stack(
        [
            _logsumexp(np.where(member[k], joint, -np.inf), -1)
            - _logsumexp(np.where(member[k], log_prior, -np.inf), -1)
            for k in range(len(types))
        ],
        -1,
    )  # (S, M, N, T+1, K)
    tpost = post @ member.T.astype(post.dtype)
    true_types = [m.kind.name for m in built.truths]
    tidx = np.array([types.index(t) if t in types else -1 for t in true_types])
    p_true_type = np.where(
        (tidx >= 0)[None, :, None, None],
        np.take_along_axis(tpost, np.maximum(tidx, 0)[None, :, None, None, None], -1)[..., 0],
        0.0,
    )
    th = np.asarray(built.true_hypothesis)
    p_true = np.where(
        (th >= 0)[None, :, None, None],
        np.take_along_axis(post, np.maximum(th, 0)[None, :, None, None, None], -1)[..., 0],
        np.nan,
    )
    run, push, step = ("strategy", "true_mechanism", "trial"), None, None
    push = (*run, "push")
    step = (*run, "step")
    ds = xr.Dataset(
        {
            "action": (push, _stack(cfg, results, "action").astype(np.int32)),
            "target": ((*push, "xy"), _stack(cfg, results, "targets")),
            "valid": ((*push, "action_index"), _stack(cfg, results, "valid").astype(np.int8)),
            "observation": ((*push, "xy"), _stack(cfg, results, "observations")),
            "true_handle": ((*push, "xy"), _stack(cfg, results, "true_handles")),
            "posterior": ((*step, "hypothesis"), post),
            "log_evidence": ((*step, "hypothesis"), le),
            "log_prior": (("hypothesis",), log_prior),
            "type_posterior": ((*step, "type"), tpost),
            "log_type_evidence": ((*step, "type"), lte),
            "p_true_type": (step, p_true_type),
            "p_true": (step, p_true),
            "map_hypothesis": (step, post.argmax(-1).astype(np.int32)),
            "p_map": (step, post.max(-1)),
        },
        coords={
            "strategy": list(cfg.strategies),
            "true_mechanism": list(built.truth_names),
            "true_type": ("true_mechanism", true_types),
            "true_hypothesis": ("true_mechanism", th.astype(np.int32)),
            "trial": np.arange(N),
            "push": np.arange(1, T1),
            "step": np.arange(T1),
            "hypothesis": list(built.hypothesis_names),
            "hypothesis_type": ("hypothesis", htypes),
            "type": types,
            "xy": ["x", "y"],
            "action_index": np.arange(ds_actions(results)),
        },
    )
    for name, attrs in VARIABLE_ATTRS.items():
        ds[name].attrs.update(attrs)
    f = cfg.filter
    ds.attrs.update(
        {
            "Conventions": "CF-1.10",
            "title": f"mechppl study {cfg.study.name}"
            + (f": {cfg.study.title}" if cfg.study.title else ""),
            "source": f"mechppl {version} (mechppl.studies.runner)",
            "references": "Interactive Bayesian Identification of Kinematic Mechanisms (MIT, 2015)",
            "comment": "step 0 is the prior; step t is after t actions (pushes 1..t)",
            "mechppl_version": version,
            "study": cfg.study.name,
            "config": config_text,
            "config_canonical": cfg.canonical(),
            "config_digest": cfg.digest(),
            "filter_kind": f.kind,
            "strategies": ", ".join(cfg.strategies),
            "action_set": cfg.actions.set,
            "seed": int(cfg.run.seed),
            "trials": int(cfg.run.trials),
            "steps": int(cfg.run.steps),
            "key_scheme": cfg.run.keys,
            "world_sigma_trans_m": float(built.world_noise.sigma_trans),
            "world_sigma_obs_m": float(built.world_noise.sigma_obs),
            "world_bias": float(cfg.world.bias),
            "world_kind": cfg.world.kind,
            "world_physics": cfg.world.physics or "none",
            "filter_sigma_trans_m": -1.0
            if built.filter_noise is None
            else float(built.filter_noise.sigma_trans),
            "filter_sigma_obs_m": -1.0
            if built.filter_noise is None
            else float(built.filter_noise.sigma_obs),
        }
    )
    return ds


def ds_actions(results: dict) -> int:
    """A (number of candidate actions) from any batch."""
    return next(iter(results.values()))["valid"].shape[-1]


def to_inference_data(ds):
    """The study's posteriors as ArviZ ``InferenceData``: group ``posterior`` with
    ``p_hypothesis`` (the posterior over hypotheses) and ``log_type_evidence``, the trials
    as draws of one chain (dims chain, draw, strategy, true_mechanism, step, ...), so
    ``arviz.summary(idata, kind="stats")`` gives their spread over trials. From a file:
    ``to_inference_data(xarray.open_dataset(OUT / "results.nc"))``."""
    import arviz as az

    return az.InferenceData(posterior=_posterior_group(ds))


def _posterior_group(ds):
    import xarray as xr

    def draws(v):
        return v.rename(trial="draw").expand_dims(chain=[0]).transpose("chain", "draw", ...)

    g = xr.Dataset(
        {
            "p_hypothesis": draws(ds.posterior),
            "log_type_evidence": draws(ds.log_type_evidence),
        }
    )
    g.attrs = {"mechppl_version": ds.attrs["mechppl_version"], "study": ds.attrs["study"]}
    return g


def log_bayes_factors(ds):
    """log K (natural log) of the true type against each rival type, per run and step:
    ``log p(o | true type) - log p(o | rival)`` from ``log_type_evidence``; dims
    (strategy, true_mechanism, trial, step, rival); NaN for the true type itself and
    where the true type is no hypothesis."""
    lte = ds.log_type_evidence  # (S, M, N, T+1, K)
    types = list(ds["type"].values)
    tidx = np.array([types.index(t) if t in types else -1 for t in ds.true_type.values])
    v = lte.values
    true = np.take_along_axis(v, np.maximum(tidx, 0)[None, :, None, None, None], -1)
    out = true - v
    out = np.where((tidx >= 0)[None, :, None, None, None], out, np.nan)
    mask = np.arange(len(types))[None, :] == tidx[:, None]  # (M, K)
    out = np.where(mask[None, :, None, None, :], np.nan, out)
    da = lte.copy(data=out).rename(type="rival")
    da.attrs = {
        "long_name": "log Bayes factor of the true type against the rival type",
        "units": "1",
    }
    return da


# --- summary and files --------------------------------------------------------------------


def _AT(T: int) -> list[tuple[str, int]]:
    """The summary's fixed steps: after 5 and 10 actions where the runs have them, and the
    final step."""
    return [(f"after_{t}", t) for t in (5, 10) if t <= T] + [("final", T)]


def summarise(ds, cfg: StudyConfig, built: BuiltStudy, results: dict) -> dict:
    """Per-strategy numbers (JSON-ready): P(true type) and, where every true mechanism is a
    hypothesis, P(true) after 5 and 10 actions (where ``steps`` reaches them), at the final
    step and by step; P(MAP); type errors at the
    end; the calibration of the type forecasts (ECE over steps 1..T, mean -log P(true
    type)); the batches' wall times."""

    from mechppl.analysis.calibration import log_score, reliability
    from mechppl.io import package_version

    T = cfg.run.steps
    types = list(ds["type"].values)
    tidx = np.array([types.index(t) if t in types else -1 for t in ds.true_type.values])
    has_true = bool(np.all(np.asarray(built.true_hypothesis) >= 0))
    out = {
        "study": cfg.study.name,
        "title": cfg.study.title,
        "config_digest": cfg.digest(),
        "mechppl_version": package_version(),
        "filter": cfg.filter.kind,
        "hypotheses": list(built.hypothesis_names),
        "true_mechanisms": list(built.truth_names),
        "trials": cfg.run.trials,
        "steps": T,
        "seed": cfg.run.seed,
        "key_scheme": cfg.run.keys,
        "world": cfg.world.kind
        + (f" ({cfg.world.physics} physics, MuJoCo)" if cfg.world.kind == "physics" else ""),
        "device": str(jax.devices()[0]),
        "strategies": {},
    }
    N, M = cfg.run.trials, len(built.truths)
    for si, s in enumerate(cfg.strategies):
        sel = ds.isel(strategy=si)
        ptt = sel.p_true_type.values.reshape(M * N, T + 1)
        tpost = sel.type_posterior.values.reshape(M * N, T + 1, len(types))
        truth = np.repeat(tidx, N)
        final_type = tpost[:, -1].argmax(-1)
        wrong = final_type != truth
        secs = [float(results[b]["seconds"]) for b in results if b.strategy_index == si]
        v = {"runs": int(M * N)}
        pmap = sel.p_map.values.reshape(-1, T + 1)
        for label, t in _AT(T):
            v[f"p_true_type_{label}"] = float(ptt[:, t].mean())
            v[f"p_map_{label}"] = float(pmap[:, t].mean())
        v.update(
            {
                "p_true_type_by_step": [float(x) for x in ptt.mean(0)],
                "p_map_by_step": [float(x) for x in pmap.mean(0)],
            }
        )
        v |= {
            "type_errors": int(wrong.sum()),
            "type_errors_per_100": float(100 * wrong.mean()),
            "misclassified": [
                {
                    "true": str(built.truth_names[r // N]),
                    "trial": int(r % N),
                    "chosen_type": types[int(final_type[r])],
                }
                for r in np.nonzero(wrong)[0][:50]
            ],
            "batch_seconds": float(sum(secs)),
        }
        if bool(np.all(tidx >= 0)):
            pooled = tpost[:, 1:].reshape(-1, len(types))
            pooled_truth = np.repeat(truth, T)
            nt = len(built.hypothesis_names)  # a type's probability sums its pairs'
            v["type_ece"] = reliability(pooled, pooled_truth, n_terms=nt).ece
            v["type_log_score"] = log_score(pooled, pooled_truth, n_terms=nt)
        if has_true:
            pt = sel.p_true.values.reshape(M * N, T + 1)
            final = sel.map_hypothesis.values.reshape(M * N, T + 1)[:, -1]
            true_h = np.repeat(np.asarray(built.true_hypothesis), N)
            for label, t in _AT(T):
                v[f"p_true_{label}"] = float(pt[:, t].mean())
            v["p_true_by_step"] = [float(x) for x in pt.mean(0)]
            v["errors"] = int((final != true_h).sum())
        out["strategies"][s] = v
    return out


def write_outputs(out, ds, summary: dict, *, figures: bool = True) -> list[str]:
    """``results.nc``, ``summary.json`` and the
    figures, each atomically; returns the names written."""
    out = Path(out)
    write_netcdf(ds, out / RESULTS)
    written = [RESULTS]
    if figures:
        from mechppl.plotting import save_figure

        written.append(save_figure(strategies_figure(ds), out / "strategies.png", dpi=110).name)
        if len(ds["type"]) > 1:
            written.append(save_figure(evidence_figure(ds), out / "evidence.png", dpi=110).name)
        if ds.sizes["true_mechanism"] <= POSTERIOR_FIGURE_MAX:
            from mechppl.studies.thesis import posterior_figure

            view = ds.rename(true_mechanism="true_pair")
            for s in ds.strategy.values:
                p = out / f"posterior_{s}.png"
                written.append(save_figure(posterior_figure(view, str(s)), p, dpi=110).name)
    summary = {**summary, "files": sorted([*written, SUMMARY])}
    write_text(out / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return summary["files"]


def _mean_se(x, axis=0):
    x = np.asarray(x, float)
    n = np.sum(np.isfinite(x), axis=axis)
    m = np.nanmean(x, axis=axis)
    sd = np.nanstd(x, axis=axis, ddof=1) if x.shape[axis] > 1 else np.zeros_like(m)
    return m, np.where(n > 1, sd / np.sqrt(np.maximum(n, 1)), 0.0)


def strategies_figure(ds):
    """P(true type) (solid) and, where defined, P(true) (dashed), mean ± standard error
    over runs per step, one colour per strategy. A pyplot-free Figure."""
    from matplotlib.ticker import MaxNLocator

    from mechppl.plotting import new_figure, outside_legend

    fig = new_figure((8.5, 4.2))
    ax = fig.subplots()
    steps = ds.step.values
    for i, s in enumerate(ds.strategy.values):
        sel = ds.sel(strategy=s)
        for var, ls in (("p_true_type", "-"), ("p_true", "--")):
            x = sel[var].values.reshape(-1, len(steps))
            if not np.isfinite(x).any():
                continue
            m, se = _mean_se(x)
            ax.plot(steps, m, ls=ls, marker="o", ms=3, color=f"C{i}")
            ax.fill_between(steps, m - se, m + se, color=f"C{i}", alpha=0.15, lw=0)
        ax.plot([], [], color=f"C{i}", lw=4, label=str(s))
    ax.plot([], [], color="k", ls="-", label="P(true type)")
    if np.isfinite(ds.p_true.values).any():
        ax.plot([], [], color="k", ls="--", label="P(true hypothesis)")
    runs = ds.sizes["true_mechanism"] * ds.sizes["trial"]
    ax.set(xlabel="actions taken (0 = prior)", ylabel="posterior probability", ylim=(-0.02, 1.02))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"{ds.attrs['study']}: mean ± s.e. over {runs} runs per strategy", fontsize=10)
    outside_legend(ax, fontsize=8)
    return fig


def evidence_figure(ds):
    """The log Bayes factor of the true type against each rival over steps, mean ± s.e.
    over runs (true mechanisms and trials), one panel per strategy, one line per rival.
    A pyplot-free Figure."""
    from matplotlib.ticker import MaxNLocator

    from mechppl.plotting import new_figure, outside_legend

    lbf = log_bayes_factors(ds)
    S = ds.sizes["strategy"]
    fig = new_figure((3.6 * S + 2.0, 3.8))
    axes = fig.subplots(1, S, squeeze=False, sharey=True)[0]
    steps = ds.step.values
    for ax, s in zip(axes, ds.strategy.values, strict=True):
        x = lbf.sel(strategy=s).values  # (M, N, T+1, K)
        for k, rival in enumerate(lbf.rival.values):
            v = x[..., k].reshape(-1, len(steps))
            if not np.isfinite(v).any():
                continue
            m, se = _mean_se(v)
            ax.errorbar(
                steps, m, yerr=se, marker="o", ms=3, capsize=2, color=f"C{k}", label=str(rival)
            )
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_title(str(s), fontsize=9)
        ax.set_xlabel("actions taken")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].set_ylabel("log K(true type : rival) [nats]")
    leg = outside_legend(axes[-1], fontsize=8)
    if leg is not None:
        leg.set_title("rival type", prop={"size": 8})
    fig.suptitle(
        f"{ds.attrs['study']}: evidence for the true type, mean ± s.e. over runs", fontsize=10
    )
    return fig


# --- the CLI's entry ----------------------------------------------------------------------


def prepare_config_study(
    name_or_path, out=None, *, dask=None, workers=2, quiet=False, progress=None
):
    """The CLI's prepare phase for a config study: load, validate and build the config and
    check the output folder (no work, nothing written); returns ``work() -> int``.

    Raises:
        ConfigError, StudyFolderError, OutputPathError: user errors (exit code 2).
    """
    from mechppl.studies.config import load_config

    cfg, text = load_config(name_or_path)
    out = Path(out if out is not None else f"study-{cfg.study.name}")
    check_study_folder(out, cfg)  # the folder first: a refusal costs no filter's build
    built = build_study(cfg)
    if dask is not None and dask != "local" and not str(dask).startswith(("tcp://", "tls://")):
        raise ConfigError(
            f"--dask {dask!r}: use 'local' (a LocalCluster) or a scheduler address tcp://HOST:PORT"
        )

    def work() -> int:
        s = run_config_study(
            cfg,
            out,
            config_text=text,
            dask=dask,
            workers=workers,
            progress=(not quiet) if progress is None else progress,
            built=built,
        )
        if not quiet:
            for name, v in s["strategies"].items():
                extra = f", P(true) {v['p_true_final']:.2f}" if "p_true_final" in v else ""
                print(
                    f"{name}: after {s['steps']} actions P(true type) "
                    f"{v['p_true_type_final']:.2f}{extra}, type errors "
                    f"{v['type_errors']}/{v['runs']}"
                )
            print(
                f"wrote {out}/: {', '.join(s['files'])} ({s['batches_run']} batches run, "
                f"{s['batches_resumed']} resumed)"
            )
        return 0

    return work
