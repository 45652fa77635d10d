"""Task adapter of pre-processing (paper §3.1): ``scenelib.preprocess.preprocess``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from scenelib.preprocess import WORK_WIDTH, Preprocessed, PreprocessConfig, preprocess, work_scale_for

from .models import load_trained_models, trained_models_fingerprint
from .registry import Stage, register

__all__ = ["PreprocessStageConfig", "STAGE", "resolved_config"]


@dataclass(frozen=True)
class PreprocessStageConfig(PreprocessConfig):
    """:class:`scenelib.preprocess.PreprocessConfig` with ``work_scale = 0`` (the default)
    meaning: the factor that gives the frame the working width the models were trained at
    (their training report's ``work_width``; 160 for models that do not record it), so a
    frame of any resolution is pre-processed as the models expect (640×480 → 4)."""

    work_scale: int = 0


def resolved_config(frame, models, cfg: PreprocessConfig) -> PreprocessConfig:
    """``cfg`` with an automatic ``work_scale`` (0) replaced by the frame's factor."""
    if int(cfg.work_scale) != 0:
        return cfg
    report = getattr(models, "report", None) or {}
    width = int(report.get("work_width") or WORK_WIDTH)
    return dataclasses.replace(cfg, work_scale=work_scale_for(frame.camera.width, width))


def compute(frame, upstream, models, cfg: PreprocessConfig, rng) -> Preprocessed:
    """Validate the depth (all-zero / non-finite depth is bad input), then pre-process."""
    frame.validate_depth()
    return preprocess(frame, models.preprocess_models, resolved_config(frame, models, cfg))


def summarize(pre: Preprocessed) -> dict:
    return {"frame_found": bool(pre.frame.found), "superpixels": int(pre.n_superpixels),
            "floor_y": float(pre.floor_y) if np.isfinite(pre.floor_y) else None}


STAGE = register(Stage(
    name="preprocess", config_cls=PreprocessStageConfig, inputs=(), compute=compute, result_cls=Preprocessed,
    load_models=load_trained_models, model_fingerprint=trained_models_fingerprint, summarize=summarize))
