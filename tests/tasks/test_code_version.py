"""Stage code versions are computed from the source of the modules a stage imports
(tasks.keys.ModuleGraph), and a broken built-in stage module fails loudly."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tasks.keys import PROJECT_PACKAGES, ModuleGraph, code_modules, code_version
from tasks.registry import Stage, StageImportError, registered

ROOT = Path(__file__).resolve().parents[2]
OBJECT_STAGES = {"regions", "proposals_eval", "retrieval", "retrieval_eval", "fitting", "composition"}


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))


def _graph(root: Path, packages=PROJECT_PACKAGES, exclude=()) -> ModuleGraph:
    return ModuleGraph({p: root for p in packages}, exclude=exclude)


def _touch(path: Path) -> None:
    path.write_text(path.read_text() + "\n# edited\n")


@pytest.fixture(scope="module")
def project_copy(tmp_path_factory):
    """A copy of the project's three packages (sources only)."""
    root = tmp_path_factory.mktemp("project")
    for pkg in PROJECT_PACKAGES:
        shutil.copytree(ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return root


def _versions(root: Path) -> dict[str, str]:
    from tasks.keys import MACHINERY_MODULES

    g = _graph(root, exclude=MACHINERY_MODULES)
    return {n: code_version(s, g) for n, s in registered().items()}


@pytest.mark.parametrize("edited, changed", [
    # the layout renders through render.py, which its hand-kept list had left out
    ("scenelib/render.py", "every stage that reaches it"),
    ("tasks/fitting.py", {"fitting"}),
    ("tasks/object_models.py", OBJECT_STAGES),
    ("tasks/scoring.py", {"scoring"}),
    ("scenelib/synth/generate.py", set()),  # the data generator: no stage imports it
    ("scenelib/preview.py", set()),
    ("tasks/registry.py", set()),  # the machinery, not what a stage computes
])
def test_editing_a_module_changes_exactly_the_stages_that_import_it(project_copy, edited, changed, tmp_path):
    root = tmp_path / "p"
    shutil.copytree(project_copy, root)
    before = _versions(root)
    _touch(root / edited)
    after = _versions(root)
    got = {n for n in before if before[n] != after[n]}
    if isinstance(changed, str):  # render.py: reached through layout, training, fitting, scoring ...
        assert {"layout", "fitting", "scoring", "preprocess"} <= got, got
        assert got == {n for n, s in registered().items() if "scenelib.render" in code_modules(s, _graph(root))}
    else:
        assert got == changed, (edited, got)


def test_the_layout_stage_covers_what_the_old_list_missed():
    mods = code_modules(registered()["layout"])
    assert {"scenelib.render", "scenelib.preprocess", "scenelib.scene", "tasks.layout", "tasks.models"} <= set(mods)
    assert "scenelib.layout" in code_modules(registered()["scoring"])  # scoring imports it in compute
    assert "tasks.registry" not in mods and not any(m.startswith("scenelib.synth") for m in mods)


def test_graph_follows_relative_lazy_and_package_imports(tmp_path):
    _write(tmp_path, {
        "lib/__init__.py": "VERSION = 1\n",
        "lib/a.py": "from .b import f\n",
        "lib/b.py": "def f():\n    from . import c\n    return c\n",  # a lazy import inside a function
        "lib/c.py": "X = 1\n",
        "lib/d.py": "Y = 2\n",
        "lib/layout/__init__.py": "from .proposals import propose\nfrom .select import choose\n",
        "lib/layout/proposals.py": "from ..a import f\n",
        "lib/layout/select.py": "import numpy as np\n",
        "lib/layout.py": "import lib.d\n",  # shadowed by the package of the same name, as in Python
        "lib/plug.py": "MODS = ['lib.d']\n",  # a module named in a list (importlib.import_module)
        "lib/tc.py": ("from typing import TYPE_CHECKING\nfrom lib import (\n    c,\n    d,\n)\n"),
        "app/__init__.py": "",
        "app/stage1.py": "from lib.layout import propose\n",
        "app/stage2.py": "import lib.c\n",
        "app/stage3.py": "from lib import plug\n",
    })
    g = _graph(tmp_path, packages=("lib", "app"))
    assert g.closure(["app.stage1"]) == ["app", "app.stage1", "lib", "lib.a", "lib.b", "lib.c", "lib.layout",
                                         "lib.layout.proposals", "lib.layout.select"]
    assert g.closure(["app.stage2"]) == ["app", "app.stage2", "lib", "lib.c"]
    assert g.closure(["app.stage3"]) == ["app", "app.stage3", "lib", "lib.d", "lib.plug"]
    assert g.imports("lib.tc") == {"lib", "lib.c", "lib.d"}  # a parenthesised multi-line import
    fp = g.fingerprint(["app.stage1"])
    _touch(tmp_path / "lib/layout/select.py")
    _touch(tmp_path / "lib/d.py")
    g2 = _graph(tmp_path, packages=("lib", "app"))
    assert {m for m in fp if fp[m] != g2.fingerprint(["app.stage1"])[m]} == {"lib.layout.select"}
    # a module of another package (a test's stage) is a leaf by its own source
    assert g.imports("numpy") == frozenset()


def test_a_stage_defined_outside_the_project_counts_its_own_source(tmp_path, monkeypatch):
    """A stage module of another package (a plugin's, a test's) counts by its own source,
    and the project modules it imports are followed."""
    import importlib

    _write(tmp_path, {"plugin_stage_mod.py": """
        from dataclasses import dataclass

        from scenelib.render import MeshSet  # noqa: F401
        from tasks.registry import Stage


        @dataclass(frozen=True)
        class Cfg:
            k: int = 1


        class Result:
            def to_store(self):
                return {}, {}

            @classmethod
            def from_store(cls, arrays, attrs):
                return cls()


        def compute(frame, upstream, models, cfg, rng):
            return Result()


        STAGE = Stage(name="plugin_stage", config_cls=Cfg, inputs=(), compute=compute, result_cls=Result)
    """})
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("plugin_stage_mod")
    g = _graph(ROOT, exclude={"tasks", "tasks.registry"})
    mods = code_modules(mod.STAGE, g)
    assert "plugin_stage_mod" in mods and "scenelib.render" in mods and "tasks.registry" not in mods
    v = code_version(mod.STAGE, g)
    _touch(tmp_path / "plugin_stage_mod.py")
    g2 = _graph(ROOT, exclude={"tasks", "tasks.registry"})
    assert code_version(mod.STAGE, g2) != v


def test_code_versions_are_computed_once_per_process():
    stages = list(registered().values())
    code_version(stages[0])
    t = time.perf_counter()
    for _ in range(200):
        for s in stages:
            code_version(s)
    per_call = (time.perf_counter() - t) / (200 * len(stages))
    assert per_call < 1e-4, per_call  # a cache hit, not a re-read of the sources


def test_the_whole_graph_is_cheap_to_build():
    g = _graph(ROOT)
    t = time.perf_counter()
    for s in registered().values():
        code_modules(s, g)
    assert time.perf_counter() - t < 2.0  # ~0.1 s on an idle core; once per process


def test_a_broken_stage_module_fails_loudly_naming_it(tmp_path):
    """load_builtin_stages raises for a stage module that does not import (it used to drop the stage)."""
    shadow = tmp_path / "shadow"
    shutil.copytree(ROOT / "tasks", shadow / "tasks", ignore=shutil.ignore_patterns("__pycache__"))
    (shadow / "tasks" / "fitting.py").write_text("from scenelib.no_such_module import nothing\n")
    code = textwrap.dedent("""
        from tasks.registry import StageImportError, load_builtin_stages
        try:
            load_builtin_stages()
        except StageImportError as e:
            print("RAISED", e)
        else:
            print("NOT RAISED")
    """)
    env_path = f"{shadow}:{ROOT}"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"}, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    line = out.stdout.strip().splitlines()[-1]
    assert line.startswith("RAISED") and "tasks.fitting" in line and "scenelib.no_such_module" in line, line


def test_stage_import_error_is_an_import_error():
    assert issubclass(StageImportError, ImportError)
