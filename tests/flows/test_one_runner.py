"""One image through ``scene3d parse``, ``evaluate --plain`` and the orchestrated flow:
the same stages with the same configs give the same outputs, stage by stage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from helpers import FAST

from flows.evaluate import evaluate_dataset
from service.frames import parse_frame
from service.runs import run_plain_evaluation
from tasks.cache import stored_form
from tasks.frame import MODEL_STAGES, plan, run_frame
from tasks.registry import get_stage

STAGES = MODEL_STAGES + ("scoring",)
INTERNAL = ("_summary", "_code_version")


def _same(a, b, where: str) -> None:
    """Stored forms ``(arrays, attrs)`` equal: arrays bit for bit (NaN = NaN), attrs as JSON."""
    (aa, am), (ba, bm) = a, b
    assert sorted(aa) == sorted(ba), f"{where}: arrays {sorted(aa)} vs {sorted(ba)}"
    for k in aa:
        x, y = np.asarray(aa[k]), np.asarray(ba[k])
        assert x.dtype == y.dtype and x.shape == y.shape, f"{where}/{k}: {x.dtype}{x.shape} vs {y.dtype}{y.shape}"
        assert np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"), f"{where}/{k} differs"
    am, bm = ({k: _untimed(v) if k == "rows" else v for k, v in m.items() if k not in INTERNAL} for m in (am, bm))
    assert am == bm, f"{where}: attrs differ"


def _untimed(rows: list) -> list:
    """Scoring's metric rows without its own timings (seconds differ between runs)."""
    return [r for r in rows if r.get("family") != "timing"]


def _rows(ws, run_id: str, image_id: str) -> dict:
    return {(r["method"], r["family"], r["metric"]): r["value"]
            for r in ws.read_metrics([run_id]).to_pylist()
            if r["image_id"] == image_id and r["family"] != "timing"}


@pytest.mark.slow
def test_parse_plain_and_flow_give_the_same_stage_outputs(synth_ws):
    ws = synth_ws
    ds = ws.dataset("synthrooms")
    image_id = ds.image_ids("test")[0]
    frame, gt = ds.read_frame(image_id), ds.read_gt(image_id)

    res = evaluate_dataset(dataset="synthrooms", workspace=ws.url, run_id="flow", image_ids=[image_id],
                           workers=1, configs=FAST)
    assert res["images_ok"] == 1, res["outcomes"]
    # the plain loop's runner: every stage of the flow (scoring and the evaluation stages too)
    stages, configs = plan(None, FAST)
    names = [s.name for s in stages]
    assert names == res["stages"] and set(STAGES) <= set(names)
    flow = {n: ws.stage("flow", image_id, n).read() for n in names}
    mem = run_frame(frame, stages, configs, workspace=ws, model_id="default", gt=gt)
    for n in names:
        _same(stored_form(*mem.results[n].to_store()), flow[n], f"run_frame vs flow: {n}")

    # parse: the model-producing stages with the same configs
    parsed = parse_frame(ds.read_frame(image_id), ws.url, "default",
                         overrides={k: v for k, v in FAST.items() if k in MODEL_STAGES})
    for n in MODEL_STAGES:
        _same(stored_form(*parsed.results[n].to_store()), flow[n], f"parse vs flow: {n}")
    assert set(parsed.seconds) == set(MODEL_STAGES)

    # evaluate --plain writes the flow's metric rows for the image (all but timings)
    summary = run_plain_evaluation(ws, "synthrooms", "test", ["ours_auto", "sensor", "bbox", "box_layout",
                                                              "gt_render"],
                                   run_id="plain", limit=1, overrides=FAST, echo=lambda *_: None)
    assert summary["ok"] == 1 and summary["failed"] == 0
    a, b = _rows(ws, "plain", image_id), _rows(ws, "flow", image_id)
    assert set(a) == set(b) and len(a) > 50
    bad = [k for k in a if not (a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])))]
    assert not bad, bad[:5]


def test_plan_applies_proposals_and_overrides():
    stages, configs = plan(["fitting"], {"regions": {"num_proposals": 7}}, "annotated")
    assert [s.name for s in stages] == ["preprocess", "regions", "retrieval", "fitting"]
    assert configs["regions"].num_proposals == 7 and configs["regions"].proposals == "annotated"
    with pytest.raises(ValueError, match="not in this run"):
        plan(["regions"], {"composition": {}})
    with pytest.raises(ValueError, match="--proposals"):
        plan(None, None, "gt")


def test_run_frame_needs_the_workspace_for_trained_stages():
    from helpers import toy_frame

    stages, configs = plan(["preprocess"])
    with pytest.raises(ValueError, match="needs trained models"):
        run_frame(toy_frame(0), stages, configs)


def test_preprocess_work_scale_follows_the_trained_width():
    from types import SimpleNamespace

    from helpers import toy_frame
    from tasks.preprocess import resolved_config

    cfg = get_stage("preprocess").make_config()
    frame = toy_frame(0)  # helpers' toy camera
    w = frame.camera.width
    assert resolved_config(frame, SimpleNamespace(report={"work_width": w // 2}), cfg).work_scale == 2
    assert resolved_config(frame, SimpleNamespace(report={}), cfg).work_scale == max(1, round(w / 160))
    fixed = get_stage("preprocess").make_config({"work_scale": 3})
    assert resolved_config(frame, SimpleNamespace(report={"work_width": 10}), fixed).work_scale == 3
