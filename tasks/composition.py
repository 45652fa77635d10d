"""Task adapter of scene composition (paper §3.4): ``scenelib.objects_pipeline.composition_stage``.

Its ``scene`` (layouts + objects, a ``SceneModel``) is what the scoring stage
scores as ``ours_auto`` / ``ours_annotated``.
"""

from __future__ import annotations

from scenelib.composition import Composition, CompositionConfig
from scenelib.objects_pipeline import composition_stage

from .object_models import load_object_models, object_models_fingerprint
from .registry import Stage, register

__all__ = ["STAGE"]


def compute(frame, upstream, models, cfg: CompositionConfig, rng) -> Composition:
    return composition_stage(frame, upstream["preprocess"], upstream["layout"].surfaces, upstream["regions"],
                             upstream["fitting"], models, cfg)


def summarize(c: Composition) -> dict:
    return {"objects": int(len(c.selected_objects)), "layouts": int(len(c.selected_layouts)),
            "cost": float(c.terms.get("total", float("nan"))), "confined": len(c.notes)}


STAGE = register(Stage(
    name="composition", config_cls=CompositionConfig, inputs=("preprocess", "layout", "regions", "fitting"),
    compute=compute, result_cls=Composition, load_models=load_object_models,
    model_fingerprint=object_models_fingerprint, summarize=summarize))
