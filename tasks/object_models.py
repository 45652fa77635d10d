"""Trained object models (codebook, exemplar library, CCA metrics) as the object stages use them.

Loaded once per worker process and model fingerprint, shared by the regions /
retrieval / fitting / composition / retrieval_eval stages.
"""

from __future__ import annotations

from scenelib.config import stable_hash

__all__ = ["OBJECT_PARTS", "load_object_models", "object_models_fingerprint"]

#: parts stored by object training (``scenelib.training_objects.ObjectModels.PARTS``)
OBJECT_PARTS = ("object_codebook", "object_library", "object_metrics", "object_report")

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
    for name in OBJECT_PARTS:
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
