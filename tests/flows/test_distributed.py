"""The evaluate flow on a real ``dask scheduler`` + two ``dask worker`` processes
(started here on 127.0.0.1, stopped by their PIDs), including losing a worker mid-run."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

import toy_stages
from helpers import kill_tree, markers, toy_dataset, wait_for

from flows.evaluate import evaluate_dataset
from storage import Workspace

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(address: str, env: dict, log) -> subprocess.Popen:
    # started outside the checkout, as a worker on another host would be: its spill
    # folder ("storage/") then sits on sys.path and must not shadow our package
    cwd = tempfile.mkdtemp(prefix="dask-worker-cwd-")
    return subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
                             "--no-dashboard", "--memory-limit", "1GiB", "--host", "127.0.0.1",
                             "--death-timeout", "30"], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=cwd)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``(address, [worker Popen, ...], env)`` of a scheduler with two workers."""
    from distributed import Client

    from flows.runtime import ensure_prefect_api

    ensure_prefect_api()  # the harness's URL, exported for the workers
    env = dict(os.environ)
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path_factory.mktemp("dask") / "dask.log", "wb")
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=log, stderr=subprocess.STDOUT)]
    try:
        wait_for(lambda: _connectable(port), 60, "the dask scheduler")
        workers = [_worker(address, env, log) for _ in range(2)]
        procs += workers
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        yield address, workers, env, log
    finally:
        for p in reversed(procs):
            kill_tree(p.pid)
        log.close()


def _connectable(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_evaluate_on_external_scheduler(cluster, tmp_path):
    address, workers, _, _ = cluster
    ws = Workspace(str(tmp_path / "ws"))
    toy_dataset(ws, "toy", 4)
    res = evaluate_dataset(dataset="toy", workspace=ws.url, stages=toy_stages.NAMES, scheduler=address,
                           run_id="d1")
    assert res["images_ok"] == 4 and res["stages_computed"] == 12
    pids = {o["pid"] for o in res["outcomes"]}
    assert pids <= {w.pid for w in workers} and len(pids) == 2  # ran on the two external workers
    ms = markers(ws, "d1", [f"img{i:03d}" for i in range(4)], toy_stages.NAMES)
    assert all(m and m["status"] == "ok" for m in ms.values())
    assert len([r for r in ws.read_metrics("d1").to_pylist() if r["family"] == "toy"]) == 4


def test_pipeline_on_external_scheduler(cluster, synth_ws):
    """The real stages over SynthRooms images on the external workers."""
    from helpers import FAST

    address, workers, _, _ = cluster
    res = evaluate_dataset(dataset="synthrooms", workspace=synth_ws.url, run_id="dreal", limit=2,
                           scheduler=address, configs=FAST)
    assert res["images_ok"] == 2 and res["images_failed"] == 0, res["outcomes"]
    assert {o["pid"] for o in res["outcomes"]} <= {w.pid for w in workers}
    ids = synth_ws.dataset("synthrooms").image_ids("test")[:2]
    ms = markers(synth_ws, "dreal", ids, res["stages"])
    assert all(m and m["status"] == "ok" for m in ms.values())
    fams = {(r["image_id"], r["family"]) for r in synth_ws.read_metrics("dreal").to_pylist()}
    assert all((i, f) in fams for i in ids for f in ("layout_label", "layout_depth", "occupancy", "segmentation"))


def test_worker_killed_mid_run(cluster, tmp_path):
    """One worker process is SIGKILLed while a stage runs on it: every image still
    completes, on the surviving worker, with one metric row per (image, metric)."""
    address, workers, env, log = cluster
    ws = Workspace(str(tmp_path / "ws"))
    n = 6
    toy_dataset(ws, "toy", n)
    import threading

    result = {}

    def go():
        result["res"] = evaluate_dataset(dataset="toy", workspace=ws.url, stages=toy_stages.NAMES,
                                         scheduler=address, run_id="d2",
                                         configs={"toy_post": {"sleep": 1.0}})

    ids = [f"img{i:03d}" for i in range(n)]
    t = threading.Thread(target=go)
    t.start()
    victim = workers[0]
    from distributed import Client

    with Client(address, timeout=30) as c:
        addr = {pid: a for a, pid in c.run(os.getpid).items()}[victim.pid]
        # kill it while it runs a task: a stage is in progress on it
        wait_for(lambda: len(c.processing(workers=[addr]).get(addr, ())) > 0
                 and sum(m is not None for m in markers(ws, "d2", ids, ["toy_pre"]).values()) >= 2,
                 60, "a task running on the victim worker")
        time.sleep(0.3)
        in_flight = len(c.processing(workers=[addr])[addr])
        kill_tree(victim.pid)
    assert in_flight > 0
    t.join(300)
    assert not t.is_alive(), "flow did not finish after the worker loss"
    res = result["res"]
    assert res["images_ok"] == n and res["images_failed"] == 0, res["outcomes"]
    ms = markers(ws, "d2", ids, toy_stages.NAMES)
    assert all(m and m["status"] == "ok" for m in ms.values())
    rows = ws.read_metrics("d2").to_pylist()
    keys = [(r["image_id"], r["method"], r["family"], r["metric"]) for r in rows]
    assert len(keys) == len(set(keys))
    assert sorted(r["image_id"] for r in rows if r["family"] == "toy") == ids
    # the work after the loss ran on the surviving worker
    pids = {o["pid"] for o in res["outcomes"]}
    assert workers[1].pid in pids
    # replace the lost worker for later tests in this module
    workers[0] = _worker(address, env, log)
