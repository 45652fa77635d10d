"""The generic stage machinery with small test stages: keys, markers, failures, re-processing."""

from __future__ import annotations

import numpy as np
import pytest

import toy_stages
from helpers import markers, toy_dataset

from flows.evaluate import evaluate_dataset
from storage import Workspace


@pytest.fixture()
def ws(tmp_path):
    return Workspace(str(tmp_path / "ws"))


def run(ws, **kw):
    kw.setdefault("stages", toy_stages.NAMES)
    kw.setdefault("workers", 2)
    return evaluate_dataset(dataset="toy", workspace=ws.url, **kw)


@pytest.mark.parametrize("granularity", ["image", "stage"])
def test_evaluate_writes_every_output_and_metric_row(ws, granularity):
    toy_dataset(ws, "toy", 4)
    res = run(ws, run_id="r1", granularity=granularity)
    ids = [f"img{i:03d}" for i in range(4)]
    assert res["images_ok"] == 4 and res["images_failed"] == 0
    assert res["stages_computed"] == 12 and res["stages_reused"] == 0
    ms = markers(ws, "r1", ids, toy_stages.NAMES)
    assert all(m is not None and m["status"] == "ok" for m in ms.values())
    # the stored arrays are what the stages compute
    frame = ws.dataset("toy").read_frame("img002")
    arrays, attrs = ws.stage("r1", "img002", "toy_post").read()
    np.testing.assert_allclose(arrays["shifted"], frame.depth, rtol=1e-6)
    tab = ws.read_metrics("r1").to_pylist()
    toy = {r["image_id"]: r for r in tab if r["family"] == "toy"}
    assert sorted(toy) == ids
    np.testing.assert_allclose(toy["img002"]["value"], frame.depth.mean(), rtol=1e-5)
    timing = [r for r in tab if r["family"] == "timing" and r["metric"] in toy_stages.NAMES]
    assert len(timing) == 12
    status = [r for r in tab if r["family"] == "status"]
    assert len(status) == 4 and all(r["value"] == 1.0 for r in status)
    runs = ws.read_runs().to_pylist()
    assert [r["run_id"] for r in runs] == ["r1"] and runs[0]["n_ok"] == 4 and runs[0]["n_failed"] == 0


def test_rerun_of_finished_run_computes_nothing_and_writes_no_duplicates(ws):
    toy_dataset(ws, "toy", 3)
    run(ws, run_id="r2")
    n_rows = ws.read_metrics("r2").num_rows
    res = run(ws, run_id="r2")
    assert res["stages_computed"] == 0 and res["stages_reused"] == 9
    assert res["images_skipped"] == 3
    assert ws.read_metrics("r2").num_rows == n_rows
    # the random draws are those of the generator seeded from (run seed, image, stage)
    import hashlib

    def u32(t):
        return int.from_bytes(hashlib.sha256(t.encode()).digest()[:4], "little")

    _, a1 = ws.stage("r2", "img001", "toy_pre").read()
    expected = np.random.default_rng([0, u32("img001"), u32("toy_pre")]).normal(size=3)
    np.testing.assert_allclose(a1["noise"], expected)


def test_config_change_recomputes_that_stage_and_downstream_only(ws):
    toy_dataset(ws, "toy", 3)
    run(ws, run_id="r3")
    before = markers(ws, "r3", ["img000"], toy_stages.NAMES)
    res = run(ws, run_id="r3", configs={"toy_post": {"offset": 2.0}})
    per = {(o["image_id"], o["stage"]): o for o in res["outcomes"]}
    for i in ("img000", "img001", "img002"):
        assert not per[(i, "toy_pre")]["computed"]
        assert per[(i, "toy_post")]["computed"] and per[(i, "toy_score")]["computed"]
    after = markers(ws, "r3", ["img000"], toy_stages.NAMES)
    assert after[("img000", "toy_pre")] == before[("img000", "toy_pre")]
    assert after[("img000", "toy_post")]["key"] != before[("img000", "toy_post")]["key"]
    arrays, _ = ws.stage("r3", "img000", "toy_post").read()
    frame = ws.dataset("toy").read_frame("img000")
    np.testing.assert_allclose(arrays["shifted"], frame.depth + 2.0, rtol=1e-6)
    # the metric rows follow (latest wins, one per image)
    toy = [r for r in ws.read_metrics("r3").to_pylist() if r["family"] == "toy"]
    assert len(toy) == 3
    m = {r["image_id"]: r["value"] for r in toy}
    np.testing.assert_allclose(m["img000"], frame.depth.mean() + 2.0, rtol=1e-5)


def test_rewritten_image_is_recomputed_even_with_the_same_attrs(ws):
    ds = toy_dataset(ws, "toy", 2)
    run(ws, run_id="r6")
    from helpers import toy_frame

    f = toy_frame(1)
    f.depth[:] = f.depth * 2.0  # new content, same attrs (split, camera, shape)
    before = ds.image_attrs("img001")
    ds.write_image("img001", f, split="test")
    assert ds.image_attrs("img001") == before
    res = run(ws, run_id="r6")
    computed = sorted((o["image_id"], o["stage"]) for o in res["outcomes"] if o["computed"])
    assert computed == [("img001", s) for s in sorted(toy_stages.NAMES)]
    arrays, _ = ws.stage("r6", "img001", "toy_post").read()
    np.testing.assert_allclose(arrays["shifted"], f.depth, rtol=1e-6)


def test_new_images_and_force(ws):
    ds = toy_dataset(ws, "toy", 2)
    run(ws, run_id="r4")
    from helpers import toy_frame

    ds.write_image("img002", toy_frame(2), split="test")
    res = run(ws, run_id="r4")
    computed = sorted((o["image_id"], o["stage"]) for o in res["outcomes"] if o["computed"])
    assert computed == [("img002", s) for s in sorted(toy_stages.NAMES)]
    res = run(ws, run_id="r4", force=["toy_post"])
    computed = {(o["image_id"], o["stage"]) for o in res["outcomes"] if o["computed"]}
    assert computed == {(f"img{i:03d}", s) for i in range(3) for s in ("toy_post", "toy_score")}


@pytest.mark.parametrize("granularity", ["image", "stage"])
def test_bad_input_fails_alone_with_its_message(ws, granularity):
    ds = toy_dataset(ws, "toy", 4, zero_depth={1})
    # corrupt one chunk of img002's depth
    import glob
    import os

    chunks = [p for p in glob.glob(os.path.join(ws.url, "store.zarr", "datasets", "toy", "img002", "depth", "**"),
                                   recursive=True) if os.path.isfile(p) and not p.endswith("zarr.json")]
    assert chunks, "no depth chunk file found"
    with open(chunks[0], "wb") as f:
        f.write(b"\x00garbage-not-zstd" * 7)
    res = run(ws, run_id="r5", granularity=granularity)
    assert res["images_failed"] == 2 and res["images_ok"] == 2
    st = res["statuses"]
    assert st["img000"] == "ok" and st["img003"] == "ok"
    errors = {r["image_id"]: r for r in ws.read_errors("r5").to_pylist()}
    assert sorted(errors) == ["img001", "img002"]
    assert "all zero" in errors["img001"]["message"] and errors["img001"]["stage"] == "toy_pre"
    assert "img002" in errors["img002"]["message"] and "depth" in errors["img002"]["message"]
    m = ws.stage("r5", "img001", "toy_pre").marker()
    assert m["status"] == "failed" and "all zero" in m["message"]
    assert ws.stage("r5", "img001", "toy_post").marker() is None  # downstream skipped
    outs = {(o["image_id"], o["stage"]): o for o in res["outcomes"]}
    assert outs[("img001", "toy_post")]["status"] == "skipped"
    status = {r["image_id"]: r["value"] for r in ws.read_metrics("r5").to_pylist() if r["family"] == "status"}
    assert status == {"img000": 1.0, "img001": 0.0, "img002": 0.0, "img003": 1.0}
    assert ws.stage("r5", "img003", "toy_score").marker()["status"] == "ok"


def _worker_env(dask_worker=None) -> dict:
    import os

    from scenelib.threads import native_threads

    env = {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    env["native_threads"] = native_threads()
    env["profile_callback"] = "profile" in dask_worker.periodic_callbacks
    cb = dask_worker.periodic_callbacks
    env["monitor_ms"] = cb["monitor"].callback_time
    env["tick_ms"] = cb["tick"].callback_time
    env["memory_monitor_ms"] = cb["memory_monitor"].callback_time
    env["disk_io"] = dask_worker.monitor.monitor_disk_io
    return env


def _frozen(dask_worker=None) -> tuple[int, int]:
    import gc
    import os

    return os.getpid(), gc.get_freeze_count()


def test_workers_freeze_their_heap_once_after_their_first_image_and_only_workers(ws):
    """tasks.run.settle_heap: a worker's full collections walked ~280 000 long-lived objects."""
    import gc

    from distributed import Client

    from flows.runtime import local_cluster
    from tasks.run import settle_heap

    toy_dataset(ws, "toy", 4)
    with Client(local_cluster(2)) as c:
        res = run(ws, run_id="heap")
        first = dict(c.run(_frozen).values())
        run(ws, run_id="heap", force=["toy_pre"])
        second = dict(c.run(_frozen).values())
    assert res["images_ok"] == 4
    ran = {o["pid"] for o in res["outcomes"] if o["computed"]}
    assert ran and ran <= set(first)
    assert all(first[pid] > 10_000 for pid in ran)  # modules, Prefect, Dask: frozen
    # once per process, not after every image (frozen objects still get freed: fewer)
    assert second.keys() == first.keys() and all(second[p] <= first[p] for p in first)
    # a process that is not a Dask worker (this one) is left alone
    assert settle_heap() is False and gc.get_freeze_count() == 0


def test_local_workers_get_one_thread_per_library_no_malloc_trim_threshold_and_quiet_monitors():
    """Dask's default MALLOC_TRIM_THRESHOLD_=65536 made the stages ~1.7x slower in a worker;
    Open3D's ray casting follows OMP_NUM_THREADS; the 10 ms stack sampler is off and the
    system / memory monitors sample less often (flows.runtime.WORKER_DASK_CONFIG)."""
    from distributed import Client

    from flows.runtime import local_cluster

    cluster = local_cluster(2)
    with Client(cluster) as c:
        envs = c.run(_worker_env)
    assert len(envs) == 2
    for env in envs.values():
        assert env == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                       "native_threads": 1, "profile_callback": False, "monitor_ms": 2000, "tick_ms": 500,
                       "memory_monitor_ms": 500, "disk_io": False}
