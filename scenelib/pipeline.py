"""The whole per-image pipeline in one call, and the methods ``ours_auto`` / ``ours_annotated``.

:func:`run_pipeline` chains pre-processing, layout proposals, region proposals,
retrieval, fitting and composition (the same functions the orchestrated stages
call) for a single frame. Registering ``ours_auto`` and ``ours_annotated`` in
the evaluation method registry lets the plain-loop ``scene3d evaluate
--methods ours_auto`` score the full model without the orchestration.
"""

from __future__ import annotations

from dataclasses import dataclass


from .composition import Composition, CompositionConfig
from .config import stage_rng
from .fitting import FitConfig
from .objects_pipeline import (RegionsStageConfig, RetrievalStageConfig, composition_stage, fitting_stage,
                               regions_stage, retrieval_stage)
from .scene import Frame

__all__ = ["PipelineResult", "run_pipeline"]


@dataclass
class PipelineResult:
    """Every stage's result of one frame (``composition.scene`` is the full model)."""

    pre: object
    layout: object
    regions: object
    retrievals: object
    fits: object
    composition: Composition


def run_pipeline(frame: Frame, trained, objects, *, proposals: str = "auto", seed: int = 0,
                 regions_cfg: RegionsStageConfig | None = None,
                 retrieval_cfg: RetrievalStageConfig = RetrievalStageConfig(),
                 fit_cfg: FitConfig = FitConfig(), composition_cfg: CompositionConfig = CompositionConfig(),
                 ) -> PipelineResult:
    """Run the paper's pipeline on one frame.

    Parameters
    ----------
    frame : Frame (``instances`` needed when ``proposals="annotated"``)
    trained : scenelib.training.TrainedModels (pre-processing + layout)
    objects : scenelib.training_objects.ObjectModels
    proposals : {"auto", "annotated"}
    seed : int, run seed (region proposals draw from (seed, image id, "regions"))
    """
    from .layout import propose_layout
    from .preprocess import preprocess

    rcfg = regions_cfg or RegionsStageConfig(proposals=proposals)
    if rcfg.proposals != proposals:
        raise ValueError(f"regions_cfg.proposals is {rcfg.proposals!r} but proposals={proposals!r}")
    pre = preprocess(frame, trained.preprocess_models, trained.preprocess_cfg)
    lay = propose_layout(frame, pre, trained.planes, trained.layout_cfg)
    reg = regions_stage(frame, pre, rcfg, stage_rng(seed, frame.image_id, "regions"),
                        merge_model=getattr(objects, "merge", None))
    ret = retrieval_stage(frame, pre, reg, objects, retrieval_cfg)
    fits = fitting_stage(frame, pre, reg, ret, objects, fit_cfg)
    comp = composition_stage(frame, pre, lay.surfaces, reg, fits, objects, composition_cfg)
    return PipelineResult(pre, lay, reg, ret, fits, comp)


_CACHE: dict = {}


def _models(loader):
    """(TrainedModels, ObjectModels) of a model loader, cached per loader object."""
    from .training import TrainedModels
    from .training_objects import ObjectModels

    hit = _CACHE.get(id(loader))
    if hit is not None and hit[0] is loader:
        return hit[1]
    models = (TrainedModels.from_parts(loader), ObjectModels.from_parts(loader))
    if len(_CACHE) >= 2:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[id(loader)] = (loader, models)
    return models


def _register_methods() -> None:
    from .evaluation.prediction import Prediction
    from .evaluation.registry import MethodInputs, register_method

    def _predict(inputs: MethodInputs, proposals: str, name: str) -> Prediction:
        trained, objects = _models(inputs.models)
        opts = dict(inputs.options)
        rcfg = RegionsStageConfig(proposals=proposals, **{k: v for k, v in opts.items()
                                                          if k in RegionsStageConfig.__dataclass_fields__
                                                          and k != "proposals"})
        res = run_pipeline(inputs.frame, trained, objects, proposals=proposals, seed=inputs.seed, regions_cfg=rcfg)
        c = res.composition
        return Prediction.from_scene(c.scene, name, layout=True, objects=True,
                                     info={"regions": len(res.regions), "fits": len(res.fits),
                                           "objects": int(len(c.selected_objects)), **c.terms})

    @register_method("ours_auto", needs=("models",), replace=True,
                     description="the full model (paper §3): automatic region proposals")
    def ours_auto(inputs: MethodInputs) -> Prediction:
        """Layout + objects from automatic region proposals (paper §3)."""
        return _predict(inputs, "auto", "ours_auto")

    @register_method("ours_annotated", needs=("models", "gt_segments"), replace=True,
                     description="the full model from ground-truth object regions (paper §3.4, last paragraph)")
    def ours_annotated(inputs: MethodInputs) -> Prediction:
        """Layout + one object per ground-truth region."""
        return _predict(inputs, "annotated", "ours_annotated")


_register_methods()
