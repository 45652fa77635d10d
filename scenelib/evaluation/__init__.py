"""The evaluation of the paper's §4: metrics, per-image scoring, the method registry.

Evaluators accumulate mergeable counts (:class:`Ratio`: ``num``/``den``), so a
dataset figure is Σnum / Σden and a per-image figure is the same computation
on one image. :func:`evaluate_image` is the reusable
"predict + score → rows" unit; :mod:`.tables` turns rows into the paper's tables.
"""

from .base import CONSTANTS, Counts, DatasetEvaluator, Ratio, pool, ratio_rows
from .frame import frame_counts, frame_error_deg, manhattan_symmetries
from .layout import LayoutDepthEvaluator, LayoutLabelEvaluator, layout_depth_counts, layout_label_counts
from .prediction import FAMILIES, IMAGE_FAMILIES, Prediction
from .proposals import ProposalEvaluator, proposal_best_iou, proposal_counts
from .registry import MethodInputs, get_method, list_methods, predict, register_method
from .retrieval import RetrievalEvaluator, rank_database, retrieval_counts, topk_confusion
from .scoring import EvalConfig, GroundTruth, evaluate_image, prepare_ground_truth, score_counts, score_prediction
from .segmentation import SegmentationEvaluator, best_iou_per_region, coverage_counts
from .voxels import (FreespaceEvaluator, OccupancyEvaluator, VoxelScope, distance_to, free_in_front_of,
                     voxel_counts, voxel_scope, voxelize_in_scope)

__all__ = [
    "CONSTANTS", "Counts", "DatasetEvaluator", "Ratio", "pool", "ratio_rows",
    "frame_counts", "frame_error_deg", "manhattan_symmetries",
    "LayoutDepthEvaluator", "LayoutLabelEvaluator", "layout_depth_counts", "layout_label_counts",
    "FAMILIES", "IMAGE_FAMILIES", "Prediction",
    "ProposalEvaluator", "proposal_best_iou", "proposal_counts",
    "MethodInputs", "get_method", "list_methods", "predict", "register_method",
    "RetrievalEvaluator", "rank_database", "retrieval_counts", "topk_confusion",
    "EvalConfig", "GroundTruth", "evaluate_image", "prepare_ground_truth", "score_counts", "score_prediction",
    "SegmentationEvaluator", "best_iou_per_region", "coverage_counts",
    "FreespaceEvaluator", "OccupancyEvaluator", "VoxelScope", "distance_to", "free_in_front_of",
    "voxel_counts", "voxel_scope", "voxelize_in_scope",
]
