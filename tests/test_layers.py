"""The layers run one way: ``dcsjax`` (the DCS library) ← ``sim`` (the environment) ← the
experiment library ``experiments.avoidance`` ← its sweeps ``experiments.sweep`` ← the benchmarks
and profiles ``experiments.bench`` and, beside them, the reports ``experiments.report`` and the
baselines ``experiments.baselines`` (none uses another) ← the command-line programs in
``experiments/``.

Checked on the source (every import statement of every module, at any depth) and on a fresh
interpreter; and the installed package works outside the checkout. No two modules of the
project share a name (the NumPy references of ``dcsjax`` and ``sim`` excepted: each mirrors
its own package)."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import venv
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dcsjax", "sim", "experiments")

SWEEP = 3  # the sweeps, and beside them the baselines (libraries on the experiment library)
BENCH = 4  # the benchmarks and profiles, and beside them the reports
# the packages of layer 4: each may use its own modules, not another's
BESIDE = ("experiments.bench", "experiments.report")
PROGRAM = 5


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _package(module: str) -> str | None:
    """The layer-4 package ``module`` belongs to (None: not one)."""
    return next((p for p in BESIDE if _in(module, p)), None)


def layer(module: str) -> int:
    """0: dcsjax, 1: sim, 2: the experiment library, 3: its sweeps and the baselines, 4: the
    benchmarks and profiles and the reports, 5: a command-line program."""
    top = module.split(".")[0]
    if top == "dcsjax":
        return 0
    if top == "sim":
        return 1
    if _in(module, "experiments.avoidance"):
        return 2
    if _in(module, "experiments.sweep") or _in(module, "experiments.baselines"):
        return SWEEP
    if _package(module) is not None:
        return BENCH
    return PROGRAM


def layer_allows(name: str, mod: str) -> bool:
    """Whether module ``name`` may import module ``mod`` (its layer's rule)."""
    own, target = layer(name), layer(mod)
    if own == PROGRAM:  # a command-line program uses the libraries, not another program
        return target < PROGRAM or mod == "experiments"
    if own == target == BENCH:  # the benchmarks and the reports side by side
        return _package(name) == _package(mod)
    return target <= own


def modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


def project_imports(name: str, path: Path):
    """``(imported module, imported names, line)`` for every import of a project module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES:
                    yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] in PACKAGES:
                yield mod, [a.name for a in node.names], node.lineno


ALL = list(modules())


def test_the_checker_sees_every_layer():
    layers = {layer(n) for n, _ in ALL}
    assert layers == {0, 1, 2, SWEEP, BENCH, PROGRAM}
    assert layer("experiments.avoidance.cli") == 2 and layer("experiments.dcs_demo") == PROGRAM
    assert layer("experiments.sweep") == SWEEP and layer("experiments.sweep.cli") == SWEEP
    assert layer("experiments.bench") == BENCH and layer("experiments.bench.train") == BENCH
    assert layer("experiments.benchmarks") == PROGRAM  # a prefix of the name is not the package
    assert layer("experiments.sweeps") == PROGRAM
    # the benchmarks use the libraries, the sweeps and each other; the experiment library not
    assert layer_allows("experiments.bench.train", "experiments.bench.measure")
    assert layer_allows("experiments.bench.measure", "experiments.avoidance.program")
    assert layer_allows("experiments.bench.measure", "experiments.sweep.plan")
    assert layer_allows("experiments.bench.simulator", "sim.reference_numpy")
    assert not layer_allows("experiments.avoidance.api", "experiments.bench.reference")
    assert not layer_allows("experiments.avoidance", "experiments.bench")
    # the sweeps use the experiment library, it not them; neither the benchmarks nor reports
    assert layer_allows("experiments.sweep.plan", "experiments.avoidance.setup")
    assert not layer_allows("experiments.avoidance.api", "experiments.sweep")
    assert not layer_allows("experiments.sweep.runner", "experiments.bench.measure")
    assert not layer_allows("experiments.sweep.runner", "experiments.report.tables")
    assert not layer_allows("experiments.sweep", "experiments.dcs_demo")
    # the reports beside the benchmarks: they use the libraries and themselves, the experiment
    # library not them, a program may
    assert layer("experiments.report") == BENCH and layer("experiments.report.compare") == BENCH
    assert layer("experiments.reports") == PROGRAM
    assert layer_allows("experiments.report.tables", "experiments.avoidance.datasets")
    assert layer_allows("experiments.report.formatting", "experiments.report.tables")
    assert layer_allows("experiments.report.tables", "dcsjax.stats")
    assert not layer_allows("experiments.avoidance", "experiments.report")
    assert not layer_allows("experiments.report.compare", "experiments.bench.measure")
    assert not layer_allows("experiments.bench.train", "experiments.report")
    assert layer_allows("experiments.dcs_demo", "experiments.report")
    # the baselines beside the sweeps: on the experiment library, below the benchmarks (which
    # measure them) and the reports
    assert layer("experiments.baselines.run") == SWEEP
    assert layer_allows("experiments.baselines.run", "experiments.baselines.adapters")
    assert layer_allows("experiments.baselines.run", "experiments.avoidance.program")
    assert layer_allows("experiments.bench.learners", "experiments.baselines.run")
    assert not layer_allows("experiments.baselines.run", "experiments.report.tables")
    assert not layer_allows("experiments.baselines.run", "experiments.bench.measure")
    assert not layer_allows("experiments.avoidance.setup", "experiments.baselines")


# The experiment library read bottom-up, each layer importing only those below it (and its
# own modules): configuration -> program -> setup -> driver -> results -> api/cli. [decision]
# setup above program: a Setup owns its compiled program; summary (the run's arrays and
# summary) with the driver that produces them.
AVOIDANCE_LAYERS = (
    ("configuration", ("config", "streams", "rules", "build", "pretrain")),
    ("program", ("program", "evaluation", "grid")),
    ("setup", ("setup",)),
    ("driver", ("driver", "summary")),
    ("results", ("datasets", "figures", "outdir")),
    ("api/cli", ("api", "cli", "rooms", "__main__", "")),
)


def avoidance_layer(module: str) -> int:
    """The layer inside ``experiments.avoidance`` of one of its modules."""
    sub = module.removeprefix("experiments.avoidance").lstrip(".").split(".")[0]
    return next(i for i, (_, mods) in enumerate(AVOIDANCE_LAYERS) if sub in mods)


def test_the_experiment_library_reads_in_layers():
    mine = [(n, p) for n, p in ALL if _in(n, "experiments.avoidance")]
    assert {avoidance_layer(n) for n, _ in mine} == set(range(len(AVOIDANCE_LAYERS)))
    bad = []
    for name, path in mine:
        for mod, names, line in project_imports(name, path):
            if not _in(mod, "experiments.avoidance"):
                continue
            targets = [mod] if mod != "experiments.avoidance" else [f"{mod}.{n}" for n in names]
            for t in targets:
                if avoidance_layer(t) > avoidance_layer(name):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports {t}")
    assert not bad, bad
    assert avoidance_layer("experiments.avoidance.setup") > avoidance_layer(
        "experiments.avoidance.program"
    )


def test_no_two_modules_share_a_name():
    """A module's name says one thing: ``report``, ``sweep``, ``results``, ``grid`` … exist
    once in the project. The NumPy references (``dcsjax.reference_numpy``,
    ``sim.reference_numpy``) each mirror their own package, and every package has its
    ``__init__``/``__main__``/``cli``."""
    excepted = {"__main__", "cli", "reference_numpy"}
    # a package counts by its own name (its __init__), so a package and a module clash too
    names = Counter(name.split(".")[-1] for name, _ in ALL)
    twice = sorted(n for n, c in names.items() if c > 1 and n not in excepted)
    assert not twice, twice


@pytest.mark.parametrize("name, path", ALL, ids=[n for n, _ in ALL])
def test_no_module_imports_a_layer_above_it_or_a_private_name(name, path):
    own = layer(name)
    for mod, names, line in project_imports(name, path):
        where = f"{path.relative_to(ROOT)}:{line} imports {mod}"
        target = layer(mod)
        assert layer_allows(name, mod), where
        if own == 1 and target == 0:  # the environment needs only these of the DCS library
            assert mod in ("dcsjax.validation", "dcsjax.batching"), where
        privates = [n for n in names if n.startswith("_") and n != "__version__"]
        same_module = mod == name
        assert same_module or not privates, f"{where}: private names {privates}"


def test_no_private_attribute_of_another_module_is_used():
    """``module._name`` or ``obj._method`` of another module's object: only ``self._x`` and a
    module's own names; ``jax``'s ``_cache_size`` is the one outside private accepted."""
    allowed = {"_cache_size", "_replace", "_asdict", "_fields", "__version__"}
    bad = []
    for _, path in ALL:
        tree = ast.parse(path.read_text())
        own = {  # names the module defines itself (its classes' private methods included)
            n.name
            for n in ast.walk(tree)
            if isinstance(n, ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef)
        } | {
            t.id
            for n in ast.walk(tree)
            if isinstance(n, ast.Assign)
            for t in n.targets
            if isinstance(t, ast.Name)
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr.startswith("_"):
                if node.attr.startswith("__") or node.attr in allowed or node.attr in own:
                    continue
                base = node.value
                if isinstance(base, ast.Name) and base.id in ("self", "cls"):
                    continue
                if isinstance(base, ast.Call) and getattr(base.func, "id", "") == "type":
                    continue  # type(obj)._RANGES: a class's own table
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno} .{node.attr}")
    assert not bad, bad


def test_no_public_name_of_a_package_hides_one_of_its_modules():
    """``experiments.report.markdown`` once was both a module and the function the package
    exports, so ``from experiments.report import markdown`` gave the function: a package's
    public names and its modules' names are distinct."""
    import importlib
    import pkgutil

    clashes = []
    for name, path in ALL:
        if path.name != "__init__.py":
            continue
        pkg = importlib.import_module(name)
        subs = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
        for public in getattr(pkg, "__all__", ()):
            obj = getattr(pkg, public)
            if public in subs and getattr(obj, "__name__", "") != f"{name}.{public}":
                clashes.append(f"{name}.{public}")
    assert not clashes, clashes


def test_importing_the_library_loads_neither_the_environment_nor_the_experiment():
    code = (
        "import sys, dcsjax; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('sim', 'experiments')]; "
        "assert not bad, bad; "
        "import sim; "
        "assert not [m for m in sys.modules if m.startswith('experiments')]; "
        "assert 'gymnax' not in sys.modules"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_importing_the_experiment_library_loads_no_sweep_no_benchmark_and_no_report():
    code = (
        "import sys, experiments.avoidance; "
        "bad = [m for m in sys.modules if m.startswith(('experiments.bench', "
        "'experiments.report', 'experiments.sweep'))]; "
        "assert not bad, bad"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_the_public_api():
    import dcsjax
    import experiments.avoidance as A

    for name in ("ReinforceDCS", "ReinforceParams", "stats", "results", "DCSParams", "network"):
        assert name in dcsjax.__all__ and hasattr(dcsjax, name), name
    for name in ("train", "evaluate", "load", "load_agent", "resolve_config", "DEFAULTS"):
        assert name in A.__all__ and hasattr(A, name), name
    # plumbing stays importable from its module but is not part of the public API
    import sim

    for pkg, name in (
        (dcsjax, "reference_numpy"),
        (sim, "orient_where"),
        (A, "build_params"),
        (A, "get_program"),
        (A, "run_keys"),
    ):
        assert name not in pkg.__all__, (pkg.__name__, name)


def _site_packages(env: Path) -> Path:
    return next((env / "lib").glob("python*/site-packages"))


@pytest.mark.slow
def test_installed_package_runs_outside_the_checkout(tmp_path):
    """``pip install .`` (a wheel, no editable link) into a fresh venv; from a directory
    outside the checkout the experiment, the sweep and the summary run as console scripts and
    as ``python -m``, and they import the installed copy, not the checkout."""
    here = Path(sys.executable).parent
    # build from a copy of the sources, so the checkout gets no build/ directory
    src = tmp_path / "src"
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, src / name, ignore=skip)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    wheels = tmp_path / "wheels"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--quiet",
            "-w",
            str(wheels),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    env = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env)
    # the dependencies: this interpreter's site-packages (a path entry: its .pth files, such
    # as an editable install of this checkout, are not processed)
    deps = Path(next(p for p in sys.path if p.endswith("site-packages")))
    (_site_packages(env) / "deps.pth").write_text(f"{deps}\n")
    wheel = next(wheels.glob("dcsjax-*.whl"))
    pip = [str(env / "bin" / "python"), "-m", "pip", "install", "--no-deps", "--quiet"]
    r = subprocess.run([*pip, str(wheel)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    clean["PATH"] = f"{env / 'bin'}{os.pathsep}{here}{os.pathsep}{clean.get('PATH', '')}"

    def run(*cmd):
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=work, env=clean, timeout=600)
        assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
        return r.stdout

    py = str(env / "bin" / "python")
    where = run(py, "-c", "import experiments.avoidance as A, sim; print(A.__file__, sim.__file__)")
    assert str(ROOT) not in where and str(_site_packages(env)) in where, where
    small = ["--seeds", "2", "--trials", "3", "--chunk-steps", "60", "--eval-steps", "20"]
    # no evaluations (only the training chunk to compile): the installed copy is what is tested
    no_eval = ["--eval-steps", "0", "--set", "evaluation.episodes=0"]
    run(str(env / "bin" / "dcsjax-avoidance"), *small, *no_eval, "--no-plots", "--out", "run")
    assert (work / "run" / "results.npz").exists() and (work / "run" / "summary.json").exists()
    table = run(str(env / "bin" / "dcsjax-summarize"), "run")
    assert "| 2 × 3 |" in table
    plan = run(py, "-m", "experiments.sweep", *small, "--grid", "beta_mu=1e-4,2e-4", "--dry-run")
    assert "grid beta_mu[2] = 2 points" in plan
    text = run(py, "-m", "experiments.avoidance", "--explain", "0", "--out", "run")
    assert text.startswith("seed 0:")
