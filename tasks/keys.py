"""Keys of stage outputs, code versions and per-(image, stage) random generators.

The key of a stage output is the stable hash of everything it depends on:
the stage's config, the keys of its inputs (so a change upstream
changes every key downstream), the stage's code version, the image it reads and
the trained models it uses. A stored output whose marker carries the same key
is valid and is loaded instead of recomputed.

A stage's code version is computed, not listed: the source text of every module
of the project packages (:data:`PROJECT_PACKAGES`) that the stage's own module
imports, transitively (:class:`ModuleGraph`, static analysis of the import
statements with :mod:`ast`). Editing ``scenelib/render.py`` changes the version
of every stage whose code reaches it and of no other.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import inspect
import re
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, Iterable, Mapping


from scenelib.config import config_hash, stable_hash, stage_rng  # noqa: F401 (stage_rng re-exported)

__all__ = ["MACHINERY_MODULES", "PROJECT_PACKAGES", "ModuleGraph", "code_modules", "code_version", "data_key",
           "project_graph", "run_code_version", "stage_key", "stage_rng"]

#: Top-level packages whose modules make up a stage's code version.
PROJECT_PACKAGES = ("scenelib", "tasks", "storage")

#: Modules every stage module imports for the registry machinery, not for what it computes:
#: their source is not part of any code version (``tasks`` only binds ``storage``; the
#: registry holds the ``Stage`` type). Their own imports are not followed either.
MACHINERY_MODULES = frozenset({"tasks", "tasks.registry"})

#: a line that starts an import statement (with a parenthesised or backslash-continued tail)
_IMPORT_LINE = re.compile(r"^[ \t]*((?:from[ \t]+[.\w]+[ \t]+import[ \t]*(?:\([^)]*\)|[^\n]*(?:\\\n[^\n]*)*))"
                          r"|(?:import[ \t]+[^\n]*(?:\\\n[^\n]*)*))", re.M)
#: a string literal that is a dotted module name
_QUOTED_NAME = re.compile(r"""(["'])([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)\1""")


class ModuleGraph:
    """The import graph of a set of top-level packages, read from their source with :mod:`ast`.

    Parameters
    ----------
    roots : mapping package name -> folder that holds it
        e.g. ``{"scenelib": Path("/repo"), ...}`` (``/repo/scenelib/__init__.py``).
    exclude : set of str
        Modules left out of every closure (with what only they import).

    Edges of a module are every ``import`` / ``from ... import`` in it (at module
    level or inside functions, relative ones resolved; ``from pkg import name``
    counts ``pkg.name`` when that is a module), each importing module's parent
    packages (importing ``a.b.c`` runs ``a/__init__.py`` and ``a/b/__init__.py``)
    and string constants that name a module of the packages (modules imported with
    ``importlib.import_module`` from a list). Imports under ``if TYPE_CHECKING:``
    count too (none of the project's modules has any). A module of a package the graph
    does not cover is a leaf.
    Sources are read once per graph.
    """

    def __init__(self, roots: Mapping[str, Path | str], exclude: Iterable[str] = ()) -> None:
        self.roots = {k: Path(v) for k, v in roots.items()}
        self.exclude = frozenset(exclude)
        self._files: dict[str, Path | None] = {}
        self._edges: dict[str, frozenset[str]] = {}
        self._hashes: dict[str, str] = {}
        self._lock = threading.RLock()

    def covers(self, module: str) -> bool:
        """Whether ``module`` belongs to one of the graph's packages."""
        return module.split(".", 1)[0] in self.roots

    def add_file(self, module: str, path: Path | str) -> None:
        """Make ``module``, of a package the graph does not cover, a node read from ``path``
        (its imports of covered modules are followed)."""
        with self._lock:
            self._files[module] = Path(path)
            self._edges.pop(module, None)
            self._hashes.pop(module, None)

    def file(self, module: str) -> Path | None:
        """The source file of ``module`` (``…/name.py`` or ``…/name/__init__.py``), or None."""
        if module not in self._files:
            path = None
            if self.covers(module):
                base = self.roots[module.split(".", 1)[0]].joinpath(*module.split("."))
                for cand in (base / "__init__.py", base.with_name(base.name + ".py")):  # as Python: package first
                    if cand.is_file():
                        path = cand
                        break
            self._files[module] = path
        return self._files[module]

    def is_package(self, module: str) -> bool:
        f = self.file(module)
        return f is not None and f.name == "__init__.py"

    def imports(self, module: str) -> frozenset[str]:
        """Modules of the covered packages that ``module`` imports directly (see the class)."""
        with self._lock:
            if module not in self._edges:
                self._edges[module] = frozenset(self._scan(module))
            return self._edges[module]

    def _scan(self, module: str) -> set[str]:
        path = self.file(module)
        if path is None:
            return set()
        text = path.read_text(encoding="utf-8", errors="replace")
        package = module if self.is_package(module) else module.rpartition(".")[0]
        found: set[str] = {module.rpartition(".")[0]} - {""}  # its parent packages run first
        for node in _import_statements(text):
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
                continue
            base = _resolve_from(node, package)
            if base is None:
                continue
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names
                         if alias.name != "*" and self.file(f"{base}.{alias.name}") is not None)
        for m in _QUOTED_NAME.finditer(text):  # e.g. a list of modules for importlib.import_module
            if self.covers(m.group(2)) and self.file(m.group(2)) is not None:
                found.add(m.group(2))
        out = set()
        for m in found:
            # ``import a.b.c`` runs a, a.b and a.b.c
            p = m.split(".")
            out.update(q for q in (".".join(p[:i]) for i in range(1, len(p) + 1))
                       if self.covers(q) and self.file(q) is not None)
        out.discard(module)
        return out

    def closure(self, modules: Iterable[str]) -> list[str]:
        """``modules`` and every covered module they import, transitively (sorted; the
        excluded ones and what is reached only through them left out)."""
        seen: set[str] = set()
        todo = [m for m in modules if m not in self.exclude]
        while todo:
            m = todo.pop()
            if m in seen:
                continue
            seen.add(m)
            todo.extend(d for d in self.imports(m) if d not in seen and d not in self.exclude)
        return sorted(seen)

    def source_hash(self, module: str) -> str:
        """sha256 (12 hex digits) of ``module``'s source file; ``"missing"`` if there is none."""
        with self._lock:
            if module not in self._hashes:
                path = self.file(module)
                if path is None:
                    spec = _find_spec(module)
                    path = Path(spec.origin) if spec is not None and spec.origin and Path(spec.origin).is_file() else None
                self._hashes[module] = (hashlib.sha256(path.read_bytes()).hexdigest()[:12]
                                        if path is not None else "missing")
            return self._hashes[module]

    def fingerprint(self, modules: Iterable[str]) -> dict[str, str]:
        """Module -> source hash over the :meth:`closure` of ``modules``."""
        return {m: self.source_hash(m) for m in self.closure(modules)}


def _import_statements(text: str):
    """Every ``import`` / ``from … import`` statement of a module's source, at any depth
    (functions, classes, ``if`` / ``try`` blocks): each line that starts one is parsed
    with :mod:`ast` on its own, which is ~20x faster than parsing the whole module. A
    line of a docstring that reads like an import counts too (over, never under)."""
    for m in _IMPORT_LINE.finditer(text):
        try:
            tree = ast.parse(m.group(1).strip())
        except SyntaxError:
            continue
        yield from (n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom)))


def _resolve_from(node: ast.ImportFrom, package: str) -> str | None:
    if not node.level:
        return node.module
    parts = package.split(".") if package else []
    if node.level - 1 > len(parts) or (node.level - 1 == len(parts) and not node.module):
        return None
    base = parts[:len(parts) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else [])) or None


def _find_spec(module: str):
    try:
        return importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None


def _package_root(name: str) -> Path | None:
    mod = sys.modules.get(name)
    origin = getattr(mod, "__file__", None) if mod is not None else None
    if origin is None:
        spec = _find_spec(name)
        origin = spec.origin if spec is not None and spec.origin not in (None, "namespace") else None
    return Path(origin).resolve().parent.parent if origin else None


@functools.lru_cache(maxsize=1)
def project_graph() -> ModuleGraph:
    """The :class:`ModuleGraph` of this checkout's :data:`PROJECT_PACKAGES` (one per process)."""
    roots = {p: r for p in PROJECT_PACKAGES if (r := _package_root(p)) is not None}
    return ModuleGraph(roots, exclude=MACHINERY_MODULES)


def _entry_modules(stage) -> list[str]:
    """Modules that define the stage's callables and types, plus its optional ``code`` extras."""
    mods = set(stage.code)
    for obj in (stage.compute, stage.config_cls, stage.result_cls, stage.load_models,
                stage.model_fingerprint, stage.summarize):
        if obj is None:
            continue
        mod = inspect.getmodule(obj)
        if mod is not None and mod.__name__ != "__main__":
            mods.add(mod.__name__)
    return sorted(mods)


def code_modules(stage, graph: ModuleGraph | None = None) -> list[str]:
    """Every module whose source is part of ``stage``'s code version: the modules defining
    its compute / config / result / model functions, the stage's optional extra ``code``
    modules, and the project modules they import, transitively.

    A defining module outside the project packages (a test's stage) counts by its own
    source, and its project imports are followed."""
    graph = graph or project_graph()
    entries = _entry_modules(stage)
    for m in entries:
        if not graph.covers(m) and graph.file(m) is None:
            spec = _find_spec(m)
            if spec is not None and spec.origin and Path(spec.origin).is_file():
                graph.add_file(m, Path(spec.origin))
    return graph.closure(entries)


def code_version(stage, graph: ModuleGraph | None = None) -> str:
    """Code version of ``stage``: scenelib's version, the stage's manual ``version`` and
    the source text of every module of :func:`code_modules`.

    Computed once per process and stage (the sources are read once per process), so
    it costs nothing per image; a module edited while the process runs counts from
    the next process on.

    Returns
    -------
    str
        16 hex digits.
    """
    if graph is not None:
        return _code_version(stage, graph)
    return _cached_code_version(stage)


@functools.lru_cache(maxsize=None)
def _cached_code_version(stage) -> str:
    return _code_version(stage, project_graph())


def _code_version(stage, graph: ModuleGraph) -> str:
    import scenelib

    return stable_hash({"scenelib": scenelib.__version__, "version": stage.version,
                        "sources": {m: graph.source_hash(m) for m in code_modules(stage, graph)}})


@functools.lru_cache(maxsize=1)
def _git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def run_code_version(stages) -> str:
    """Code version of a run: ``<scenelib version>+<hash of the stage code versions>[.g<git rev>]``."""
    import scenelib

    h = stable_hash({s.name: code_version(s) for s in stages}, n=8)
    rev = _git_revision()
    return f"{scenelib.__version__}+{h}" + (f".g{rev}" if rev else "")


def data_key(dataset: str, image_id: str, image_attrs: Mapping[str, Any], version: str = "") -> str:
    """Key of a dataset image as a stage input: its dataset, id, stored attrs and
    ``version`` (when it was written, so that rewriting an image with the same
    attrs still invalidates what was computed from the old one)."""
    return stable_hash({"dataset": dataset, "image": image_id, "attrs": dict(image_attrs),
                        "version": version})


def stage_key(stage, cfg: Any, input_keys: Mapping[str, str], data: str,
              models: str | None = None) -> str:
    """The key of one (image, stage) output.

    Parameters
    ----------
    stage : tasks.registry.Stage
    cfg : the stage's config dataclass instance
    input_keys : dict stage name -> key of that upstream output
    data : key of the image (:func:`data_key`)
    models : fingerprint of the trained models the stage uses, or None
    """
    missing = set(stage.inputs) - set(input_keys)
    if missing:
        raise ValueError(f"stage {stage.name!r}: no key for input(s) {sorted(missing)}")
    return stable_hash({"stage": stage.name, "config": config_hash(cfg),
                        "inputs": {k: input_keys[k] for k in sorted(stage.inputs)},
                        "code": code_version(stage), "data": data, "models": models}, n=24)

