"""Prefect tasks of scene3d: one per pipeline stage (``tasks/<stage>.py``), all
run by the generic load-or-compute task of :mod:`tasks.run` from the stage
registry of :mod:`tasks.registry`.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path


def _ensure_storage_importable() -> None:
    """Make ``import storage`` find this project's package on Dask workers.

    A ``dask worker`` puts its local directory on ``sys.path``, and that directory
    holds a ``storage/`` folder (its spill space). With an *editable* install the
    project's packages are found by a meta-path finder that runs after the path
    finder, so ``storage`` resolved to that empty namespace folder. When that
    would happen, the checkout that holds this package is put on ``sys.path``.
    """
    mod = sys.modules.get("storage")
    if mod is not None and getattr(mod, "__file__", None):
        return
    spec = importlib.util.find_spec("storage") if mod is None else None
    if mod is None and spec is not None and spec.origin not in (None, "namespace"):
        importlib.import_module("storage")
        return
    root = Path(__file__).resolve().parent.parent
    if (root / "storage" / "__init__.py").is_file():
        sys.modules.pop("storage", None)
        if str(root) not in sys.path:
            sys.path.insert(0, str(root))
    # Bind it now: the worker may put its spill folder on sys.path only later
    # (seen with a worker started outside the checkout), and ``tasks`` imports
    # ``storage`` lazily.
    importlib.import_module("storage")


_ensure_storage_importable()
