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


def load_arrays(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Load and verify a pair written by :func:`save_arrays` (files without ``meta_sha256``,
    written before it existed, are verified by the npz checksum alone)."""
    path = Path(path)
    npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
    staged = path.with_suffix(".next.npz")
    if not js.exists():
        raise ResultsError(f"{js} is missing")
    meta = read_json_object(js, "a results description")
    want = meta.pop("meta_sha256", None)
    if want is not None and want != _meta_digest(meta):
        raise ResultsError(f"{js} fails its integrity check (its content was edited or damaged)")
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


def _result_dirs(path) -> list[Path]:
    """A results directory, a sweep directory holding ``part-I-of-N/`` parts, or a list."""
    if isinstance(path, list | tuple):
        return [d for p in path for d in _result_dirs(p)]
    path = Path(path)
    if not path.is_dir():
        raise ResultsError(f"{path} is not a results directory")
    if (path / "results.json").exists() or (path / "results.npz").exists():
        return [path]
    parts = sorted(path.glob("part-*-of-*"))
    if not parts:
        raise ResultsError(
            f"{path} holds no results (no results.npz, no part-I-of-N/ directories); "
            "did the run finish?"
        )
    return parts


def _read_config(path: Path) -> dict:
    cfg_file = path / "config.json"
    if not cfg_file.exists():
        return {}
    return read_json_object(cfg_file, "a configuration")


def load(path):
    """Load results into an :class:`xarray.Dataset` (one call).

    ``path`` is a results directory of ``experiments.avoidance`` — variables carry their dims,
    e.g. ``collided(seed, trial)``, ``learned(seed)``, ``eval_speed(seed, eval)`` — or of
    ``experiments.sweep``, whose variables get one leading dim per grid axis
    (``learned(beta_mu, beta_sigma, seed)``, coordinates holding the grid values). A sweep split
    into parts (``--part I/N`` or ``--distributed``) is merged: pass the sweep's ``--out``
    (holding ``part-I-of-N/``) or a list of part directories; a missing or repeated grid point
    is an error. ``ds.attrs`` hold the resolved config (JSON text under ``config``), the
    package version, the code's git commit and the JAX version; a sweep adds ``grid_axes``.
    """
    import xarray as xr

    dirs = _result_dirs(path)
    loaded = []
    for d in dirs:
        arrays, meta = load_arrays(d / "results")
        if not isinstance(meta.get("dims"), dict):
            raise ResultsError(f"{d}/results.json has no 'dims' (not written by these programs?)")
        for name in meta["dims"]:
            if name not in arrays:
                raise ResultsError(f"{d}/results.npz lacks variable {name!r}")
        loaded.append((d, arrays, meta, _read_config(d)))
    sweeps = [json.loads(m.get("attrs", {}).get("sweep", "null")) for _, _, m, _ in loaded]
    if sweeps[0] is None:
        if len(loaded) > 1:
            raise ResultsError(f"{[str(d) for d in dirs]}: only sweep parts can be merged")
        d, arrays, meta, cfg = loaded[0]
        return _dataset(xr, arrays, meta["dims"], meta, cfg)
    arrays, dims, meta, cfg = _merge_sweep(loaded, sweeps)
    return _dataset(xr, arrays, dims, meta, cfg)


def _dataset(xr, arrays, dims, meta, cfg):
    data_vars, coords = {}, {}
    for name, d in dims.items():
        target = coords if name in meta.get("coords", []) else data_vars
        target[name] = (tuple(d), arrays[name], meta.get("var_attrs", {}).get(name, {}))
    ds = xr.Dataset(data_vars=data_vars, coords=coords)
    attrs = dict(meta.get("attrs", {}))
    if cfg:
        attrs["config"] = json.dumps(cfg.get("config", cfg))
        for k, v in cfg.get("provenance", {}).items():
            attrs[k] = v if isinstance(v, str | int | float) else json.dumps(v)
    ds.attrs.update(attrs)
    return ds


def _merge_sweep(loaded, sweeps):
    """Concatenate sweep parts along their grid points and unstack them into grid dims."""
    first = sweeps[0]
    cfg0 = loaded[0][3].get("config")
    for (d, _, _, cfg), sw in zip(loaded, sweeps):
        if sw is None or sw["axes"] != first["axes"] or sw["n_points"] != first["n_points"]:
            raise ResultsError(f"{d} is not a part of the same sweep as {loaded[0][0]}")
        if cfg.get("config") != cfg0:
            raise ResultsError(f"{d} was run with a different configuration than {loaded[0][0]}")
    points = np.concatenate([a["point"] for _, a, _, _ in loaded])
    n_points = first["n_points"]
    seen = np.bincount(points, minlength=n_points)
    if (seen > 1).any():
        raise ResultsError(f"grid points {np.flatnonzero(seen > 1).tolist()} appear twice")
    if (seen == 0).any():
        missing = np.flatnonzero(seen == 0).tolist()
        parts = sorted({tuple(s["part"]) for s in sweeps})
        raise ResultsError(
            f"the sweep has {n_points} grid points but {len(missing)} are missing "
            f"({missing[:10]}{' ...' if len(missing) > 10 else ''}); parts found: "
            f"{', '.join(f'{i}/{n}' for i, n in parts)}"
        )
    order = np.argsort(points)
    meta = loaded[0][2]
    n_eval = max(a["eval"].size for _, a, _, _ in loaded)
    axes = first["axes"]
    shape = tuple(len(ax["values"]) for ax in axes)
    arrays, dims = {}, {}
    for name, d in meta["dims"].items():
        if d[0] != "point" or name == "point":
            continue
        parts = [a[name] for _, a, _, _ in loaded]
        if "eval" in d:
            parts = [pad_last_axis(x, n_eval) for x in parts]
        x = np.concatenate(parts, axis=0)[order]
        arrays[name] = x.reshape(shape + x.shape[1:])
        dims[name] = [ax["name"] for ax in axes] + list(d[1:])
    for ax in axes:
        arrays[ax["name"]] = np.asarray(ax["values"])
        dims[ax["name"]] = [ax["name"]]
    arrays["seed"] = loaded[0][1]["seed"]
    arrays["trial"] = loaded[0][1]["trial"]
    arrays["eval"] = np.arange(n_eval)
    for c in ("seed", "trial", "eval"):
        dims[c] = [c]
    attrs = dict(meta.get("attrs", {}))
    attrs["sweep"] = json.dumps(dict(first, part=[0, 1], points=list(range(n_points))))
    attrs["parts"] = json.dumps([str(d) for d, _, _, _ in loaded])
    attrs["grid_axes"] = json.dumps([ax["name"] for ax in axes])
    coords = [ax["name"] for ax in axes] + ["seed", "trial", "eval"]
    return arrays, dims, dict(meta, attrs=attrs, coords=coords), loaded[0][3]
