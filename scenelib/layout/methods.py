"""The layout stage's evaluation methods ``ours_layout`` and ``visible_labeler``.

:func:`ours_layout_prediction` and :func:`visible_labeler_prediction` build
the two predictions from a stage result (the orchestrated scoring task calls
them on the stored results); the methods registered here under the same names
compute those results from a frame and the trained models, for the plain
evaluation loop. The evaluation registry imports this module on first lookup
(:data:`scenelib.evaluation.registry.PLUGIN_MODULES`).
"""

from __future__ import annotations

from ..evaluation.prediction import Prediction
from ..evaluation.registry import MethodInputs, register_method
from ..preprocess import Preprocessed, preprocess
from ..training import trained_models_of
from .config import LayoutConfig
from .proposals import LayoutProposals, propose_layout
from .visible import visible_layout_labels

__all__ = ["ours_layout_prediction", "visible_labeler_prediction"]


def ours_layout_prediction(lp: LayoutProposals, pre: Preprocessed | None = None) -> Prediction:
    """The ``ours_layout`` prediction: layout proposals alone (paper §3.2).

    Scored on layout labels / depth and the room frame; ``info`` carries the
    proposals' message and surface count (and, given ``pre``, whether a
    Manhattan frame was found).
    """
    info = {"message": lp.message, "surfaces": len(lp.surfaces)}
    if pre is not None:
        info["frame_found"] = bool(pre.frame.found)
    return Prediction.from_scene(lp.to_scene(), "ours_layout", layout=True, objects=False, frame=True, info=info)


def visible_labeler_prediction(pre: Preprocessed) -> Prediction:
    """The ``visible_labeler`` prediction: :func:`visible_layout_labels` of a pre-processing result."""
    return Prediction(method="visible_labeler", layout_labels=visible_layout_labels(pre),
                      room_from_camera=pre.R_room, families=frozenset({"layout_label"}))


@register_method("ours_layout", needs=("models",), replace=True,
                 description="layout proposals alone (paper §3.2): planes, extents, cut-outs")
def ours_layout(inputs: MethodInputs) -> Prediction:
    """Layout proposals alone (paper §3.2), scored on layout labels / depth and the room frame."""
    tm = trained_models_of(inputs.models)
    frame = inputs.frame
    pre = preprocess(frame, tm.preprocess_models, tm.preprocess_cfg)   # the features the models know
    # selection / extent settings are inference-time: the current defaults or the caller's options
    lcfg = LayoutConfig(**inputs.options.get("layout", {}))
    return ours_layout_prediction(propose_layout(frame, pre, tm.planes, lcfg), pre)


@register_method("visible_labeler", needs=("models",), replace=True,
                 description="structure classifier's per-pixel layout labels, no occluded reasoning")
def visible_labeler(inputs: MethodInputs) -> Prediction:
    """NYUParser-style baseline: each pixel's most likely layout class, walls named by normal."""
    tm = trained_models_of(inputs.models)
    return visible_labeler_prediction(preprocess(inputs.frame, tm.preprocess_models, tm.preprocess_cfg))
