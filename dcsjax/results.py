"""Results on disk: atomic writes, checksummed checkpoints, and one-call loading.

A results directory written by the experiment programs holds

* ``config.json`` — the resolved configuration plus provenance (package version, git commit,
  JAX version, command line, machine);
* ``results.npz`` + ``results.json`` — the arrays and their description (dims, coords,
  attrs), checksummed;
* ``checkpoint.npz`` + ``checkpoint.json`` — the full training state after the last chunk
  (checksummed; a file failing its check is refused, never loaded);
* ``plots/`` — figures.

:func:`load` turns the directory into an :class:`xarray.Dataset` with named dims (``seed``,
``trial``, ``eval``, …) in one call.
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
    """Write ``data`` to ``path`` atomically (temp file in the same directory + rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def save_arrays(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """``path.npz`` (the arrays) then ``path.json`` (meta + sha256 of the npz), both atomic.
    The json is written last, so a run killed in between leaves the previous pair intact
    *or* a new npz whose checksum does not match (refused on load)."""
    path = Path(path)
    data = _npz_bytes(arrays)
    atomic_write_bytes(path.with_suffix(".npz"), data)
    meta = {**meta, "sha256": hashlib.sha256(data).hexdigest()}
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1, default=_json))


def load_arrays(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Load and verify a pair written by :func:`save_arrays`."""
    path = Path(path)
    npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
    for f in (npz, js):
        if not f.exists():
            raise ResultsError(f"{f} is missing")
    try:
        meta = json.loads(js.read_text())
    except json.JSONDecodeError as e:
        raise ResultsError(f"{js} is not valid JSON (truncated?): {e}") from None
    data = npz.read_bytes()
    if hashlib.sha256(data).hexdigest() != meta.get("sha256"):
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


def load(path: str | Path):
    """Load a results directory into an :class:`xarray.Dataset` (one call).

    Variables carry their dims (e.g. ``collided(seed, trial)``, ``learned(seed)``,
    ``eval_speed(seed, eval)``); ``ds.attrs`` hold the resolved config (as JSON text under
    ``config``), the package version, the code's git commit and the JAX version.
    """
    import xarray as xr

    path = Path(path)
    if not path.is_dir():
        raise ResultsError(f"{path} is not a results directory")
    arrays, meta = load_arrays(path / "results")
    data_vars, coords = {}, {}
    for name, dims in meta["dims"].items():
        if name not in arrays:
            raise ResultsError(f"{path}/results.npz lacks variable {name!r}")
        target = coords if name in meta.get("coords", []) else data_vars
        target[name] = (tuple(dims), arrays[name], meta.get("var_attrs", {}).get(name, {}))
    ds = xr.Dataset(data_vars=data_vars, coords=coords)
    cfg_file = path / "config.json"
    attrs = dict(meta.get("attrs", {}))
    if cfg_file.exists():
        try:
            cfg = json.loads(cfg_file.read_text())
        except json.JSONDecodeError as e:
            raise ResultsError(f"{cfg_file} is not valid JSON: {e}") from None
        attrs["config"] = json.dumps(cfg.get("config", cfg))
        for k, v in cfg.get("provenance", {}).items():
            attrs[k] = v if isinstance(v, str | int | float) else json.dumps(v)
    ds.attrs.update(attrs)
    return ds
