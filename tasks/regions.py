"""Task adapter of region proposals (paper §3.3): ``scenelib.objects_pipeline.regions_stage``."""

from __future__ import annotations

from scenelib.objects_pipeline import RegionsStageConfig, regions_stage
from scenelib.regions import RegionProposals

from .registry import Stage, register

__all__ = ["STAGE"]


def compute(frame, upstream, models, cfg: RegionsStageConfig, rng) -> RegionProposals:
    return regions_stage(frame, upstream["preprocess"], cfg, rng)


def summarize(r: RegionProposals) -> dict:
    return {"regions": len(r), "mode": r.mode}


STAGE = register(Stage(
    name="regions", config_cls=RegionsStageConfig, inputs=("preprocess",), compute=compute,
    result_cls=RegionProposals, code=("scenelib.regions", "scenelib.objects_pipeline"), summarize=summarize))
