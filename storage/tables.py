"""Parquet tables of the workspace: metric rows, run attempts, error rows, run manifests.

Each table is a Parquet dataset hive-partitioned by ``run_id``
(``<table>/run_id=<id>/part-<name>.parquet``). Two ways to write:

* :func:`write_rows` appends one new file with a unique name, written under a
  temporary name and renamed, so a reader never sees half a file and concurrent
  writers never overwrite each other. Re-writing a row with the same key appends
  a newer copy; readers keep the latest (``created_at`` / ``updated_at``).
* :func:`upsert` merges rows into the partition and leaves it *tidy*: one file
  (``part-compacted.parquet``) holding exactly one row per key. Rows equal to the
  stored ones (on the compared columns) change nothing, and an already tidy
  partition with nothing new is not touched. The new file replaces the old one by
  an atomic rename (a reader sees the old content or the new, never a mix); files
  appended before are removed after it (a crash in between leaves rows twice,
  which readers deduplicate and the next upsert or :func:`compact` removes).

The ``run_id`` column lives in the folder name only, so DuckDB's
``read_parquet('metrics/*/*.parquet', hive_partitioning=true)`` reads it back.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import uuid
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

__all__ = ["COMPACTED", "ERRORS", "MANIFESTS", "METRICS", "RUNS", "TableSpec", "compact", "partition_files",
           "partitions", "read_rows", "upsert", "write_rows"]

_TS = pa.timestamp("us", tz="UTC")
#: The one file of a tidy partition (see :func:`upsert`).
COMPACTED = "part-compacted.parquet"


@dataclass(frozen=True)
class TableSpec:
    """A table's schema (without ``run_id``), its dedup key and its 'latest' column."""

    name: str
    schema: pa.Schema
    required: tuple[str, ...]
    key: tuple[str, ...]
    order: str
    #: column -> the column an older schema stored it under (read when the new one is absent)
    renamed: tuple[tuple[str, str], ...] = ()

    @property
    def full_schema(self) -> pa.Schema:
        return pa.schema([pa.field("run_id", pa.string())] + list(self.schema))


METRICS = TableSpec(
    name="metrics",
    schema=pa.schema([
        ("dataset", pa.string()), ("split", pa.string()), ("image_id", pa.string()),
        ("method", pa.string()), ("family", pa.string()), ("metric", pa.string()),
        ("value", pa.float64()), ("num", pa.float64()), ("den", pa.float64()),
        ("config_hash", pa.string()), ("code_version", pa.string()), ("created_at", _TS),
    ]),
    required=("image_id", "method", "family", "metric", "value"),
    key=("run_id", "image_id", "method", "family", "metric"),
    order="created_at",
)

RUNS = TableSpec(
    name="runs",
    schema=pa.schema([
        ("attempt", pa.string()), ("dataset", pa.string()), ("split", pa.string()),
        ("started_at", _TS), ("ended_at", _TS), ("duration_s", pa.float64()),
        ("n_ok", pa.int64()), ("n_failed", pa.int64()), ("n_reused", pa.int64()),
        ("stages_computed", pa.int64()), ("stages_reused", pa.int64()),
        ("status", pa.string()), ("code_version", pa.string()), ("config_hash", pa.string()),
        ("config_json", pa.string()), ("updated_at", _TS),
    ]),
    required=(),
    key=("run_id", "attempt"),
    order="updated_at",
    renamed=(("n_reused", "n_skipped"),),  # the images whose every stage was reused
)

#: Which stage output each (image, stage) of a run used: the content-addressed key.
MANIFESTS = TableSpec(
    name="manifests",
    schema=pa.schema([
        ("image_id", pa.string()), ("stage", pa.string()), ("key", pa.string()), ("status", pa.string()),
        ("computed", pa.bool_()), ("attempt", pa.string()), ("created_at", _TS),
    ]),
    required=("image_id", "stage", "key"),
    key=("run_id", "image_id", "stage"),
    order="created_at",
)

ERRORS = TableSpec(
    name="errors",
    schema=pa.schema([
        ("image_id", pa.string()), ("stage", pa.string()), ("message", pa.string()),
        ("created_at", _TS),
    ]),
    required=("image_id", "stage", "message"),
    key=("run_id", "image_id", "stage"),
    order="created_at",
)


def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


def _ts(v: Any, field: str, default_now: bool) -> _dt.datetime | None:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return _now() if default_now else None
    if isinstance(v, str):
        try:
            v = _dt.datetime.fromisoformat(v)
        except ValueError:
            raise ValueError(f"{field} must be an ISO-8601 time, got {v!r}") from None
    if isinstance(v, np.datetime64):
        v = v.astype("datetime64[us]").astype(_dt.datetime)
    if not isinstance(v, _dt.datetime):
        raise ValueError(f"{field} must be a datetime or ISO-8601 string, got {v!r}")
    return v.replace(tzinfo=_dt.timezone.utc) if v.tzinfo is None else v.astimezone(_dt.timezone.utc)


def _coerce(spec: TableSpec, rows: Iterable[dict], run_id: str) -> pa.Table:
    """Rows (dicts) -> a table of ``spec.schema``, validating each row."""
    rows = list(rows)
    cols: dict[str, list] = {f.name: [] for f in spec.schema}
    for i, r in enumerate(rows):
        if not isinstance(r, dict):
            raise ValueError(f"{spec.name} row {i} must be a dict, got {type(r).__name__}")
        for new, old in spec.renamed:  # a row of the older schema
            if old in r:
                r = {k: v for k, v in r.items() if k != old}
                r.setdefault(new, rows[i][old])
        if "run_id" in r and r["run_id"] not in (None, run_id):
            raise ValueError(f"{spec.name} row {i} has run_id {r['run_id']!r}, written under {run_id!r}")
        missing = [k for k in spec.required if k not in r or r[k] is None]
        if missing:
            raise ValueError(f"{spec.name} row {i} lacks {', '.join(missing)} "
                             f"(needs {', '.join(spec.required)})")
        unknown = set(r) - set(cols) - {"run_id", "config"}
        if unknown:
            raise ValueError(f"{spec.name} row {i} has unknown columns {sorted(unknown)} "
                             f"(columns: run_id, {', '.join(cols)})")
        now_default = {"created_at", "updated_at"}
        for f in spec.schema:
            v = r.get(f.name)
            if f.name == "config_json" and v is None and "config" in r:
                v = r["config"]
            if f.name == "config_json" and v is not None and not isinstance(v, str):
                v = json.dumps(v, sort_keys=True, default=str)
            if pa.types.is_timestamp(f.type):
                v = _ts(v, f"{spec.name} row {i} {f.name}", f.name in now_default)
            elif pa.types.is_floating(f.type):
                if v is not None:
                    try:
                        v = float(v)
                    except (TypeError, ValueError):
                        raise ValueError(f"{spec.name} row {i} {f.name} must be a number, got {v!r}") from None
            elif pa.types.is_integer(f.type):
                v = None if v is None else int(v)
            elif pa.types.is_boolean(f.type):
                v = None if v is None else bool(v)
            else:
                v = "" if v is None else str(v)
            cols[f.name].append(v)
    return pa.table({k: pa.array(v, type=spec.schema.field(k).type) for k, v in cols.items()},
                    schema=spec.schema)


def _partition(root: str, run_id: str) -> str:
    return f"{root}/run_id={run_id}"


def write_rows(fs, root: str, spec: TableSpec, rows: list[dict], *, run_id: str) -> int:
    """Write ``rows`` as one new Parquet file in the partition of ``run_id``, atomically.

    Returns the number of rows written (0 writes nothing).
    """
    table = _coerce(spec, rows, run_id)
    if table.num_rows == 0:
        return 0
    part = _partition(root, run_id)
    fs.makedirs(part, exist_ok=True)
    name = f"part-{uuid.uuid4().hex}"
    tmp, final = f"{part}/.{name}.parquet.tmp", f"{part}/{name}.parquet"
    try:
        with fs.open(tmp, "wb") as fh:
            pq.write_table(table, fh, compression="zstd")
        fs.mv(tmp, final)
    finally:
        if fs.exists(tmp):
            fs.rm(tmp)
    return table.num_rows


def _files(fs, root: str, run_ids: list[str] | None) -> dict[str, list[str]]:
    """Committed Parquet files per run id."""
    if not fs.exists(root):
        return {}
    out: dict[str, list[str]] = {}
    for d in fs.ls(root, detail=False):
        base = d.rstrip("/").rsplit("/", 1)[-1]
        if not base.startswith("run_id="):
            continue
        rid = base[len("run_id="):]
        if run_ids is not None and rid not in run_ids:
            continue
        files = sorted(f for f in fs.ls(d, detail=False)
                       if f.endswith(".parquet") and not f.rsplit("/", 1)[-1].startswith((".", "_")))
        if files:
            out[rid] = files
    return out


def partitions(fs, root: str) -> list[str]:
    """Run ids with at least one committed file in the table at ``root``."""
    return sorted(_files(fs, root, None))


def partition_files(fs, root: str, run_id: str) -> list[tuple[str, int, float, int]]:
    """``(path, size, mtime, inode)`` of the committed files of one partition (sorted by path;
    empty if there are none): a file replaced by :func:`upsert` keeps its name, not its
    inode or mtime (the inode is 0 where the filesystem has none)."""
    part = _partition(root, run_id)
    try:
        entries = fs.ls(part, detail=True)
    except FileNotFoundError:
        return []
    out = []
    for e in entries:
        name = e["name"]
        if name.endswith(".parquet") and not name.rsplit("/", 1)[-1].startswith((".", "_")):
            mtime = e.get("mtime") or e.get("LastModified") or e.get("created") or 0
            out.append((name, int(e.get("size") or 0),
                        float(mtime.timestamp() if hasattr(mtime, "timestamp") else mtime), int(e.get("ino") or 0)))
    return sorted(out)


def _read_files(fs, spec: TableSpec, rid: str, files: list[str]) -> pa.Table:
    parts = []
    for f in files:
        with fs.open(f, "rb") as fh:
            t = pq.read_table(fh)
        # Files written by an older schema: add missing columns as nulls, order as the spec.
        cols = {}
        renamed = dict(spec.renamed)
        for fld in spec.schema:
            src = fld.name if fld.name in t.column_names else renamed.get(fld.name)
            cols[fld.name] = (t[src].cast(fld.type) if src in t.column_names
                              else pa.nulls(t.num_rows, fld.type))
        parts.append(pa.table(cols, schema=spec.schema))
    t = pa.concat_tables(parts) if parts else spec.schema.empty_table()
    return t.add_column(0, "run_id", pa.array([rid] * t.num_rows, pa.string()))


def dedup(table: pa.Table, spec: TableSpec) -> pa.Table:
    """Keep, per ``spec.key``, the row with the latest ``spec.order`` (later file wins ties)."""
    if table.num_rows == 0:
        return table
    n = table.num_rows
    # Rank rows: latest first; among equal times the one read last (later in the table) first.
    order_vals = table[spec.order].cast(pa.int64()).fill_null(np.iinfo(np.int64).min).to_numpy()
    rank = np.lexsort((-np.arange(n), -order_vals.astype(np.float64)))
    pos = np.empty(n, np.int64)
    pos[rank] = np.arange(n)
    t = table.append_column("__pos", pa.array(pos))
    best = t.group_by(list(spec.key)).aggregate([("__pos", "min")])["__pos_min"].to_numpy()
    keep = np.sort(rank[np.sort(best)])
    return table.take(pa.array(keep))


def read_rows(fs, root: str, spec: TableSpec, run_ids: list[str] | str | None) -> pa.Table:
    """All rows of the table (or of some runs), deduplicated, sorted by key."""
    if isinstance(run_ids, str):
        run_ids = [run_ids]
    for attempt in range(3):  # a concurrent compaction may delete a listed file
        try:
            files = _files(fs, root, run_ids)
            parts = [_read_files(fs, spec, rid, fl) for rid, fl in sorted(files.items())]
            break
        except FileNotFoundError:
            if attempt == 2:
                raise
    t = pa.concat_tables(parts) if parts else spec.full_schema.empty_table()
    t = dedup(t, spec)
    if t.num_rows:
        t = t.sort_by([(k, "ascending") for k in spec.key])
    return t


def _normal(v: Any) -> Any:
    """A value as compared by :func:`upsert` (NaN equal to NaN)."""
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    return v


def _replace_partition(fs, part: str, table: pa.Table, old_files: list[str]) -> None:
    """Write ``table`` as the partition's one file (atomic rename over the previous one),
    then remove the other ``old_files``."""
    final = f"{part}/{COMPACTED}"
    tmp = f"{part}/.{uuid.uuid4().hex}.parquet.tmp"
    fs.makedirs(part, exist_ok=True)
    try:
        with fs.open(tmp, "wb") as fh:
            pq.write_table(table, fh, compression="zstd")
        fs.mv(tmp, final)  # local: os.rename, which replaces the old file atomically
    finally:
        if fs.exists(tmp):
            fs.rm(tmp)
    for f in old_files:
        if f.rstrip("/").rsplit("/", 1)[-1] != COMPACTED:
            try:
                fs.rm(f)
            except FileNotFoundError:
                pass


def upsert(fs, root: str, spec: TableSpec, rows: list[dict], *, run_id: str,
           compare: tuple[str, ...]) -> int:
    """Merge ``rows`` into the partition of ``run_id`` and leave it tidy (one file, one row
    per key).

    A row whose key is stored with equal ``compare`` columns is left as stored (with its
    old ``created_at``); the others replace or add to the stored rows. Nothing is written
    when no row changes and the partition already is one file.

    Returns
    -------
    int
        Rows added or changed (0: the partition was left as it was, or only tidied).
    """
    new = _coerce(spec, rows, run_id)
    files = _files(fs, root, [run_id]).get(run_id, [])
    old = (dedup(_read_files(fs, spec, run_id, files), spec).drop(["run_id"]) if files
           else spec.schema.empty_table())
    key = [k for k in spec.key if k != "run_id"]

    def index(t: pa.Table) -> dict[tuple, tuple]:
        ks = list(zip(*(t[k].to_pylist() for k in key))) if t.num_rows else []
        cs = list(zip(*(t[c].to_pylist() for c in compare))) if t.num_rows else []
        return {k: tuple(_normal(v) for v in c) for k, c in zip(ks, cs)}

    stored = index(old)
    new = dedup(new.add_column(0, "run_id", pa.array([run_id] * new.num_rows, pa.string())), spec).drop(["run_id"])
    incoming = index(new)
    changed = [k not in stored or stored[k] != c for k, c in incoming.items()]
    n_changed = int(sum(changed))
    if n_changed == 0 and len(files) <= 1:
        return 0
    if n_changed:
        new_keys = set(k for k, ch in zip(incoming, changed) if ch)
        ks = list(zip(*(new[k].to_pylist() for k in key)))
        take = [i for i, k in enumerate(ks) if k in new_keys]
        merged = pa.concat_tables([old, new.take(pa.array(take, pa.int64()))])
        merged = dedup(merged.add_column(0, "run_id", pa.array([run_id] * merged.num_rows, pa.string())),
                       spec).drop(["run_id"])
    else:
        merged = old
    merged = merged.sort_by([(k, "ascending") for k in key]) if merged.num_rows else merged
    _replace_partition(fs, _partition(root, run_id), merged, files)
    return n_changed


def compact(fs, root: str, spec: TableSpec, run_id: str) -> int:
    """Rewrite the partition of ``run_id`` as one deduplicated file; return its row count.

    The compacted file replaces the partition's previous one by an atomic rename; the
    files listed at the start are removed after that (rows appended meanwhile by a
    concurrent writer stay in their own file).
    """
    files = _files(fs, root, [run_id]).get(run_id, [])
    if not files:
        return 0
    t = dedup(_read_files(fs, spec, run_id, files), spec).drop(["run_id"])
    key = [k for k in spec.key if k != "run_id"]
    t = t.sort_by([(k, "ascending") for k in key]) if t.num_rows else t
    if len(files) > 1 or files[0].rstrip("/").rsplit("/", 1)[-1] != COMPACTED:
        _replace_partition(fs, _partition(root, run_id), t, files)
    return t.num_rows
