"""Training a workspace: the pre-processing classifiers and layout plane SVMs, then the
object models (codebook, CCA metrics, exemplar library, region merge model), stored
in the workspace (arrays + JSON).

The training figures (held-out per-class accuracy of the structure
classifier, boundary accuracy / precision / recall, per-class plane-SVM
precision / recall) are stored beside the models as the part
``training_report`` and written to ``reports/train-<model-id>.json``; the object
models' to ``reports/train-objects-<model-id>.json``.
"""

from __future__ import annotations

import json
import time

from scenelib.jsonsafe import to_jsonable

from .errors import UserError

__all__ = ["summary_lines", "train_objects_workspace", "train_workspace"]


def _train_images(ws, dataset: str, limit: int | None, what: str):
    """``(dataset, ids)`` of the train split (the first ``limit``); at least two images."""
    ds = ws.dataset(dataset)
    ids = ds.image_ids(split="train")
    if limit is not None:
        ids = ids[: max(int(limit), 0)]
    if len(ids) < 2:
        raise UserError(f"dataset {dataset!r} has {len(ids)} complete train image(s); {what} needs at least 2 "
                        f"(generate some with `scene3d synth`)")
    return ds, ids


def _store_models(ws, dataset: str, model_id: str, models, seconds: float) -> None:
    """Complete ``models.report`` (strict JSON) and store every part of ``models`` under ``model_id``."""
    models.report = to_jsonable({**models.report, "dataset": dataset, "split": "train", "model_id": model_id,
                                 "seconds": round(seconds, 2)}, nonfinite="none")
    for name, (arrays, meta) in models.to_parts().items():
        ws.save_model(model_id, name, arrays, to_jsonable(meta, nonfinite="none"))


def train_workspace(ws, dataset: str, model_id: str, *, limit: int | None = None, echo=print) -> dict:
    """Train on ``dataset``'s train split of workspace ``ws`` and store the models.

    Returns
    -------
    dict, the training report (also stored as the model part ``training_report``)
    """
    from scenelib.training import TrainedModels, train_models

    ds, ids = _train_images(ws, dataset, limit, "training")
    t0 = time.perf_counter()

    def samples():
        for image_id in ids:
            gt = ds.read_gt(image_id)
            if gt is None:
                echo(f"  {image_id}: no ground truth, skipped")
                continue
            yield ds.read_frame(image_id), gt

    def progress(k: int) -> None:
        if k % 10 == 0 or k == len(ids):
            echo(f"  features: {k}/{len(ids)} images ({time.perf_counter() - t0:.0f} s)")

    models = train_models(samples(), progress=progress)
    _store_models(ws, dataset, model_id, models, time.perf_counter() - t0)
    # check the stored form loads (arrays + JSON only)
    TrainedModels.from_parts(lambda name: ws.load_model(model_id, name))
    # the object models: codebooks, CCA metrics, exemplar library
    models.report["objects"] = train_objects_workspace(ws, dataset, model_id, limit=limit, echo=echo)
    _write_report(ws, model_id, models.report)
    return models.report


def _write_report(ws, model_id: str, report: dict) -> None:
    import fsspec

    base = str(ws.reports_dir).rstrip("/")
    fs, path = fsspec.core.url_to_fs(base)
    fs.makedirs(path, exist_ok=True)
    with fs.open(f"{path}/train-{model_id}.json", "w") as fh:
        json.dump(report, fh, indent=1)


def _summary(report: dict) -> str:
    s = report["structure_held_out"]
    b = report["boundary_held_out"]
    lines = [f"trained on {report['images']} images in {report['seconds']} s",
             "structure classes (held-out accuracy): " + ", ".join(
                 f"{c} {s.get('accuracy_' + c) if s.get('accuracy_' + c) is None else round(s['accuracy_' + c], 3)}"
                 for c in ("floor", "wall", "ceiling", "object")) + f"; overall {s['overall_accuracy']:.3f}",
             f"boundaries (held-out): accuracy {b['accuracy']:.3f}, precision {b['precision']:.3f}, "
             f"recall {b['recall']:.3f} ({b['pairs']} pairs)"]
    for k, v in report["plane_svms"].items():
        h = v.get("held_out", {})
        fmt = (lambda x: "n/a" if x is None else f"{x:.3f}")
        lines.append(f"plane SVM {k:14s} held-out precision {fmt(h.get('precision'))}, recall "
                     f"{fmt(h.get('recall'))} ({h.get('positives', 0)} of {h.get('candidates', 0)} candidates)")
    return "\n".join(lines)


# --------------------------------------------------------------------------- object models
class _TrainImages:
    """Re-iterable (frame, gt) pairs of a dataset's images, read lazily (training reads them twice)."""

    def __init__(self, ds, ids):
        self.ds, self.ids = ds, list(ids)

    def __len__(self) -> int:
        return len(self.ids)

    def __iter__(self):
        for i in self.ids:
            gt = self.ds.read_gt(i)
            yield self.ds.read_frame(i), gt


def train_objects_workspace(ws, dataset: str, model_id: str, *, limit: int | None = None, echo=print,
                            cfg=None) -> dict:
    """Train the object models on ``dataset``'s train split and store them under ``model_id``.

    Stores the parts of :class:`scenelib.training_objects.ObjectModels` (``object_codebook``,
    ``object_library``, ``object_metrics``, ``object_report`` and the region proposals' learned
    merge weights and ranking ``region_merge``, which need the model's pre-processing
    classifiers) and writes the training
    figures to ``reports/train-objects-<model-id>.json``.

    Returns
    -------
    dict, the object training report
    """
    from scenelib.training_objects import ObjectModels, ObjectTrainConfig, train_object_models

    ds, ids = _train_images(ws, dataset, limit, "object training")
    t0 = time.perf_counter()

    def progress(what: str, k: int) -> None:
        if k % 25 == 0 or k == len(ids):
            echo(f"  objects/{what}: {k}/{len(ids)} images ({time.perf_counter() - t0:.0f} s)")

    from scenelib.training import TrainedModels

    try:  # pre-processing's classifiers (trained by `scene3d train`): the region merge model needs them
        trained = TrainedModels.from_parts(lambda name: ws.load_model(model_id, name))
    except Exception as exc:  # noqa: BLE001
        raise UserError(f"model {model_id!r} has no pre-processing classifiers ({exc}); the region proposals' "
                        f"merge model needs them: run `scene3d train` first") from exc
    models = train_object_models(_TrainImages(ds, ids), cfg or ObjectTrainConfig(), progress=progress,
                                 preprocess_models=trained.preprocess_models, preprocess_cfg=trained.preprocess_cfg)
    _store_models(ws, dataset, model_id, models, time.perf_counter() - t0)
    ObjectModels.from_parts(lambda name: ws.load_model(model_id, name))  # the stored form loads
    _write_json(ws, f"train-objects-{model_id}.json", models.report)
    return models.report


def _write_json(ws, name: str, obj) -> str:
    import fsspec

    base = str(ws.reports_dir).rstrip("/")
    fs, path = fsspec.core.url_to_fs(base)
    fs.makedirs(path, exist_ok=True)
    with fs.open(f"{path}/{name}", "w") as fh:
        json.dump(obj, fh, indent=1)
    return f"{base}/{name}"


def summary_lines(report: dict) -> list[str]:
    """Human-readable lines of an object training report."""
    out = [f"object models: {report['regions']} exemplars from {report['images']} images, "
           f"{len(report['categories'])} categories (chance top-1 {report['chance_top1']:.3f})"]
    rm = report.get("region_merge") or {}
    if rm.get("held_out"):
        h = rm["held_out"]
        out.append(f"  region merge weights (pairs of unseen images): accuracy {h['accuracy']:.3f}, precision "
                   f"{h['precision'] or 0:.3f}, recall {h['recall'] or 0:.3f} ({h['pairs']} pairs); ranking from "
                   f"{rm.get('ranking', {}).get('candidates', 0)} candidate regions")
    for m, r in report.get("train_retrieval_cv", {}).items():
        if r.get("top1_acc") is None:
            continue
        out.append(f"  retrieval {m:20s} held-out top-1 {r['top1_acc']:.3f}  top-{r['k']} {r['topk_acc']:.3f} "
                   f"({r['den']} regions)")
    return out
