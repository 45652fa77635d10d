"""Instance-segmentation coverage, RMRC protocol (paper §4.4)."""

from __future__ import annotations

import numpy as np

from .base import Counts, DatasetEvaluator, Ratio

__all__ = ["best_iou_per_region", "coverage_counts", "SegmentationEvaluator"]


def _iou_matrix(a: np.ndarray, b: np.ndarray, a_none: int, b_none: int):
    """IoU between every region of label map ``a`` and every region of ``b``.

    Returns (a_ids, b_ids, areas_a, iou (len(a_ids), len(b_ids))).
    """
    a_ids, a_inv = np.unique(a.reshape(-1), return_inverse=True)
    b_ids, b_inv = np.unique(b.reshape(-1), return_inverse=True)
    inter = np.zeros((len(a_ids), len(b_ids)), np.int64)
    np.add.at(inter, (a_inv, b_inv), 1)
    area_a = inter.sum(1)
    area_b = inter.sum(0)
    union = area_a[:, None] + area_b[None, :] - inter
    iou = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    ka, kb = a_ids != a_none, b_ids != b_none
    return a_ids[ka], b_ids[kb], area_a[ka], iou[np.ix_(ka, kb)]


def best_iou_per_region(gt_regions: np.ndarray, pred_regions: np.ndarray, *,
                        gt_none: int = 0, pred_none: int = -1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each GT region, the best IoU over the predicted regions.

    Parameters
    ----------
    gt_regions : (H, W) int, GT region ids; ``gt_none`` = no region
        (SynthRooms / NYU instance maps: 0 = none, k = object id + 1).
    pred_regions : (H, W) int, predicted region ids (e.g. the rendered
        instance map); ``pred_none`` = no region (the renderer's -1).

    Returns
    -------
    ids : (G,) int, GT region ids
    areas : (G,) int64, pixel areas
    best_iou : (G,) float64 in [0, 1] (0 if no predicted region overlaps)
    """
    gt = np.asanyarray(gt_regions)
    pred = np.asanyarray(pred_regions)
    if gt.ndim != 2 or gt.shape != pred.shape:
        raise ValueError(f"gt_regions and pred_regions must be (H, W) maps of one shape, got {gt.shape}, {pred.shape}")
    ids, _, areas, iou = _iou_matrix(gt, pred, gt_none, pred_none)
    best = iou.max(1) if iou.shape[1] else np.zeros(len(ids))
    return ids, areas, best


def coverage_counts(gt_regions: np.ndarray, pred_regions: np.ndarray, *,
                    gt_none: int = 0, pred_none: int = -1) -> Counts:
    """MeanCov of one image, weighted and unweighted by GT region area.

    Returns
    -------
    counts : {"mean_cov_weighted": Ratio(Σ_r |r|·IoU_r, Σ_r |r|),
        "mean_cov_unweighted": Ratio(Σ_r IoU_r, #regions)}
        The per-image value is the image's coverage; the dataset figure is
        the *mean of per-image values* (RMRC), see :class:`SegmentationEvaluator`.

    References
    ----------
    Guo, Zou, Hoiem, §4.4 "Instance Segmentation", Fig. 7; RMRC 2014.
    """
    _, areas, best = best_iou_per_region(gt_regions, pred_regions, gt_none=gt_none, pred_none=pred_none)
    return {"mean_cov_weighted": Ratio(float(np.sum(areas * best)), float(areas.sum())),
            "mean_cov_unweighted": Ratio(float(best.sum()), len(best))}


class SegmentationEvaluator(DatasetEvaluator):
    """MeanCovW / MeanCovU: per-image coverage, averaged over images (RMRC)."""

    family = "segmentation"
    pooling = "mean"

    def counts(self, gt_regions, pred_regions, **kw) -> Counts:
        return coverage_counts(gt_regions, pred_regions, **kw)
