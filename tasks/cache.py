"""A worker's in-memory copy of what it just wrote or read (frames, stage outputs).

The stages of one image usually run one after another on the same worker
(Dask places a task where its inputs' results are), and six stages read the
pre-processing output, nine the frame. Without this, each of those reads
decodes the same Zarr arrays again.

Entries are keyed by everything that makes them valid — the stage output's
*key* (hash of config, inputs, data and code), or the image's data key — so a
hit is exactly what a read from the store would return. What is kept is the
stored form (``to_store`` arrays + JSON-normalised attrs), and every hit is a
fresh copy: a downstream stage gets the same object it would get from Zarr,
whether it runs on this worker or another, and cannot alter the cached one.

Bounded in bytes (``SCENE3D_WORKER_CACHE_MB``, default 256; ``0`` disables).
"""

from __future__ import annotations

import copy
import json
import os
import threading
from collections import OrderedDict
from typing import Any, Callable, Hashable

import numpy as np

__all__ = ["WorkerCache", "stored_form", "worker_cache"]


def _nbytes(value: Any) -> int:
    if isinstance(value, np.ndarray):
        return int(value.nbytes)
    if isinstance(value, dict):
        return sum(_nbytes(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return sum(_nbytes(v) for v in value)
    return int(getattr(value, "nbytes", 0) or 0) + 64


def stored_form(arrays: dict, attrs: dict) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, attrs)`` as a read from the store returns them.

    Arrays become contiguous numpy copies (their dtype kept, as Zarr keeps it);
    attrs go through the same JSON conversion as the store's attributes
    (tuples → lists, numpy scalars → Python numbers).
    """
    from scenelib.jsonsafe import to_jsonable

    arrs = {}
    for k, v in arrays.items():
        arrs[str(k)] = np.array(np.asarray(v), copy=True, order="C")  # 0-d stays 0-d, as in the store
    return arrs, json.loads(json.dumps(to_jsonable(dict(attrs))))


class WorkerCache:
    """A thread-safe LRU of values bounded by their total size in bytes.

    Parameters
    ----------
    max_bytes : int
        Bound on the summed array bytes; ``0`` keeps nothing.
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._items)

    @property
    def nbytes(self) -> int:
        return self._bytes

    def put(self, key: Hashable, value: Any) -> None:
        """Keep ``value`` under ``key`` (evicting the least recently used as needed)."""
        size = _nbytes(value)
        if size > self.max_bytes:
            return
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            self._items[key] = (value, size)
            self._bytes += size
            while self._bytes > self.max_bytes and self._items:
                _, (_, s) = self._items.popitem(last=False)
                self._bytes -= s

    def get(self, key: Hashable, load: Callable[[], Any]) -> Any:
        """A deep copy of the value under ``key``, loading (and keeping) it on a miss."""
        with self._lock:
            item = self._items.get(key)
            if item is not None:
                self._items.move_to_end(key)
                self.hits += 1
        if item is None:
            self.misses += 1
            value = load()
            self.put(key, value)
            return copy.deepcopy(value)
        return copy.deepcopy(item[0])

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0
            self.hits = self.misses = 0


def _max_bytes_from_env() -> int:
    raw = os.environ.get("SCENE3D_WORKER_CACHE_MB", "256").strip()
    try:
        mb = float(raw)
    except ValueError:
        raise ValueError(f"SCENE3D_WORKER_CACHE_MB must be a number of MiB, got {raw!r}") from None
    if mb < 0:
        raise ValueError(f"SCENE3D_WORKER_CACHE_MB must be >= 0, got {raw!r}")
    return int(mb * 2**20)


_CACHE: WorkerCache | None = None
_CACHE_LOCK = threading.Lock()


def worker_cache() -> WorkerCache:
    """This process's cache (created on first use from ``SCENE3D_WORKER_CACHE_MB``)."""
    global _CACHE
    with _CACHE_LOCK:
        if _CACHE is None:
            _CACHE = WorkerCache(_max_bytes_from_env())
        return _CACHE
