"""Content-addressed stage outputs (atomic publication, concurrent writers of one key),
tidy Parquet partitions and the runs table's attempts (and its rows of older workspaces)."""

from __future__ import annotations

import concurrent.futures as cf
import datetime as dt
import glob
import multiprocessing as mp
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from storage import Workspace


def _write_same_key(url: str, who: int, n: int) -> list[bool]:
    """Write the output of one key ``n`` times, as writer ``who`` (its arrays say who)."""
    ws = Workspace(url)
    out = ws.output("fitting", "k" * 24)
    done = []
    for _ in range(n):
        out.write({"who": np.full((64, 64), who, np.int32), "big": np.full((256, 256), who, np.float32)},
                  {"who": who}, key="k" * 24, seconds=0.1)
        done.append(out.is_done("k" * 24))
    return done


@pytest.mark.parametrize("kind", ["threads", "processes"])
def test_concurrent_writers_of_one_key_leave_one_complete_output(ws, kind):
    pool = (cf.ThreadPoolExecutor(4) if kind == "threads"
            else cf.ProcessPoolExecutor(3, mp_context=mp.get_context("spawn")))
    with pool as ex:
        results = list(ex.map(_write_same_key, [ws.url] * 3, [1, 2, 3], [8] * 3))
    assert all(all(r) for r in results)  # after every write, a complete output was there
    arrays, attrs = ws.output("fitting", "k" * 24).read()
    who = attrs["who"]
    assert who in (1, 2, 3)
    assert (arrays["who"] == who).all() and (arrays["big"] == who).all()  # one writer's, not a mix
    assert ws.list_outputs() == [("fitting", "k" * 24)]
    assert os.listdir(os.path.join(ws.root, "store.zarr", "tmp")) in ([], ["zarr.json"])  # no copies left


def test_an_ok_output_is_kept_and_a_failed_one_replaced(ws):
    out = ws.output("layout", "a" * 24)
    out.write_failure("a" * 24, "no floor")
    assert out.marker()["status"] == "failed"
    out.write({"x": np.arange(3)}, {"n": 3}, key="a" * 24, seconds=0.0)
    assert out.marker()["status"] == "ok"
    out.write_failure("a" * 24, "a later failure")  # an equivalent ok output stays
    assert out.marker()["status"] == "ok" and out.read()[1] == {"n": 3}
    first = out.marker()["written_at"]
    out.write({"x": np.arange(3)}, {"n": 3}, key="a" * 24, seconds=0.0)  # the first one wins
    assert out.marker()["written_at"] == first
    with pytest.raises(ValueError, match="stage key"):
        ws.output("layout", "../x")


def _metric(image_id: str, value: float, **kw) -> dict:
    r = {"dataset": "d", "split": "test", "image_id": image_id, "method": "m", "family": "f",
         "metric": "x", "value": value, "num": value, "den": 1.0, "config_hash": "c", "code_version": "v"}
    r.update(kw)
    return r


def _files(ws, table="metrics", run="r"):
    return sorted(glob.glob(os.path.join(ws.root, table, f"run_id={run}", "*")))


def test_merge_leaves_one_file_one_row_per_key_and_writes_nothing_when_equal(ws):
    assert ws.merge_metric_rows([_metric("1", 0.5), _metric("2", float("nan"))], run_id="r") == 2
    files = _files(ws)
    assert [os.path.basename(f) for f in files] == ["part-compacted.parquet"]
    stamp = os.stat(files[0]).st_mtime_ns
    # the same rows again (a re-run that recomputed nothing; NaN equals NaN): nothing written
    assert ws.merge_metric_rows([_metric("2", float("nan")), _metric("1", 0.5)], run_id="r") == 0
    assert os.stat(files[0]).st_mtime_ns == stamp
    assert ws.merge_metric_rows([_metric("1", 0.75), _metric("3", 1.0)], run_id="r") == 2
    t = ws.read_metrics("r").to_pylist()
    assert [(r["image_id"], r["value"]) for r in t][::2] == [("1", 0.75), ("3", 1.0)] and len(t) == 3
    # appended files (a plain run, an older workspace) are folded in by the next merge
    ws.write_metric_rows([_metric("4", 2.0)], run_id="r")
    ws.write_metric_rows([_metric("4", 2.0)], run_id="r")
    assert len(_files(ws)) == 3
    assert ws.merge_metric_rows([], run_id="r") == 0
    assert [os.path.basename(f) for f in _files(ws)] == ["part-compacted.parquet"]
    assert pq.read_table(_files(ws)[0]).num_rows == 4 == ws.read_metrics("r").num_rows
    assert ws.compact_metrics("r") == 4 and len(_files(ws)) == 1


def test_a_crash_between_rename_and_cleanup_is_tidied_by_the_next_merge(ws, monkeypatch):
    from storage import tables

    ws.write_metric_rows([_metric("1", 0.5)], run_id="r")
    real_rm = ws.fs.rm

    def crash(path, *a, **k):
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(ws.fs, "rm", crash)
    with pytest.raises(KeyboardInterrupt):
        ws.merge_metric_rows([_metric("2", 0.25)], run_id="r")
    monkeypatch.setattr(ws.fs, "rm", real_rm)
    assert len(_files(ws)) == 2  # the new file is in place; the old one was not removed yet
    assert ws.read_metrics("r").num_rows == 2  # readers see each key once
    assert ws.merge_metric_rows([], run_id="r") == 0
    assert [os.path.basename(f) for f in _files(ws)] == [tables.COMPACTED]
    assert pq.read_table(_files(ws)[0]).num_rows == 2


def test_runs_table_one_row_per_attempt_and_older_rows_read(ws):
    t0 = dt.datetime(2026, 12, 1, 2, tzinfo=dt.timezone.utc)
    # a row of an older workspace: one per run, no attempt, n_skipped
    old = pa.table({"dataset": ["d"], "split": ["test"], "config_json": ["{}"], "code_version": ["0.3"],
                    "started_at": pa.array([t0], pa.timestamp("us", tz="UTC")),
                    "ended_at": pa.array([t0 + dt.timedelta(minutes=2)], pa.timestamp("us", tz="UTC")),
                    "n_ok": [3], "n_failed": [0], "n_skipped": [2], "status": ["completed_with_failures"],
                    "updated_at": pa.array([t0], pa.timestamp("us", tz="UTC"))})
    os.makedirs(os.path.join(ws.root, "runs", "run_id=old"))
    pq.write_table(old, os.path.join(ws.root, "runs", "run_id=old", "part-x.parquet"))
    for k, status in enumerate(["interrupted", "completed"]):
        start = t0 + dt.timedelta(hours=k + 1)
        ws.write_run_record({"run_id": "new", "attempt": f"a{k}", "status": "running", "started_at": start})
        ws.write_run_record({"run_id": "new", "attempt": f"a{k}", "status": status, "started_at": start,
                             "ended_at": start + dt.timedelta(seconds=192), "duration_s": 192.0,
                             "n_ok": 4, "n_failed": 0, "n_reused": 1, "stages_computed": 9,
                             "stages_reused": 27})
    rows = ws.read_runs().to_pylist()
    assert [(r["run_id"], r["attempt"], r["status"]) for r in rows] == [
        ("new", "a0", "interrupted"), ("new", "a1", "completed"), ("old", None, "completed_with_failures")]
    o = rows[2]
    assert o["n_reused"] == 2 and o["duration_s"] is None and o["stages_computed"] is None
    assert o["attempt"] is None and o["config_hash"] is None  # columns the old rows lack: null
    assert ws.compact_runs("new") == 2 and len(_files(ws, "runs", "new")) == 1
    assert rows[0]["duration_s"] == 192.0


def test_a_run_reads_the_output_its_manifest_names_now(ws):
    """Workspace.stage follows the manifest, also after the manifest's one file is replaced."""
    for key, value in (("a" * 24, 1), ("b" * 24, 2)):
        ws.output("layout", key, "0001").write({"v": np.array([value])}, {}, key=key, seconds=0.0)
    ws.write_manifest_rows([{"image_id": "0001", "stage": "layout", "key": "a" * 24, "status": "ok"}],
                           run_id="r", tidy=True)
    assert ws.stage("r", "0001", "layout").read_array("v").tolist() == [1]
    ws.write_manifest_rows([{"image_id": "0001", "stage": "layout", "key": "b" * 24, "status": "ok"}],
                           run_id="r", tidy=True)
    st = ws.stage("r", "0001", "layout")
    assert st.read_array("v").tolist() == [2] and st.marker()["image_id"] == "0001"
    assert ws.stage("r", "0002", "layout").marker() is None  # not in the manifest: the old-layout slot
