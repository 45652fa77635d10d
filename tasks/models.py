"""Trained models as the stages use them: loaded once per worker process."""

from __future__ import annotations

from scenelib.config import stable_hash

__all__ = ["load_trained_models", "trained_models_fingerprint", "MODEL_PARTS"]

#: parts of a trained model of ``scene3d train`` (scenelib.training.TrainedModels.PARTS)
MODEL_PARTS = ("boundary", "structure", "plane_svms", "training_report")


def _require(model_id: str | None) -> str:
    if not model_id:
        raise ValueError("this stage needs trained models: pass --model-id (train with `scene3d train`)")
    return model_id


def load_trained_models(ws, model_id: str | None):
    """The :class:`scenelib.training.TrainedModels` stored under ``model_id``."""
    from scenelib.training import TrainedModels

    mid = _require(model_id)
    return TrainedModels.from_parts(lambda name: ws.load_model(mid, name))


def trained_models_fingerprint(ws, model_id: str | None) -> str:
    """Hash of the stored parts' completion markers (their write times): a model
    retrained under the same id gets a new fingerprint, without reading arrays."""
    from storage import StageOutput

    mid = _require(model_id)
    marks = {}
    for name in MODEL_PARTS:
        m = StageOutput(ws, f"models/{mid}/{name}", what=f"model {mid}: {name}").marker()
        marks[name] = None if m is None else [m.get("status"), m.get("written_at")]
    if all(v is None for v in marks.values()):
        raise ValueError(f"model {mid!r} is not in workspace {ws.url} (models: {', '.join(ws.list_models()) or 'none'})")
    return stable_hash(marks)
