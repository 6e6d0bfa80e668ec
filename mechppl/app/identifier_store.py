"""The saved ``Identifier`` file (:meth:`Identifier.save <mechppl.app.identifier.Identifier.save>`
/ :meth:`~mechppl.app.identifier.Identifier.load`): no pickle.

One ``.npz`` file (a zip of ``.npy`` arrays, read with ``allow_pickle=False``): the filter
state's leaves ``state_<i>``, ``key``, ``position``, ``targets``, ``observations`` ((D,),
(T, D), (T, D) with D the filter's dimension, 2 or 3), ``orientations`` (T, 4) only when
the pushes carried them (unit quaternions w, x, y, z; used by a filter that observes the
orientation, carried otherwise), and a
member ``meta.json`` (:data:`FORMAT`, :data:`FORMAT_VERSION`, the package version, the
filter's configuration, the strategy and action set, ``n_steps``, the leaves' shapes and
dtypes, and a digest of it all). :func:`write_saved` writes it atomically;
:func:`read_saved` reads and :func:`saved_state` checks it against the rebuilt filter,
every failure one ``ValueError``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import warnings
import zipfile
from pathlib import Path

import jax
import numpy as np

from mechppl import __version__
from mechppl.actions import ENTROPY_OVER
from mechppl.inference import GridFilter, ParticleBank
from mechppl.io import atomic_write
from mechppl.models.observation import Disc
from mechppl.numerics import distribution_tolerance

#: What ``meta.json`` says this file is, and the layout's version.
FORMAT = "mechppl.Identifier"
FORMAT_VERSION = 1
#: Largest saved identifier read (uncompressed bytes of all members).
MAX_SAVED_BYTES = 2 * 2**30


def write_saved(
    path: Path, config: dict, state, key, position, targets, observations, orientations=None
) -> Path:
    """Write a saved identifier to ``path``, atomically: ``config`` (``filter``,
    ``strategy``, ``action_set``, ``k``, ``over``; JSON) and the filter ``state``, the
    ``key`` data (uint32 (2,)), the gripper ``position`` (D,) and the history (lists of
    (D,) targets and observations [m], and of (4,) orientations or ``None``)."""
    leaves = [np.asarray(a) for a in jax.tree_util.tree_leaves(state)]
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "mechppl_version": __version__,
        **config,
        "n_steps": len(targets),
        "state_leaves": [{"shape": list(a.shape), "dtype": a.dtype.str} for a in leaves],
    }
    arrays = {f"state_{i}": a for i, a in enumerate(leaves)}
    arrays["key"] = key
    arrays["position"] = position
    D = int(np.shape(position)[0])
    arrays["targets"] = np.array(targets, dtype=float).reshape(-1, D)
    arrays["observations"] = np.array(observations, dtype=float).reshape(-1, D)
    if orientations is not None:  # (absent otherwise: a planar file is as it always was)
        arrays["orientations"] = np.array(orientations, dtype=float).reshape(-1, 4)
    meta["digest"] = _state_digest(meta["filter"], meta["n_steps"], arrays)
    with atomic_write(path, suffix=".npz") as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("meta.json", json.dumps(meta, indent=1))
            for name, a in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asarray(a, order="C"), allow_pickle=False)
                z.writestr(f"{name}.npy", buf.getvalue())
    return path


def key_data(seed, key) -> np.ndarray:
    """The PRNG key data an identifier holds (and a saved one stores), uint32 (2,): of
    ``jax.random.PRNGKey(seed)`` (``seed`` in 0..2³²−1) when ``key`` is None, else of
    ``key`` (a ``PRNGKey`` or a threefry ``jax.random.key``)."""
    if key is None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer in 0..2**32-1; got {seed!r}")
        if not 0 <= int(seed) < 2**32:
            raise ValueError(f"seed must be an integer in 0..2**32-1; got {seed!r}")
        return np.asarray(jax.random.PRNGKey(int(seed)))
    if isinstance(key, jax.Array) and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        impl = str(jax.random.key_impl(key))
        if "threefry" not in impl:
            raise ValueError(f"key must be a threefry key; got impl {impl}")
        key = jax.random.key_data(key)
    k = np.asarray(key)
    if k.shape != (2,) or k.dtype != np.uint32:
        raise ValueError(
            f"key must be jax.random.PRNGKey(seed) (uint32, shape (2,)) or jax.random.key(seed); "
            f"got {k.dtype} {k.shape}"
        )
    return k.copy()


def warn_if_other_version(meta: dict, where: str, stacklevel: int = 2) -> None:
    """Warn (``UserWarning``) when ``meta`` was written by another mechppl version
    (``stacklevel`` as ``warnings.warn``'s, counted from this function)."""
    version = meta["mechppl_version"]
    if version != __version__:
        warnings.warn(
            f"{where} was written by mechppl {version}; this is {__version__} (the numbers may "
            "differ in the last bits)",
            UserWarning,
            stacklevel=stacklevel,
        )


@contextlib.contextmanager
def errors_in_one_line(where: str):
    """Re-raise a ``ValueError`` as one line that begins with ``where``."""
    try:
        yield
    except ValueError as err:
        msg = " ".join(str(err).split())
        raise ValueError(msg if msg.startswith(where) else f"{where}: {msg}") from None


def read_saved(path: Path):
    """``(meta, arrays)`` of a saved identifier whose format and version this package
    reads (``meta["mechppl_version"]`` a string)."""
    meta, arrays = _read_members(path)
    if meta.get("format") != FORMAT:
        raise ValueError(f"meta.json format is {meta.get('format')!r}, not {FORMAT!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"format_version {meta.get('format_version')!r}; this mechppl reads {FORMAT_VERSION}"
        )
    if not isinstance(meta.get("mechppl_version"), str):
        raise ValueError("meta.json has no mechppl_version")
    return meta, arrays


def saved_state(filt, meta: dict, arrays: dict):
    """The saved arrays checked against ``filt`` (the filter ``meta["filter"]`` rebuilds):
    ``(state, key, position, targets, observations, orientations)`` (``orientations``
    (T, 4) or ``None``). Checks ``k`` and ``over`` (the
    entropy strategy's options), the names, shapes and dtypes
    against the filter's state, the values (finite, bounded, normalised weights, a
    posterior that is a distribution), the step count, and the digest."""
    k, over = meta.get("k"), meta.get("over")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be a positive integer; got {k!r}")
    if over not in ENTROPY_OVER:
        raise ValueError(f"over must be one of {ENTROPY_OVER}; got {over!r}")
    n_steps = meta.get("n_steps")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 0:
        raise ValueError(f"n_steps must be a non-negative integer; got {n_steps!r}")
    # the state's structure from the rebuilt filter (shapes only: nothing is computed)
    template = jax.eval_shape(filt.init, jax.ShapeDtypeStruct((2,), np.uint32))
    tleaves, treedef = jax.tree_util.tree_flatten(template)
    expected = {f"state_{i}" for i in range(len(tleaves))} | {
        "key",
        "position",
        "targets",
        "observations",
    }
    if "orientations" in arrays:
        expected.add("orientations")
    if set(arrays) != expected:
        missing, extra = sorted(expected - set(arrays)), sorted(set(arrays) - expected)
        raise ValueError(
            "the arrays do not fit the filter"
            + (f"; missing {', '.join(missing[:4])}" if missing else "")
            + (f"; unexpected {', '.join(extra[:4])}" if extra else "")
        )
    leaves = []
    for i, t in enumerate(tleaves):
        a = arrays[f"state_{i}"]
        if a.shape != t.shape or a.dtype != t.dtype:
            raise ValueError(
                f"state_{i} is {a.dtype} {a.shape}; the filter's state needs {t.dtype} {t.shape}"
            )
        if a.dtype.kind == "f" and (np.isnan(a).any() or np.isposinf(a).any()):
            raise ValueError(f"state_{i} contains NaN or +inf")
        if a.dtype.kind in "iu" and a.size and a.min() < 0:
            raise ValueError(f"state_{i} has negative counts or indices")
        leaves.append(a)
    key = arrays["key"]
    if key.shape != (2,) or key.dtype != np.uint32:
        raise ValueError(f"key must be uint32 (2,); got {key.dtype} {key.shape}")
    from mechppl.inference.base import filter_dim

    D = filter_dim(filt)
    pos = arrays["position"]
    tg, ob = arrays["targets"], arrays["observations"]
    quat = arrays.get("orientations")
    checked = [("position", pos, (D,)), ("targets", tg, (n_steps, D))]
    checked += [("observations", ob, (n_steps, D))]
    for name, a, shape in checked + (
        [("orientations", quat, (n_steps, 4))] if quat is not None else []
    ):
        if a.shape != shape or a.dtype.kind != "f":
            raise ValueError(f"{name} must be float {shape}; got {a.dtype} {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or infinite values")
    if quat is not None:
        from mechppl.logs import QUAT_TOL

        if np.any(np.abs(np.linalg.norm(quat, axis=1) - 1.0) > QUAT_TOL):
            raise ValueError(f"orientations must be unit quaternions (within {QUAT_TOL:g})")
    _check_state_values(filt, template, leaves)
    state = jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(a) for a in leaves])
    t = getattr(state, "t", None)
    if t is not None and int(t) != n_steps:
        raise ValueError(f"the state has seen {int(t)} pushes but the history {n_steps}")
    _check_posterior(filt, state)
    if meta.get("digest") != _state_digest(meta.get("filter"), n_steps, arrays):
        raise ValueError(
            "the state does not match meta.json's filter (its digest differs: another "
            "sigma, prior or hypothesis set than the state was computed with, or an edited "
            "array); save it again from the identifier that made it"
        )
    return state, key, pos, tg, ob, quat


def _read_members(path: Path):
    """``(meta dict, {name: array})`` from the zip, every failure a ValueError."""
    if not path.exists():
        raise ValueError("no such file")
    if not path.is_file():
        raise ValueError("not a file")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
            if sum(i.file_size for i in infos) > MAX_SAVED_BYTES:
                raise ValueError(f"larger than {MAX_SAVED_BYTES} bytes unpacked")
            names = [i.filename for i in infos]
            if "meta.json" not in names:
                raise ValueError("no meta.json member: not a saved mechppl Identifier")
            meta_raw = z.read("meta.json")
            arrays = {}
            for n in names:
                if n == "meta.json":
                    continue
                if not n.endswith(".npy") or n.count("/"):
                    raise ValueError(f"unexpected member {n!r}")
                arrays[n[:-4]] = np.lib.format.read_array(io.BytesIO(z.read(n)), allow_pickle=False)
    except ValueError:
        raise
    except zipfile.BadZipFile:
        raise ValueError("not a saved identifier (not a zip/.npz file)") from None
    except Exception as err:  # a corrupt member: zlib, EOF, bad .npy header, ...
        raise ValueError(f"a corrupt member ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(meta_raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise ValueError("meta.json is not valid JSON") from None
    if not isinstance(meta, dict):
        raise ValueError("meta.json must be a JSON object")
    return meta, arrays


#: θ, configurations and histories in a saved state are positions [m] or angles [rad]:
#: at most this in magnitude (docs/logs.md's 10 m bound; an angle is within ±π).
MAX_ABS_STATE = 10.0
#: leaves bounded as positions / parameters
_BOUNDED = ("theta", "x", "targets_hist", "obs_hist")


def _state_digest(filter_cfg, n_steps, arrays) -> str:
    """sha256 of the filter's configuration, the step count and every array (names,
    dtypes, shapes, bytes): ties a saved state to the filter (σ, prior, hypotheses) that
    computed it, so a meta.json edited or swapped after saving is refused by ``load``."""
    h = hashlib.sha256()
    h.update(json.dumps([filter_cfg, n_steps], sort_keys=True, allow_nan=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _leaf_name(path) -> str:
    last = path[-1]
    return str(getattr(last, "name", getattr(last, "key", getattr(last, "idx", last))))


def _check_state_values(filt, template, leaves) -> None:
    """Every leaf as data: normalised log weights (bank particles, grid cells) ≤ 0 up to the
    float slack; no type with every log weight −∞ and no −∞ log evidence of the bank
    (possible only where the observation model can give zero, the disc); θ,
    configurations and histories within ±:data:`MAX_ABS_STATE`; an ESS in [0, n]."""
    can_be_zero = isinstance(getattr(filt, "observation", None), Disc)
    normalised = {ParticleBank: ("log_w",), GridFilter: ("log_belief",)}.get(type(filt), ())
    paths = [p for p, _ in jax.tree_util.tree_flatten_with_path(template)[0]]
    for i, (path, a) in enumerate(zip(paths, leaves, strict=True)):
        if a.dtype.kind != "f" or a.size == 0:
            continue
        name, where = _leaf_name(path), f"state_{i} ({jax.tree_util.keystr(path)})"
        if name in normalised:
            tol = math.log1p(distribution_tolerance(a.shape[-1] if a.ndim else 1, a.dtype))
            if np.any(a > tol):
                raise ValueError(f"{where}: a normalised log weight above 0 ({float(a.max()):.6g})")
        if name == "log_w" and not can_be_zero and np.all(np.isneginf(a)):
            raise ValueError(f"{where}: every log weight is -inf")
        if isinstance(filt, ParticleBank) and name == "log_z" and not can_be_zero:
            if np.any(np.isneginf(a)):
                raise ValueError(
                    f"{where}: log evidence -inf (a Gaussian observation model never gives "
                    "zero likelihood)"
                )
        if name == "log_evidence" and np.all(np.isneginf(a)):
            raise ValueError(f"{where}: every log evidence is -inf")
        if name in _BOUNDED and not np.all(np.abs(a) <= MAX_ABS_STATE):
            raise ValueError(
                f"{where}: {float(np.abs(a).max()):.6g} is beyond ±{MAX_ABS_STATE:g} (m or rad)"
            )
        if name in ("ess", "min_ess"):
            n = getattr(filt, "n_particles", None)
            if np.any(a < 0) or (n is not None and np.any(a > n * (1 + 1e-3))):
                raise ValueError(f"{where}: an effective sample size outside [0, {n}]")


def _check_posterior(filt, state) -> None:
    """The state's posterior is a distribution (:func:`mechppl.numerics.distribution_tolerance`)."""
    p = np.asarray(filt.posterior(state))
    tol = distribution_tolerance(p.size, p.dtype)
    if not np.all(np.isfinite(p)) or np.any(p < -tol) or abs(float(p.sum()) - 1.0) > tol:
        raise ValueError(f"the state's posterior is not a distribution ({p.tolist()})")


__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "MAX_SAVED_BYTES",
    "read_saved",
    "saved_state",
    "warn_if_other_version",
    "write_saved",
]
