"""``code_version``: the hash of the sources that make a run's numbers.

A run's key and a tuning's key include ``code_version(controller)``: the plant, the
calibration, the loop, the metrics and the settings machinery (:data:`PLANT_SOURCES`),
plus the files under ``controllers/`` that this controller's module imports, transitively,
and those of the controllers whose tuned values it borrows. Editing the plant makes every
stored run and tuning stale; editing one controller only its own (and its borrowers').
Tools, the store, the CLI and the reports are left out (they do not change numbers).
Scenario and profile files are not hashed here: a run's key holds the resolved scenario
itself, so a new or edited TOML changes only the runs it describes.

What is hashed of a file is what runs (:func:`runnable_text`): a Python module's syntax tree
without its docstrings and bare string statements, a C++ source without its comments, its
whitespace collapsed. Comments, docstrings and formatting never move a key; any change to
code does, even one that cannot change a number (a refactor: re-key the archive with
``python -m suite.tools.rekey`` after showing a sample of runs bit-identical).
"""

import ast
import functools
import re
import hashlib
from importlib import metadata
import inspect
from pathlib import Path

__all__ = ["RUN_SOURCES", "PLANT_SOURCES", "code_version", "controller_files", "controller_source", "runnable_text"]

ROOT = Path(__file__).resolve().parent.parent

#: the files and folders (relative to the project root) whose code makes a run's numbers
RUN_SOURCES = ("suite/optics", "suite/calibration", "suite/config.py", "suite/settings.py", "suite/plant.py",
               "suite/runner.py", "suite/metrics.py", "suite/contrast.py", "suite/tuning.py", "suite/threads.py", "suite/realtime.py",
               "controllers", "scenarios/__init__.py")
#: what every run computes with, whichever controller (the loop imports ``controllers.base``)
PLANT_SOURCES = tuple(rel for rel in RUN_SOURCES if rel != "controllers") + ("controllers/base.py",)
_SUFFIXES = (".py", ".cpp")  # the PETS kernel's C++ source is part of its numbers


def _files(root: Path = ROOT, sources: tuple[str, ...] = RUN_SOURCES) -> list[Path]:
    out = []
    for rel in sources:
        p = root / rel
        out += [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.suffix in _SUFFIXES
                                              and "__pycache__" not in q.parts)
    return out


def _module_file(name: str, root: Path) -> Path | None:
    """``controllers.pets.model`` → ``controllers/pets/model.py`` (or a package's ``__init__.py``);
    None outside ``controllers.*`` and for ``controllers`` itself, which imports every controller."""
    if not name.startswith("controllers."):
        return None
    p = root.joinpath(*name.split("."))
    return next((q for q in (p.with_suffix(".py"), p / "__init__.py") if q.is_file()), None)


def controller_files(module: str, root: Path = ROOT) -> list[Path]:
    """The files under ``controllers/`` that ``module`` runs: its own, every ``controllers.*``
    module it imports at any depth (function-level imports too), the ``__init__.py`` of the
    packages they live in, and a C++ source next to a module of the same name.

    A package ``__init__`` that is hashed only because a module lives in its package is not
    followed into its own imports: those re-export a controller for the registry and run, at
    import, the same definitions-only code that ``import controllers`` runs for every run
    (``tests/test_architecture.py`` checks that importing the controllers changes no global
    state). A package that is itself imported (``from ..pets import X``) is followed."""
    hashed, followed, todo = {}, set(), [(module, True)]  # hashed: {module name: file}; todo: (name, follow its imports)
    while todo:
        name, follow = todo.pop()
        if name in followed or (not follow and name in hashed) or (path := _module_file(name, root)) is None:
            continue
        hashed[name] = path
        parts = name.split(".")
        todo += [(".".join(parts[:i]), False) for i in range(2, len(parts))]  # the packages it lives in
        if not follow:
            continue
        followed.add(name)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                todo += [(a.name, True) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                todo += [(base, True)] + [(f"{base}.{a.name}", True) for a in node.names]
    files = list(hashed.values())
    files += [p.with_suffix(".cpp") for p in files if p.with_suffix(".cpp").is_file()]
    return sorted(set(files))


def _tree_text(node) -> str:
    """A syntax tree as text: node types and their fields, leaving out empty ones (``None``,
    ``[]``), so that a field a newer Python adds empty (``type_params``) leaves the text as it
    was; no line numbers (formatting)."""
    if isinstance(node, ast.AST):
        fields = ",".join(f"{name}={_tree_text(value)}" for name, value in ast.iter_fields(node)
                          if value is not None and not (isinstance(value, list) and not value))
        return f"{type(node).__name__}({fields})"
    if isinstance(node, list):
        return "[" + ",".join(map(_tree_text, node)) + "]"
    return repr(node)


def _is_string_statement(node: ast.AST) -> bool:
    """A docstring or any other bare string statement: it runs nothing."""
    return isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)


#: a C++ comment, or a string or character literal (kept: a ``//`` inside one is no comment)
_CPP_TOKEN = re.compile(r'//[^\n]*|/\*.*?\*/|"(?:\\.|[^"\\\n])*"|\'(?:\\.|[^\'\\\n])*\'', re.S)


def runnable_text(path: Path) -> bytes:
    """What of the source file ``path`` runs, as bytes to hash: a ``.py`` file's syntax tree
    (:func:`_tree_text`) without docstrings and bare string statements; any other file
    (the PETS kernel's C++) without ``//`` and ``/* */`` comments, each run of whitespace one space."""
    text = path.read_text()
    if path.suffix != ".py":
        text = _CPP_TOKEN.sub(lambda m: " " if m.group().startswith("/") else m.group(), text)
        return " ".join(text.split()).encode()
    tree = ast.parse(text, filename=str(path))
    for node in ast.walk(tree):
        for name in ("body", "orelse", "finalbody"):
            if isinstance(body := getattr(node, name, None), list):
                setattr(node, name, [n for n in body if not _is_string_statement(n)])
    return _tree_text(tree).encode()


def _hash(files: list[Path], root: Path = ROOT) -> str:
    """First 12 hex digits of the SHA-256 of each file's path and :func:`runnable_text`."""
    h = hashlib.sha256()
    for p in sorted(set(files)):
        h.update(str(p.relative_to(root)).encode() + b"\0" + runnable_text(p) + b"\0")
    return h.hexdigest()[:12]


@functools.cache
def code_version(controller: str | None = None, root: Path = ROOT) -> str:
    """First 12 hex digits of the SHA-256 (paths and runnable text) of what a run of ``controller``
    computes with: :data:`PLANT_SOURCES` and :func:`controller_files` of its module and of
    the controllers it borrows tuned values from. ``None``: every file of :data:`RUN_SOURCES`.
    ``root``: the checkout whose files are hashed (another one, e.g. ``git archive REV``,
    gives the key that revision's runs carry; module names come from this one's registry).
    A plugin's own code is keyed by :func:`controller_source`."""
    if controller is None:
        return _hash(_files(root), root)
    from controllers.base import get_controller

    files, todo, done = _files(root, PLANT_SOURCES), [controller], set()
    while todo:
        name = todo.pop()
        if name not in done:
            done.add(name)
            cls = get_controller(name)
            files += controller_files(cls.__module__, root)
            todo += list(cls.borrowed.values())
    return _hash(files, root)


def controller_source(cls) -> str:
    """``"in-tree"`` for a controller that :func:`code_version` covers (``controllers/``);
    for a plugin, wherever it is installed (editable, inside this folder, site-packages), a
    hash of its distribution's name and version and its module's source."""
    mod = inspect.getmodule(cls)
    if mod is None or Path(inspect.getfile(mod)).resolve().is_relative_to(ROOT / "controllers"):
        return "in-tree"
    top = mod.__name__.partition(".")[0]
    dists = sorted(f"{d}=={metadata.version(d)}" for d in metadata.packages_distributions().get(top, []))
    h = hashlib.sha256(" ".join(dists).encode() + b"\0" + inspect.getsource(mod).encode())
    return h.hexdigest()[:12]
