"""The evaluate flow over small SynthRooms images with the real stages
(pre-processing, layout, scoring) on a 2-worker LocalCluster."""

from __future__ import annotations

import glob
import os

import numpy as np
import pytest

from helpers import FAST, markers

from flows.evaluate import evaluate_dataset
from storage import Workspace
from tasks.registry import registered

PIPELINE = ["preprocess", "layout", "regions", "retrieval", "fitting", "composition", "scoring"]


def fast(**more):
    out = {k: dict(v) for k, v in FAST.items()}
    for k, v in more.items():
        out.setdefault(k, {}).update(v)
    return out


@pytest.fixture()
def ws(synth_ws):
    return synth_ws


def test_every_pipeline_stage_is_registered():
    from tasks.registry import missing_stages, order_stages

    from tasks.registry import default_stages

    names = [s.name for s in order_stages(registered()[n] for n in default_stages())]
    assert not any(n.startswith("toy_") for n in names)
    assert missing_stages() == []
    assert [n for n in names if n in PIPELINE] == PIPELINE  # in pipeline order


def test_end_to_end_writes_every_stage_output_and_metric_row(ws):
    ds = ws.dataset("synthrooms")
    ids = ds.image_ids("test")[:3]
    assert len(ids) == 3
    res = evaluate_dataset(dataset="synthrooms", workspace=ws.url, run_id="e2e", limit=3, workers=2,
                           configs=fast())
    STAGES = res["stages"]
    assert set(PIPELINE) <= set(STAGES)
    assert res["images_ok"] == 3 and res["images_failed"] == 0, res["outcomes"]
    ms = markers(ws, "e2e", ids, STAGES)
    assert all(m is not None and m["status"] == "ok" for m in ms.values())
    # every stage's Zarr output is there and decodes to its result type
    from scenelib.layout import LayoutProposals
    from scenelib.preprocess import Preprocessed

    for i in ids:
        pre = Preprocessed.from_store(*ws.stage("e2e", i, "preprocess").read())
        assert pre.superpixels.shape == (30, 40)  # 160x120 at work scale 4
        lay = LayoutProposals.from_store(*ws.stage("e2e", i, "layout").read())
        assert lay.camera == ds.read_frame(i).camera
        arrays, attrs = ws.stage("e2e", i, "scoring").read()
        assert attrs["rows"]
    rows = ws.read_metrics("e2e").to_pylist()
    got = {(r["image_id"], r["method"], r["family"], r["metric"]) for r in rows}
    assert len(got) == len(rows)  # no duplicates
    for i in ids:
        for m in ("ours_auto", "ours_layout", "box_layout"):
            for metric in ("err_overall", "err_occluded", "err_visible"):
                assert (i, m, "layout_label", metric) in got and (i, m, "layout_depth", metric) in got
        assert (i, "visible_labeler", "layout_label", "err_overall") in got
        assert (i, "visible_labeler", "layout_depth", "err_overall") not in got  # labels only
        assert (i, "ours_auto", "frame", "err_deg") in got and (i, "ours_layout", "frame", "err_deg") in got
        assert (i, "sensor", "freespace", "recall") in got and (i, "bbox", "occupancy", "recall") in got
        for s in STAGES:
            assert (i, "ours_auto", "timing", s) in got
        assert (i, "ours_auto", "status", "ok") in got
    by = {(r["image_id"], r["method"], r["family"], r["metric"]): r for r in rows}
    # gt_render is the upper bound: its layout error is exactly zero
    assert all(by[(i, "gt_render", "layout_label", "err_overall")]["value"] == 0 for i in ids)
    runs = {r["run_id"]: r for r in ws.read_runs().to_pylist()}
    assert runs["e2e"]["n_ok"] == 3 and runs["e2e"]["dataset"] == "synthrooms"
    # the headline pools num/den over the images
    head = {(h["method"], h["family"], h["metric"]): h["value"] for h in res["headline"]}
    sel = [by[(i, "ours_auto", "layout_label", "err_overall")] for i in ids]
    assert head[("ours_auto", "layout_label", "err_overall")] == pytest.approx(
        sum(r["num"] for r in sel) / sum(r["den"] for r in sel), abs=1e-6)


def test_config_change_reprocesses_that_stage_and_downstream_only(ws):
    common = dict(dataset="synthrooms", workspace=ws.url, run_id="cfg", limit=2, workers=2)
    STAGES = evaluate_dataset(**common, configs=fast())["stages"]
    ids = ws.dataset("synthrooms").image_ids("test")[:2]
    before = markers(ws, "cfg", ids, STAGES)
    res = evaluate_dataset(**common, configs=fast(layout={"nms_dist": 0.3}))
    computed = {(o["image_id"], o["stage"]) for o in res["outcomes"] if o["computed"]}
    # layout and what depends on it: composition (uses the layout surfaces) and scoring
    assert computed == {(i, s) for i in ids for s in ("layout", "composition", "scoring")}
    after = markers(ws, "cfg", ids, STAGES)
    for i in ids:
        for s in set(STAGES) - {"layout", "composition", "scoring"}:
            assert after[(i, s)] == before[(i, s)]  # untouched, same write time
        assert after[(i, "layout")]["key"] != before[(i, "layout")]["key"]
        assert after[(i, "scoring")]["key"] != before[(i, "scoring")]["key"]
    # and a scoring-only change touches scoring only
    res = evaluate_dataset(**common, configs=fast(layout={"nms_dist": 0.3}, scoring={"baselines": ["sensor"]}))
    computed = {(o["image_id"], o["stage"]) for o in res["outcomes"] if o["computed"]}
    assert computed == {(i, "scoring") for i in ids}


def test_bad_frames_fail_alone(ws):
    """An all-zero depth frame and a frame with a corrupt depth chunk each fail
    with a recorded message; the other images finish."""
    ds = ws.dataset("synthrooms")
    ids = ds.image_ids("test")[:4]
    zero, corrupt = ids[1], ids[2]
    f = ds.read_frame(zero)
    f.depth[:] = 0
    f.depth_raw = None
    ds.write_image(zero, f, split="test", gt=ds.read_gt(zero))
    chunks = [p for p in glob.glob(os.path.join(ws.url, "store.zarr", "datasets", "synthrooms", corrupt, "depth", "**"),
                                   recursive=True) if os.path.isfile(p) and not p.endswith("zarr.json")]
    assert chunks
    with open(chunks[0], "wb") as fh:
        fh.write(b"not a zstd frame" * 5)
    res = evaluate_dataset(dataset="synthrooms", workspace=ws.url, run_id="bad", limit=4, workers=2,
                           configs=fast())
    assert res["statuses"] == {ids[0]: "ok", zero: "failed", corrupt: "failed", ids[3]: "ok"}
    errors = {r["image_id"]: r for r in ws.read_errors("bad").to_pylist()}
    assert set(errors) == {zero, corrupt}
    assert errors[zero]["stage"] == "preprocess" and "all zero" in errors[zero]["message"]
    assert "depth" in errors[corrupt]["message"] and corrupt in errors[corrupt]["message"]
    for i in (ids[0], ids[3]):
        assert ws.stage("bad", i, "scoring").marker()["status"] == "ok"
    assert ws.stage("bad", zero, "layout").marker() is None
    rows = ws.read_metrics("bad").to_pylist()
    status = {r["image_id"]: r["value"] for r in rows if r["family"] == "status" and r["method"] == "ours_auto"}
    assert status == {ids[0]: 1.0, zero: 0.0, corrupt: 0.0, ids[3]: 1.0}
    assert {r["image_id"] for r in rows if r["family"] == "layout_label"} == {ids[0], ids[3]}
