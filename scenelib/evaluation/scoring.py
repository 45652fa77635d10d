"""Per-image scoring: GT prepared once, any :class:`Prediction` → flat metric rows.

This is the reusable "predict + score → rows" unit of the evaluation: the
plain-loop ``scene3d evaluate`` and the orchestrated flow both call
:func:`evaluate_image` (or :func:`prepare_ground_truth` + :func:`score_prediction`)
per image, and reduce the rows by Σnum / Σden.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..render import render
from ..scene import Frame, SceneModel
from .base import Counts, ratio_rows
from .frame import frame_counts
from .layout import layout_depth_counts, layout_label_counts
from .prediction import IMAGE_FAMILIES, Prediction
from .registry import ModelLoader, predict
from .segmentation import coverage_counts
from .voxels import VoxelScope, distance_to, free_in_front_of, voxel_counts, voxel_scope, voxelize_in_scope

__all__ = ["EvalConfig", "GroundTruth", "prepare_ground_truth", "score_prediction",
           "score_counts", "evaluate_image"]


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation settings; defaults are the paper's (§4).

    Attributes
    ----------
    voxel_size : float, metres (0.03)
    eps_rel : float, ε = eps_rel · depth for the tolerant voxel metrics (0.05)
    frame_symmetries : {"manhattan", "vertical"}, see :func:`frame_error_deg`.
        Default "vertical": the up axis must agree (an estimate that takes a wall
        direction for gravity is wrong by 90°); the two wall axes may swap.
    families : tuple of str, the image families to compute when a prediction claims them
    """

    voxel_size: float = 0.03
    eps_rel: float = 0.05
    frame_symmetries: str = "vertical"
    families: tuple = IMAGE_FAMILIES


def _closed_layout(scene: SceneModel) -> SceneModel:
    """The GT layout with every hole closed (solid walls bound the voxel scope)."""
    lays = [dataclasses.replace(s, holes=[]) for s in scene.layouts]
    return SceneModel(scene.camera, scene.room_from_camera, lays, [])


class GroundTruth:
    """One image's ground truth in the forms the metrics need, computed once.

    Renders are made on construction; the voxel scope, GT occupancy and the
    distance transforms lazily (only if a voxel family is scored).

    Parameters
    ----------
    frame : Frame, the observed frame (its ``instances`` are the GT regions for
        segmentation: 0 = none, k = object id + 1; if missing, the GT render's
        instance map is used)
    scene : SceneModel, the GT 3D model, camera frame
    cfg : EvalConfig
    """

    def __init__(self, frame: Frame, scene: SceneModel, cfg: EvalConfig = EvalConfig()):
        if scene.camera.shape != frame.camera.shape:
            raise ValueError(f"image {frame.image_id!r}: GT scene camera {scene.camera.shape} "
                             f"does not match the frame {frame.camera.shape}")
        self.frame, self.scene, self.cfg = frame, scene, cfg
        self.camera = frame.camera
        lay = render(scene, self.camera, what="layout")
        full = render(scene, self.camera, what="both")
        #: (H, W) int16 GT layout labels, layout alone (0 = opening / miss)
        self.layout_labels = lay.layout
        #: (H, W) float32 GT layout depth, layout alone, metres (0 = none)
        self.layout_depth = lay.depth
        #: (H, W) bool, the full GT render shows an object
        self.occluded = full.instance >= 0
        #: (H, W) bool, the full GT render's first hit is a layout surface
        self.visible = full.layout > 0
        if frame.instances is not None:
            self.regions = np.asarray(frame.instances).astype(np.int64)
        else:
            self.regions = np.where(full.instance >= 0, full.instance.astype(np.int64) + 1, 0)

    @cached_property
    def scope(self) -> VoxelScope:
        closed = render(_closed_layout(self.scene), self.camera, what="layout").depth
        return voxel_scope(closed, self.camera, self.scene.room_from_camera, voxel_size=self.cfg.voxel_size)

    @cached_property
    def occupied(self) -> np.ndarray:
        return voxelize_in_scope(self.scene.objects, self.scope)

    @cached_property
    def free(self) -> np.ndarray:
        return self.scope.mask & ~self.occupied

    def _max_eps(self) -> float:
        s = self.scope
        return float(self.cfg.eps_rel * s.depth[s.mask].max()) if s.mask.any() else 0.0

    @cached_property
    def occupied_distance(self) -> np.ndarray:
        return distance_to(self.occupied, self.cfg.voxel_size, query=self.scope.mask, max_distance=self._max_eps())

    @cached_property
    def free_distance(self) -> np.ndarray:
        return distance_to(self.free, self.cfg.voxel_size, query=self.scope.mask, max_distance=self._max_eps())


def prepare_ground_truth(frame: Frame, scene: SceneModel, cfg: EvalConfig = EvalConfig()) -> GroundTruth:
    """Build the per-image :class:`GroundTruth` (renders now, voxels on demand)."""
    return GroundTruth(frame, scene, cfg)


def _pred_layout(pred: Prediction, gt: GroundTruth, cache: dict):
    if "layout" not in cache:
        cache["layout"] = render(pred.scene, gt.camera, what="layout")
    return cache["layout"]


def _pred_occupied(pred: Prediction, gt: GroundTruth, cache: dict) -> np.ndarray:
    if "occ" not in cache:
        cache["occ"] = voxelize_in_scope(pred.scene.objects, gt.scope)
    return cache["occ"]


def score_counts(pred: Prediction, gt: GroundTruth) -> dict[str, Counts]:
    """Counts of every family the prediction claims: ``{family: {metric: Ratio}}``."""
    cfg = gt.cfg
    out: dict[str, Counts] = {}
    cache: dict = {}
    fams = [f for f in cfg.families if f in pred.families]
    for fam in fams:
        if fam == "layout_label":
            lab = pred.layout_labels if pred.layout_labels is not None else _pred_layout(pred, gt, cache).layout
            out[fam] = layout_label_counts(lab, gt.layout_labels, gt.occluded, gt.visible)
        elif fam == "layout_depth":
            dep = pred.layout_depth if pred.layout_depth is not None else _pred_layout(pred, gt, cache).depth
            out[fam] = layout_depth_counts(dep, gt.layout_depth, gt.occluded, gt.visible)
        elif fam == "frame":
            R = pred.room_from_camera if pred.room_from_camera is not None else pred.scene.room_from_camera
            out[fam] = frame_counts(R, gt.scene.room_from_camera, symmetries=cfg.frame_symmetries)
        elif fam == "occupancy":
            out[fam] = voxel_counts(_pred_occupied(pred, gt, cache), gt.occupied, gt.scope,
                                    eps_rel=cfg.eps_rel, gt_distance=gt.occupied_distance)
        elif fam == "freespace":
            if pred.free_depth is not None:
                free = free_in_front_of(pred.free_depth, gt.scope)
            else:
                free = gt.scope.mask & ~_pred_occupied(pred, gt, cache)
            out[fam] = voxel_counts(free, gt.free, gt.scope, eps_rel=cfg.eps_rel, gt_distance=gt.free_distance)
        elif fam == "segmentation":
            inst = pred.instances if pred.instances is not None else render(pred.scene, gt.camera).instance
            out[fam] = coverage_counts(gt.regions, inst, gt_none=0, pred_none=-1)
    return out


def score_prediction(pred: Prediction, gt: GroundTruth) -> list[dict]:
    """Metric rows ``{image_id, method, family, metric, value, num, den}`` of one prediction.

    Examples
    --------
    >>> gt = prepare_ground_truth(frame, gt_scene)                   # doctest: +SKIP
    >>> rows = score_prediction(Prediction.from_scene(model, "ours_auto"), gt)  # doctest: +SKIP
    """
    rows = []
    for fam, counts in score_counts(pred, gt).items():
        rows += ratio_rows(counts, method=pred.method, family=fam, image_id=gt.frame.image_id)
    return rows


def _row(image_id, method, family, metric, value, num, den) -> dict:
    return {"image_id": image_id, "method": method, "family": family, "metric": metric,
            "value": float(value), "num": float(num), "den": float(den)}


def evaluate_image(frame: Frame, gt_scene: SceneModel, methods: list[str], *,
                   cfg: EvalConfig = EvalConfig(), models: ModelLoader | None = None, seed: int = 0,
                   predictions: dict[str, Prediction] | None = None,
                   options: dict[str, dict] | None = None) -> tuple[list[dict], list[dict]]:
    """Predict with each registered method and score it: the per-image unit of a run.

    Parameters
    ----------
    frame : Frame, observed (with GT instances, handed only to methods needing them)
    gt_scene : SceneModel, the GT model
    methods : list of registered method names (see :func:`list_methods`)
    predictions : dict, optional, extra ready-made predictions ``{method: Prediction}``
        (e.g. the pipeline's stored ``SceneModel``) scored alongside
    options : dict, optional, per-method options

    Returns
    -------
    rows : list of dict, metric rows plus ``timing`` (``predict``, ``score``
        seconds) and ``status`` (``ok`` 1/0) rows per method
    errors : list of dict ``{image_id, stage, message}`` (the workspace's error
        rows; ``stage`` = ``evaluate:predict:<method>`` or ``evaluate:score:<method>``),
        one per failed method; a failing method does not stop the others
    """
    image_id = frame.image_id
    rows: list[dict] = []
    errors: list[dict] = []
    gt = prepare_ground_truth(frame, gt_scene, cfg)
    todo: list[tuple[str, Prediction | None]] = [(m, None) for m in methods]
    todo += list((predictions or {}).items())
    for name, pred in todo:
        stage = "predict"
        try:
            t0 = time.perf_counter()
            if pred is None:
                pred = predict(name, frame, gt=gt_scene, models=models, seed=seed,
                               options=(options or {}).get(name))
            t1 = time.perf_counter()
            stage = "score"
            mrows = score_prediction(dataclasses.replace(pred, method=name), gt)
            t2 = time.perf_counter()
        except Exception as e:  # one method's failure is recorded, the others go on
            errors.append({"image_id": image_id, "stage": f"evaluate:{stage}:{name}",
                           "message": f"{type(e).__name__}: {e}"})
            rows.append(_row(image_id, name, "status", "ok", 0, 0, 1))
            continue
        rows += mrows
        rows.append(_row(image_id, name, "timing", "predict", t1 - t0, t1 - t0, 1))
        rows.append(_row(image_id, name, "timing", "score", t2 - t1, t2 - t1, 1))
        rows.append(_row(image_id, name, "status", "ok", 1, 1, 1))
    return rows, errors
