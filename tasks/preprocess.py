"""Task adapter of pre-processing (paper §3.1): ``scenelib.preprocess.preprocess``."""

from __future__ import annotations

import numpy as np

from scenelib.preprocess import Preprocessed, PreprocessConfig, preprocess

from .models import load_trained_models, trained_models_fingerprint
from .registry import Stage, register

__all__ = ["STAGE"]


def compute(frame, upstream, models, cfg: PreprocessConfig, rng) -> Preprocessed:
    """Validate the depth (all-zero / non-finite depth is bad input), then pre-process."""
    frame.validate_depth()
    return preprocess(frame, models.preprocess_models, cfg)


def summarize(pre: Preprocessed) -> dict:
    return {"frame_found": bool(pre.frame.found), "superpixels": int(pre.n_superpixels),
            "floor_y": float(pre.floor_y) if np.isfinite(pre.floor_y) else None}


STAGE = register(Stage(
    name="preprocess", config_cls=PreprocessConfig, inputs=(), compute=compute, result_cls=Preprocessed,
    load_models=load_trained_models, model_fingerprint=trained_models_fingerprint, summarize=summarize))
