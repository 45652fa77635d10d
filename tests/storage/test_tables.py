"""Parquet metric / run / error tables: atomic, idempotent, concurrent, DuckDB-readable."""

from __future__ import annotations

import concurrent.futures as cf
import datetime as dt
import glob
import multiprocessing as mp
import os

import duckdb
import pytest

from storage import Workspace


def _row(image_id: str, metric: str = "err_overall", value: float = 0.5, **kw) -> dict:
    r = {"dataset": "synthrooms", "split": "test", "image_id": image_id, "method": "ours_auto",
         "family": "layout_label", "metric": metric, "value": value, "num": value * 10, "den": 10.0,
         "config_hash": "abc", "code_version": "0.1.0"}
    r.update(kw)
    return r


def _files(ws, table="metrics"):
    return sorted(glob.glob(os.path.join(ws.root, table, "*", "*")))


def test_metric_rows_schema_and_duckdb(ws):
    n = ws.write_metric_rows([_row("0001"), _row("0002", value=0.25)], run_id="run-a")
    ws.write_metric_rows([_row("0001", value=0.75)], run_id="run-b")
    assert n == 2
    t = ws.read_metrics()
    assert t.column_names == ["run_id", "dataset", "split", "image_id", "method", "family", "metric",
                              "value", "num", "den", "config_hash", "code_version", "created_at"]
    assert t.num_rows == 3
    assert ws.read_metrics(["run-b"]).column("value").to_pylist() == [0.75]
    assert ws.read_metrics("run-a").column("image_id").to_pylist() == ["0001", "0002"]
    # DuckDB reads the hive-partitioned files directly.
    pattern = os.path.join(ws.root, "metrics", "*", "*.parquet")
    rows = duckdb.sql(f"select run_id, image_id, value from read_parquet('{pattern}', hive_partitioning=true) "
                      "order by run_id, image_id").fetchall()
    assert rows == [("run-a", "0001", 0.5), ("run-a", "0002", 0.25), ("run-b", "0001", 0.75)]
    # ws.query with the registered views; pooled figure = sum(num)/sum(den)
    q = ws.query("select run_id, sum(num)/sum(den) as pooled from metrics group by run_id order by run_id")
    assert q.to_pylist() == [{"run_id": "run-a", "pooled": 0.375}, {"run_id": "run-b", "pooled": 0.75}]


def test_idempotent_rewrite_and_compaction(ws):
    t0 = dt.datetime(2024, 1, 1, tzinfo=dt.timezone.utc)
    ws.write_metric_rows([_row("0001", value=0.1, created_at=t0), _row("0002", value=0.2, created_at=t0)],
                         run_id="r")
    # The same keys again (a resumed run re-scoring): newer created_at wins.
    ws.write_metric_rows([_row("0001", value=0.9, created_at=t0 + dt.timedelta(seconds=1))], run_id="r")
    ws.write_metric_rows([_row("0002", value=0.2, created_at=t0)], run_id="r")  # identical duplicate
    assert len(_files(ws)) == 3  # three files, nothing overwritten
    t = ws.read_metrics("r")
    assert t.num_rows == 2
    assert dict(zip(t.column("image_id").to_pylist(), t.column("value").to_pylist())) == {"0001": 0.9, "0002": 0.2}
    # other metrics of the same image are other keys
    ws.write_metric_rows([_row("0001", metric="err_visible", value=0.3)], run_id="r")
    assert ws.read_metrics("r").num_rows == 3
    assert ws.compact_metrics("r") == 3
    files = _files(ws)
    assert len(files) == 1 and files[0].endswith(".parquet")
    raw = duckdb.sql(f"select count(*) from read_parquet('{files[0]}')").fetchall()[0][0]
    assert raw == 3
    after = ws.read_metrics("r")
    assert sorted(zip(after.column("image_id").to_pylist(), after.column("metric").to_pylist(),
                      after.column("value").to_pylist())) == [
        ("0001", "err_overall", 0.9), ("0001", "err_visible", 0.3), ("0002", "err_overall", 0.2)]
    assert ws.compact_metrics("nothing-here") == 0


def test_atomic_write_leaves_no_partial_file(ws, monkeypatch):
    import pyarrow.parquet as pq

    ws.write_metric_rows([_row("0001")], run_id="r")
    real = pq.write_table

    def die_mid_write(table, where, **kw):
        where.write(b"PAR1 half a file")
        raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", die_mid_write)
    with pytest.raises(OSError, match="disk full"):
        ws.write_metric_rows([_row("0002")], run_id="r")
    monkeypatch.setattr(pq, "write_table", real)
    assert len(_files(ws)) == 1  # no temp file left, no partial .parquet visible
    assert ws.read_metrics().column("image_id").to_pylist() == ["0001"]
    pattern = os.path.join(ws.root, "metrics", "*", "*.parquet")
    assert duckdb.sql(f"select count(*) from read_parquet('{pattern}', hive_partitioning=true)").fetchall()[0][0] == 1


def test_bad_rows_rejected(ws):
    with pytest.raises(ValueError, match="lacks metric"):
        ws.write_metric_rows([{"image_id": "1", "method": "m", "family": "f", "value": 1.0}], run_id="r")
    with pytest.raises(ValueError, match="value must be a number"):
        ws.write_metric_rows([_row("1", value="high")], run_id="r")
    with pytest.raises(ValueError, match="unknown columns"):
        ws.write_metric_rows([_row("1", colour="red")], run_id="r")
    with pytest.raises(ValueError, match="written under"):
        ws.write_metric_rows([_row("1", run_id="other")], run_id="r")
    with pytest.raises(ValueError, match="run id"):
        ws.write_metric_rows([_row("1")], run_id="a/b")
    assert ws.write_metric_rows([], run_id="r") == 0
    assert ws.read_metrics().num_rows == 0 and _files(ws) == []


def _write_metrics(url: str, images: list[str]) -> int:
    w = Workspace(url)
    for iid in images:
        w.write_metric_rows([_row(iid), _row(iid, metric="err_visible")], run_id="conc")
        w.write_errors([{"image_id": iid, "stage": "layout", "message": f"boom {iid}"}], run_id="conc")
    return len(images)


def test_concurrent_metric_writers(ws):
    images = [f"{i:03d}" for i in range(24)]
    with cf.ProcessPoolExecutor(3, mp_context=mp.get_context("spawn")) as ex:
        assert sum(ex.map(_write_metrics, [ws.url] * 3, [images[0::3], images[1::3], images[2::3]])) == 24
    t = ws.read_metrics("conc")
    assert t.num_rows == 48
    assert sorted(set(t.column("image_id").to_pylist())) == images
    assert len(_files(ws)) == 24
    e = ws.read_errors()
    assert e.num_rows == 24 and set(e.column("message").to_pylist()) == {f"boom {i}" for i in images}


def test_run_records_latest_wins(ws):
    start = dt.datetime(2024, 5, 1, 12, tzinfo=dt.timezone.utc)
    ws.write_run_record({"run_id": "r1", "dataset": "synthrooms", "split": "test",
                         "config": {"layout": {"C": 1}}, "code_version": "0.1.0",
                         "started_at": start, "status": "running"})
    ws.write_run_record({"run_id": "r2", "dataset": "nyu", "status": "running", "started_at": start})
    ws.write_run_record({"run_id": "r1", "dataset": "synthrooms", "split": "test",
                         "config_json": '{"layout": {"C": 1}}', "code_version": "0.1.0",
                         "started_at": start, "ended_at": start + dt.timedelta(minutes=3),
                         "n_ok": 9, "n_failed": 1, "n_skipped": 0, "status": "done"})
    runs = ws.read_runs()
    assert runs.num_rows == 2
    r1 = [r for r in runs.to_pylist() if r["run_id"] == "r1"][0]
    assert r1["status"] == "done" and r1["n_ok"] == 9 and r1["n_failed"] == 1
    assert r1["config_json"] == '{"layout": {"C": 1}}'
    assert (r1["ended_at"] - r1["started_at"]).total_seconds() == 180
    q = ws.query("select run_id, status from runs order by run_id").to_pylist()
    assert q == [{"run_id": "r1", "status": "done"}, {"run_id": "r2", "status": "running"}]
    with pytest.raises(ValueError, match="run_id"):
        ws.write_run_record({"dataset": "x"})


def test_errors_table(ws):
    ws.write_errors([{"image_id": "0003", "stage": "fitting", "message": "no correspondences"}], run_id="r")
    ws.write_errors([{"image_id": "0003", "stage": "fitting", "message": "retry failed too"}], run_id="r")
    ws.write_errors([{"image_id": "0004", "stage": "load", "message": "CorruptEntry"}], run_id="s")
    e = ws.read_errors("r").to_pylist()
    assert len(e) == 1 and e[0]["message"] == "retry failed too"
    assert ws.read_errors().num_rows == 2
    out = ws.query("select e.image_id, e.stage from errors e order by image_id").to_pylist()
    assert out == [{"image_id": "0003", "stage": "fitting"}, {"image_id": "0004", "stage": "load"}]
    with pytest.raises(ValueError, match="lacks stage"):
        ws.write_errors([{"image_id": "1", "message": "x"}], run_id="r")
