"""Task adapter of scoring (paper §4): ``scenelib.evaluation.evaluate_image``.

Scores, against the image's ground truth: the pipeline's full model (the
composition stage's scene, ``ours_auto`` / ``ours_annotated``), the layout
stage's proposals alone (``ours_layout``), the structure classifier's
per-pixel labels of the pre-processing stage (``visible_labeler``), the connected
components of its structure-class map (``cc_segments``) — all from
the stored upstream results, nothing recomputed — and the baselines.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scenelib.evaluation.prediction import Prediction
from scenelib.evaluation.scoring import EvalConfig, evaluate_image
from scenelib.layout.methods import ours_layout_prediction, visible_labeler_prediction

from .registry import Stage, register

__all__ = ["ScoringConfig", "ScoreRows", "STAGE"]


@dataclass(frozen=True)
class ScoringConfig:
    """Scoring settings.

    Attributes
    ----------
    baselines : tuple of str, registered methods scored beside ours
    pipeline_methods : tuple of str, the pipeline's methods to score, each when the stage
        output it is scored from is an input of this run's scoring stage
        (``tasks.registry.METHOD_STAGES``; ``ours_auto`` / ``ours_annotated`` only as
        ``proposals`` says)
    layout_methods : bool, also score ``ours_layout`` (layout stage alone),
        ``visible_labeler`` (pre-processing's structure classes), paper Fig. 5, and
        ``cc_segments`` (components of the structure-class map), paper Fig. 7
    proposals : {"auto", "annotated"}, names our method ``ours_auto`` / ``ours_annotated``
    voxel_size, eps_rel : see :class:`scenelib.evaluation.scoring.EvalConfig`
    """

    baselines: tuple = ("sensor", "bbox", "box_layout", "gt_render")
    pipeline_methods: tuple = ("ours_auto", "ours_annotated", "ours_layout", "visible_labeler", "cc_segments")
    proposals: str = "auto"
    layout_methods: bool = True
    voxel_size: float = 0.03
    eps_rel: float = 0.05


@dataclass
class ScoreRows:
    """Metric rows (``method, family, metric, value, num, den``) and per-method errors of one image."""

    rows: list = field(default_factory=list)
    errors: list = field(default_factory=list)

    def to_store(self):
        return {}, {"format": "scene3d.scores/1", "rows": self.rows, "errors": self.errors}

    @classmethod
    def from_store(cls, arrays, attrs):
        return cls(list(attrs.get("rows", [])), list(attrs.get("errors", [])))


def compute(frame, upstream, models, cfg: ScoringConfig, rng) -> ScoreRows:
    gt = upstream.get("gt")
    if gt is None:
        raise ValueError(f"image {frame.image_id!r} has no 3D ground truth to score against")
    method = "ours_annotated" if cfg.proposals == "annotated" else "ours_auto"
    wanted = set(cfg.pipeline_methods)
    comp = upstream.get("composition")  # the full model (layouts + objects) of the composition stage
    preds = {}
    if method in wanted and (comp is not None or "layout" in upstream):
        scene = comp.scene if comp is not None else upstream["layout"].to_scene()
        preds[method] = Prediction.from_scene(scene, method, layout=True, objects=True if comp is not None else None)
    if cfg.layout_methods and "layout" in upstream and "ours_layout" in wanted:
        preds["ours_layout"] = ours_layout_prediction(upstream["layout"], upstream.get("preprocess"))
    if cfg.layout_methods and "preprocess" in upstream:
        pre = upstream["preprocess"]
        if "visible_labeler" in wanted:
            preds["visible_labeler"] = visible_labeler_prediction(pre)
        if "cc_segments" in wanted and np.isfinite(pre.sp_probs).any():  # with the trained structure classifier
            from scenelib.baselines import cc_segments_prediction

            preds["cc_segments"] = cc_segments_prediction(pre)
    seed = int(rng.integers(2**31))
    rows, errors = evaluate_image(frame, gt, list(cfg.baselines),
                                  cfg=EvalConfig(voxel_size=cfg.voxel_size, eps_rel=cfg.eps_rel),
                                  seed=seed, predictions=preds)
    keep = ("method", "family", "metric", "value", "num", "den")
    return ScoreRows([{k: r.get(k) for k in keep} for r in rows],
                     [{"stage": e["stage"], "message": e["message"]} for e in errors])


def summarize(s: ScoreRows) -> dict:
    return {"rows": s.rows, "errors": s.errors}


STAGE = register(Stage(
    name="scoring", config_cls=ScoringConfig, inputs=("preprocess", "layout", "composition"), compute=compute, result_cls=ScoreRows,
    needs_gt=True, summarize=summarize))
