"""The object stages (regions, retrieval, retrieval_eval, fitting, composition) registered
in ``tasks`` and run through ``tasks.run.execute_stage`` on tiny SynthRooms frames, in
auto and annotated mode; scoring scores the composed full model."""

from __future__ import annotations

import numpy as np
import pytest

from scenelib.objects_pipeline import RetrievalEval, Retrievals
from scenelib.composition import Composition
from scenelib.fitting import FitResults
from scenelib.regions import RegionProposals
from scenelib.training_objects import METHODS, ObjectTrainConfig, train_object_models

OBJECT_STAGES = ("regions", "proposals_eval", "retrieval", "retrieval_eval", "fitting", "composition")


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    from scenelib.synth import SynthConfig, generate_scene, image_id_of
    from scenelib.training import train_models
    from storage import Workspace

    ws = Workspace(str(tmp_path_factory.mktemp("objects") / "ws"))
    ds = ws.dataset("synthrooms", create=True)
    cfg = SynthConfig(width=160, height=120)
    for i in range(5):  # 2 train, 3 test images
        s = generate_scene(0, i, cfg)
        ds.write_image(image_id_of(i), s.frame, split=s.split, gt=s.gt, extra=s.extra(), attrs=s.attrs)
    train = [(ds.read_frame(i), ds.read_gt(i)) for i in ds.image_ids("train")]
    assert len(train) >= 2 and ds.image_ids("test")
    tm = train_models(train)
    parts = dict(tm.to_parts())
    parts.update(train_object_models(train, ObjectTrainConfig(codebook_k=16, max_descriptors=3000),
                                     preprocess_models=tm.preprocess_models, preprocess_cfg=tm.preprocess_cfg
                                     ).to_parts())
    for name, (arrays, meta) in parts.items():
        ws.save_model("default", name, arrays, meta)
    return ws


def _run(ws, run_id, proposals, configs=None):
    from service.runs import build_spec
    from tasks.run import execute_stage

    configs = dict(configs or {})
    configs.setdefault("scoring", {"baselines": ["sensor"]})  # ours only (and one cheap baseline): fast
    spec = build_spec(workspace=ws.url, dataset="synthrooms", run_id=run_id, model_id="default",
                      proposals=proposals, configs=configs)
    image = ws.dataset("synthrooms").image_ids("test")[0]
    outs = {}
    for s in spec.stages:
        outs[s.name] = execute_stage(spec, image, s.name, {n: outs[n] for n in s.inputs})
    from service.records import manifest_rows

    ws.write_manifest_rows(manifest_rows(outs.values(), attempt="test"), run_id=run_id)  # as the flow does
    return spec, image, outs


def test_object_stages_are_registered_with_their_inputs():
    from tasks.registry import get_stage, registered

    names = list(registered())
    for s in OBJECT_STAGES:
        assert s in names
    assert get_stage("fitting").inputs == ("preprocess", "regions", "retrieval")
    assert set(get_stage("composition").inputs) == {"preprocess", "layout", "regions", "fitting"}
    assert "composition" in get_stage("scoring").inputs
    assert get_stage("retrieval_eval").needs_gt


def test_auto_pipeline_through_tasks(ws):
    spec, image, outs = _run(ws, "auto", "auto", {"regions": {"num_proposals": 8}})
    assert all(o.status == "ok" for o in outs.values()), {k: o.message for k, o in outs.items()}
    read = lambda stage: ws.stage("auto", image, stage).read()  # noqa: E731
    reg = RegionProposals.from_store(*read("regions"))
    frame = ws.dataset("synthrooms").read_frame(image)
    assert reg.mode == "auto" and 0 < len(reg) <= 8 and reg.shape == frame.depth.shape
    ret = Retrievals.from_store(*read("retrieval"))
    assert ret.rows.shape == (len(reg), 10) and np.all(np.diff(ret.distances, axis=1) >= 0)
    fits = FitResults.from_store(*read("fitting"))
    assert len(fits) <= 3 * len(reg) and {f.region for f in fits.fits} <= set(range(len(reg)))
    # every fitted exemplar is one of its region's ten retrieved ones
    assert all(f.exemplar_id in ret.exemplar_ids[f.region] for f in fits.fits)
    comp = Composition.from_store(*read("composition"))
    assert len(comp.scene.objects) == len(comp.selected_objects)
    assert all(o.exemplar in {f.exemplar_id for f in fits.fits} for o in comp.scene.objects)
    rows = outs["scoring"].summary["rows"]
    fams = {(r["method"], r["family"]) for r in rows}
    assert ("ours_auto", "occupancy") in fams and ("ours_auto", "segmentation") in fams
    ev = RetrievalEval.from_store(*read("retrieval_eval"))
    got = {(r["method"], r["metric"]) for r in outs["retrieval_eval"].summary["rows"]}
    assert got == {(m, x) for m in METHODS for x in ("top1_acc", "top10_acc")}
    assert all(r["num"] <= r["den"] == len(ev.true) for r in ev.rows)
    # proposal recall rows: num / den over the image's GT objects, best IoUs recomputed by hand
    from scenelib.objects_pipeline import ProposalsEval

    pe = ProposalsEval.from_store(*read("proposals_eval"))
    inst = frame.instances
    masks = reg.masks()
    for gid, best in zip(pe.ids, pe.best_iou):
        g = inst == gid
        ious = [(g & m).sum() / (g | m).sum() for m in masks]
        assert best == pytest.approx(max(ious))
    prow = {r["metric"]: r for r in outs["proposals_eval"].summary["rows"]}
    assert prow["recall_iou50"]["den"] == len(pe.ids) == len(np.unique(inst[inst > 0]))
    assert prow["recall_iou50"]["num"] == (pe.best_iou >= 0.5).sum() >= prow["recall_iou70"]["num"]
    # re-running loads every stage from its marker
    _, _, again = _run(ws, "auto", "auto", {"regions": {"num_proposals": 8}})
    assert not any(o.computed for o in again.values())


def test_annotated_pipeline_selects_one_object_per_fitted_gt_region(ws):
    spec, image, outs = _run(ws, "ann", "annotated")
    assert all(o.status == "ok" for o in outs.values()), {k: o.message for k, o in outs.items()}
    reg = RegionProposals.from_store(*ws.stage("ann", image, "regions").read())
    gt_ids = np.unique(ws.dataset("synthrooms").read_frame(image).instances)
    assert reg.mode == "annotated" and sorted(reg.instance_ids) == sorted(gt_ids[gt_ids > 0])
    fits = FitResults.from_store(*ws.stage("ann", image, "fitting").read())
    comp = Composition.from_store(*ws.stage("ann", image, "composition").read())
    assert sorted(o.source_region for o in comp.scene.objects) == sorted({f.region for f in fits.fits})
    assert any(r["method"] == "ours_annotated" for r in outs["scoring"].summary["rows"])


def test_confusion_of_a_run(ws):
    from tasks.retrieval import retrieval_confusion

    _, image, outs = _run(ws, "auto", "auto", {"regions": {"num_proposals": 8}})
    ev = RetrievalEval.from_store(*ws.stage("auto", image, "retrieval_eval").read())
    c = retrieval_confusion(ws, "auto", "cca:3d+sift", image_ids=[image])
    j = ev.methods.index("cca:3d+sift")
    assert c["queries"] == len(ev.true) and c["images"] == 1
    cats = c["categories"]
    top1 = np.asarray(c["top1"])
    for cat in set(ev.true):
        q = [i for i, t in enumerate(ev.true) if t == cat]
        hits = sum(bool(ev.hit1[j][i]) for i in q)
        assert top1[cats.index(cat), cats.index(cat)] == pytest.approx(hits / len(q))
    # top-10 diagonal >= top-1 diagonal
    topk = np.asarray(c["topk"])
    d1, dk = np.diag(top1), np.diag(topk)
    ok = np.isfinite(d1)
    assert np.all(dk[ok] >= d1[ok])


def test_missing_object_models_fail_the_stage_with_a_clear_message(ws, tmp_path):
    import shutil

    from storage import Workspace
    from service.runs import build_spec
    from tasks.run import execute_stage

    dst = tmp_path / "ws2"
    shutil.copytree(ws.url, dst)
    shutil.rmtree(dst / "store.zarr" / "models" / "default" / "object_library")
    w2 = Workspace(str(dst))
    spec = build_spec(workspace=w2.url, dataset="synthrooms", run_id="x", model_id="default",
                      stages=["retrieval"], configs={"regions": {"num_proposals": 4}})
    image = w2.dataset("synthrooms").image_ids("test")[0]
    outs = {}
    for s in spec.stages:
        outs[s.name] = execute_stage(spec, image, s.name, {n: outs[n] for n in s.inputs})
    assert outs["regions"].status == "ok"
    assert outs["retrieval"].status == "failed" and "object_library" in outs["retrieval"].message


def test_report_writes_the_retrieval_confusion(ws, tmp_path):
    from PIL import Image

    from service.report import build_report
    from service.records import metric_rows

    spec, image, outs = _run(ws, "auto", "auto", {"regions": {"num_proposals": 8}})
    rows = metric_rows(list(outs.values()), run_id="auto", dataset="synthrooms", split="test", config_hash="x",
                       code_version="x", method="ours_auto")
    assert {r["method"] for r in rows if r["family"] == "retrieval"} == set(METHODS)
    ws.write_metric_rows(rows, run_id="auto")
    res = build_report(ws, ["auto"], out=str(tmp_path / "rep.html"))
    p = res["paths"]
    assert p["confusion_png"].endswith("rep-retrieval-confusion.png")
    img = Image.open(p["confusion_png"])
    assert img.size[0] > 50 and img.size[1] > 30
    lines = open(p["confusion_csv"]).read().strip().splitlines()
    ev = RetrievalEval.from_store(*ws.stage("auto", image, "retrieval_eval").read())
    n_cats = min(15, len(set(ev.true)))
    assert len(lines) == 1 + 2 * n_cats and lines[0].startswith("which,true,")


def test_worker_cache_gives_the_same_outputs_as_reading_the_store(ws):
    """Every stage's stored output is identical whether its inputs came from the
    worker's memory (the default) or from Zarr (the cache emptied before each stage)."""
    from service.runs import build_spec
    from tasks.cache import worker_cache
    from tasks.run import execute_stage

    cache = worker_cache()
    results = {}
    for run_id, clear in (("cached", False), ("uncached", True)):
        spec = build_spec(workspace=ws.url, dataset="synthrooms", run_id=run_id, model_id="default",
                          configs={"scoring": {"baselines": ["sensor"]}, "regions": {"num_proposals": 6},
                                   "retrieval": {"k": 3}},
                          force="preprocess" if clear else None)  # outputs are shared: recompute them all
        image = ws.dataset("synthrooms").image_ids("test")[1]
        cache.clear()
        outs = {}
        for s in spec.stages:
            if clear:
                cache.clear()
            outs[s.name] = execute_stage(spec, image, s.name, {n: outs[n] for n in s.inputs})
            assert outs[s.name].status == "ok", outs[s.name].message
        hits = cache.hits
        assert all(o.computed for o in outs.values())
        results[run_id] = {s.name: ws.output(s.name, outs[s.name].key).read() for s in spec.stages}
        if clear:
            assert hits == 0
        else:
            assert hits >= len(spec.stages)  # the frame and preprocess at least were served from memory
    for stage, (arrays, attrs) in results["cached"].items():
        arrays2, attrs2 = results["uncached"][stage]
        assert sorted(arrays) == sorted(arrays2), stage
        for name in arrays:
            np.testing.assert_array_equal(arrays[name], arrays2[name], err_msg=f"{stage}/{name}")
        assert _untimed(attrs) == _untimed(attrs2), stage


def _untimed(attrs):
    """Attrs without wall-clock measurements (``timing`` rows), which differ run to run."""
    out = dict(attrs)
    for k in ("rows",):
        if k in out:
            out[k] = [r for r in out[k] if r.get("family") != "timing"]
    if "_summary" in out:
        out["_summary"] = _untimed(out["_summary"])
    return out
