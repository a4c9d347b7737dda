"""Results on disk: atomic writes, checksummed checkpoints, and one-call loading.

A results directory written by the experiment programs holds

* ``config.json`` — the resolved configuration plus provenance (package version, git commit,
  JAX version, command line, machine);
* ``results.npz`` + ``results.json`` — the arrays and their description (dims, coords,
  attrs), checksummed;
* ``checkpoint.npz`` + ``checkpoint.json`` — the full training state after the last chunk
  (checksummed, the json's own content included; a file failing its check is refused, never
  loaded; ``*.next.npz`` is the staging file of an unfinished write, see :func:`save_arrays`);
* ``plots/`` — figures.

:func:`load` turns the directory into an :class:`xarray.Dataset` with named dims (``seed``,
``trial``, ``eval``, …) in one call. (Which directories a sweep writes, and how its parts are
merged, is the experiment's business: ``experiments.avoidance.load``.)
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import jax
import numpy as np

from dcsjax.validation import ConfigError

_UMASK = os.umask(0)
os.umask(_UMASK)


class ResultsError(ConfigError):
    """A results or checkpoint file is missing, truncated or fails its integrity check."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same directory + rename).

    On any failure the temp file is removed and ``path`` keeps its old content; an ``OSError``
    (disk full, no permission) is re-raised with the same errno and ``path`` as its filename,
    so the one-line message says which file could not be written."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from e
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError) and e.errno is not None:
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _meta_digest(meta: dict) -> str:
    """sha256 of the JSON content of ``meta`` (canonical: parsed back, keys sorted), without
    its own ``meta_sha256`` entry."""
    body = {k: v for k, v in meta.items() if k != "meta_sha256"}
    canon = json.dumps(json.loads(json.dumps(body, default=_json)), sort_keys=True)
    return hashlib.sha256(canon.encode()).hexdigest()


def save_arrays(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """``path.npz`` (the arrays) and ``path.json`` (meta, the npz's sha256 and the meta's own
    sha256), committed by one rename, so that a run killed at any instant, or a full disk,
    leaves either the previous pair or the new one, both loadable:

    1. the new arrays go to ``path.next.npz`` (atomic) — the previous pair is untouched;
    2. ``path.json`` is replaced (atomic): the commit — from here on :func:`load_arrays` takes
       the new arrays from ``path.next.npz`` while it is still there;
    3. ``path.next.npz`` is renamed to ``path.npz``.
    """
    path = Path(path)
    data = _npz_bytes(arrays)
    npz, staged = path.with_suffix(".npz"), path.with_suffix(".next.npz")
    atomic_write_bytes(staged, data)
    meta = {**meta, "sha256": hashlib.sha256(data).hexdigest()}
    meta["meta_sha256"] = _meta_digest(meta)
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1, default=_json))
    os.replace(staged, npz)


def read_json_object(path: Path, what: str) -> dict:
    """The JSON object in ``path``; truncated, non-UTF-8 or non-object content is a
    :class:`ResultsError` naming the file (``what`` it should have been)."""
    try:
        data = json.loads(Path(path).read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ResultsError(f"{path} is not valid JSON (truncated?): {e}") from None
    if not isinstance(data, dict):
        raise ResultsError(f"{path} is not {what} (expected a JSON object)")
    return data


def load_meta(path: Path) -> dict:
    """The verified description ``path.json`` of a pair written by :func:`save_arrays` (its own
    ``meta_sha256``, where there is one; the arrays are not read)."""
    js = Path(path).with_suffix(".json")
    if not js.exists():
        raise ResultsError(f"{js} is missing")
    meta = read_json_object(js, "a results description")
    want = meta.pop("meta_sha256", None)
    if want is not None and want != _meta_digest(meta):
        raise ResultsError(f"{js} fails its integrity check (its content was edited or damaged)")
    return meta


def load_arrays(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Load and verify a pair written by :func:`save_arrays` (files without ``meta_sha256``,
    written before it existed, are verified by the npz checksum alone)."""
    path = Path(path)
    npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
    staged = path.with_suffix(".next.npz")
    meta = load_meta(path)
    data = None
    for f in (npz, staged):  # staged: killed between the commit and the final rename
        if f.exists():
            d = f.read_bytes()
            if hashlib.sha256(d).hexdigest() == meta.get("sha256"):
                data = d
                break
    if data is None:
        if not npz.exists():
            raise ResultsError(f"{npz} is missing")
        raise ResultsError(f"{npz} fails its integrity check (sha256 differs from {js.name})")
    try:
        with np.load(io.BytesIO(data)) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # a corrupt zip
        raise ResultsError(f"{npz} cannot be read: {e}") from None
    return arrays, meta


def _json(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


# ---- checkpoints of pytrees ------------------------------------------------------------------


def save_checkpoint(path: Path, tree: Any, meta: dict) -> None:
    """Save a pytree's leaves (host copies) with ``meta`` (must be JSON-able)."""
    leaves = jax.tree.leaves(jax.device_get(tree))
    save_arrays(path, {f"leaf_{i:04d}": np.asarray(x) for i, x in enumerate(leaves)}, meta)


def load_checkpoint(path: Path, template: Any) -> tuple[Any, dict]:
    """Load a checkpoint into the structure of ``template`` (shapes and dtypes must match)."""
    arrays, meta = load_arrays(path)
    leaves, treedef = jax.tree.flatten(template)
    if len(arrays) != len(leaves):
        raise ResultsError(
            f"{path}: checkpoint has {len(arrays)} arrays, this configuration needs {len(leaves)}"
        )
    out = []
    for i, ref in enumerate(leaves):
        a = arrays[f"leaf_{i:04d}"]
        if a.shape != np.shape(ref) or a.dtype != np.asarray(ref).dtype:
            raise ResultsError(
                f"{path}: array {i} has shape {a.shape}/{a.dtype}, expected "
                f"{np.shape(ref)}/{np.asarray(ref).dtype} (different configuration?)"
            )
        out.append(a)
    return jax.tree.unflatten(treedef, out), meta


# ---- results datasets ------------------------------------------------------------------------


def pad_last_axis(a: np.ndarray, n: int) -> np.ndarray:
    """Pad the last axis of ``a`` to ``n`` entries with a "missing" value: NaN for floats, -1
    for integers, False for booleans (used for evaluation axes of different lengths)."""
    a = np.asarray(a)
    if a.shape[-1] >= n:
        return a
    fill = {"b": False, "i": -1, "u": 0}.get(a.dtype.kind, np.nan)
    pad = np.full(a.shape[:-1] + (n - a.shape[-1],), fill, a.dtype)
    return np.concatenate([a, pad], axis=-1)


def to_dataset(arrays: dict, meta: dict, cfg: dict | None = None):
    """An :class:`xarray.Dataset` from arrays and their description (``meta["dims"]``: the dims
    of every variable; ``meta["coords"]``: which are coordinates; ``var_attrs``, ``attrs``);
    ``cfg`` (a ``config.json``'s content) goes to ``ds.attrs`` (``config`` as JSON text, and
    each provenance entry).

    [decision] The results' own provenance (written by the process that finished them) wins
    over ``config.json``'s (written when the run started): a resumed run reports the commit and
    command that finished it, and an entry that changed on resume is kept as ``started_<key>``
    (e.g. ``started_git_commit``), so a run whose chunks span commits says so."""
    import xarray as xr

    dims = meta["dims"]
    data_vars, coords = {}, {}
    for name, d in dims.items():
        target = coords if name in meta.get("coords", []) else data_vars
        target[name] = (tuple(d), arrays[name], meta.get("var_attrs", {}).get(name, {}))
    ds = xr.Dataset(data_vars=data_vars, coords=coords)
    attrs = dict(meta.get("attrs", {}))
    if cfg:
        attrs["config"] = json.dumps(cfg.get("config", cfg))
        for k, v in cfg.get("provenance", {}).items():
            v = v if isinstance(v, str | int | float) else json.dumps(v)
            if k not in attrs:
                attrs[k] = v
            elif attrs[k] != v:
                attrs[f"started_{k}"] = v
    ds.attrs.update(attrs)
    return ds


def read_results(path) -> tuple[dict, dict, dict]:
    """``(arrays, meta, config)`` of a results directory (``results.npz`` + ``results.json``,
    and ``config.json`` when present); every variable named in ``meta["dims"]`` must exist."""
    d = Path(path)
    if not d.is_dir():
        raise ResultsError(f"{d} is not a results directory")
    if not ((d / "results.json").exists() or (d / "results.npz").exists()):
        raise ResultsError(f"{d} holds no results (no results.npz); did the run finish?")
    arrays, meta = load_arrays(d / "results")
    if not isinstance(meta.get("dims"), dict):
        raise ResultsError(f"{d}/results.json has no 'dims' (not written by these programs?)")
    for name in meta["dims"]:
        if name not in arrays:
            raise ResultsError(f"{d}/results.npz lacks variable {name!r}")
    cfg_file = d / "config.json"
    cfg = read_json_object(cfg_file, "a configuration") if cfg_file.exists() else {}
    return arrays, meta, cfg


def load(path):
    """One results directory as an :class:`xarray.Dataset` (:func:`read_results`,
    :func:`to_dataset`). Sweeps split into parts are merged by the experiment's loader,
    ``experiments.avoidance.load``."""
    return to_dataset(*read_results(path))
