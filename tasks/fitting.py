"""Task adapter of model fitting (paper §3.3): ``scenelib.objects_pipeline.fitting_stage``."""

from __future__ import annotations

from scenelib.fitting import FitConfig, FitResults
from scenelib.objects_pipeline import fitting_stage

from .object_models import load_object_models, object_models_fingerprint
from .registry import Stage, register

__all__ = ["STAGE"]


def compute(frame, upstream, models, cfg: FitConfig, rng) -> FitResults:
    return fitting_stage(frame, upstream["preprocess"], upstream["regions"], upstream["retrieval"], models, cfg)


def summarize(f: FitResults) -> dict:
    return {"fits": len(f), "regions_fitted": len({x.region for x in f.fits})}


STAGE = register(Stage(
    name="fitting", config_cls=FitConfig, inputs=("preprocess", "regions", "retrieval"), compute=compute,
    result_cls=FitResults, load_models=load_object_models, model_fingerprint=object_models_fingerprint,
    summarize=summarize))
