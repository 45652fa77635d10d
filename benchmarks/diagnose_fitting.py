"""Per-cause breakdown of the fitted models' occupancy on a workspace split.

    python benchmarks/diagnose_fitting.py -w WS [--dataset synthrooms] [--split test] [--limit 8]
        [--proposals annotated] [--cache DIR] [--set FIELD=VALUE ...] [--compose FIELD=VALUE ...]
        [--json OUT]

Runs pre-processing, layout, regions and retrieval once per image (kept under
``--cache`` as arrays + JSON, so re-runs with other fitting settings start at
fitting), then fitting and composition with the current code, and prints

- pooled occupancy precision / recall (and ε variants) of the composed scene
  (``ours_<proposals>``) and of the ``bbox`` baseline on the same images;
- the object stages' CPU seconds per image for fitting and composition;
- in annotated mode, :func:`scenelib.evaluation.diagnostics.diagnose_fits`'
  per-cause table (oracle substitutions of bottom, ray depth, centre, box,
  pose; category accuracy; drops by composition; occlusion / truncation).

``--set`` overrides :class:`scenelib.fitting.FitConfig` fields (e.g.
``--set icp_iterations=20``), ``--compose`` those of
:class:`scenelib.composition.CompositionConfig` (e.g. ``--compose confine=false``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from scenelib.composition import CompositionConfig  # noqa: E402
from scenelib.evaluation import Prediction, Ratio, predict, prepare_ground_truth, score_counts  # noqa: E402
from scenelib.evaluation.diagnostics import diagnose_fits, format_breakdown, summarize_diagnoses  # noqa: E402
from scenelib.fitting import FitConfig  # noqa: E402
from scenelib.jsonsafe import to_jsonable  # noqa: E402
from scenelib.layout import LayoutProposals, propose_layout  # noqa: E402
from scenelib.objects_pipeline import (Retrievals, RegionsStageConfig, composition_stage, fitting_stage,  # noqa: E402
                                       regions_stage, retrieval_stage)
from scenelib.config import stage_rng  # noqa: E402
from scenelib.preprocess import Preprocessed, preprocess  # noqa: E402
from scenelib.regions import RegionProposals  # noqa: E402
from scenelib.scene import SceneObject  # noqa: E402


def _save(path: Path, obj) -> None:
    arrays, attrs = obj.to_store()
    np.savez(path.with_suffix(".npz"), **arrays)
    path.with_suffix(".json").write_text(json.dumps(to_jsonable(attrs)))


def _load(path: Path, cls):
    if not path.with_suffix(".json").exists():
        return None
    with np.load(path.with_suffix(".npz"), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return cls.from_store(arrays, json.loads(path.with_suffix(".json").read_text()))


def _cpu() -> float:
    t = os.times()
    return t.user + t.system


def _parse_set(items, cls=FitConfig, option="--set") -> dict:
    from common import parse_cli_overrides

    return parse_cli_overrides(cls, items, option)


def main() -> None:
    from storage import Workspace
    from scenelib.training import TrainedModels
    from tasks.object_models import load_region_merge
    from scenelib.training_objects import ObjectModels

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-w", "--workspace", required=True)
    ap.add_argument("--dataset", default="synthrooms")
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=8)
    ap.add_argument("--skip", type=int, default=0, help="skip the first N images")
    ap.add_argument("--model-id", default="default")
    ap.add_argument("--proposals", default="annotated", choices=("annotated", "auto"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cache", default=None, help="folder for the cached upstream stages")
    ap.add_argument("--set", action="append", help="FitConfig FIELD=VALUE")
    ap.add_argument("--compose", action="append", help="CompositionConfig FIELD=VALUE")
    ap.add_argument("--json", default=None, help="write the per-object rows and summary here")
    ap.add_argument("--no-diagnose", action="store_true")
    args = ap.parse_args()

    ws = Workspace(args.workspace)
    ds = ws.dataset(args.dataset)
    load = lambda name: ws.load_model(args.model_id, name)  # noqa: E731
    trained, objects = TrainedModels.from_parts(load), ObjectModels.from_parts(load)
    # auto proposals merge superpixels with the learned weights, as the regions task does
    merge_model = load_region_merge(ws, args.model_id) if args.proposals == "auto" else None
    if args.proposals == "auto" and merge_model is None:
        raise SystemExit(f"--proposals auto needs a region_merge model under model id {args.model_id!r} "
                         f"in {args.workspace} (run `scene3d train`)")
    fit_cfg = FitConfig(**_parse_set(args.set))
    comp_cfg = CompositionConfig(**_parse_set(args.compose, CompositionConfig, "--compose"))
    cache = Path(args.cache or Path(args.workspace) / "diagnose-cache")
    cache.mkdir(parents=True, exist_ok=True)
    ids = ds.image_ids(split=args.split)[args.skip:args.skip + args.limit]
    gt_cache: dict = {}

    def source_shape(eid: str):
        parts = eid.split("/")
        if len(parts) < 4:
            return None
        img, oid = "/".join(parts[2:-1]), int(parts[-1])
        if img not in gt_cache:
            try:
                gt_cache[img] = ds.read_gt(img)
            except Exception:
                gt_cache[img] = None
        g = gt_cache[img]
        obj = next((o for o in (g.objects if g else []) if o.id == oid), None)
        return None if obj is None else (obj.vertices, obj.faces)

    totals = {m: {} for m in (f"ours_{args.proposals}", "bbox")}
    diags, cpu = [], {"fitting": [], "composition": []}
    for i, image_id in enumerate(ids, 1):
        frame, gt_scene = ds.read_frame(image_id), ds.read_gt(image_id)
        base = cache / f"{args.dataset}-{image_id}-{args.proposals}-s{args.seed}"
        pre = _load(base.with_name(base.name + "-pre"), Preprocessed)
        if pre is None:
            pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
            _save(base.with_name(base.name + "-pre"), pre)
        lay = _load(base.with_name(base.name + "-layout"), LayoutProposals)
        if lay is None:
            lay = propose_layout(frame, pre, trained.planes, trained.layout_cfg)
            _save(base.with_name(base.name + "-layout"), lay)
        reg = _load(base.with_name(base.name + "-regions"), RegionProposals)
        if reg is None:
            reg = regions_stage(frame, pre, RegionsStageConfig(proposals=args.proposals),
                                stage_rng(args.seed, frame.image_id, "regions"), merge_model=merge_model)
            _save(base.with_name(base.name + "-regions"), reg)
        ret = _load(base.with_name(base.name + "-retrievals"), Retrievals)
        if ret is None:
            ret = retrieval_stage(frame, pre, reg, objects)
            _save(base.with_name(base.name + "-retrievals"), ret)
        c0 = _cpu()
        fits = fitting_stage(frame, pre, reg, ret, objects, fit_cfg)
        c1 = _cpu()
        comp = composition_stage(frame, pre, lay.surfaces, reg, fits, objects, comp_cfg)
        c2 = _cpu()
        cpu["fitting"].append(c1 - c0)
        cpu["composition"].append(c2 - c1)
        gt = prepare_ground_truth(frame, gt_scene)
        preds = {f"ours_{args.proposals}": Prediction.from_scene(comp.scene, f"ours_{args.proposals}",
                                                                 layout=True, objects=True),
                 "bbox": predict("bbox", frame, gt=gt_scene)}
        line = []
        for m, p in preds.items():
            occ = score_counts(p, gt)["occupancy"]
            for k, r in occ.items():
                t = totals[m].setdefault(k, [0.0, 0.0])
                t[0] += r.num
                t[1] += r.den
            line.append(f"{m} P {occ['precision'].value:.2f} R {occ['recall'].value:.2f}")
        if args.proposals == "annotated" and not args.no_diagnose:
            lib = objects.library
            row_of = {eid: j for j, eid in reversed(list(enumerate(lib.ids)))}
            cands = []
            for f in fits.fits:
                j = row_of[f.exemplar_id]
                cands.append(SceneObject(lib.vertices[j], lib.faces[j], f.object_to_camera,
                                         category=lib.categories[j], exemplar=f.exemplar_id,
                                         score=-float(f.cost), source_region=int(f.region)))
            d = diagnose_fits(image_id, gt_scene, np.asarray(frame.instances), gt.scope, reg.instance_ids, cands,
                              set(int(x) for x in comp.selected_objects), source_shape=source_shape)
            diags += d
        print(f"[{i}/{len(ids)}] {image_id}: {'; '.join(line)}; fitting {c1 - c0:.1f} s CPU, "
              f"composition {c2 - c1:.1f} s CPU", flush=True)
    print(f"\nFitConfig overrides: {_parse_set(args.set)}; CompositionConfig overrides: "
          f"{_parse_set(args.compose, CompositionConfig, '--compose')}")
    for m, t in totals.items():
        print(f"{m:<16} " + "  ".join(f"{k} {Ratio(*v).value:.3f}" for k, v in t.items()))
    print(f"CPU s / image: fitting {np.mean(cpu['fitting']):.2f}, composition {np.mean(cpu['composition']):.2f}")
    summary = summarize_diagnoses(diags) if diags else {}
    if diags:
        print()
        print(format_breakdown(summary))
    if args.json:
        Path(args.json).write_text(json.dumps(to_jsonable({"totals": totals, "cpu": cpu, "summary": summary,
                                                           "objects": [d.to_dict() for d in diags]}), indent=1))


if __name__ == "__main__":
    main()
