"""Layout pixel-labelling error and layout depth error (paper §4.1)."""

from __future__ import annotations

import numpy as np

from .base import CONSTANTS, Counts, DatasetEvaluator, Ratio

__all__ = ["layout_label_counts", "layout_depth_counts", "LayoutLabelEvaluator", "LayoutDepthEvaluator"]

_SUBSETS = ("overall", "occluded", "visible")


def _check_maps(name: str, shape: tuple[int, int], **maps: np.ndarray) -> dict[str, np.ndarray]:
    out = {}
    for k, a in maps.items():
        a = np.asanyarray(a)
        if a.shape != shape:
            raise ValueError(f"{name}: {k} must be {shape} like the ground truth, got {a.shape}")
        out[k] = a
    return out


def _subset_masks(valid: np.ndarray, occluded: np.ndarray, visible: np.ndarray) -> dict[str, np.ndarray]:
    return {"overall": valid, "occluded": valid & occluded, "visible": valid & visible}


def layout_label_counts(pred_labels: np.ndarray, gt_labels: np.ndarray,
                        occluded: np.ndarray, visible: np.ndarray) -> Counts:
    """Wrong / counted pixels of a 5-class layout labelling.

    Parameters
    ----------
    pred_labels : (H, W) int, predicted layout label per pixel (0..5; 0 =
        none / opening), the render of the predicted layout surfaces alone.
    gt_labels : (H, W) int, the GT layout surfaces rendered alone. Pixels with
        label 0 (openings, misses) are not counted.
    occluded : (H, W) bool, the GT render with objects shows an object here.
    visible : (H, W) bool, the GT render's first hit is a layout surface.

    Returns
    -------
    counts : {"err_overall", "err_occluded", "err_visible": Ratio(wrong, counted)}

    References
    ----------
    Guo, Zou, Hoiem, §4.1 "Layout Evaluation", Fig. 4(a).
    """
    gt = np.asanyarray(gt_labels)
    m = _check_maps("layout_label_counts", gt.shape, pred_labels=pred_labels,
                    occluded=occluded, visible=visible)
    valid = gt > 0
    wrong = m["pred_labels"] != gt
    return {f"err_{k}": Ratio(np.count_nonzero(wrong & s), np.count_nonzero(s))
            for k, s in _subset_masks(valid, m["occluded"].astype(bool), m["visible"].astype(bool)).items()}


def layout_depth_counts(pred_depth: np.ndarray, gt_depth: np.ndarray,
                        occluded: np.ndarray, visible: np.ndarray) -> Counts:
    """Σ|predicted layout depth − GT layout depth| and pixel counts.

    Parameters
    ----------
    pred_depth : (H, W) float, metres, the predicted layout's depth (for the
        ``sensor`` baseline, the observed depth). A missing prediction (0)
        where the GT has a layout counts with error ``gt_depth`` (as if the
        prediction were 0 m): leaving such pixels out would reward gaps.
    gt_depth : (H, W) float, metres, depth of the GT layout rendered alone;
        pixels with 0 (openings, misses) are not counted.
    occluded, visible : (H, W) bool, as in :func:`layout_label_counts`.

    Returns
    -------
    counts : {"err_overall", "err_occluded", "err_visible": Ratio(Σ|Δ| m, pixels)}

    References
    ----------
    Guo, Zou, Hoiem, §4.1, Fig. 4(c).
    """
    gt = np.asanyarray(gt_depth, dtype=np.float64)
    m = _check_maps("layout_depth_counts", gt.shape, pred_depth=pred_depth,
                    occluded=occluded, visible=visible)
    pred = np.nan_to_num(np.asarray(m["pred_depth"], np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    pred = np.where(pred > CONSTANTS.min_depth, pred, 0.0)
    valid = gt > CONSTANTS.min_depth
    err = np.abs(pred - gt)
    return {f"err_{k}": Ratio(float(err[s].sum()), np.count_nonzero(s))
            for k, s in _subset_masks(valid, m["occluded"].astype(bool), m["visible"].astype(bool)).items()}


class LayoutLabelEvaluator(DatasetEvaluator):
    """Pooled layout pixel-labelling error (Σwrong / Σpixels)."""

    family = "layout_label"

    def counts(self, pred_labels, gt_labels, occluded, visible) -> Counts:
        return layout_label_counts(pred_labels, gt_labels, occluded, visible)


class LayoutDepthEvaluator(DatasetEvaluator):
    """Pooled mean absolute layout depth error (Σ|Δ| / Σpixels, metres)."""

    family = "layout_depth"

    def counts(self, pred_depth, gt_depth, occluded, visible) -> Counts:
        return layout_depth_counts(pred_depth, gt_depth, occluded, visible)
