"""Run records: metric rows, the ``runs`` row and the Prefect artifact of a run.

Pure shaping of the outcomes a flow collected; the writes go through storage.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from datetime import datetime, timezone
from typing import Any, Iterable

import pyarrow as pa

__all__ = ["headline_metrics", "image_status", "metric_rows", "run_record", "runs_row", "utc_now"]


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


def run_record(*, run_id: str, dataset: str, split: str, config: dict, code_version: str,
               started_at: datetime, finished_at: datetime, statuses: dict[str, str],
               outcomes: list, status: str) -> dict:
    """The ``runs`` table row of one run.

    ``images_ok`` + ``images_failed`` + ``images_skipped`` = ``images_total``,
    where skipped images were already complete (every stage reused).
    """
    return {
        "run_id": run_id, "dataset": dataset, "split": split,
        "config": json.dumps(config, sort_keys=True), "code_version": code_version,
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
    """The columns of the workspace ``runs`` table (storage schema) from a run record."""
    return {"run_id": record["run_id"], "dataset": record["dataset"], "split": record["split"],
            "config_json": record["config"], "code_version": record["code_version"],
            "started_at": record["started_at"], "ended_at": record["finished_at"],
            "n_ok": record["images_ok"], "n_failed": record["images_failed"],
            "n_skipped": record["images_skipped"], "status": record["status"]}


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
    runs = runs.filter(pc.equal(runs["dataset"], dataset)) if runs.num_rows else runs
    run_ids = None
    if runs.num_rows:
        run_ids = runs.sort_by([("started_at", "descending")])["run_id"].to_pylist()[:recent_runs]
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
