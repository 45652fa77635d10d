"""Hand-computed cases for every metric of the paper's §4 (expected values worked out here)."""

import math

import numpy as np
import pytest

from scenelib.evaluation import (
    LayoutLabelEvaluator, Ratio, RetrievalEvaluator, SegmentationEvaluator, VoxelScope,
    coverage_counts, frame_error_deg, layout_depth_counts, layout_label_counts, manhattan_symmetries,
    proposal_counts, retrieval_counts, voxel_counts,
)
from scenelib.voxel import VoxelGrid

from ._evaluation_scenes import axis_rotation


# -- counts --------------------------------------------------------------------------

def test_ratio_pools_and_nan_on_empty():
    assert (Ratio(1, 2) + Ratio(0, 8)).value == pytest.approx(0.1)
    assert math.isnan(Ratio(0, 0).value)


# -- layout labels / depth -------------------------------------------------------------

GT_LAB = np.array([[1, 1, 3], [0, 5, 5]])
PRED_LAB = np.array([[1, 2, 3], [4, 5, 0]])
OCC = np.array([[False, True, False], [False, True, True]])


def test_layout_label_error_by_hand():
    c = layout_label_counts(PRED_LAB, GT_LAB, OCC, ~OCC)
    # GT label 0 at (1,0) is not counted -> 5 pixels; wrong: (0,1) 2≠1 and (1,2) 0≠5
    assert (c["err_overall"].num, c["err_overall"].den) == (2, 5)
    # occluded & counted: (0,1), (1,1), (1,2) -> 2 wrong of 3
    assert (c["err_occluded"].num, c["err_occluded"].den) == (2, 3)
    # visible & counted: (0,0), (0,2) -> none wrong
    assert (c["err_visible"].num, c["err_visible"].den) == (0, 2)


def test_layout_label_rejects_wrong_shape():
    with pytest.raises(ValueError, match="pred_labels must be"):
        layout_label_counts(PRED_LAB[:1], GT_LAB, OCC, ~OCC)


def test_layout_depth_error_by_hand():
    gt = np.array([[2.0, 2.0], [3.0, 0.0]])
    pred = np.array([[2.5, 2.0], [0.0, 1.0]])
    occ = np.array([[True, False], [True, False]])
    c = layout_depth_counts(pred, gt, occ, ~occ)
    # counted: 3 pixels (GT 0 excluded); |Δ| = 0.5, 0, 3 (a missing prediction counts as 0 m)
    assert c["err_overall"].num == pytest.approx(3.5) and c["err_overall"].den == 3
    assert c["err_occluded"].num == pytest.approx(3.5) and c["err_occluded"].den == 2
    assert c["err_visible"].value == pytest.approx(0.0) and c["err_visible"].den == 1


def test_pooled_differs_from_mean_of_images():
    ev = LayoutLabelEvaluator()
    # image A: 1 wrong of 2 counted (0.5); image B: 0 wrong of 8 (0.0)
    a = np.array([[1, 2]]), np.array([[1, 1]])
    b = np.full((2, 4), 3), np.full((2, 4), 3)
    for pred, gt in (a, b):
        ev.process(pred, gt, np.zeros(gt.shape, bool), np.ones(gt.shape, bool))
    per_image = [c["err_overall"].value for _, c in ev.per_image]
    assert per_image == [0.5, 0.0]
    assert ev.evaluate()["err_overall"] == pytest.approx(1 / 10)  # pooled Σnum/Σden, not 0.25


# -- voxels ----------------------------------------------------------------------------

def _scope(mask=None, depth=20.0, size=1.0):
    g = VoxelGrid((0.0, 0.0, 0.0), size, (4, 4, 4))
    mask = np.ones(g.shape, bool) if mask is None else mask
    return VoxelScope(g, np.eye(3), mask, np.full(g.shape, depth, np.float32), np.zeros(g.shape, np.int32))


def _slab(x0, x1):
    v = np.zeros((4, 4, 4), bool)
    v[x0:x1] = True
    return v


def test_voxel_precision_recall_by_hand():
    gt, pred = _slab(0, 2), _slab(1, 3)  # 32 voxels each, overlap x=1: 16
    c = voxel_counts(pred, gt, _scope(depth=20.0))  # ε = 0.05·20 = 1 voxel
    assert (c["precision"].num, c["precision"].den) == (16, 32)
    assert (c["recall"].num, c["recall"].den) == (16, 32)
    # x=2 voxels are 1 voxel from GT x=1; GT x=0 is 1 voxel from pred x=1: all within ε
    assert c["precision_eps"].value == 1.0 and c["recall_eps"].value == 1.0


def test_voxel_eps_rejects_beyond_tolerance():
    gt, pred = _slab(0, 2), _slab(1, 3)
    c = voxel_counts(pred, gt, _scope(depth=10.0))  # ε = 0.5 voxel: only exact overlaps count
    assert c["precision_eps"].value == 0.5 and c["recall_eps"].value == 0.5
    far = voxel_counts(_slab(3, 4), _slab(0, 1), _scope(depth=50.0))  # ε = 2.5 voxels, gap 3
    assert far["precision_eps"].value == 0.0 and far["recall_eps"].value == 0.0
    near = voxel_counts(_slab(3, 4), _slab(0, 1), _scope(depth=60.0))  # ε = 3 voxels
    assert near["precision_eps"].value == 1.0


def test_voxel_scope_excludes_voxels():
    gt, pred = _slab(0, 2), _slab(1, 3)
    mask = _slab(0, 2)  # pred's x=2 slab is out of scope
    c = voxel_counts(pred, gt, _scope(mask))
    assert (c["precision"].num, c["precision"].den) == (16, 16)
    assert (c["recall"].num, c["recall"].den) == (16, 32)


def test_voxel_empty_sets_are_nan_not_zero():
    empty = np.zeros((4, 4, 4), bool)
    c = voxel_counts(empty, _slab(0, 1), _scope())
    assert math.isnan(c["precision"].value) and c["recall"].value == 0.0


# -- segmentation ----------------------------------------------------------------------

def _two_regions():
    gt = np.zeros((4, 4), int)
    gt[:, :2] = 1      # region 1: 8 px
    gt[:2, 2:] = 2     # region 2: 4 px
    pred = np.full((4, 4), -1)
    pred[:, :3] = 7    # one predicted region over columns 0..2: 12 px
    return gt, pred


def test_coverage_two_regions_by_hand():
    gt, pred = _two_regions()
    c = coverage_counts(gt, pred)
    # IoU(r1, A) = 8/12; IoU(r2, A) = 2/(4+12-2) = 1/7
    assert c["mean_cov_weighted"].value == pytest.approx((8 * 2 / 3 + 4 / 7) / 12)
    assert c["mean_cov_unweighted"].value == pytest.approx((2 / 3 + 1 / 7) / 2)
    pred[:2, 2:] = 9   # now region 2 is predicted exactly; A shrinks to 10 px: IoU(r1) = 8/10
    c = coverage_counts(gt, pred)
    assert c["mean_cov_unweighted"].value == pytest.approx((0.8 + 1.0) / 2)


def test_segmentation_is_mean_over_images():
    gt, pred = _two_regions()
    ev = SegmentationEvaluator()
    ev.process(gt, pred)                       # weighted 31/63 over 12 px
    ev.process(np.ones((1, 1), int), np.zeros((1, 1), int))  # 1 px, IoU 1
    w1 = (8 * 2 / 3 + 4 / 7) / 12
    assert ev.evaluate()["mean_cov_weighted"] == pytest.approx((w1 + 1.0) / 2)  # not (12·w1 + 1)/13


# -- retrieval -------------------------------------------------------------------------

DB = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 5.0]])
DB_LAB = np.array(["chair", "table", "chair"])
Q = np.array([[0.9, 0.0], [0.4, 0.0], [0.6, 4.0]])
Q_LAB = np.array(["table", "chair", "table"])


def test_retrieval_three_item_database():
    c = retrieval_counts(Q, Q_LAB, DB, DB_LAB, k=2)
    # q1 -> item 1 (table) ✓; q2 -> item 0 (chair) ✓; q3 -> item 2 (chair, 1.17) ✗, 2nd item 1 (4.02) table ✓
    assert (c["top1_acc"].num, c["top1_acc"].den) == (2, 3)
    assert (c["top2_acc"].num, c["top2_acc"].den) == (3, 3)
    # a projection onto x only: q3 (x=0.6) -> item 1 (table, 0.4) ✓
    c = retrieval_counts(Q, Q_LAB, DB, DB_LAB, k=2, projection=np.array([[1.0], [0.0]]))
    assert c["top1_acc"].value == 1.0


def test_retrieval_confusion_top1_and_topk():
    ev = RetrievalEvaluator(k=2)
    ev.process(Q, Q_LAB, DB, DB_LAB)
    cats, m1 = ev.confusion(top=1, categories=["chair", "table"])
    # true table: q1 -> table, q3 -> chair; true chair: q2 -> chair
    np.testing.assert_allclose(m1, [[1.0, 0.0], [0.5, 0.5]])
    _, m2 = ev.confusion(top=2, categories=["chair", "table"])
    np.testing.assert_allclose(m2, np.eye(2))
    assert ev.evaluate()["top1_acc"] == pytest.approx(2 / 3)


def test_retrieval_rejects_dimension_mismatch():
    with pytest.raises(ValueError, match="differ in dimension"):
        retrieval_counts(Q[:, :1], Q_LAB, DB, DB_LAB)


# -- frame -----------------------------------------------------------------------------

def test_frame_error_modulo_symmetries():
    assert len(manhattan_symmetries()) == 24 and len(manhattan_symmetries("vertical")) == 4
    I = np.eye(3)
    assert frame_error_deg(axis_rotation(2, 10) @ I, I) == pytest.approx(10.0)
    assert frame_error_deg(axis_rotation(1, 93) @ I, I) == pytest.approx(3.0)  # 90° about up is a symmetry
    assert frame_error_deg(axis_rotation(0, 90), I) == pytest.approx(0.0, abs=1e-6)
    assert frame_error_deg(axis_rotation(0, 90), I, symmetries="vertical") == pytest.approx(90.0)
    with pytest.raises(ValueError, match="orthonormal"):
        frame_error_deg(2 * I, I)


# -- proposals -------------------------------------------------------------------------

def test_proposal_recall_by_hand():
    gt = np.zeros((4, 4), int)
    gt[:, :2] = 1        # 8 px
    gt[:2, 2:] = 2       # 4 px
    p1 = np.zeros((4, 4), bool)
    p1[:3, :2] = True    # 6 px inside object 1: IoU 6/8
    p2 = np.zeros((4, 4), bool)
    p2[:3, 2:] = True    # 6 px covering object 2: IoU 4/6
    c = proposal_counts(gt, [p1, p2])
    assert (c["recall_iou50"].num, c["recall_iou50"].den) == (2, 2)
    assert (c["recall_iou70"].num, c["recall_iou70"].den) == (1, 2)
    assert c["mean_best_iou"].value == pytest.approx((0.75 + 4 / 6) / 2)
    c = proposal_counts(gt, [])
    assert c["recall_iou50"].value == 0.0 and c["mean_best_iou"].den == 2


def test_proposal_recall_by_size_and_number():
    gt = np.zeros((10, 20), int)      # 200 px
    gt[:5, :4] = 1                    # 20 px = 10 % of the image
    gt[9, 19] = 2                     # 1 px = 0.5 % of the image
    big = gt == 1
    tiny = gt == 2
    c = proposal_counts(gt, [tiny, big], curve=(1, 2))
    assert (c["recall_iou50"].num, c["recall_iou50"].den) == (2, 2)
    assert (c["recall_iou50_ge05pct"].num, c["recall_iou50_ge05pct"].den) == (2, 2)
    assert (c["recall_iou50_ge1pct"].num, c["recall_iou50_ge1pct"].den) == (1, 1)
    # the first proposal only: the tiny object
    assert (c["recall_iou50_at1"].num, c["recall_iou50_at1"].den) == (1, 2)
    assert c["recall_iou70_ge1pct_at1"].value == 0.0 and c["mean_best_iou_at2"].value == 1.0
    assert "recall_iou50_at10" not in c
