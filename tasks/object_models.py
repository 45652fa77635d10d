"""Trained object models (codebook, exemplar library, CCA metrics) as the object stages use them.

Loaded once per worker process and model fingerprint, shared by the regions /
retrieval / fitting / composition / retrieval_eval stages.
"""

from __future__ import annotations

from scenelib.config import stable_hash

__all__ = ["OBJECT_PARTS", "REGION_MERGE_PART", "load_object_models", "object_models_fingerprint",
           "load_region_merge", "region_merge_fingerprint"]

#: parts stored by object training (``scenelib.training_objects.ObjectModels.PARTS``)
OBJECT_PARTS = ("object_codebook", "object_library", "object_metrics", "object_report")
#: the region proposals' learned merge weights and ranking (``scenelib.region_learning.MergeModel.PART``)
REGION_MERGE_PART = "region_merge"

_CACHE: dict = {}


def _require(model_id: str | None) -> str:
    if not model_id:
        raise ValueError("this stage needs trained object models: pass --model-id (train with `scene3d train`)")
    return model_id


def object_models_fingerprint(ws, model_id: str | None) -> str:
    """Hash of the object parts' completion markers: retraining under the same id changes it."""
    from storage import StageOutput

    mid = _require(model_id)
    marks = {}
    for name in OBJECT_PARTS + (REGION_MERGE_PART,):
        m = StageOutput(ws, f"models/{mid}/{name}", what=f"model {mid}: {name}").marker()
        marks[name] = None if m is None else [m.get("status"), m.get("written_at")]
    if any(marks[n] is None for n in OBJECT_PARTS[:3]):
        missing = [n for n in OBJECT_PARTS[:3] if marks[n] is None]
        raise ValueError(f"model {mid!r} in workspace {ws.url} has no object models ({', '.join(missing)} "
                         f"missing): retrain it with `scene3d train`")
    return stable_hash(marks)


def load_object_models(ws, model_id: str | None):
    """The :class:`scenelib.training_objects.ObjectModels` stored under ``model_id`` (cached per process)."""
    from scenelib.training_objects import ObjectModels

    mid = _require(model_id)
    key = (str(ws.url), mid, object_models_fingerprint(ws, mid))
    if key not in _CACHE:
        _CACHE.clear()
        _CACHE[key] = ObjectModels.from_parts(lambda name: ws.load_model(mid, name))
    return _CACHE[key]


_MERGE_CACHE: dict = {}


def region_merge_fingerprint(ws, model_id: str | None) -> str:
    """Hash of the ``region_merge`` part's completion marker (``"none"`` when the model has none:
    annotated proposals do not need it, automatic ones fail with a message naming it)."""
    from storage import StageOutput

    if not model_id:
        return "none"
    m = StageOutput(ws, f"models/{model_id}/{REGION_MERGE_PART}", what=f"model {model_id}: {REGION_MERGE_PART}").marker()
    return "none" if m is None else stable_hash([m.get("status"), m.get("written_at")])


def load_region_merge(ws, model_id: str | None):
    """The :class:`scenelib.region_learning.MergeModel` stored under ``model_id``, or None
    (no model id, or a model trained without it); cached per process."""
    from scenelib.region_learning import MergeModel

    fp = region_merge_fingerprint(ws, model_id)
    if fp == "none":
        return None
    key = (str(ws.url), model_id, fp)
    if key not in _MERGE_CACHE:
        _MERGE_CACHE.clear()
        _MERGE_CACHE[key] = MergeModel.from_store(*ws.load_model(model_id, REGION_MERGE_PART))
    return _MERGE_CACHE[key]
