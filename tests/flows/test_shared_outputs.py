"""Stage outputs shared by runs: reuse across run ids, the run history, tidy Parquet, gc.

Toy stages on tiny frames (tests/flows/toy_stages.py); the real stages are in
test_runs_real.py.
"""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
from pathlib import Path

import duckdb
import pytest

import toy_stages
from helpers import toy_dataset, toy_frame, wait_for

from flows.evaluate import evaluate_dataset
from storage import Workspace

HERE = Path(__file__).resolve().parent
N_STAGES = len(toy_stages.NAMES)


@pytest.fixture()
def ws(tmp_path):
    return Workspace(str(tmp_path / "ws"))


def run(ws, run_id, **kw):
    kw.setdefault("stages", toy_stages.NAMES)
    kw.setdefault("workers", 2)
    return evaluate_dataset(dataset="toy", workspace=ws.url, run_id=run_id, **kw)


def attempts(ws, run_id):
    return sorted((r for r in ws.read_runs().to_pylist() if r["run_id"] == run_id), key=lambda r: r["started_at"])


def computed_pairs(ws, run_id):
    m = ws.read_manifest(run_id).to_pylist()
    return {(r["image_id"], r["stage"]) for r in m if r["computed"]}


def duckdb_count(ws) -> tuple[int, int]:
    """(rows in the metric files, distinct (run_id, image, method, family, metric)), by DuckDB."""
    pattern = os.path.join(ws.root, "metrics", "*", "*.parquet")
    src = f"read_parquet('{pattern}', hive_partitioning = true)"
    n = duckdb.sql(f"SELECT count(*) FROM {src}").fetchall()[0][0]
    d = duckdb.sql(f"SELECT count(*) FROM (SELECT DISTINCT run_id, image_id, method, family, metric FROM {src})"
                   ).fetchall()[0][0]
    return n, d


def test_a_new_run_id_reuses_every_output_and_a_config_change_recomputes_downstream(ws):
    toy_dataset(ws, "toy", 4)
    first = run(ws, "night-1")
    assert first["stages_computed"] == 4 * N_STAGES
    second = run(ws, "night-2")  # another id, same config: nothing to compute
    assert second["stages_computed"] == 0 and second["stages_reused"] == 4 * N_STAGES
    row = attempts(ws, "night-2")[-1]
    assert (row["status"], row["stages_computed"], row["stages_reused"], row["n_reused"], row["n_ok"]) == \
        ("completed", 0, 4 * N_STAGES, 4, 4)
    # both manifests name the same outputs; the store holds them once
    m1 = {(r["image_id"], r["stage"]): r["key"] for r in ws.read_manifest("night-1").to_pylist()}
    m2 = {(r["image_id"], r["stage"]): r["key"] for r in ws.read_manifest("night-2").to_pylist()}
    assert m1 == m2 and len(m1) == 4 * N_STAGES
    assert len(ws.list_outputs()) == 4 * N_STAGES
    assert computed_pairs(ws, "night-2") == set()
    # the second run's metrics equal the first's (read from the shared outputs)
    def vals(rid):
        return {(r["image_id"], r["metric"]): r["value"] for r in ws.read_metrics(rid).to_pylist()
                if r["family"] == "toy"}
    assert vals("night-1") == vals("night-2") and len(vals("night-2")) == 4
    third = run(ws, "night-3", configs={"toy_post": {"offset": 1.5}})
    row = attempts(ws, "night-3")[-1]
    ids = [f"img{i:03d}" for i in range(4)]
    assert row["stages_computed"] == 8 and row["stages_reused"] == 4
    assert computed_pairs(ws, "night-3") == {(i, s) for i in ids for s in ("toy_post", "toy_score")}
    assert third["stages_computed"] == 8
    assert len(ws.list_outputs()) == 4 * N_STAGES + 8


def test_added_images_are_the_only_work_of_the_next_run(ws):
    ds = toy_dataset(ws, "toy", 3)
    run(ws, "a")
    for i in (3, 4):
        ds.write_image(f"img{i:03d}", toy_frame(i), split="test")
    run(ws, "b")
    row = attempts(ws, "b")[-1]
    assert computed_pairs(ws, "b") == {(f"img{i:03d}", s) for i in (3, 4) for s in toy_stages.NAMES}
    assert (row["stages_computed"], row["stages_reused"], row["n_reused"], row["n_ok"]) == \
        (2 * N_STAGES, 3 * N_STAGES, 3, 5)


def test_rerun_writes_nothing_and_a_sigterm_attempt_is_recorded_interrupted(ws, tmp_path):
    from flows.runtime import ensure_prefect_api

    ensure_prefect_api()  # the child talks to the harness's API server
    n = 6
    toy_dataset(ws, "toy", n)
    log = open(tmp_path / "child.log", "wb")
    child = subprocess.Popen([sys.executable, str(HERE / "drive_run.py"), ws.url, "k1", "2", "0.6"],
                             env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT, cwd=str(tmp_path))
    try:
        def some_done():
            k = sum(1 for st, _ in ws.list_outputs() if st == "toy_score")
            return 2 <= k < n
        wait_for(some_done, 120, "part of the run to finish", poll=0.02)
        os.kill(child.pid, signal.SIGTERM)
        assert child.wait(60) == 128 + signal.SIGTERM
    finally:
        if child.poll() is None:
            from helpers import kill_tree

            kill_tree(child.pid)
        log.close()
    rows = attempts(ws, "k1")
    assert [r["status"] for r in rows] == ["interrupted"], (tmp_path / "child.log").read_text()[-3000:]
    assert rows[0]["ended_at"] is not None and rows[0]["duration_s"] > 0
    # the interrupted attempt's manifest names (some of) what it computed
    stored = len(ws.list_outputs())
    assert 0 < stored < n * N_STAGES

    res = run(ws, "k1", configs={"toy_post": {"sleep": 0.6}})  # resume
    assert res["stages_computed"] == n * N_STAGES - stored
    rows = attempts(ws, "k1")
    assert [r["status"] for r in rows] == ["interrupted", "completed"]
    assert rows[1]["attempt"] != rows[0]["attempt"] and rows[1]["stages_reused"] == stored
    files = sorted(glob.glob(os.path.join(ws.root, "metrics", "*", "*.parquet")))
    assert [os.path.basename(f) for f in files] == ["part-compacted.parquet"]
    before = {f: os.stat(f).st_mtime_ns for f in glob.glob(os.path.join(ws.root, "*", "run_id=k1", "*"))
              if "/runs/" not in f}
    run(ws, "k1", configs={"toy_post": {"sleep": 0.6}})  # a re-run: nothing recomputed ...
    after = {f: os.stat(f).st_mtime_ns for f in glob.glob(os.path.join(ws.root, "*", "run_id=k1", "*"))
             if "/runs/" not in f}
    assert after == before  # ... writes no metric, error or manifest file
    assert [r["status"] for r in attempts(ws, "k1")] == ["interrupted", "completed", "completed"]
    run(ws, "k2", configs={"toy_post": {"sleep": 0.6}})  # another run id, reusing everything
    n_rows, n_keys = duckdb_count(ws)
    assert n_rows == n_keys == ws.read_metrics().num_rows
    assert n_rows == len(ws.read_metrics("k1")) + len(ws.read_metrics("k2")) > 6 * 5


def test_gc_keeps_what_the_last_run_references_and_frees_the_rest(ws):
    toy_dataset(ws, "toy", 3)
    run(ws, "g1")
    run(ws, "g2")
    run(ws, "g3", configs={"toy_post": {"offset": 3.0}})
    last = {(r["stage"], r["key"]) for r in ws.read_manifest("g3").to_pylist()}
    old = set(ws.list_outputs()) - last
    assert len(old) == 6  # g1/g2's toy_post and toy_score
    dry = ws.collect_garbage(1, dry_run=True)
    assert set(dry.removed) == old and dry.removed_bytes > 0 and set(ws.list_outputs()) == last | old
    rep = ws.collect_garbage(1)
    assert rep.kept_runs == ["g3"] and set(rep.removed) == old and rep.removed_bytes == dry.removed_bytes
    assert set(ws.list_outputs()) == last
    assert run(ws, "g4", configs={"toy_post": {"offset": 3.0}})["stages_computed"] == 0
    assert ws.collect_garbage(None).removed == []  # every run kept: nothing goes


def test_gc_and_runs_commands(ws, capsys):
    from flows.cli import main

    toy_dataset(ws, "toy", 2)
    run(ws, "cmd-a-run-id-that-is-rather-long-for-a-table")
    run(ws, "cmd-b", configs={"toy_post": {"offset": 1.0}})
    assert main(["runs", "--workspace", ws.url]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert max(len(line) for line in lines) <= 100, out
    assert "cmd-a-run-id-that-is-rather-long-for-a-table" in out  # ids never cut
    assert sum(" completed " in line for line in lines) == 2
    assert main(["gc", "--keep-runs", "1", "--dry-run", "--workspace", ws.url]) == 0
    out = capsys.readouterr().out
    assert "would remove 4 stage outputs" in out and "(toy_post 2, toy_score 2)" in out
    assert len(ws.list_outputs()) == 2 * N_STAGES + 4
    assert main(["gc", "--keep-runs", "1", "--workspace", ws.url]) == 0
    assert "removed 4 stage outputs, freeing" in capsys.readouterr().out
    assert len(ws.list_outputs()) == 2 * N_STAGES


def test_a_workspace_of_the_per_run_layout_is_migrated_and_reused(ws):
    """Outputs under runs/<run>/<image>/<stage> (the layout before content addressing) move to
    the shared store on the next run, which computes nothing; the old run still reads."""
    import shutil

    toy_dataset(ws, "toy", 2)
    run(ws, "old")
    store = Path(ws.root) / "store.zarr"
    # rebuild the older layout from this run: one folder per (run, image, stage), no manifest
    for r in ws.read_manifest("old").to_pylist():
        dst = store / "runs" / "old" / r["image_id"] / r["stage"]
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(store / "outputs" / r["stage"] / r["key"]), str(dst))
    shutil.rmtree(Path(ws.root) / "manifests")
    ws = Workspace(ws.url)
    assert ws.list_outputs() == [] and ws.list_stage_runs() == ["old"]
    legacy = ws.stage("old", "img001", "toy_post").read()  # the old layout reads as is
    res = run(ws, "new")
    assert res["stages_computed"] == 0 and res["stages_reused"] == 2 * N_STAGES
    assert not (store / "runs").exists() and len(ws.list_outputs()) == 2 * N_STAGES
    migrated = ws.stage("old", "img001", "toy_post")
    assert migrated.path.startswith("outputs/toy_post/")
    assert migrated.read()[1] == legacy[1]


def test_an_attempt_whose_flow_raises_is_recorded_failed(ws, monkeypatch):
    import flows.evaluate as fe

    class Broken:
        def with_options(self, **kw):
            def run(*a, **k):
                raise RuntimeError("the cluster went away")
            return run

    toy_dataset(ws, "toy", 1)
    monkeypatch.setattr(fe, "evaluate_images", Broken())
    with pytest.raises(RuntimeError, match="cluster went away"):
        run(ws, "broken")
    rows = attempts(ws, "broken")
    assert [r["status"] for r in rows] == ["failed"] and rows[0]["ended_at"] is not None
    assert len(glob.glob(os.path.join(ws.root, "runs", "run_id=broken", "*.parquet"))) == 1
