"""Shared helpers of the benchmark harness: machine description and timing rows.

Benchmarks write their figures as metric rows of family ``timing`` into the
workspace's metrics Parquet, so dashboards and `scene3d report`
see them beside accuracy figures.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import time
from contextlib import contextmanager

import psutil


def machine() -> str:
    """A one-line description of this machine (for the README)."""
    cpu = platform.processor() or platform.machine()
    mem = psutil.virtual_memory().total / 2**30
    return f"{os.cpu_count()} cores ({cpu}), {mem:.0f} GiB RAM, Python {platform.python_version()}"


def run_id(name: str) -> str:
    return f"bench-{name}-{_dt.datetime.now(_dt.timezone.utc):%Y%m%d-%H%M%S}"


@contextmanager
def timer(out: list):
    t = time.perf_counter()
    yield
    out.append(time.perf_counter() - t)


def peak_rss_mb() -> float:
    """Peak resident set size of this process, MiB."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def write_timing(workspace: str | None, run: str, rows: list[tuple[str, str, float]], *,
                 dataset: str = "bench", image_id: str = "", method: str = "bench") -> None:
    """Write (metric, unit-less value) rows of family ``timing``; silently skipped without storage."""
    from storage import Workspace

    import scenelib

    now = _dt.datetime.now(_dt.timezone.utc).isoformat()
    ws = Workspace(workspace)
    ws.write_metric_rows([
        {"run_id": run, "dataset": dataset, "split": "", "image_id": image_id or metric,
         "method": method, "family": "timing", "metric": metric, "value": float(v),
         "num": float(v), "den": 1.0, "config_hash": "", "code_version": scenelib.__version__,
         "created_at": now}
        for metric, _, v in rows], run_id=run)


def parse_cli_overrides(cls, items, flag: str) -> dict:
    """``FIELD=VALUE`` command-line items -> config fields of dataclass ``cls``, typed by field;
    a bad item ends the benchmark with one line naming ``flag`` and the field."""
    from scenelib.config import parse_field_text

    out = {}
    for item in items or []:
        k, _, v = item.partition("=")
        try:
            out[k] = parse_field_text(cls, k, v, where=f"{flag} {k}")
        except ValueError as e:
            raise SystemExit(str(e)) from None
    return out
