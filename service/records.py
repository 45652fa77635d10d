"""Run records: metric rows, the ``runs`` rows (one per attempt), manifest rows.

Pure shaping of the outcomes a flow collected; the writes go through storage.
"""

from __future__ import annotations

import json
import math
import uuid
from collections import defaultdict
from datetime import datetime, timezone
from typing import Any, Iterable

import pyarrow as pa

__all__ = ["RUN_STATUSES", "attempt_row", "format_duration", "headline_metrics", "image_status", "manifest_rows",
           "metric_rows", "new_attempt_id", "run_record", "runs_row", "utc_now"]

#: The ``status`` of an attempt in the runs table.
RUN_STATUSES = ("running", "completed", "failed", "interrupted")


def utc_now() -> datetime:
    return datetime.now(timezone.utc)


def image_status(outcomes: Iterable) -> dict[str, str]:
    """Per image: ``ok`` (all stages ok, something computed), ``skipped`` (all
    stages ok and up to date: nothing had to be computed) or ``failed``."""
    by: dict[str, list] = defaultdict(list)
    for o in outcomes:
        by[o.image_id].append(o)
    out = {}
    for image_id, os_ in by.items():
        if any(o.status != "ok" for o in os_):
            out[image_id] = "failed"
        elif any(o.computed for o in os_):
            out[image_id] = "ok"
        else:
            out[image_id] = "skipped"
    return out


def metric_rows(outcomes: list, *, run_id: str, dataset: str, split: str, config_hash: str,
                code_version: str, method: str) -> list[dict]:
    """Metric rows of a run from its stage outcomes.

    * the scoring stage's rows (``summary["rows"]``: method/family/metric/value/num/den);
    * ``timing``: seconds per stage (``metric`` = stage name) and ``peak_rss_mb``;
    * ``status``: ``ok`` 1/0 per image (the message is in the errors table).
    """
    created = utc_now().isoformat()
    base = dict(run_id=run_id, dataset=dataset, split=split, config_hash=config_hash,
                code_version=code_version, created_at=created)
    rows: list[dict] = []
    per_image: dict[str, list] = defaultdict(list)
    for o in outcomes:
        per_image[o.image_id].append(o)
    for image_id, os_ in sorted(per_image.items()):
        ok = all(o.status == "ok" for o in os_)
        rows.append(dict(base, image_id=image_id, method=method, family="status", metric="ok",
                         value=float(ok), num=float(ok), den=1.0))
        peak = 0.0
        for o in os_:
            if o.status == "ok":
                rows.append(dict(base, image_id=image_id, method=method, family="timing", metric=o.stage,
                                 value=float(o.seconds), num=float(o.seconds), den=1.0))
            peak = max(peak, float(o.peak_rss_mb or 0.0))
            for r in (o.summary or {}).get("rows", []) if o.status == "ok" else []:
                if r["family"] == "status" and r["method"] == method:
                    continue  # the pipeline's own status row (above) covers our method
                rows.append(dict(base, image_id=image_id, method=str(r["method"]), family=str(r["family"]),
                                 metric=str(r["metric"]), value=_f(r.get("value")), num=_f(r.get("num")),
                                 den=_f(r.get("den"))))
        if peak:
            rows.append(dict(base, image_id=image_id, method=method, family="timing", metric="peak_rss_mb",
                             value=peak, num=peak, den=1.0))
    return rows


def _f(x: Any) -> float:
    try:
        return float(x) if x is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


def headline_metrics(rows: list[dict]) -> list[dict]:
    """Pooled dataset figures per (method, family, metric): Σnum/Σden where the
    rows carry counts, else the mean of the per-image values (NaNs ignored)."""
    acc: dict[tuple, list] = defaultdict(lambda: [0.0, 0.0, 0.0, 0])
    for r in rows:
        if r["family"] in ("timing",):
            continue
        a = acc[(r["method"], r["family"], r["metric"])]
        num, den, val = r.get("num"), r.get("den"), r.get("value")
        if num is not None and den is not None and not (math.isnan(num) or math.isnan(den)):
            a[0] += num
            a[1] += den
        if val is not None and not math.isnan(val):
            a[2] += val
            a[3] += 1
    out = []
    for (method, family, metric), (num, den, vsum, n) in sorted(acc.items()):
        value = num / den if den > 0 else (vsum / n if n else math.nan)
        out.append({"method": method, "family": family, "metric": metric,
                    "value": round(value, 6) if not math.isnan(value) else None, "images": n})
    return out


def new_attempt_id(started_at: datetime) -> str:
    """A unique, time-sortable id of one attempt of a run: ``YYYYmmddTHHMMSS-<6 hex>``."""
    return f"{started_at:%Y%m%dT%H%M%S}-{uuid.uuid4().hex[:6]}"


def run_record(*, run_id: str, dataset: str, split: str, config: dict, code_version: str,
               started_at: datetime, finished_at: datetime, statuses: dict[str, str],
               outcomes: list, status: str, attempt: str = "", config_hash: str = "") -> dict:
    """The summary of one attempt of a run (what the flow returns; :func:`runs_row` makes
    its ``runs`` table row).

    ``images_ok`` + ``images_failed`` + ``images_skipped`` = ``images_total``,
    where skipped images were already complete (every stage reused).
    """
    return {
        "run_id": run_id, "attempt": attempt, "dataset": dataset, "split": split,
        "config": json.dumps(config, sort_keys=True), "config_hash": config_hash, "code_version": code_version,
        "started_at": started_at.isoformat(), "finished_at": finished_at.isoformat(),
        "seconds": (finished_at - started_at).total_seconds(),
        "status": status,
        "images_total": len(statuses),
        "images_ok": sum(v == "ok" for v in statuses.values()),
        "images_failed": sum(v == "failed" for v in statuses.values()),
        "images_skipped": sum(v == "skipped" for v in statuses.values()),
        "stages_computed": sum(o.status == "ok" and o.computed for o in outcomes),
        "stages_reused": sum(o.status == "ok" and not o.computed for o in outcomes),
        "stages_failed": sum(o.status == "failed" for o in outcomes),
        "stages_skipped": sum(o.status == "skipped" for o in outcomes),
    }


def runs_row(record: dict) -> dict:
    """The ``runs`` table row (storage schema) of a finished attempt, from its run record.

    ``n_ok`` counts the images without failure (computed now or reused), ``n_reused`` those
    whose every stage was reused.
    """
    started = datetime.fromisoformat(record["started_at"])
    ended = datetime.fromisoformat(record["finished_at"])
    return {"run_id": record["run_id"], "attempt": record.get("attempt") or None,
            "dataset": record["dataset"], "split": record["split"],
            "started_at": started, "ended_at": ended, "duration_s": (ended - started).total_seconds(),
            "n_ok": record["images_ok"] + record["images_skipped"], "n_failed": record["images_failed"],
            "n_reused": record["images_skipped"], "stages_computed": record["stages_computed"],
            "stages_reused": record["stages_reused"], "status": record["status"],
            "code_version": record["code_version"], "config_hash": record.get("config_hash", ""),
            "config_json": record["config"], "updated_at": utc_now()}


def attempt_row(*, run_id: str, attempt: str, dataset: str, split: str, started_at: datetime, status: str,
                code_version: str, config_hash: str, config: dict, ended_at: datetime | None = None,
                counts: dict | None = None) -> dict:
    """A ``runs`` table row of an attempt that has no run record: one starting (``running``)
    or one stopped before it finished (``interrupted`` / ``failed``, with ``ended_at``)."""
    if status not in RUN_STATUSES:
        raise ValueError(f"run status must be one of {', '.join(RUN_STATUSES)}, got {status!r}")
    row = {"run_id": run_id, "attempt": attempt, "dataset": dataset, "split": split, "started_at": started_at,
           "ended_at": ended_at, "duration_s": (ended_at - started_at).total_seconds() if ended_at else None,
           "status": status, "code_version": code_version, "config_hash": config_hash,
           "config_json": json.dumps(config, sort_keys=True), "updated_at": utc_now()}
    row.update(counts or {})
    return row


def manifest_rows(outcomes: Iterable, *, attempt: str) -> list[dict]:
    """The manifest rows of a run's outcomes: which stored output (key) each (image, stage)
    used, whether this attempt computed it; skipped stages have none."""
    return [{"image_id": o.image_id, "stage": o.stage, "key": o.key, "status": o.status,
             "computed": bool(o.computed), "attempt": attempt}
            for o in outcomes if o.key and o.status in ("ok", "failed")]


def format_duration(seconds: float | None) -> str:
    """``0.4s``, ``12s``, ``3m12s``, ``1h05m``; ``-`` for none."""
    if seconds is None or not math.isfinite(seconds):
        return "-"
    if seconds < 10:
        return f"{seconds:.1f}s"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def stage_seconds_history(ws, dataset: str, stages: list[str],
                          recent_runs: int = 20) -> dict[tuple[str, str], float]:
    """The latest measured seconds of each (image, stage) of ``dataset`` (``timing`` rows),
    for ordering work; {} when there are none.

    Only the metric partitions of the ``recent_runs`` latest runs of ``dataset`` in the runs
    table are read, so the cost stays bounded as a workspace collects runs (reading every
    partition took 0.5 s on 65 runs); when the runs table has no run of the dataset (rows
    written without run records), every partition is read.

    An ordering hint only: a metrics table that cannot be read gives {} (logged by the
    caller), never a failed run.
    """
    import pyarrow.compute as pc

    if not stages:
        return {}
    runs = ws.read_runs()
    if runs.num_rows:  # attempts still running (this one, or one killed) have written no timings
        runs = runs.filter(pc.and_(pc.equal(runs["dataset"], dataset),
                                   pc.invert(pc.fill_null(pc.equal(runs["status"], "running"), False))))
    run_ids = None
    if runs.num_rows:
        run_ids = list(dict.fromkeys(runs.sort_by([("started_at", "descending")])["run_id"].to_pylist()))[:recent_runs]
    t = ws.read_metrics(run_ids)
    if not t.num_rows:
        return {}
    t = t.filter(pc.and_(pc.and_(pc.equal(t["family"], "timing"), pc.equal(t["dataset"], dataset)),
                         pc.is_in(t["metric"], value_set=pa.array(list(stages), pa.string()))))
    out: dict[tuple[str, str], float] = {}
    for r in t.sort_by([("created_at", "ascending")]).select(["image_id", "metric", "value"]).to_pylist():
        if r["value"] is not None and math.isfinite(r["value"]):
            out[(r["image_id"], r["metric"])] = float(r["value"])  # later rows overwrite: latest wins
    return out
