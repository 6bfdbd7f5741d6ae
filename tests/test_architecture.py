"""The rooms' one-way arrows (docs/ARCHITECTURE.md), read from the sources with ``ast``:
controllers never import the plant, the loop, the store or telemetry; no import cycle among
``suite`` modules; the core never imports the tools; ``code_version`` hashes every module a
run imports (a package ``__init__``'s re-exports aside, which change no state), and no tool."""

import ast
from pathlib import Path

import pytest

from suite.version import PLANT_SOURCES, ROOT, RUN_SOURCES, _files, controller_files

PACKAGES = ("suite", "controllers", "scenarios")
FORBIDDEN_FOR_CONTROLLERS = ("suite.plant", "suite.runner", "suite.store", "suite.telemetry", "suite.tuning",
                             "suite.sweep", "suite.report", "suite.tools", "suite.cli", "suite.gym_env")


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules ``path`` imports, at any depth of its code (function-level too)."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            found |= {base} | {f"{base}.{a.name}" for a in node.names}
    return {m for m in found if m in modules and m != name}


def _graph() -> dict[str, set[str]]:
    files = {_module(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    return {m: _imports(p, set(files)) for m, p in files.items()}


GRAPH = _graph()


def test_no_controller_imports_the_plant_the_loop_the_store_or_telemetry():
    bad = [f"{m} -> {d}" for m, deps in GRAPH.items() if m.startswith("controllers")
           for d in deps if d.startswith(FORBIDDEN_FOR_CONTROLLERS)]
    assert not bad, "controllers see slopes, commands and calibration only:\n" + "\n".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_among_suite_modules():
    suite = {m: {d for d in deps if d.startswith("suite")} for m, deps in GRAPH.items() if m.startswith("suite")}
    assert not _cycles(suite)


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_core_never_imports_the_tools():
    bad = [f"{m} -> {d}" for m, deps in GRAPH.items() if not m.startswith("suite.tools")
           for d in deps if d.startswith("suite.tools") and m != "suite.cli"]
    assert not bad, bad


def _closure(start: list[str]) -> set[str]:
    seen, todo = set(), list(start)
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += GRAPH[m]
    return seen


def _hashed_modules() -> set[str]:
    return {_module(p) for p in _files() if p.suffix == ".py"}


def test_code_version_hashes_every_module_a_run_or_a_tuning_imports():
    needed = _closure(["suite.runner", "suite.tuning"] + [m for m in GRAPH if m.startswith("controllers")])
    needed -= {"suite.errors", "suite.version"}  # messages and the hash itself: no numbers
    missing = sorted(needed - _hashed_modules())
    assert not missing, f"add to suite.version.RUN_SOURCES: {missing}"


@pytest.mark.parametrize("room", ["suite.tools", "suite.store", "suite.sweep", "suite.cli", "suite.report",
                                  "suite.conformance", "suite.gym_env", "suite.telemetry"])
def test_code_version_leaves_out_the_tools_and_the_rooms_that_only_read_runs(room):
    assert not {m for m in _hashed_modules() if m == room or m.startswith(room + ".")}
    assert all((ROOT / rel).exists() for rel in RUN_SOURCES)


def _closure_without(start: list[str], stop: set[str]) -> set[str]:
    """Like :func:`_closure`, not walking into ``stop`` (the ``controllers`` package, whose
    ``__init__`` imports every controller for the registry)."""
    seen, todo = set(), list(start)
    while todo:
        m = todo.pop()
        if m not in seen and m not in stop:
            seen.add(m)
            todo += GRAPH[m]
    return seen


def test_the_plant_sources_hold_every_suite_module_a_run_imports():
    needed = {m for m in _closure_without(["suite.runner", "suite.tuning"], {"controllers"})
              if not m.startswith("controllers") or m == "controllers.base"}
    needed -= {"suite.errors", "suite.version"}
    plant = {_module(p) for p in _files(sources=PLANT_SOURCES) if p.suffix == ".py"}
    assert not sorted(needed - plant), "add to suite.version.PLANT_SOURCES"


@pytest.mark.parametrize("name", ["integrator", "lqg", "eof", "pets", "po4ao", "theoretical"])
def test_a_controllers_files_hold_every_module_its_module_imports(name):
    from controllers.base import get_controller

    module = get_controller(name).__module__
    needed = {m for m in _closure_without([module], {"controllers"}) if m.startswith("controllers.")}
    hashed = {_module(p) for p in controller_files(module) if p.suffix == ".py"}
    assert needed <= hashed, sorted(needed - hashed)
    assert "controllers" not in hashed  # the registry's import of every controller is not a dependency


def test_editing_one_controller_leaves_the_others_runs_valid(monkeypatch):
    """The file set behind each ``code_version(controller)``: a PO4AO file keys PO4AO only;
    the integrator's file keys the controllers that borrow its tuned gain; the plant keys all."""
    import suite.version as version

    monkeypatch.setattr(version, "_hash", lambda files, root: frozenset(str(p.relative_to(root)) for p in files))
    version.code_version.cache_clear()
    try:
        files = {n: version.code_version(n) for n in ("integrator", "lqg", "eof", "pets", "po4ao", "theoretical")}
    finally:
        version.code_version.cache_clear()
    assert all("suite/plant.py" in f and "controllers/base.py" in f for f in files.values())
    assert [n for n, f in files.items() if "controllers/po4ao/policy.py" in f] == ["po4ao"]
    assert sorted(n for n, f in files.items() if "controllers/integrator.py" in f) == ["eof", "integrator", "lqg",
                                                                                       "pets", "po4ao"]
    assert "controllers/pets/cpu_kernel.cpp" in files["pets"]
    # PO4AO runs the PETS model, grid and least squares, not the PETS controller or kernel
    assert {"controllers/pets/model.py", "controllers/pets/__init__.py"} <= files["po4ao"]
    assert not {"controllers/pets/controller.py", "controllers/pets/cpu_kernel.cpp"} & files["po4ao"]
    assert not any("controllers/lqg.py" in files[n] for n in ("integrator", "eof", "theoretical"))


def test_a_parent_package_is_hashed_but_not_followed_and_an_imported_one_is_followed(tmp_path):
    """``controllers.b.m`` imports ``controllers.a.x``: ``a/__init__.py`` is hashed, and what it
    imports for re-export (``a/y.py``) is not; ``from ..a import Y`` follows ``a/__init__``."""
    def tree(import_line: str) -> list[str]:
        root = tmp_path / str(len(list(tmp_path.iterdir())))
        for rel, text in {"controllers/__init__.py": "from . import a, b\n", "controllers/a/__init__.py": "from .y import Y\n",
                          "controllers/a/x.py": "X = 1\n", "controllers/a/y.py": "Y = 2\n",
                          "controllers/b/__init__.py": "", "controllers/b/m.py": import_line}.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_text(text)
        return sorted(str(p.relative_to(root)) for p in controller_files("controllers.b.m", root))

    assert tree("from ..a.x import X\n") == ["controllers/a/__init__.py", "controllers/a/x.py",
                                               "controllers/b/__init__.py", "controllers/b/m.py"]
    assert "controllers/a/y.py" in tree("from ..a import Y\n")
    assert "controllers/a/y.py" in tree("def f():\n    from controllers.a import y\n")


GLOBAL_STATE = """
import hashlib, os, random
import numpy as np, torch
def state():
    return {"dtype": str(torch.get_default_dtype()), "device": str(torch.get_default_device()),
            "threads": torch.get_num_threads(), "interop": torch.get_num_interop_threads(),
            "torch_rng": hashlib.sha256(torch.random.get_rng_state().numpy().tobytes()).hexdigest(),
            "numpy_rng": hashlib.sha256(repr(np.random.get_state()).encode()).hexdigest(),
            "random": hashlib.sha256(repr(random.getstate()).encode()).hexdigest(), "numpy_err": np.geterr(),
            "deterministic": torch.are_deterministic_algorithms_enabled(), "grad": torch.is_grad_enabled(),
            "matmul": torch.get_float32_matmul_precision(), "cudnn": torch.backends.cudnn.benchmark,
            "env": dict(os.environ)}
before = state()
import controllers
after = state()
print([k for k in before if before[k] != after[k]])
"""


def test_importing_the_controllers_changes_no_global_state():
    """Every run imports every controller (the registry), and :func:`controller_files` does not
    hash what a package ``__init__`` re-exports: both are sound only while importing a
    controller's code defines things and changes nothing a run computes with."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", GLOBAL_STATE], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", f"importing controllers changed: {r.stdout}"


def test_every_package_ships_in_the_distribution():
    """A package missing from pyproject's list imports here (the install is editable) and is
    absent from a wheel: ``pip install .`` once shipped without ``controllers.po4ao``."""
    import tomllib

    from setuptools import find_packages
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    shipped = set(packages) if isinstance(packages, list) else set(find_packages(str(ROOT), **packages["find"]))
    on_disk = {_module(p) for root in PACKAGES for p in (ROOT / root).rglob("__init__.py")}
    assert on_disk and on_disk <= shipped, sorted(on_disk - shipped)
    assert not {p for p in shipped if p.startswith("tests")}
