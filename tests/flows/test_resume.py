"""Crash and resume: the flow's process is SIGKILLed mid-run (with its workers);
the re-run computes exactly the (image, stage) pairs that had no valid output in the store."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import toy_stages
from helpers import kill_tree, stored_pairs, toy_dataset, wait_for

from flows.evaluate import evaluate_dataset
from storage import Workspace

HERE = Path(__file__).resolve().parent


def test_killed_flow_resumes_with_only_the_missing_pairs(tmp_path):
    from flows.runtime import ensure_prefect_api

    ensure_prefect_api()  # the child talks to the harness's API server
    ws = Workspace(str(tmp_path / "ws"))
    n = 6
    toy_dataset(ws, "toy", n)
    ids = [f"img{i:03d}" for i in range(n)]
    log = open(tmp_path / "child.log", "wb")
    child = subprocess.Popen([sys.executable, str(HERE / "drive_run.py"), ws.url, "c1", "2", "0.6"],
                             env=dict(os.environ), stdout=log, stderr=subprocess.STDOUT, cwd=str(tmp_path))
    try:
        def some_done():
            k = sum(stage == "toy_score" for _, stage in stored_pairs(ws))
            return 2 <= k < n
        wait_for(some_done, 120, "part of the run to finish", poll=0.02)
    finally:
        kill_tree(child.pid)
        log.close()
    assert child.wait(10) is not None
    before = {(i, s): None for i in ids for s in toy_stages.NAMES}
    valid = {p for p, m in stored_pairs(ws).items() if m["status"] == "ok"}  # what was written before the kill
    assert 0 < len(valid) < len(before), (len(valid), (tmp_path / "child.log").read_text()[-2000:])

    res = evaluate_dataset(dataset="toy", workspace=ws.url, run_id="c1", stages=toy_stages.NAMES,
                           workers=2, configs={"toy_post": {"sleep": 0.6}})
    computed = {(o["image_id"], o["stage"]) for o in res["outcomes"] if o["computed"]}
    reused = {(o["image_id"], o["stage"]) for o in res["outcomes"] if o["status"] == "ok" and not o["computed"]}
    assert computed == set(before) - valid
    assert reused == valid
    assert res["stages_computed"] == len(before) - len(valid)
    assert res["images_ok"] + res["images_skipped"] == n
    rows = ws.read_metrics("c1").to_pylist()
    keys = [(r["image_id"], r["method"], r["family"], r["metric"]) for r in rows]
    assert len(keys) == len(set(keys))
    assert sorted(r["image_id"] for r in rows if r["family"] == "toy") == ids
