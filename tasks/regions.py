"""Task adapters of region proposals (paper §3.3, ``scenelib.objects_pipeline.regions_stage``) and of
their recall of the GT objects (``proposals_eval``, the ``proposals`` metric rows)."""

from __future__ import annotations

from scenelib.objects_pipeline import (ProposalsEval, ProposalsEvalConfig, RegionsStageConfig, proposals_eval_stage,
                                       regions_stage)
from scenelib.regions import RegionProposals

from .object_models import load_region_merge, region_merge_fingerprint
from .registry import Stage, register

__all__ = ["STAGE", "EVAL_STAGE"]


def compute(frame, upstream, models, cfg: RegionsStageConfig, rng) -> RegionProposals:
    return regions_stage(frame, upstream["preprocess"], cfg, rng, merge_model=models)


def summarize(r: RegionProposals) -> dict:
    return {"regions": len(r), "mode": r.mode}


STAGE = register(Stage(
    name="regions", config_cls=RegionsStageConfig, inputs=("preprocess",), compute=compute,
    result_cls=RegionProposals, load_models=load_region_merge, model_fingerprint=region_merge_fingerprint,
    summarize=summarize))


def compute_eval(frame, upstream, models, cfg: ProposalsEvalConfig, rng) -> ProposalsEval:
    return proposals_eval_stage(frame, upstream["regions"], cfg)


def summarize_eval(r: ProposalsEval) -> dict:
    return {"rows": r.rows}


#: ``proposals`` metric rows (recall of GT objects by the regions); outside the per-image chain
EVAL_STAGE = register(Stage(
    name="proposals_eval", config_cls=ProposalsEvalConfig, inputs=("regions",), compute=compute_eval,
    result_cls=ProposalsEval, needs_gt=True, summarize=summarize_eval))
