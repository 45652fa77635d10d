"""Stable hashing of frozen stage-config dataclasses."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from .jsonsafe import to_jsonable

__all__ = ["config_hash", "config_to_dict", "stable_hash", "stage_rng"]


def config_to_dict(cfg: Any) -> dict:
    """A frozen config dataclass as a JSON-ready dict (nested dataclasses too)."""
    return to_jsonable(cfg, nonfinite="str", sort_keys=True)


def stable_hash(obj: Any, n: int = 16) -> str:
    """Hex digest of a JSON-serialisable object, independent of key order."""
    text = json.dumps(to_jsonable(obj, nonfinite="str", sort_keys=True), sort_keys=True, separators=(",", ":"),
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def config_hash(cfg: Any) -> str:
    """Stable hash of a config dataclass, including its class name."""
    return stable_hash({"class": type(cfg).__qualname__, "fields": config_to_dict(cfg)})


def _u32(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def stage_rng(seed: int, image_id: str, stage: str) -> np.random.Generator:
    """The generator of one (run seed, image, stage): same inputs, same draws.

    The one derivation used everywhere — the orchestrated tasks, ``scene3d parse``
    and :func:`scenelib.pipeline.run_pipeline` — so all give identical results.
    """
    return np.random.default_rng([int(seed), _u32(image_id), _u32(stage)])
