"""The packages import each other in one direction only:

    scenelib  ←  storage  ←  tasks  ←  service  ←  flows

and ``service`` (plain functions the Prefect flows and the commands share) imports
neither Prefect nor Typer; the Prefect flow modules (``flows/*.py``) take their logic
from ``service``, never from the commands (``flows/commands/``). Every module is read
with ``ast`` (nothing is imported), relative imports resolved against its package.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: package -> top-level modules it must not import (a name, or a dotted prefix)
FORBIDDEN = {
    "scenelib": ("storage", "tasks", "service", "flows"),
    "storage": ("tasks", "service", "flows"),
    "tasks": ("service", "flows"),
    "service": ("flows", "prefect", "typer"),
}
#: the console-script entry, whose job is to load every command module
COMMAND_LOADERS = ("flows/cli.py",)


def imported_modules(path: Path, root: Path) -> list[tuple[int, str]]:
    """(line, dotted module) of every import in ``path``, relative ones made absolute.

    ``from a import b`` counts as importing both ``a`` and ``a.b`` (``b`` may be a module).
    """
    package = list(path.relative_to(root).parent.parts)  # of a module and of a package's __init__ alike
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if a.name != "*"]
    return out


def _hits(mod: str, banned: tuple[str, ...]) -> bool:
    return any(mod == b or mod.startswith(b + ".") for b in banned)


def layer_violations(root: Path) -> list[str]:
    """Every import of ``root``'s packages that breaks the layering, as ``file:line imports module``."""
    bad: list[str] = []
    for package, banned in FORBIDDEN.items():
        for path in sorted((root / package).rglob("*.py")):
            for line, mod in imported_modules(path, root):
                if _hits(mod, banned):
                    bad.append(f"{path.relative_to(root)}:{line} imports {mod}")
    for path in sorted((root / "flows").glob("*.py")):  # the Prefect flows and the runtime, not the commands
        name = path.relative_to(root).as_posix()
        if name in COMMAND_LOADERS:
            continue
        for line, mod in imported_modules(path, root):
            if _hits(mod, ("flows.commands",)):
                bad.append(f"{name}:{line} imports {mod}")
    return sorted(set(bad))


def test_the_packages_import_in_one_direction_only():
    for package in ("scenelib", "storage", "tasks", "service", "flows"):
        assert (ROOT / package / "__init__.py").is_file(), package
    assert layer_violations(ROOT) == []


def test_the_check_finds_each_kind_of_wrong_import(tmp_path):
    files = {
        "scenelib/__init__.py": "",
        "scenelib/algo.py": "import numpy as np\nfrom storage.workspace import Workspace\n",
        "storage/__init__.py": "from scenelib import algo\n",
        "storage/zarr_io.py": "def f():\n    from tasks import registry\n",
        "tasks/__init__.py": "",
        "tasks/run.py": "import service.runs\n",
        "service/__init__.py": "",
        "service/ok.py": "from . import errors\nfrom tasks.run import RunSpec\n",
        "service/runs.py": "from ..flows.app import UserError\nimport prefect\n",
        "service/cmd.py": "from typer import Option\n",
        "flows/__init__.py": "",
        "flows/cli.py": "from . import commands\n",
        "flows/train.py": "from service.train import train_workspace\nfrom .commands.train import train\n",
        "flows/report.py": "from flows import commands\n",
        "flows/commands/__init__.py": "",
        "flows/commands/train.py": "from ..app import app\nfrom service.train import train_workspace\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert layer_violations(tmp_path) == sorted([
        "flows/report.py:1 imports flows.commands",
        "flows/train.py:2 imports flows.commands.train",
        "flows/train.py:2 imports flows.commands.train.train",
        "scenelib/algo.py:2 imports storage.workspace",
        "scenelib/algo.py:2 imports storage.workspace.Workspace",
        "service/cmd.py:1 imports typer",
        "service/cmd.py:1 imports typer.Option",
        "service/runs.py:1 imports flows.app",
        "service/runs.py:1 imports flows.app.UserError",
        "service/runs.py:2 imports prefect",
        "storage/zarr_io.py:2 imports tasks",
        "storage/zarr_io.py:2 imports tasks.registry",
        "tasks/run.py:1 imports service.runs",
    ])


def test_service_loads_without_typer_or_flows():
    code = textwrap.dedent("""
        import sys
        import service.errors, service.frames, service.records, service.report, service.synth
        import service.train, service.workspace
        bad = sorted(m for m in sys.modules if m.split(".")[0] in ("flows", "typer", "prefect"))
        print(",".join(bad) or "ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


def test_a_user_error_from_the_service_is_one_line_and_exit_2(tmp_path, capsys):
    import flows.app
    from flows.cli import main
    from service.errors import UserError

    assert flows.app.UserError is UserError
    rc = main(["evaluate", "--methods", " , ", "--workspace", str(tmp_path / "ws")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == ["error: --methods must name at least one method"]
