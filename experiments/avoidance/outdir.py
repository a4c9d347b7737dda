"""The results directory: checked before anything is compiled, and held by one process.

[decision] A process that writes a results directory holds an exclusive ``flock`` on
``OUT/.lock`` until it is done; a second process asking for the same directory (to start,
overwrite or resume it) is refused at once, so the results of two processes can never
interleave. The lock is released by the kernel when the process ends, however it ends.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from pathlib import Path

from dcsjax.results import read_json_object
from dcsjax.validation import ConfigError
from experiments.avoidance.config import with_defaults

LOCK = ".lock"


def config_diff(want, have, name: str) -> list[str]:
    """Dotted names where two JSON-like values differ (``config.reinforce.beta_mu``)."""
    if isinstance(want, dict) and isinstance(have, dict):
        return [
            d
            for k in sorted(set(want) | set(have))
            for d in config_diff(want.get(k), have.get(k), f"{name}.{k}")
        ]
    return [] if want == have else [name]


def _entries(out: Path) -> list[Path]:
    return [p for p in out.iterdir() if p.name != LOCK]


def _lock(out: Path):
    """Take ``out/.lock`` (exclusive, non-blocking); returns the open file that holds it."""
    out.mkdir(parents=True, exist_ok=True)
    f = open(out / LOCK, "a")  # noqa: SIM115 (held until release)
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise FileExistsError(
            f"{out} is being written by another process: wait for it or use another --out"
        ) from None
    return f


@contextlib.contextmanager
def claim(out: Path | None, resume: bool, overwrite: bool, expect: dict):
    """Check, lock and prepare the results directory; yields it (``None`` stays ``None``: a run
    kept in memory). ``resume`` needs a checkpoint and a ``config.json`` whose entries equal
    ``expect`` (e.g. ``{"config": cfg}``); otherwise a non-empty directory is refused unless
    ``overwrite``. Raises with a message naming what differs. The lock is held until the
    ``with`` block ends."""
    if out is None:
        if resume:
            raise ConfigError("resume needs a results directory (--out)")
        yield None
        return
    out = Path(out)
    if out.exists() and not out.is_dir():
        if resume or not overwrite:
            raise FileExistsError(
                f"{out} exists and is not a directory: pass --overwrite or another --out"
            )
        out.unlink()
    if not resume and out.is_dir() and _entries(out) and not overwrite:
        raise FileExistsError(f"{out} exists and is not empty: pass --overwrite or another --out")
    held = _lock(out)
    try:
        if resume:
            if not (out / "config.json").exists() or not any(out.glob("checkpoint*.json")):
                raise ConfigError(f"--resume: {out} has no checkpoint to resume from")
            saved = read_json_object(out / "config.json", "a run's configuration")
            if "config" in saved:
                saved["config"] = with_defaults(saved["config"])
            diff = [
                d.removeprefix("config.")
                for name, want in expect.items()
                for d in config_diff(want, saved.get(name), name)
            ]
            if diff:
                raise ConfigError(
                    f"--resume: options differ from the run in {out} ({', '.join(diff)}); "
                    "give the same options"
                )
        else:
            for p in _entries(out):  # --overwrite (checked above); the lock stays
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        if not os.access(out, os.W_OK):
            raise PermissionError(f"{out} is not writable")
        yield out
    finally:
        held.close()
