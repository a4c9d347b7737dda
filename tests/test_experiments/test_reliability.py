"""Reliability of the command line and of the files it writes: SIGKILL + ``--resume``,
corrupted checkpoints, unwritable output, disk full, ``--debug``, and bad inputs.

Promises tested (the issue): a run killed at any moment loses at most the current chunk and
``--resume`` finishes it bit-identically; a checkpoint failing its integrity check is refused
with a message naming the file and is left untouched; an unwritable output directory or a full
disk gives one readable line and a non-zero exit, never a half-written result or a deleted
one; ``--debug`` alone shows a traceback.

"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dcsjax import results as R
from dcsjax.reinforce import ReinforceDCS
from dcsjax.validation import ConfigError
from experiments import avoidance as A
from experiments.avoidance import driver
from experiments.avoidance import setup as setup_mod
from experiments.avoidance.cli import main as avoidance_main

ROOT = Path(__file__).resolve().parents[2]

# Subprocess runs: long enough (about 30 chunks) to be killed in the middle. No final
# evaluation (its compilation in every subprocess is the slowest part; resuming a run with one
# is tested in-process with the tiny run of conftest.py).
KILL = [
    "--seeds",
    "3",
    "--trials",
    "40",
    "--chunk-steps",
    "200",
    "--eval-steps",
    "50",
    "--set",
    "evaluation.episodes=0",
    "--no-plots",
]


def digest(d: Path) -> dict[str, str]:
    """sha256 of every file under ``d`` (relative path -> hex)."""
    return {
        str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.rglob("*"))
        if p.is_file()
    }


def arrays_identical(a: Path, b: Path) -> None:
    """``results.npz`` of two runs are equal bit for bit (same names, dtypes, shapes, bytes)."""
    x, _ = R.load_arrays(a / "results")
    y, _ = R.load_arrays(b / "results")
    assert sorted(x) == sorted(y)
    for k in x:
        assert x[k].dtype == y[k].dtype and x[k].shape == y[k].shape, k
        assert x[k].tobytes() == y[k].tobytes(), f"{k} differs"


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
    assert lines[0].startswith("error: ") and "Traceback" not in err
    return lines[0]


def tmp_files(d: Path) -> list[Path]:
    return [p for p in d.rglob("*") if p.name.endswith(".tmp")]


# --------------------------------------------------------------------------------------------
# A reference run in this process (shared by the in-process tests below)
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory, small) -> Path:
    out = tmp_path_factory.mktemp("reference") / "run"
    assert avoidance_main([*small, "--out", str(out)]) == 0
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["chunk"] >= 1, "the small run must take at least two chunks"
    return out


class Killed(BaseException):
    """Stands for SIGKILL at one exact instant (nothing in the program can catch it)."""


def _fail_on(monkeypatch, name: str, nth: int, exc):
    """Make ``os.fsync`` raise ``exc`` on the ``nth`` (1-based) write of a temp file for
    ``name`` = ``stem.suffix`` (the fd's target is read from /proc; ``.stem.<any>.suffix.*``
    also matches, e.g. a staging file ``.checkpoint.next.npz.*.tmp``)."""
    real = os.fsync
    seen = {"n": 0}
    stem, suffix = name.split(".", 1)

    def fsync(fd):
        target = Path(os.readlink(f"/proc/self/fd/{fd}")).name
        if target.startswith(f".{stem}.") and f".{suffix}." in target:
            seen["n"] += 1
            if seen["n"] == nth:
                raise exc
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return seen


needs_proc = pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc")


@pytest.fixture(scope="module")
def partial(reference, tmp_path_factory, small) -> Path:
    """An unfinished run: killed while writing its second checkpoint (chunk 0 is saved)."""
    if not Path("/proc/self/fd").is_dir():
        pytest.skip("needs /proc")
    out = tmp_path_factory.mktemp("partial") / "run"
    with pytest.MonkeyPatch.context() as mp:
        _fail_on(mp, "checkpoint.npz", 2, Killed())
        with pytest.raises(Killed):
            avoidance_main([*small, "--out", str(out)])
    assert json.loads((out / "checkpoint.json").read_text())["chunk"] == 0
    assert not (out / "results.npz").exists()
    return out


@pytest.fixture
def partial_copy(partial, tmp_path) -> Path:
    """A copy of the unfinished run whose files the test may damage."""
    dst = tmp_path / "run"
    shutil.copytree(partial, dst)
    return dst


@pytest.fixture
def finished_copy(reference, tmp_path) -> Path:
    """A copy of the finished run whose files the test may damage."""
    dst = tmp_path / "run"
    shutil.copytree(reference, dst)
    return dst


# --------------------------------------------------------------------------------------------
# Corrupted checkpoints and results are refused with a message naming the file, untouched
# --------------------------------------------------------------------------------------------


def _flip_npz(d: Path):
    p = d / "checkpoint.npz"
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0x01
    p.write_bytes(bytes(b))


def _truncate(name: str, frac: float):
    def f(d: Path):
        p = d / name
        data = p.read_bytes()
        p.write_bytes(data[: int(len(data) * frac)])

    return f


def _edit_json(name: str, fn):
    def f(d: Path):
        p = d / name
        p.write_text(json.dumps(fn(json.loads(p.read_text()))))

    return f


def _flip_json_high_bit(d: Path):
    p = d / "checkpoint.json"
    b = bytearray(p.read_bytes())
    b[10] ^= 0x80  # an ASCII byte becomes invalid UTF-8
    p.write_bytes(bytes(b))


CORRUPTIONS = [
    pytest.param(_flip_npz, "checkpoint.npz", "integrity", id="npz-one-flipped-byte"),
    pytest.param(
        _truncate("checkpoint.npz", 0.5), "checkpoint.npz", "integrity", id="npz-truncated"
    ),
    pytest.param(_truncate("checkpoint.npz", 0.0), "checkpoint.npz", "integrity", id="npz-empty"),
    pytest.param(
        _truncate("checkpoint.json", 0.6), "checkpoint.json", "not valid JSON", id="json-truncated"
    ),
    pytest.param(
        _edit_json("checkpoint.json", lambda m: {**m, "sha256": "0" * 64}),
        ("checkpoint.npz", "checkpoint.json"),
        "integrity",
        id="json-checksum-edited",
    ),
    pytest.param(
        lambda d: (d / "checkpoint.npz").unlink(), "checkpoint.npz", "missing", id="npz-missing"
    ),
    pytest.param(
        _truncate("config.json", 0.5), "config.json", "not valid JSON", id="config-json-truncated"
    ),
    pytest.param(
        _edit_json("checkpoint.json", lambda m: {**m, "chunk": m["chunk"] - 1}),
        "checkpoint.json",
        "integrity",
        id="json-chunk-edited",
    ),
    pytest.param(
        _edit_json("checkpoint.json", lambda m: {**m, "chunk": 10**6}),
        "checkpoint.json",
        "integrity",
        id="json-chunk-edited-past-the-end",
    ),
    pytest.param(_flip_json_high_bit, "checkpoint.json", "", id="json-invalid-utf8"),
    pytest.param(
        lambda d: (d / "checkpoint.json").write_text("[1, 2]"),
        "checkpoint.json",
        "",
        id="json-not-an-object",
    ),
    pytest.param(
        lambda d: (d / "config.json").write_bytes(b"\xff\xfe{}"),
        "config.json",
        "",
        id="config-json-invalid-utf8",
    ),
]


@pytest.mark.parametrize(("damage", "name", "what"), CORRUPTIONS)
def test_damaged_checkpoint_is_refused_and_left_untouched(
    partial_copy, capsys, damage, name, what, small
):
    run = partial_copy
    damage(run)
    before = digest(run)
    capsys.readouterr()
    rc = avoidance_main([*small, "--out", str(run), "--resume"])
    line = one_error_line(capsys.readouterr().err)
    assert rc == 2
    names = name if isinstance(name, tuple) else (name,)
    assert any(n in line for n in names) and what in line, line
    assert digest(run) == before  # nothing rewritten, nothing deleted
    assert not tmp_files(run)


RESULT_DAMAGE = [
    pytest.param(
        _truncate("results.json", 0.5), "results.json", "not valid JSON", id="json-truncated"
    ),
    pytest.param(_truncate("results.npz", 0.9), "results.npz", "integrity", id="npz-truncated"),
    pytest.param(
        lambda d: (d / "results.json").unlink(), "results.json", "missing", id="json-missing"
    ),
    pytest.param(
        _truncate("config.json", 0.5), "config.json", "not valid JSON", id="config-truncated"
    ),
    pytest.param(
        lambda d: (d / "results.json").write_text("[]"), "results.json", "", id="json-not-an-object"
    ),
    pytest.param(
        _edit_json("results.json", lambda m: {k: v for k, v in m.items() if k != "dims"}),
        "results.json",
        "",
        id="json-without-dims",
    ),
]


@pytest.mark.parametrize(("damage", "name", "what"), RESULT_DAMAGE)
def test_damaged_results_are_refused_by_load(finished_copy, damage, name, what):
    damage(finished_copy)
    with pytest.raises(R.ResultsError) as exc:
        A.load(finished_copy)
    assert name in str(exc.value) and what in str(exc.value)


def test_results_npz_that_is_not_a_zip_is_refused(tmp_path):
    """Garbage with a matching checksum (a bad writer, not bit rot) is refused, not loaded."""
    garbage = b"not a zip file at all"
    (tmp_path / "r.npz").write_bytes(garbage)
    (tmp_path / "r.json").write_text(json.dumps({"sha256": hashlib.sha256(garbage).hexdigest()}))
    with pytest.raises(R.ResultsError, match=r"r\.npz cannot be read"):
        R.load_arrays(tmp_path / "r")


def test_checkpoint_of_another_configuration_is_refused(partial_copy, capsys, small):
    before = digest(partial_copy)
    rc = avoidance_main([*small, "--out", str(partial_copy), "--resume", "--set", "gamma=0.5"])
    line = one_error_line(capsys.readouterr().err)
    assert rc == 2 and "options differ" in line and "reinforce.gamma" in line
    assert digest(partial_copy) == before


# --------------------------------------------------------------------------------------------
# Disk full (ENOSPC): atomic writes leave the old file and no temp file
# --------------------------------------------------------------------------------------------


def _enospc():
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.fixture(params=["write", "fsync"])
def disk_full(request, monkeypatch):
    """Make the next atomic write fail with ENOSPC in ``write`` (half the data written) or in
    ``fsync`` (where a full disk often shows up)."""
    real_fdopen = os.fdopen

    class HalfWriter:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            self.f.write(data[: len(data) // 2])
            self.f.flush()
            raise _enospc()

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    if request.param == "write":
        monkeypatch.setattr(os, "fdopen", lambda fd, mode: HalfWriter(real_fdopen(fd, mode)))
    else:

        def fsync(fd):
            raise _enospc()

        monkeypatch.setattr(os, "fsync", fsync)
    return request.param


def test_atomic_write_on_full_disk_keeps_old_content(tmp_path, disk_full):
    target = tmp_path / "results.npz"
    target.write_bytes(b"old results")
    with pytest.raises(OSError) as exc:
        R.atomic_write_bytes(target, b"new results " * 1000)
    assert exc.value.errno == errno.ENOSPC
    assert target.read_bytes() == b"old results"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.npz"]  # no temp file left
    with pytest.raises(OSError):
        R.atomic_write_bytes(tmp_path / "new.json", b"{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.npz"]  # nothing half-made


def test_save_arrays_on_full_disk_keeps_the_previous_pair(tmp_path, monkeypatch):
    """ENOSPC while writing the npz: the previous npz + json still load."""
    R.save_arrays(tmp_path / "r", {"x": np.arange(3)}, {"v": 1})
    real = R.atomic_write_bytes

    def full(path, data):
        if Path(path).suffix == ".npz":
            raise _enospc()
        real(path, data)

    monkeypatch.setattr(R, "atomic_write_bytes", full)
    with pytest.raises(OSError, match="No space left"):
        R.save_arrays(tmp_path / "r", {"x": np.arange(5)}, {"v": 2})
    arrays, meta = R.load_arrays(tmp_path / "r")
    assert arrays["x"].tolist() == [0, 1, 2] and meta["v"] == 1


def test_save_arrays_failing_at_the_json_keeps_a_loadable_pair(tmp_path, monkeypatch):
    R.save_arrays(tmp_path / "r", {"x": np.arange(3)}, {"v": 1})
    real = R.atomic_write_bytes

    def full(path, data):
        if Path(path).suffix == ".json":
            raise _enospc()
        real(path, data)

    monkeypatch.setattr(R, "atomic_write_bytes", full)
    with pytest.raises(OSError):
        R.save_arrays(tmp_path / "r", {"x": np.arange(5)}, {"v": 2})
    arrays, meta = R.load_arrays(tmp_path / "r")  # the old or the new pair, but loadable
    assert arrays["x"].size in (3, 5)


@needs_proc
def test_cli_disk_full_at_the_first_write_stops_before_training(
    tmp_path, capsys, monkeypatch, small
):
    """config.json is written before anything is compiled: a full disk shows up there."""
    seen = _fail_on(monkeypatch, "config.json", 1, _enospc())
    monkeypatch.setattr(driver, "run", lambda *a, **k: pytest.fail("training started"))
    out = tmp_path / "run"
    assert avoidance_main([*small, "--out", str(out)]) == 2
    assert seen["n"] == 1
    line = one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line
    # no config.json, no temp file (the writer's lock file stays, empty)
    assert [p.name for p in out.iterdir()] == [".lock"]


@needs_proc
def test_cli_disk_full_during_a_checkpoint(reference, tmp_path, capsys, monkeypatch, small):
    """ENOSPC on the second checkpoint: one line, exit 2, the first checkpoint intact, no
    temp file, no results; after space is freed ``--resume`` finishes bit-identically."""
    out = tmp_path / "run"
    _fail_on(monkeypatch, "checkpoint.npz", 2, _enospc())
    assert avoidance_main([*small, "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line
    assert not tmp_files(out) and not (out / "results.npz").exists()
    _, meta = R.load_arrays(out / "checkpoint")
    assert meta["chunk"] == 0  # the last good checkpoint
    monkeypatch.undo()
    assert avoidance_main([*small, "--out", str(out), "--resume"]) == 0
    arrays_identical(reference, out)


@needs_proc
def test_kill_between_checkpoint_files_loses_at_most_one_chunk(
    reference, tmp_path, monkeypatch, small
):
    out = tmp_path / "run"
    _fail_on(monkeypatch, "checkpoint.json", 2, Killed())  # after the 2nd npz is in place
    with pytest.raises(Killed):
        avoidance_main([*small, "--out", str(out)])
    monkeypatch.undo()
    assert avoidance_main([*small, "--out", str(out), "--resume"]) == 0
    arrays_identical(reference, out)


# --------------------------------------------------------------------------------------------
# Unwritable output directory
# --------------------------------------------------------------------------------------------


def test_output_under_a_regular_file_is_refused_before_training(
    tmp_path, capsys, monkeypatch, small
):
    """(Works as root, which ignores permission bits.)"""
    f = tmp_path / "somefile"
    f.write_text("keep me")
    monkeypatch.setattr(driver, "run", lambda *a, **k: pytest.fail("training started"))
    assert avoidance_main([*small, "--out", str(f / "x")]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "somefile" in line
    assert f.read_text() == "keep me" and sorted(tmp_path.iterdir()) == [f]
    # an --out that is itself a file is refused (without --overwrite) and kept
    assert avoidance_main([*small, "--out", str(f)]) == 2
    assert "pass --overwrite" in one_error_line(capsys.readouterr().err)
    assert f.read_text() == "keep me"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores chmod")
def test_output_in_read_only_directory_is_refused(tmp_path, capsys, monkeypatch, small):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    monkeypatch.setattr(driver, "run", lambda *a, **k: pytest.fail("training started"))
    try:
        assert avoidance_main([*small, "--out", str(parent / "x")]) == 2
        line = one_error_line(capsys.readouterr().err)
        assert "ermission" in line
        assert list(parent.iterdir()) == []
    finally:
        parent.chmod(0o700)


# --------------------------------------------------------------------------------------------
# Bad inputs on the command line: one line naming the problem, nothing created
# --------------------------------------------------------------------------------------------

ROOM = [[0, 0], [6, 0], [6, 6], [0, 6]]


def _world(tmp_path, spec=None, raw=None) -> str:
    p = tmp_path / "world.json"
    if raw is not None:
        p.write_bytes(raw)
    else:
        p.write_text(json.dumps(spec))
    return str(p)


def _config(tmp_path, text) -> str:
    p = tmp_path / "config.json"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(p)


BAD_INPUTS = [
    (
        lambda t: ["--world", _world(t, {"polygons": [ROOM], "start": [3, 3, float("nan")]})],
        r"world\.json|start",
    ),
    (
        lambda t: ["--world", _world(t, {"walls": ROOM, "start": [3, 3, 0]})],
        r"'walls' has shape \(4, 2\)",
    ),
    (
        lambda t: [
            "--world",
            _world(t, {"polygons": [[[x * 1e6, y] for x, y in ROOM]], "start": [3e6, 3, 0]}),
        ],
        r"beyond \+-10000 m",
    ),
    (lambda t: ["--world", _world(t, raw=b'{"polygons": [[[0, 0], [6, 0]')], r"not valid JSON"),
    (lambda t: ["--test-world", _world(t, raw=b"\xff\xfe\x00")], r"not valid JSON"),
    (lambda t: ["--world", str(t)], r"cannot read the world file"),
    (lambda t: ["--config", _config(t, '{"reinforce": {"gamma": 0.5')], r"not valid JSON"),
    (
        lambda t: ["--config", _config(t, '{"reinforce": {"gama": 0.5}}')],
        r"did you mean 'reinforce\.gamma'",
    ),
    (lambda t: ["--config", _config(t, '{"dcs": {"d": NaN}}')], r"DCSParams\.d = nan"),
    (lambda t: ["--config", _config(t, "[1, 2]")], r"expected a JSON object"),
    (lambda t: ["--set", "dcs.eps_bb=0.1"], r"did you mean 'dcs\.eps_b'"),
    (lambda t: ["--set", "reinforcee.gamma=0.1"], r"did you mean 'reinforce'"),
    (lambda t: ["--set", 'sim.noise="0.05"'], r"SimParams\.noise = '0\.05' has the wrong type"),
    (lambda t: ["--set", "sim.cone_width=-1e-300"], r"SimParams\.cone_width .*out of range"),
    (lambda t: ["--set", "dcs.d=1e39"], r"DCSParams\.d .*float32"),
]


@pytest.mark.parametrize(("args", "pattern"), BAD_INPUTS)
def test_bad_input_gives_one_line_naming_the_problem(
    tmp_path, capsys, monkeypatch, args, pattern, small
):
    monkeypatch.setattr(
        setup_mod, "get_program", lambda *a: pytest.fail("compiled for a bad input")
    )
    out = tmp_path / "out"
    assert avoidance_main([*small, *args(tmp_path), "--out", str(out)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert re.search(pattern, line), line
    assert not out.exists()


def test_config_file_not_utf8(tmp_path, capsys, small):
    out = tmp_path / "out"
    assert (
        avoidance_main([*small, "--config", _config(tmp_path, b"\xff\xfe{}"), "--out", str(out)])
        == 2
    )
    assert "config.json" in one_error_line(capsys.readouterr().err)


def test_fuzzy_rules_of_the_wrong_input_dimension(tmp_path):
    """A rule file written for 7 sonars cannot start the 8-sonar controller."""
    ctl = ReinforceDCS(n_max=8, obs_dim=8, action_dim=2)
    rule = {"if": [2.0] * 7, "then": {"mu": [0.3, 0.0], "sigma": [0.1, 0.3], "value": 0.0}}
    p = tmp_path / "rules.json"
    p.write_text(json.dumps([rule, {**rule, "if": [1.0] * 7}]))
    with pytest.raises(ConfigError, match=r"rules have 7 inputs but the network has dim=8"):
        ctl.init(rules=json.loads(p.read_text()))
    with pytest.raises(ConfigError, match=r"rule antecedents have inconsistent shapes"):
        ctl.init(rules=[rule, {**rule, "if": [1.0] * 8}])
    with pytest.raises(ConfigError, match=r"rule 0 must be a record"):
        ctl.init(rules=[[2.0] * 8])


# --------------------------------------------------------------------------------------------
# Real processes: --debug, SIGKILL and --resume
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cli_env(tmp_path_factory) -> dict:
    """Subprocess environment; a shared persistent compilation cache makes every run after
    the first one start in seconds (the compiled programs, and so the results, are the same)."""
    cache = tmp_path_factory.mktemp("jax_cache")
    env = dict(os.environ)
    env.update(
        PYTHONPATH=str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""),
        JAX_PLATFORMS="cpu",
        JAX_COMPILATION_CACHE_DIR=str(cache),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )
    return env


def cli(env, *args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "experiments.avoidance", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def start(env, *args) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "experiments.avoidance", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def wait_for(pred, proc, timeout=240.0):
    t0 = time.monotonic()
    while not pred():
        if proc.poll() is not None:
            pytest.fail(
                f"the run ended (rc {proc.returncode}) before it could be killed: "
                f"{proc.stderr.read().decode()[-2000:]}"
            )
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("timed out waiting for the run")
        time.sleep(0.01)


def checkpoint_chunk(out: Path) -> int:
    try:
        return json.loads((out / "checkpoint.json").read_text())["chunk"]
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return -1


def kill(proc):
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    proc.stderr.close()


def test_debug_shows_a_traceback_and_only_then(cli_env, tmp_path):
    out = tmp_path / "out"
    plain = cli(cli_env, "--set", "gamma=2", "--out", str(out))
    assert plain.returncode == 2
    assert one_error_line(plain.stderr).startswith("error: ReinforceParams.gamma = 2.0 ")
    debug = cli(cli_env, "--set", "gamma=2", "--out", str(out), "--debug")
    assert debug.returncode not in (0, 2)
    assert "Traceback (most recent call last)" in debug.stderr
    assert "ConfigError: ReinforceParams.gamma = 2.0" in debug.stderr
    assert not out.exists()


@pytest.mark.slow
def test_kill_during_the_first_chunk_loses_nothing_silently(cli_env, tmp_path):
    """Killed before any checkpoint: --resume says there is none, a plain rerun is refused
    (only --overwrite starts again); neither touches the directory."""
    out = tmp_path / "run"
    env = {k: v for k, v in cli_env.items() if not k.startswith("JAX_")}  # no shared cache
    proc = start(env, *KILL, "--out", str(out))
    wait_for(lambda: (out / "config.json").exists(), proc)
    kill(proc)
    assert not (out / "checkpoint.json").exists(), "killed too late for this test"
    before = digest(out)
    r = cli(cli_env, *KILL, "--out", str(out), "--resume")
    assert r.returncode == 2 and "no checkpoint to resume from" in one_error_line(r.stderr)
    r = cli(cli_env, *KILL, "--out", str(out))
    assert r.returncode == 2 and "pass --overwrite" in one_error_line(r.stderr)
    assert digest(out) == before


@pytest.mark.slow
def test_sigkill_then_resume_is_bit_identical(cli_env, tmp_path):
    ref = tmp_path / "ref"
    r = cli(cli_env, *KILL, "--out", str(ref))
    assert r.returncode == 0, r.stderr
    n_chunks = json.loads((ref / "checkpoint.json").read_text())["chunk"] + 1
    assert n_chunks >= 5, "the run is too short to be killed in the middle"

    out = tmp_path / "run"
    proc = start(cli_env, *KILL, "--out", str(out))
    wait_for(lambda: checkpoint_chunk(out) >= 1, proc)
    kill(proc)  # SIGKILL: no handler runs
    killed_at = checkpoint_chunk(out)
    assert killed_at < n_chunks - 1 and not (out / "results.npz").exists()
    # killed again, this time while resuming
    proc = start(cli_env, *KILL, "--out", str(out), "--resume")
    wait_for(lambda: checkpoint_chunk(out) >= killed_at + 2, proc)
    kill(proc)
    assert not (out / "results.npz").exists()

    r = cli(cli_env, *KILL, "--out", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    arrays_identical(ref, out)
    a = json.loads((ref / "summary.json").read_text())
    b = json.loads((out / "summary.json").read_text())
    for s in (a, b):  # wall times and the throughput measured with them differ
        s.pop("wall_seconds")
        for k in ("env_steps_per_second", "seconds", "seconds_to_first_check"):
            s["training"].pop(k, None)
        assert "final_evaluation" not in s
    assert a == b


@pytest.fixture(scope="session")
def small(tiny_args):
    """In-process runs: the tiny run of ``conftest.py`` (compiled once per process), no plots."""
    return [*tiny_args, "--no-plots"]
