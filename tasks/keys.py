"""Keys of stage outputs, code versions and per-(image, stage) random generators.

The key of a stage output is the stable hash of everything it depends on:
the stage's config, the keys of its inputs (so a change upstream
changes every key downstream), the stage's code version, the image it reads and
the trained models it uses. A stored output whose marker carries the same key
is valid and is loaded instead of recomputed.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import inspect
import subprocess
from pathlib import Path
from typing import Any, Mapping


from scenelib.config import config_hash, stable_hash, stage_rng  # noqa: F401 (stage_rng re-exported)

__all__ = ["code_version", "data_key", "run_code_version", "stage_key", "stage_rng"]


@functools.lru_cache(maxsize=None)
def _module_source_hash(module: str) -> str:
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin or not Path(spec.origin).is_file():
        return "missing"
    paths = [Path(spec.origin)]
    if spec.submodule_search_locations:  # a package: every .py file under it
        paths = sorted(p for loc in spec.submodule_search_locations for p in Path(loc).rglob("*.py"))
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def code_version(stage) -> str:
    """Code version of ``stage``: scenelib's version, the stage's manual
    ``version`` and the source text of the modules it names (plus the module
    defining its ``compute``).

    Returns
    -------
    str
        16 hex digits.
    """
    import scenelib

    mods = set(stage.code)
    mod = inspect.getmodule(stage.compute)
    if mod is not None and mod.__name__ != "__main__":
        mods.add(mod.__name__)
    return stable_hash({"scenelib": scenelib.__version__, "version": stage.version,
                        "sources": {m: _module_source_hash(m) for m in sorted(mods)}})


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

