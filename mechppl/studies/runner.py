"""The generic study runner: a config (:mod:`.config`) in, one dataset out (``docs/studies.md``).

A study is strategies x true mechanisms x trials closed-loop runs (:mod:`.loop`: one
jitted ``vmap`` of the closed loop; the strategy is a ``lax.switch`` branch, so one
compile serves them all). The runs go in *batches*: one batch is one strategy and a
range of ``run.batch_trials`` trials, over every true mechanism.

* **Keys.** Every run's key is a function of the seed, the strategy's key id
  (``run.strategy_keys``, default its position), the true mechanism's index and the
  trial's index alone (:func:`run_keys`, the functions of :mod:`.keys`), never of the order
  in which batches ran, so a resumed study, a Dask study and an uninterrupted one are the
  same numbers. ``"fold_in"`` (default) leaves the existing runs as they were when trials
  or true mechanisms are added; ``"thesis"``, ``"chapter5"`` and ``"robot"`` are the thesis
  studies' keys, kept as named functions because their numbers depend on them.
* **Reporters.** What a study writes besides its batches — its own variables of
  ``results.nc``, ``summary.json``, tables and figures — is the reporter named by
  ``study.reporter`` (:mod:`.reporters`; default the generic one). ``mechppl study
  thesis-3.5|thesis-3.6|thesis-5.4|thesis-5.4-robot`` are configs with reporters, run here.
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

Outputs in ``OUT``: ``results.nc`` (:func:`~mechppl.studies.dataset.to_dataset`; ArviZ
reads its posteriors through :func:`to_inference_data`), the reporter's ``summary.json``
(generic: :func:`~mechppl.studies.dataset.summarise`), tables and figures (generic:
``strategies.png``, ``evidence.png``, ``posterior_<strategy>.png``), and the bookkeeping
``config.toml``, ``manifest.json`` and ``batches/``.
"""

from __future__ import annotations

import datetime
import json
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from mechppl.io import (
    LOCK_NAME,
    OutputPathError,
    atomic_write,
    check_folder_busy,
    check_output_dir,
    own_folder,
    package_version,
    write_netcdf,
    write_text,
)
from mechppl.simulation.host_loop import run_host_loops
from mechppl.simulation.loop import LoopRecord, make_closed_loop, make_loop_step
from mechppl.studies.build import BuiltStudy, build_study
from mechppl.studies.config import ConfigError, StudyConfig, load_config, parse_config
from mechppl.studies.dataset import (  # noqa: F401  (re-exported: the dataset's public names)
    VARIABLE_ATTRS,
    _stack,
    log_bayes_factors,
    summarise,
    to_dataset,
    to_inference_data,
)
from mechppl.studies.keys import KEY_FUNCTIONS, run_keys  # noqa: F401  (re-exported)
from mechppl.studies.reporters import (  # noqa: F401  (re-exported)
    GENERIC,
    REPORTERS,
    Reporter,
    StudyRun,
    get_reporter,
    register_reporter,
)

RESULTS = "results.nc"
SUMMARY = "summary.json"
MANIFEST = "manifest.json"
CONFIG_COPY = "config.toml"
BATCHES = "batches"
#: the fields of one batch file, (M, b, ...) each
FIELDS = ("action", "targets", "valid", "observations", "true_handles", "posterior", "log_evidence")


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


# --- the engine: one compile per config and process ---------------------------------------

_ENGINES: dict[str, tuple[BuiltStudy, Callable]] = {}


def _loop_with_final(filt, worlds, cfg: StudyConfig, final: Callable):
    """``run(key, world_index, strategy_index) -> (LoopRecord, final(filt, last state))``:
    :func:`~mechppl.simulation.loop.make_closed_loop`'s run with the reporter's read-outs
    of the final filter state."""
    init, step = make_loop_step(
        filt,
        worlds,
        strategy=tuple(cfg.strategies),
        action_set=cfg.actions.set,
        k=cfg.actions.k,
        over=cfg.actions.over,
    )

    def run(key, world_index, strategy_index):
        carry0 = init(key, world_index)
        keys = jax.random.split(key, cfg.run.steps)
        carry, recs = jax.lax.scan(
            lambda c, kt: step(kt, c, world_index, strategy_index), carry0, keys
        )
        post = jnp.concatenate([filt.posterior(carry0.state)[None], recs.posterior])
        le = jnp.concatenate([filt.log_evidence(carry0.state)[None], recs.log_evidence])
        rec = LoopRecord(
            recs.action, recs.target, recs.valid, recs.observation, recs.true_handle, post, le
        )
        return rec, final(filt, carry.state)

    return run


def engine(cfg: StudyConfig, built: BuiltStudy | None = None) -> tuple[BuiltStudy, Callable]:
    """(built study, jitted ``vmap`` of the closed loop) of a config, cached per process
    by the config's digest (a Dask worker compiles once for all its batches; after the
    first batch the cache holds the compiled executable)."""
    d = cfg.digest()
    if d not in _ENGINES:
        built = built or build_study(cfg)
        final = get_reporter(cfg.study.reporter).final
        if final is None:
            loop = make_closed_loop(
                built.filt,
                built.worlds,
                strategy=tuple(cfg.strategies),
                action_set=cfg.actions.set,
                steps=cfg.run.steps,
                k=cfg.actions.k,
                over=cfg.actions.over,
            )
        else:
            loop = _loop_with_final(built.filt, built.worlds, cfg, final)
        _ENGINES[d] = (built, jax.jit(jax.vmap(loop, in_axes=(0, 0, None))))
    return _ENGINES[d]


def _batch_fields(cfg: StudyConfig) -> tuple[str, ...]:
    return FIELDS + get_reporter(cfg.study.reporter).fields


def run_batch(cfg: StudyConfig, batch: Batch, built: BuiltStudy | None = None) -> dict:
    """The arrays of one batch: each (M, t1 - t0, ...) (:data:`FIELDS` and the reporter's
    fields), plus ``seconds`` (its wall time, the compile included on a process's first
    batch) and ``compile_seconds`` (that compile)."""
    if cfg.world.kind == "physics" or get_reporter(cfg.study.reporter).host_loop:
        built = built or _built(cfg)
        return run_host_batch(cfg, batch, built, built.worlds)
    t_start = time.perf_counter()
    built, fn = engine(cfg, built)
    M, B, n = len(built.worlds), cfg.run.batch_trials, batch.t1 - batch.t0
    keys = run_keys(cfg, M, batch.strategy_index, batch.t0, batch.t1)
    if n < B:  # one compiled shape: pad the last batch with copies, dropped below
        keys = jnp.concatenate([keys, jnp.repeat(keys[:, :1], B - n, axis=1)], axis=1)
    args = (keys.reshape(M * B, -1), jnp.repeat(jnp.arange(M), B), jnp.int32(batch.strategy_index))
    compile_seconds = 0.0
    if not isinstance(fn, jax.stages.Compiled):  # the process's first batch: compile once
        fn = fn.lower(*args).compile()
        compile_seconds = time.perf_counter() - t_start
        _ENGINES[cfg.digest()] = (built, fn)
    rec = jax.block_until_ready(fn(*args))
    rec, extra = rec if get_reporter(cfg.study.reporter).final is not None else (rec, {})
    out = {}
    for f in _batch_fields(cfg):
        a = np.asarray(getattr(rec, f) if f in FIELDS else extra[f])
        out[f] = a.reshape((M, B) + a.shape[1:])[:, :n]
    out["seconds"] = np.float64(time.perf_counter() - t_start)
    out["compile_seconds"] = np.float64(compile_seconds)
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
    t_start = time.perf_counter()
    M, n = len(worlds), batch.t1 - batch.t0
    keys = run_keys(cfg, M, batch.strategy_index, batch.t0, batch.t1)
    states, rec = run_host_loops(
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
    final = get_reporter(cfg.study.reporter).final
    if final is not None:  # per run, on the host, as the host loop left each state
        per_run = [
            final(built.filt, jax.tree_util.tree_map(lambda a, i=i: a[i], states))
            for i in range(M * n)
        ]
        for f in per_run[0]:
            a = np.stack([np.asarray(d[f]) for d in per_run])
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
            fields = _batch_fields(cfg)
            d = {f: z[f] for f in fields}
            d["seconds"] = z["seconds"]
            d["compile_seconds"] = z["compile_seconds"] if "compile_seconds" in z else 0.0
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # a damaged file: the batch runs again
    n = batch.t1 - batch.t0
    if any(d[f].shape[:2] != (M, n) for f in fields):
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
        out: the output folder (new, empty, or a folder of this config: resumed), or
            ``None``: a temporary folder, removed afterwards (no figures drawn).
        config_text: the TOML text (stored in ``config.toml`` and the dataset's
            attributes; default: the canonical JSON).
        dask: ``None`` (in-process), ``"local"`` (a ``LocalCluster`` of ``workers``
            processes) or a scheduler address ``"tcp://HOST:PORT"``.
        progress: a tqdm bar over batches with an ETA.
        figures: write the figures.
        on_batch: called after each batch is written (tests use it).
    """
    if out is None:
        with tempfile.TemporaryDirectory(prefix="mechppl-study-") as tmp:
            return run_config_study(
                cfg,
                Path(tmp) / "s",
                config_text=config_text,
                dask=dask,
                workers=workers,
                progress=progress,
                figures=False,
                built=built,
                on_batch=on_batch,
            )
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
    session = {
        "created": manifest.get("created", created),
        "batches": len(batches),
        "batches_resumed": resumed,
        "batches_run": len(todo),
        "run_seconds_this_session": time.perf_counter() - t0,
        "dask": dask,
    }
    rep = get_reporter(cfg.study.reporter)
    ds = to_dataset(cfg, built, results, config_text=stored_text, version=version)
    run = StudyRun(cfg, built, results, ds, session)
    if rep.dataset is not None:
        run = run._replace(ds=rep.dataset(ds, run))
    summary = rep.summary(run)
    summary["files"] = write_outputs(out, run, summary, rep, figures=figures)
    return summary


def _run_on_dask(cfg, text, todo, address, workers, finished, bar) -> None:
    """The batches as Dask tasks; each result written by the client as it arrives."""
    # lazy: distributed is optional and only a --dask study needs it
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


def write_outputs(out, run: StudyRun, summary: dict, rep: Reporter, *, figures=True) -> list:
    """``results.nc``, the reporter's tables and figures, and ``summary.json`` (last), each
    atomically; returns the names written."""
    out = Path(out)
    write_netcdf(run.ds, out / RESULTS)
    written = [RESULTS, *rep.write(out, run, summary, figures), SUMMARY]
    summary["files"] = sorted(written)
    write_text(out / SUMMARY, json.dumps(summary, indent=2, default=float) + "\n")
    return summary["files"]


# --- the CLI's entry ----------------------------------------------------------------------


def prepare_config_study(
    name_or_path, out=None, *, dask=None, workers=2, quiet=False, progress=None
):
    """The CLI's prepare phase for a config study: load, validate and build the config and
    check the output folder (no work, nothing written); returns ``work() -> int``.

    Raises:
        ConfigError, StudyFolderError, OutputPathError: user errors (exit code 2).
    """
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
            print(get_reporter(cfg.study.reporter).text(s))
            print(
                f"wrote {out}/: {', '.join(s['files'])} ({s['batches_run']} batches run, "
                f"{s['batches_resumed']} resumed)"
            )
        return 0

    return work
