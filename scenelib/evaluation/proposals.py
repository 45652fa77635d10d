"""Region-proposal recall of GT object masks (DESIGN §6 ``proposals``)."""

from __future__ import annotations

import numpy as np

from .base import Counts, DatasetEvaluator, Ratio

__all__ = ["proposal_best_iou", "proposal_counts", "ProposalEvaluator"]


def _as_masks(proposals, shape) -> np.ndarray:
    if isinstance(proposals, np.ndarray) and proposals.ndim == 3:
        m = proposals.astype(bool, copy=False)
    else:
        props = list(proposals)
        m = np.stack([np.asarray(p, bool) for p in props]) if props else np.zeros((0,) + shape, bool)
    if m.shape[1:] != shape:
        raise ValueError(f"proposal masks must be (P, {shape[0]}, {shape[1]}), got {m.shape}")
    return m


def proposal_best_iou(gt_instances: np.ndarray, proposals, *, gt_none: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Best IoU of every GT object mask over a set of (possibly overlapping) proposals.

    Parameters
    ----------
    gt_instances : (H, W) int, GT instance map (``gt_none`` = no object)
    proposals : (P, H, W) bool or a sequence of (H, W) bool masks

    Returns
    -------
    ids : (G,) GT instance ids; best_iou : (G,) float64 (0 without proposals)
    """
    gt = np.asanyarray(gt_instances)
    if gt.ndim != 2:
        raise ValueError(f"gt_instances must be an (H, W) instance map, got {gt.shape}")
    masks = _as_masks(proposals, gt.shape)
    ids, inv = np.unique(gt.reshape(-1), return_inverse=True)
    keep = ids != gt_none
    area = np.bincount(inv, minlength=len(ids))
    best = np.zeros(len(ids))
    for m in masks.reshape(len(masks), gt.size):
        inter = np.bincount(inv[m], minlength=len(ids))
        union = area + np.count_nonzero(m) - inter
        best = np.maximum(best, np.where(union > 0, inter / np.maximum(union, 1), 0.0))
    return ids[keep], best[keep]


def proposal_counts(gt_instances: np.ndarray, proposals, *, gt_none: int = 0) -> Counts:
    """``recall_iou50``, ``recall_iou70`` (GT objects with a proposal of IoU ≥ t) and ``mean_best_iou``.

    Counts pool over GT objects: Ratio(#recalled, #GT), Ratio(Σ best IoU, #GT).
    """
    _, best = proposal_best_iou(gt_instances, proposals, gt_none=gt_none)
    n = len(best)
    return {"recall_iou50": Ratio(np.count_nonzero(best >= 0.5), n),
            "recall_iou70": Ratio(np.count_nonzero(best >= 0.7), n),
            "mean_best_iou": Ratio(float(best.sum()), n)}


class ProposalEvaluator(DatasetEvaluator):
    """Pooled proposal recall over all GT objects of all images."""

    family = "proposals"

    def counts(self, gt_instances, proposals, **kw) -> Counts:
        return proposal_counts(gt_instances, proposals, **kw)
