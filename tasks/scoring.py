"""Task adapter of scoring (paper §4): ``scenelib.evaluation.evaluate_image``.

Scores the pipeline's scene model — the composition's full model once that
stage is in the pipeline, the layout-only model of the layout stage until then —
and the baselines, against the image's ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from scenelib.evaluation.prediction import Prediction
from scenelib.evaluation.scoring import EvalConfig, evaluate_image

from .registry import Stage, register

__all__ = ["ScoringConfig", "ScoreRows", "STAGE"]


@dataclass(frozen=True)
class ScoringConfig:
    """Scoring settings.

    Attributes
    ----------
    baselines : tuple of str, registered methods scored beside ours (DESIGN §6)
    proposals : {"auto", "annotated"}, names our method ``ours_auto`` / ``ours_annotated``
    voxel_size, eps_rel : see :class:`scenelib.evaluation.scoring.EvalConfig`
    """

    baselines: tuple = ("sensor", "bbox", "box_layout", "gt_render")
    proposals: str = "auto"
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
    comp = upstream.get("composition")  # the full model (layouts + objects) of the composition stage
    scene = comp.scene if comp is not None else upstream["layout"].to_scene()
    pred = Prediction.from_scene(scene, method, layout=True, objects=True if comp is not None else None)
    seed = int(rng.integers(2**31))
    rows, errors = evaluate_image(frame, gt, list(cfg.baselines),
                                  cfg=EvalConfig(voxel_size=cfg.voxel_size, eps_rel=cfg.eps_rel),
                                  seed=seed, predictions={method: pred})
    keep = ("method", "family", "metric", "value", "num", "den")
    return ScoreRows([{k: r.get(k) for k in keep} for r in rows],
                     [{"stage": e["stage"], "message": e["message"]} for e in errors])


def summarize(s: ScoreRows) -> dict:
    return {"rows": s.rows, "errors": s.errors}


STAGE = register(Stage(
    name="scoring", config_cls=ScoringConfig, inputs=("layout", "composition"), compute=compute, result_cls=ScoreRows,
    needs_gt=True, code=("scenelib.evaluation", "scenelib.baselines", "scenelib.render", "scenelib.voxel"),
    summarize=summarize))
