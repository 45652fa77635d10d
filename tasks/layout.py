"""Task adapter of layout proposals (paper §3.2): ``scenelib.layout.propose_layout``."""

from __future__ import annotations

from scenelib.layout import LayoutConfig, LayoutProposals, propose_layout

from .models import load_trained_models, trained_models_fingerprint
from .registry import Stage, register

__all__ = ["STAGE"]


def compute(frame, upstream, models, cfg: LayoutConfig, rng) -> LayoutProposals:
    return propose_layout(frame, upstream["preprocess"], models.planes, cfg)


def summarize(lay: LayoutProposals) -> dict:
    return {"surfaces": len(lay.surfaces), "message": lay.message}


STAGE = register(Stage(
    name="layout", config_cls=LayoutConfig, inputs=("preprocess",), compute=compute,
    result_cls=LayoutProposals, load_models=load_trained_models,
    model_fingerprint=trained_models_fingerprint, summarize=summarize))
