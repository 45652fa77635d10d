"""Region-proposal recall of GT object masks (the ``proposals`` metric family).

A GT object is recalled at IoU ``t`` when some proposal's pixel mask overlaps it
with intersection-over-union ≥ ``t``. Besides recall over all GT objects, the
figures are broken down by object size (objects covering ≥ 0.5 % and ≥ 1 % of
the image) and, for ranked proposals, by the number of proposals kept (the
first 10 / 25 / 50 / 100 / 200: the recall-vs-number curve).
"""

from __future__ import annotations

import numpy as np

from .base import Counts, DatasetEvaluator, Ratio

__all__ = ["proposal_iou_matrix", "proposal_best_iou", "proposal_counts", "proposal_curve_counts",
           "ProposalEvaluator", "SIZE_BUCKETS", "CURVE_COUNTS"]

#: (metric suffix, minimum fraction of the image's pixels) of the size breakdown
SIZE_BUCKETS = (("", 0.0), ("_ge05pct", 0.005), ("_ge1pct", 0.01))
#: numbers of proposals of the recall-vs-number curve
CURVE_COUNTS = (10, 25, 50, 100, 200)


def _as_masks(proposals, shape) -> np.ndarray:
    if isinstance(proposals, np.ndarray) and proposals.ndim == 3:
        m = proposals.astype(bool, copy=False)
    else:
        props = list(proposals)
        m = np.stack([np.asarray(p, bool) for p in props]) if props else np.zeros((0,) + shape, bool)
    if m.shape[1:] != shape:
        raise ValueError(f"proposal masks must be (P, {shape[0]}, {shape[1]}), got {m.shape}")
    return m


def proposal_iou_matrix(gt_instances: np.ndarray, proposals, *,
                        gt_none: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel IoU of every proposal with every GT object.

    Parameters
    ----------
    gt_instances : (H, W) int, GT instance map (``gt_none`` = no object)
    proposals : (P, H, W) bool or a sequence of (H, W) bool masks, in rank order

    Returns
    -------
    ids : (G,) GT instance ids; area : (G,) int64 pixels of each GT object;
    iou : (P, G) float64
    """
    gt = np.asanyarray(gt_instances)
    if gt.ndim != 2:
        raise ValueError(f"gt_instances must be an (H, W) instance map, got {gt.shape}")
    masks = _as_masks(proposals, gt.shape)
    ids, inv = np.unique(gt.reshape(-1), return_inverse=True)
    keep = ids != gt_none
    area = np.bincount(inv, minlength=len(ids))
    iou = np.zeros((len(masks), len(ids)))
    for k, m in enumerate(masks.reshape(len(masks), gt.size)):
        inter = np.bincount(inv[m], minlength=len(ids))
        union = area + np.count_nonzero(m) - inter
        iou[k] = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
    return ids[keep], area[keep].astype(np.int64), iou[:, keep]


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
    ids, _, iou = proposal_iou_matrix(gt_instances, proposals, gt_none=gt_none)
    return ids, (iou.max(axis=0) if len(iou) else np.zeros(len(ids)))


def _recall_counts(best: np.ndarray, frac: np.ndarray, suffix: str = "") -> Counts:
    out: Counts = {}
    for tag, lo in SIZE_BUCKETS:
        sel = frac >= lo
        b, n = best[sel], int(np.count_nonzero(sel))
        out[f"recall_iou50{tag}{suffix}"] = Ratio(np.count_nonzero(b >= 0.5), n)
        out[f"recall_iou70{tag}{suffix}"] = Ratio(np.count_nonzero(b >= 0.7), n)
        out[f"mean_best_iou{tag}{suffix}"] = Ratio(float(b.sum()), n)
    return out


def proposal_counts(gt_instances: np.ndarray, proposals, *, gt_none: int = 0,
                    curve: tuple[int, ...] = ()) -> Counts:
    """Recall of the GT objects by the proposals, pooled over GT objects.

    ``recall_iou50`` / ``recall_iou70`` (GT objects with a proposal of IoU ≥ 0.5 / 0.7,
    ``Ratio(#recalled, #GT)``) and ``mean_best_iou`` (``Ratio(Σ best IoU, #GT)``) over all
    GT objects, and the same with suffix ``_ge05pct`` / ``_ge1pct`` over the objects
    covering at least 0.5 % / 1 % of the image. With ``curve`` (numbers of proposals),
    also every figure over the first N proposals only, suffix ``_at{N}`` (proposals are
    taken in the order given, i.e. their rank).
    """
    gt = np.asanyarray(gt_instances)
    ids, area, iou = proposal_iou_matrix(gt, proposals, gt_none=gt_none)
    frac = area / max(gt.size, 1)
    best = iou.max(axis=0) if len(iou) else np.zeros(len(ids))
    out = _recall_counts(best, frac)
    for n in curve:
        sub = iou[: int(n)]
        out.update(_recall_counts(sub.max(axis=0) if len(sub) else np.zeros(len(ids)), frac, f"_at{int(n)}"))
    return out


def proposal_curve_counts(gt_instances: np.ndarray, proposals, *, gt_none: int = 0,
                          counts: tuple[int, ...] = CURVE_COUNTS) -> Counts:
    """:func:`proposal_counts` with the recall-vs-number curve at ``counts`` proposals."""
    return proposal_counts(gt_instances, proposals, gt_none=gt_none, curve=counts)


class ProposalEvaluator(DatasetEvaluator):
    """Pooled proposal recall over all GT objects of all images."""

    family = "proposals"

    def counts(self, gt_instances, proposals, **kw) -> Counts:
        return proposal_counts(gt_instances, proposals, **kw)
