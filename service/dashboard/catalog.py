"""What the report's methods and metrics mean, and which way each metric is better."""

from __future__ import annotations

__all__ = ["METHOD_NOTES", "METRIC_NOTES", "FAMILY_NOTES", "HEADLINE", "MEMORY_METRICS", "higher_is_better",
           "method_note", "metric_note"]

#: one line per method (retrieval feature sets are described by :func:`method_note`)
METHOD_NOTES: dict[str, str] = {
    "ours_auto": "the full pipeline (layout, automatic region proposals, retrieval, fitting, composition)",
    "ours_annotated": "the full pipeline on the ground-truth object regions instead of proposals",
    "ours_layout": "layout proposals alone (planes, extents, cut-outs), before composition",
    "visible_labeler": "per-pixel layout class of the structure classifier, no reasoning about occlusion "
                       "(NYUParser-like)",
    "box_layout": "one cuboid room fitted to the depth (after Zhang et al.)",
    "sensor": "the observed depth taken as the layout depth; free space is what lies in front of it",
    "bbox": "3D bounding boxes around the points of the ground-truth segments",
    "cc_segments": "connected components of the per-pixel structure-class map (after Gupta et al.)",
    "gt_render": "the ground-truth 3D model rendered: an upper bound of what the metrics can give",
}

_FEATURES = {"3d": "3D features (normals, box, colour)", "sift": "SIFT-like bags of words",
             "color": "colour", "normal": "normals", "bbox": "box size and position"}

#: family → what it measures (one line)
FAMILY_NOTES: dict[str, str] = {
    "layout_label": "pixels whose layout class (floor, ceiling, 3 walls) is wrong, visible and behind "
                    "objects; pooled Σwrong/Σpixels, lower is better",
    "layout_depth": "mean |depth of the predicted room − GT room| per pixel in metres, pooled over pixels; "
                    "lower is better",
    "frame": "angle between the estimated and the true room axes, mean over images; lower is better",
    "freespace": "voxels predicted free that are free (precision) and free voxels found (recall), pooled "
                 "over voxels; ε: within 5 % of the depth",
    "occupancy": "voxels predicted occupied by objects that are (precision) and occupied voxels found "
                 "(recall), pooled over voxels; ε: within 5 % of the depth",
    "segmentation": "RMRC instance coverage: mean best IoU of each GT region, weighted by area (W) or not (U), "
                    "mean over images",
    "retrieval": "test regions whose nearest training exemplar (or one of the 10 nearest) has the right "
                 "category, pooled over regions",
    "proposals": "GT objects overlapped by a region proposal at IoU ≥ 0.5 / 0.7, pooled over objects",
    "timing": "wall seconds per image and stage (mean over images); lower is better",
    "memory": "peak resident memory of the worker per image, MiB; lower is better",
    "status": "fraction of images whose every stage finished",
}

#: (family, metric) → one line, where the family's note is not enough
METRIC_NOTES: dict[tuple[str, str], str] = {
    ("layout_label", "err_overall"): "layout error over all pixels with a GT layout class (%)",
    ("layout_label", "err_occluded"): "layout error on pixels where an object hides the room (%)",
    ("layout_label", "err_visible"): "layout error on pixels where the room itself is seen (%)",
    ("layout_depth", "err_overall"): "room depth error over all pixels (m)",
    ("layout_depth", "err_occluded"): "room depth error behind objects (m)",
    ("layout_depth", "err_visible"): "room depth error where the room is seen (m)",
    ("frame", "err_deg"): "room frame error (degrees)",
    ("segmentation", "mean_cov_weighted"): "MeanCovW: coverage weighted by region area",
    ("segmentation", "mean_cov_unweighted"): "MeanCovU: every region counts the same",
    ("retrieval", "top1_acc"): "1-NN category accuracy",
    ("retrieval", "top10_acc"): "right category among the 10 nearest exemplars",
    ("proposals", "recall_iou50"): "GT objects recalled at IoU 0.5",
    ("proposals", "recall_iou70"): "GT objects recalled at IoU 0.7",
    ("proposals", "mean_best_iou"): "mean over GT objects of the best proposal's IoU",
    ("status", "ok"): "images whose stages all finished",
    ("timing", "peak_rss_mb"): "peak resident memory (MiB)",
}

#: rows of the ``timing`` family that are not seconds
MEMORY_METRICS = frozenset({"peak_rss_mb"})

#: the headline figures (family, metric, label), shown in trends, comparisons and the Prefect artifact
HEADLINE: tuple[tuple[str, str, str], ...] = (
    ("layout_label", "err_overall", "layout error (%)"),
    ("layout_depth", "err_overall", "layout depth error (m)"),
    ("frame", "err_deg", "room frame error (°)"),
    ("freespace", "precision", "free-space precision"),
    ("freespace", "recall", "free-space recall"),
    ("occupancy", "precision", "occupancy precision"),
    ("occupancy", "recall", "occupancy recall"),
    ("segmentation", "mean_cov_weighted", "MeanCovW"),
    ("status", "ok", "images ok (fraction)"),
)

_LOWER = {"layout_label", "layout_depth", "frame", "timing", "memory"}


def higher_is_better(family: str, metric: str) -> bool:
    """Direction of a metric: errors, seconds and memory are better lower, the rest higher."""
    if family == "timing" or metric in MEMORY_METRICS:
        return False
    if family in _LOWER or metric.startswith("err"):
        return False
    return True


def method_note(method: str) -> str:
    """One line saying what ``method`` is (``raw:``/``cca:`` retrieval feature sets spelled out)."""
    if method in METHOD_NOTES:
        return METHOD_NOTES[method]
    if ":" in method:
        metric, feats = method.split(":", 1)
        base, *dropped = feats.split("-")
        used = " + ".join(_FEATURES.get(f, f) for f in base.split("+"))
        text = ("CCA-learned metric" if metric == "cca" else "Euclidean distance on raw features") + f" on {used}"
        if dropped:
            text += " without " + ", ".join(_FEATURES.get(f, f) for f in dropped)
        return text
    return "a registered method (no description)"


def metric_note(family: str, metric: str) -> str:
    """One line for a metric: its own note, else its family's."""
    return METRIC_NOTES.get((family, metric)) or FAMILY_NOTES.get(family, "")
