"""The report's data: runs (latest attempt each), metric rows, per-run pooled figures, per-image values.

Metric rows of the reported runs are read with :meth:`Workspace.read_metrics` (deduplicated
by storage) and pooled by :func:`scenelib.evaluation.tables.summarize`. Trends over
many runs read the metric Parquet with DuckDB instead: one query per run sums each
(method, family, metric)'s ``num`` and ``den`` and averages its values, the
mergeable form of the same figures (``Σnum/Σden`` of sums is ``Σnum/Σden`` of the
rows; the mean of a per-image mean row is that mean), which ``summarize`` then pools
as usual. Those per-run sums are cached in the workspace, keyed by the run's
Parquet files, so a rebuild reads only the runs that changed.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Iterable

from scenelib.config import stable_hash

from .catalog import MEMORY_METRICS

__all__ = ["RunInfo", "ImageRow", "load_runs", "run_pools", "pipeline_method", "image_rows", "stage_names",
           "config_diff", "fscore"]


@dataclass
class RunInfo:
    """One run as the report needs it (the latest attempt; any column may be missing)."""

    run_id: str
    dataset: str | None = None
    split: str | None = None
    attempt: str | None = None
    started_at: _dt.datetime | None = None
    ended_at: _dt.datetime | None = None
    duration_s: float | None = None
    n_ok: int | None = None
    n_failed: int | None = None
    n_reused: int | None = None
    status: str | None = None
    code_version: str | None = None
    config_hash: str | None = None
    config: dict = field(default_factory=dict)

    @property
    def when(self) -> str:
        return self.started_at.strftime("%Y-%m-%d %H:%M") if self.started_at else ""


def _get(r: dict, k: str) -> Any:
    v = r.get(k)
    return None if (isinstance(v, float) and math.isnan(v)) else v


def _config_hash(config: dict) -> str:
    """The hash the evaluation writes into its metric rows: of the stages' configs."""
    return stable_hash(config.get("stages", config)) if config else ""


def load_runs(ws) -> dict[str, RunInfo]:
    """The runs table as ``{run_id: RunInfo}``, the latest attempt of each run.

    Works with one row per run or one per attempt (``attempt`` column); columns a
    table lacks are ``None``; ``config_hash`` is computed from ``config_json``
    when the table has no such column.
    """
    rows = ws.read_runs().to_pylist()
    best: dict[str, dict] = {}

    def rank(r: dict) -> tuple:
        # an attempt's start orders it; its last update breaks ties (old one-row-per-run tables)
        start = _get(r, "started_at")
        stamp = _get(r, "updated_at") or _get(r, "ended_at") or start
        return (start.timestamp() if start else 0.0, stamp.timestamp() if stamp else 0.0, str(_get(r, "attempt") or ""))

    for r in rows:
        rid = str(r.get("run_id"))
        if rid not in best or rank(r) >= rank(best[rid]):
            best[rid] = r
    out = {}
    for rid, r in best.items():
        try:
            config = json.loads(_get(r, "config_json") or "{}")
        except json.JSONDecodeError:
            config = {}
        started, ended = _get(r, "started_at"), _get(r, "ended_at")
        duration = _get(r, "duration_s")
        if duration is None and started and ended:
            duration = (ended - started).total_seconds()
        reused = _get(r, "n_reused")
        out[rid] = RunInfo(
            run_id=rid, dataset=_get(r, "dataset"), split=_get(r, "split"), attempt=_get(r, "attempt") or None,
            started_at=started, ended_at=ended, duration_s=duration, n_ok=_get(r, "n_ok"),
            n_failed=_get(r, "n_failed"), n_reused=reused if reused is not None else _get(r, "n_skipped"),
            status=_get(r, "status"), code_version=_get(r, "code_version"),
            config_hash=_get(r, "config_hash") or _config_hash(config), config=config)
    return out


# --------------------------------------------------------------------------- pooled figures per run
_CACHE = "reports/cache/pooled"
_POOL_SQL = """
with d as (
  select image_id, method, family, metric,
         arg_max(value, created_at) as value, arg_max(num, created_at) as num, arg_max(den, created_at) as den,
         max(created_at) as created_at, arg_max(dataset, created_at) as dataset,
         arg_max(code_version, created_at) as code_version, arg_max(config_hash, created_at) as config_hash
  from read_parquet($files, union_by_name = true)
  group by image_id, method, family, metric)
select method, family, metric,
       sum(case when isnan(num) then null else num end) as num,
       sum(case when isnan(den) then null else den end) as den,
       avg(case when isnan(value) then null else value end) as value,
       count(distinct image_id) as n_images,
       arg_max(dataset, created_at) as dataset, arg_max(code_version, created_at) as code_version,
       arg_max(config_hash, created_at) as config_hash, min(created_at) as first_at
from d group by method, family, metric
"""


def _partition_files(ws) -> dict[str, list[dict]]:
    """The committed metric Parquet files of every run: ``{run_id: [{name, size}, ...]}``."""
    root = f"{ws.root}/metrics"
    if not ws.fs.exists(root):
        return {}
    out: dict[str, list[dict]] = {}
    for d in ws.fs.ls(root, detail=False):
        base = d.rstrip("/").rsplit("/", 1)[-1]
        if not base.startswith("run_id="):
            continue
        files = [f for f in ws.fs.ls(d, detail=True) if f["name"].endswith(".parquet")
                 and not f["name"].rsplit("/", 1)[-1].startswith((".", "_"))]
        if files:
            out[base[len("run_id="):]] = sorted(({"name": f["name"], "size": int(f.get("size") or 0)}
                                                for f in files), key=lambda f: f["name"])
    return out


def _pool_run(ws, con, files: list[dict]) -> list[dict]:
    proto = ws.fs.protocol if isinstance(ws.fs.protocol, str) else ws.fs.protocol[0]
    paths = [f["name"] if proto in ("file", "local") else f"{proto}://{f['name']}" for f in files]
    rows = con.sql(_POOL_SQL, params={"files": paths}).to_arrow_table().to_pylist()
    for r in rows:
        r["first_at"] = r["first_at"].isoformat() if r["first_at"] else None
    return rows


def run_pools(ws, run_ids: Iterable[str] | None = None) -> dict[str, list[dict]]:
    """Per run: one summed row per (method, family, metric), ready for ``summarize``.

    Each row has ``num``/``den`` (sums, NaN skipped), ``value`` (mean of the
    non-NaN values), ``n_images`` and the latest ``dataset``, ``code_version``,
    ``config_hash`` and the first ``created_at`` (``first_at``, ISO) of its rows.
    """
    import duckdb
    import fsspec

    files = _partition_files(ws)
    wanted = set(files) if run_ids is None else set(run_ids) & set(files)
    out: dict[str, list[dict]] = {}
    con = None
    try:
        for rid in sorted(wanted):
            stamp = stable_hash(files[rid])
            cache = f"{ws.root}/{_CACHE}/{stable_hash(rid)}.json"
            if ws.fs.exists(cache):
                with ws.fs.open(cache, "r") as fh:
                    doc = json.load(fh)
                if doc.get("run_id") == rid and doc.get("files") == stamp:
                    out[rid] = doc["rows"]
                    continue
            if con is None:
                con = duckdb.connect()
                if not isinstance(ws.fs, fsspec.implementations.local.LocalFileSystem):
                    con.register_filesystem(ws.fs)
            rows = _pool_run(ws, con, files[rid])
            ws.fs.makedirs(f"{ws.root}/{_CACHE}", exist_ok=True)
            with ws.fs.open(cache, "w") as fh:
                json.dump({"run_id": rid, "files": stamp,
                           "rows": [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                                     for k, v in r.items()} for r in rows]}, fh)
            out[rid] = rows
    finally:
        if con is not None:
            con.close()
    return out


# --------------------------------------------------------------------------- per-image values
@functools.lru_cache(maxsize=1)
def _stage_names() -> tuple[str, ...]:
    from tasks.registry import default_stages, get_stage, order_stages

    return tuple(s.name for s in order_stages(get_stage(n) for n in default_stages()))


def stage_names() -> list[str]:
    """The pipeline's stages, inputs first (their names are the ``timing`` metrics of our method)."""
    return list(_stage_names())


def pipeline_method(rows: Iterable[dict]) -> str | None:
    """The run's own method (``ours_auto`` / ``ours_annotated``): the one with per-stage timings."""
    stages = set(stage_names())
    timed = {r["method"] for r in rows if r["family"] == "timing" and r["metric"] in stages}
    for m in ("ours_auto", "ours_annotated"):
        if m in timed:
            return m
    return sorted(timed)[0] if timed else None


def fscore(p: float | None, r: float | None) -> float:
    """Harmonic mean of precision and recall (NaN when either is missing or both are 0)."""
    if p is None or r is None or math.isnan(p) or math.isnan(r) or p + r <= 0:
        return math.nan
    return 2 * p * r / (p + r)


@dataclass
class ImageRow:
    """One image of a run: the drill-down table's columns."""

    image_id: str
    values: dict[str, float]            # column name → value (NaN: not scored)
    seconds: dict[str, float]           # stage → seconds
    peak_rss_mb: float
    status: str                         # "ok" | "failed" | "scored" (no status row)
    errors: list[tuple[str, str]]       # (stage, message)


#: the drill-down table's metric columns: name → (family, metric, higher is better)
IMAGE_COLUMNS: dict[str, tuple[str, str]] = {
    "layout err %": ("layout_label", "err_overall"),
    "layout depth err m": ("layout_depth", "err_overall"),
    "frame err °": ("frame", "err_deg"),
    "occupancy F": ("occupancy", "f"),
    "free-space F": ("freespace", "f"),
    "MeanCovW": ("segmentation", "mean_cov_weighted"),
    "proposal recall@0.5": ("proposals", "recall_iou50"),
    "retrieval top-1": ("retrieval", "top1_acc"),
}


def image_rows(rows: list[dict], errors: list[dict], method: str | None,
               retrieval_method: str = "cca:3d+sift") -> list[ImageRow]:
    """Per image of one run: our method's figures, stage seconds, memory, status and errors."""
    stages = set(stage_names())
    by_img: dict[str, dict[tuple[str, str, str], float]] = defaultdict(dict)
    for r in rows:
        v = r.get("value")
        by_img[r["image_id"]][(r["method"], r["family"], r["metric"])] = math.nan if v is None else float(v)
    errs: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for e in errors:
        errs[e["image_id"]].append((e["stage"], e["message"]))
    out = []
    for iid in sorted(set(by_img) | set(errs)):
        d = by_img.get(iid, {})
        vals = {}
        for col, (fam, met) in IMAGE_COLUMNS.items():
            m = retrieval_method if fam == "retrieval" else method
            if met == "f":
                vals[col] = fscore(d.get((m, fam, "precision")), d.get((m, fam, "recall")))
            else:
                v = d.get((m, fam, met), math.nan)
                vals[col] = v * 100 if fam == "layout_label" else v
        secs = {met: v for (m, fam, met), v in d.items() if m == method and fam == "timing" and met in stages}
        ok = d.get((method, "status", "ok"))
        status = "scored" if ok is None else ("ok" if ok >= 1 else "failed")
        if errs.get(iid) and status != "failed":
            status = "ok, with errors" if status == "ok" else "failed"
        out.append(ImageRow(iid, vals, secs, d.get((method, "timing", next(iter(MEMORY_METRICS))), math.nan),
                            status, errs.get(iid, [])))
    return out


# --------------------------------------------------------------------------- config differences
def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def config_diff(a: dict, b: dict) -> list[tuple[str, Any, Any]]:
    """``(dotted key, value in a, value in b)`` for every setting that differs (missing: None)."""
    fa, fb = _flatten(a), _flatten(b)
    return [(k, fa.get(k), fb.get(k)) for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k)]
