"""Low-level Zarr 3 helpers: opening the store, writing and reading array groups.

Only this module and :mod:`storage.workspace` touch Zarr. Every array is
written compressed with Zstandard (with a frame checksum, so a damaged chunk
fails to decode instead of returning garbage) and with empty chunks written
out, so a missing chunk file is detectable as corruption.
"""

from __future__ import annotations

import asyncio
import datetime as _dt
import errno
import json
import os
import re
import shutil
import uuid
import warnings
from typing import Callable
from typing import Any, Mapping

import fsspec
import numpy as np
import zarr
from zarr.codecs import ZstdCodec
from zarr.core.sync import sync

from scenelib.jsonsafe import to_jsonable

from .errors import CorruptEntry, EntryNotFound

__all__ = ["StoreHandle", "check_name", "now_utc"]

#: Names of datasets, images, runs, stages and models: path-safe, no slashes.
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
#: Array names may hold one level of "/" (e.g. ``gt/object_vertices``) only internally.
_ARRAY_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
#: Arrays up to this size are stored as one chunk (one file per array: fastest for frames).
_SINGLE_CHUNK_BYTES = 64 << 20
_COMPRESSOR = ZstdCodec(level=3, checksum=True)


def now_utc() -> _dt.datetime:
    """The current time, timezone-aware UTC, microsecond resolution."""
    return _dt.datetime.now(_dt.timezone.utc)


def check_name(value: str, what: str) -> str:
    """Return ``value`` if it is a path-safe name, else raise ``ValueError`` naming ``what``."""
    if not isinstance(value, str) or not _NAME_RE.match(value):
        raise ValueError(f"{what} must be a non-empty name of letters, digits, '_', '-', '.' "
                         f"(not starting with '.', '_' or '-'), got {value!r}")
    return value


class StoreHandle:
    """One Zarr store (``<workspace>/store.zarr``) plus an fsspec view of it.

    Parameters
    ----------
    fs : fsspec.AbstractFileSystem
        Filesystem of the workspace.
    root : str
        Path of ``store.zarr`` inside ``fs`` (no protocol).
    url : str
        The store's URL (local path or ``proto://...``), for messages.
    """

    def __init__(self, fs: fsspec.AbstractFileSystem, root: str, url: str) -> None:
        self.fs = fs
        self.root = root.rstrip("/")
        self.url = url
        if _is_local(fs):
            self.zstore = zarr.storage.LocalStore(self.root)
        else:
            self.zstore = zarr.storage.FsspecStore.from_url(url)
        # The root group is created lazily by writers; readers never create anything.

    # -- paths and metadata -----------------------------------------------------
    def _meta_path(self, path: str) -> str:
        return f"{self.root}/{path}/zarr.json" if path else f"{self.root}/zarr.json"

    def group_exists(self, path: str) -> bool:
        """Whether a group's metadata document exists at ``path`` (relative to the store)."""
        return self.fs.exists(self._meta_path(path))

    def group_attrs(self, path: str, *, what: str) -> dict | None:
        """A group's attributes read straight from its ``zarr.json``; ``None`` if absent.

        Raises
        ------
        CorruptEntry
            If the metadata document exists but is not valid JSON.
        """
        try:
            raw = self.fs.cat_file(self._meta_path(path))
        except FileNotFoundError:
            return None
        try:
            meta = json.loads(raw)
            return dict(meta.get("attributes", {}))
        except (ValueError, AttributeError) as e:
            raise CorruptEntry(f"{what}: metadata {path}/zarr.json is corrupt ({e})") from None

    def child_names(self, path: str) -> list[str]:
        """Names of the sub-folders of ``path`` (sorted); empty if ``path`` is absent."""
        full = f"{self.root}/{path}"
        try:
            entries = self.fs.ls(full, detail=True)
        except FileNotFoundError:
            return []
        out = []
        for e in entries:
            if e.get("type") == "directory":
                name = e["name"].rstrip("/").rsplit("/", 1)[-1]
                if _NAME_RE.match(name):
                    out.append(name)
        return sorted(out)

    # -- groups -------------------------------------------------------------------
    def require_group(self, path: str, attributes: dict | None = None) -> zarr.Group:
        """Open the group at ``path``, creating it (and its parents) if absent.

        Never wipes anything: an existing group is opened as is.
        """
        parts = path.split("/") if path else []
        for i in range(len(parts) + 1):
            sub = "/".join(parts[:i])
            if not self.group_exists(sub):
                attrs = attributes if (i == len(parts) and attributes) else None
                try:
                    zarr.create_group(self.zstore, path=sub, overwrite=False, attributes=attrs)
                except (zarr.errors.ContainsGroupError, zarr.errors.ContainsArrayError,
                        FileExistsError):
                    pass  # another process created it meanwhile
        return zarr.open_group(self.zstore, path=path, mode="r+")

    def fresh_group(self, path: str, attributes: dict | None = None) -> zarr.Group:
        """An empty group at ``path``, replacing whatever was there *at that path only*.

        Parents are created if absent (Zarr writes the metadata of missing parent
        groups, and leaves existing ones as they are). Deleting the old subtree
        removes its completion marker first, so a reader never sees a mix of old
        and new.
        """
        return zarr.create_group(self.zstore, path=path, overwrite=True,
                                 attributes=to_jsonable(attributes or {}))

    def open_group(self, path: str) -> zarr.Group:
        return zarr.open_group(self.zstore, path=path, mode="r")

    def delete(self, path: str) -> None:
        """Remove the subtree at ``path`` (relative to the store), if present."""
        full = f"{self.root}/{path}"
        if self.fs.exists(full):
            try:
                self.fs.rm(full, recursive=True)
            except FileNotFoundError:  # removed meanwhile by another process
                pass

    # -- atomic publication -------------------------------------------------------
    def temp_path(self) -> str:
        """A fresh path under ``tmp/`` to write a group before :meth:`publish` moves it."""
        return f"tmp/{uuid.uuid4().hex}"

    def publish(self, src: str, dst: str, *, replace: Callable[[dict | None], bool]) -> bool:
        """Move the group written at ``src`` to ``dst`` (paths relative to the store).

        On a local store the move is one ``rename``: a reader sees no group at ``dst`` or
        the complete one. When ``dst`` exists already (another writer was first),
        ``replace(attrs of dst)`` decides: False keeps it and discards ``src``; True moves
        the old one aside (renamed away, then removed) and retries. Returns whether
        ``src`` was published. On other filesystems (no atomic rename of a folder) the
        group is moved in place; readers still only count it once its marker is there.
        """
        src_full, dst_full = f"{self.root}/{src}", f"{self.root}/{dst}"
        local = _is_local(self.fs)
        for _ in range(5):
            if local:
                os.makedirs(os.path.dirname(dst_full), exist_ok=True)
                try:
                    os.rename(src_full, dst_full)
                    return True
                except OSError as e:
                    if e.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                        raise
            elif not self.fs.exists(dst_full):
                self.fs.mv(src_full, dst_full, recursive=True)
                return True
            try:
                old = self.group_attrs(dst, what=dst)
            except CorruptEntry:
                old = None
            if not replace(old):
                self.delete(src)
                return False
            aside = f"{self.root}/{self.temp_path()}"
            try:
                if local:
                    os.rename(dst_full, aside)
                else:
                    self.fs.mv(dst_full, aside, recursive=True)
            except FileNotFoundError:
                continue  # another writer moved it meanwhile: try again
            if local:
                shutil.rmtree(aside, ignore_errors=True)
            else:
                self.fs.rm(aside, recursive=True)
        self.delete(src)
        return False

    def size(self, path: str) -> int:
        """Bytes of the files under ``path`` (0 if absent)."""
        full = f"{self.root}/{path}"
        try:
            return int(sum(self.fs.du(full, total=False).values()))
        except FileNotFoundError:
            return 0

    def clear_tmp(self, older_than: _dt.timedelta) -> int:
        """Remove the groups left under ``tmp/`` by writers killed before they published
        (only those last modified longer than ``older_than`` ago); returns how many."""
        n = 0
        now = _dt.datetime.now(_dt.timezone.utc).timestamp()
        try:
            entries = self.fs.ls(f"{self.root}/tmp", detail=True)
        except FileNotFoundError:
            return 0
        for e in entries:
            mtime = e.get("mtime") or e.get("created")
            if hasattr(mtime, "timestamp"):
                mtime = mtime.timestamp()
            if mtime is not None and now - float(mtime) < older_than.total_seconds():
                continue
            name = e["name"].rstrip("/").rsplit("/", 1)[-1]
            if name != "zarr.json":
                self.delete(f"tmp/{name}")
                n += 1
        return n


def write_arrays(group: zarr.Group, arrays: Mapping[str, np.ndarray], *, what: str) -> list[str]:
    """Write each array of ``arrays`` into ``group`` (compressed); return the names written.

    An existing array of the same name is replaced. Everything is written in one
    concurrent pass (``create_hierarchy`` for the metadata documents, then every
    chunk): a stage output of 31 arrays costs ~80 ms of CPU instead of ~200 ms with
    one ``create_array`` call per array, which checks every parent group of the
    store path again for each array (README, Speed). The documents and chunks
    written are the same as that path wrote (a 0-d array stays 0-d).

    Parameters
    ----------
    group : zarr.Group
        Destination group (opened writable).
    arrays : mapping of str to array-like
        Plain numeric, boolean or fixed-width string arrays; object arrays are refused.
    what : str
        Owner of the arrays, for error messages (e.g. ``"image 0001"``).
    """
    data: dict[str, np.ndarray] = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not _ARRAY_RE.match(name):
            raise ValueError(f"{what}: array name must be letters, digits, '_', '-', '.', got {name!r}")
        a = np.asarray(value)
        if a.dtype == object:
            raise ValueError(f"{what}: array {name!r} has dtype object; store numbers or fixed-width strings")
        data[name] = np.ascontiguousarray(a) if a.ndim else a  # (ascontiguousarray makes 0-d 1-d)
    if data:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*does not have a Zarr V3 specification.*")
            sync(_write_all(group._async_group, data))
    return list(data)


def _chunks(a: np.ndarray):
    if a.ndim == 0 or a.nbytes > _SINGLE_CHUNK_BYTES:
        return "auto"
    return tuple(max(1, s) for s in a.shape)


#: Array metadata documents by (shape, dtype, chunks), as ``create_array`` makes them: making
#: one costs ~0.3 ms (a whole array on an in-memory store), and the stages write the same
#: few shapes for every image. The documents are immutable and carry no name.
_TEMPLATES: dict[tuple, Any] = {}
_MAX_TEMPLATES = 4096


async def _write_all(group, data: Mapping[str, np.ndarray]) -> None:
    """The metadata documents of every array, made as ``create_array`` makes them (on an
    in-memory store), then created together under ``group``, then every chunk written."""
    from zarr.api import asynchronous as zasync

    def kind(a: np.ndarray) -> tuple:
        return a.shape, a.dtype.str, _chunks(a)

    kinds = {name: kind(a) for name, a in data.items()}
    known = {k: _TEMPLATES[k] for k in kinds.values() if k in _TEMPLATES}  # before any await
    missing = {k: data[name] for name, k in kinds.items() if k not in known}
    if missing:
        mem = zarr.storage.MemoryStore()
        made = await asyncio.gather(*(
            zasync.create_array(mem, name=f"t{i}", shape=a.shape, dtype=a.dtype, chunks=_chunks(a),
                                compressors=_COMPRESSOR) for i, a in enumerate(missing.values())))
        new = {k: t.metadata for k, t in zip(missing, made)}
        if len(_TEMPLATES) + len(new) > _MAX_TEMPLATES:
            _TEMPLATES.clear()
        _TEMPLATES.update(new)
        known.update(new)
    nodes = {name: known[k] for name, k in kinds.items()}
    created = {key.rsplit("/", 1)[-1]: node
               async for key, node in group.create_hierarchy(nodes, overwrite=True)}
    # every chunk is written, even one equal to the fill value: a missing chunk is damage
    await asyncio.gather(*(created[name].with_config({"write_empty_chunks": True}).setitem(Ellipsis, a)
                           for name, a in data.items()))


def read_array(group: zarr.Group, name: str, *, what: str, image_id: str = "") -> np.ndarray:
    """Read one array of ``group`` in full.

    Raises
    ------
    EntryNotFound
        If the array does not exist.
    CorruptEntry
        If its metadata or a chunk cannot be decoded, or a chunk is missing.
    """
    try:
        arr = group[name]
    except KeyError:
        raise EntryNotFound(f"{what}: no array {name!r}") from None
    except Exception as e:  # bad metadata JSON etc.
        raise CorruptEntry(f"{what}: array {name!r} metadata is corrupt ({type(e).__name__}: {e})",
                           image_id=image_id, array=name) from None
    if not isinstance(arr, zarr.Array):
        raise EntryNotFound(f"{what}: {name!r} is a group, not an array")
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*does not have a Zarr V3 specification.*")
            data = arr[...]
    except Exception as e:
        raise CorruptEntry(f"{what}: array {name!r} has a corrupt chunk ({type(e).__name__}: {e})",
                           image_id=image_id, array=name) from None
    # Every chunk is written (write_empty_chunks), so a missing one is damage,
    # not a fill value.
    if arr.size and arr.nchunks_initialized < arr.nchunks:
        raise CorruptEntry(f"{what}: array {name!r} is missing "
                           f"{arr.nchunks - arr.nchunks_initialized} of {arr.nchunks} chunks",
                           image_id=image_id, array=name)
    return np.asarray(data)


def array_names(group: zarr.Group) -> list[str]:
    return sorted(group.array_keys())


def _is_local(fs: fsspec.AbstractFileSystem) -> bool:
    proto = fs.protocol if isinstance(fs.protocol, str) else fs.protocol[0]
    return proto in ("file", "local")
