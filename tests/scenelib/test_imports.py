"""Import structure of scenelib: no import cycle among its modules, nothing from storage / tasks / flows.

Imports are read from the source (``ast``), lazy ones inside functions
included: a cycle that only a function-level import keeps from failing at
start-up is still a cycle.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = ("storage", "tasks", "flows")


def module_files(package_dir: Path) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package ``__init__``) of every module under ``package_dir``."""
    out = {}
    for p in sorted(package_dir.rglob("*.py")):
        parts = list(p.relative_to(package_dir.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


def imported_names(module: str, is_pkg: bool, tree: ast.AST) -> list[str]:
    """Absolute dotted names of everything ``tree`` imports, at any depth.

    ``from a import b`` gives ``a`` and ``a.b`` (``b`` may be a module or a name).
    """
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_pkg else module.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module
            names += [prefix] + [f"{prefix}.{a.name}" for a in node.names]
    return names


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports.

    Importing ``a.b.c`` imports the packages ``a`` and ``a.b`` too. A module's
    own parent packages are left out: Python initialises them before it.
    """
    mods = module_files(package_dir)
    graph = {}
    for m, (path, is_pkg) in mods.items():
        deps = set()
        for name in imported_names(m, is_pkg, ast.parse(path.read_text(encoding="utf-8"), str(path))):
            parts = name.split(".")
            for i in range(1, len(parts) + 1):
                dep = ".".join(parts[:i])
                if dep in mods and dep != m and not m.startswith(dep + "."):
                    deps.add(dep)
        graph[m] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (``[a, b, …, a]``), or None."""
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as e:
        return list(e.args[1])
    return None


def test_no_import_cycle_in_scenelib():
    graph = import_graph(ROOT / "scenelib")
    assert "scenelib.layout.proposals" in graph["scenelib.layout"]   # the graph sees the package's imports
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle among scenelib modules: " + " -> ".join(cycle)


def test_layout_methods_sit_above_training():
    """The layout evaluation methods need the trained models; the layout package itself must not."""
    graph = import_graph(ROOT / "scenelib")
    assert "scenelib.layout" in graph["scenelib.training"]
    assert "scenelib.training" in graph["scenelib.layout.methods"]
    assert "scenelib.layout.methods" not in graph["scenelib.layout"]


def test_scenelib_imports_nothing_from_storage_tasks_flows():
    bad = []
    for m, (path, is_pkg) in module_files(ROOT / "scenelib").items():
        for name in imported_names(m, is_pkg, ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if name.split(".")[0] in FORBIDDEN:
                bad.append(f"{m} imports {name}")
    assert not bad, "scenelib must not import storage / tasks / flows:\n" + "\n".join(sorted(set(bad)))


def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root / "pkg"


def test_checker_finds_a_lazy_cycle_through_a_package(tmp_path):
    pkg = _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a/__init__.py": "from .core import f\n",
        "pkg/a/core.py": "def f():\n    return 1\n",
        "pkg/a/extra.py": "from ..b import g\n",
        "pkg/b.py": "def g():\n    from .a.core import f\n    return f()\n",
    })
    assert find_cycle(import_graph(pkg)) is None           # a.extra -> b -> a -> a.core: no cycle
    (pkg / "a" / "__init__.py").write_text("from .core import f\nfrom . import extra\n")
    cycle = find_cycle(import_graph(pkg))                   # now a -> a.extra -> b -> a (lazily)
    assert cycle is not None and {"pkg.a", "pkg.a.extra", "pkg.b"} <= set(cycle)


def test_checker_resolves_relative_and_absolute_imports(tmp_path):
    pkg = _write(tmp_path, {
        "pkg/__init__.py": "import pkg.sub.leaf\n",
        "pkg/sub/__init__.py": "from .. import top\n",
        "pkg/sub/leaf.py": "from ..top import x\nimport numpy\n",
        "pkg/top.py": "x = 1\n",
    })
    g = import_graph(pkg)
    assert g == {"pkg": {"pkg.sub", "pkg.sub.leaf"}, "pkg.sub": {"pkg.top"}, "pkg.sub.leaf": {"pkg.top"},
                 "pkg.top": set()}


@pytest.mark.parametrize("line", ["import storage", "from tasks.keys import stage_key",
                                  "def f():\n    from flows import app\n"])
def test_forbidden_import_is_seen(tmp_path, line):
    pkg = _write(tmp_path, {"pkg/__init__.py": "", "pkg/m.py": line + "\n"})
    names = imported_names("pkg.m", False, ast.parse((pkg / "m.py").read_text()))
    assert names[0].split(".")[0] in FORBIDDEN
