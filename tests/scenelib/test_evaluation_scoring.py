"""Per-image scoring on tiny hand-made scenes: GT vs itself, voxel shifts, ε, scope rules, registry."""

import math

import numpy as np
import pytest

from scenelib.evaluation import (
    Prediction, evaluate_image, prepare_ground_truth, register_method, score_counts, voxel_scope,
)
from scenelib.evaluation.registry import _REGISTRY
from scenelib.render import render
from scenelib.scene import SceneModel

from ._evaluation_scenes import CAM, R_LEVEL, box_object, box_room, frame_of, rect

S = 0.03  # voxel size


def _aligned_box(i0, j0, k0, n=(4, 4, 4), id=0):
    """A box whose faces lie on 0.03 m grid planes: x ∈ [i0, i0+nx]·S etc. (camera frame)."""
    lo = np.array([i0, j0, k0], float) * S
    return box_object(lo, lo + np.array(n) * S, id=id)


def _scene_with(*objects):
    s = box_room()
    s.objects = list(objects)
    return s


def _value(rows, method, family, metric):
    (r,) = [r for r in rows if (r["method"], r["family"], r["metric"]) == (method, family, metric)]
    return r["value"]


def test_gt_against_itself_is_perfect_on_every_metric():
    gt = _scene_with(_aligned_box(-10, 5, 40, id=0), _aligned_box(8, 0, 60, n=(6, 10, 5), id=1))
    rows, errors = evaluate_image(frame_of(gt), gt, ["gt_render"])
    assert errors == []
    fams = {r["family"] for r in rows}
    assert {"layout_label", "layout_depth", "frame", "occupancy", "freespace", "segmentation"} <= fams
    for r in rows:
        if r["family"] in ("layout_label", "layout_depth", "frame"):
            assert r["value"] == pytest.approx(0.0, abs=1e-9), r
            assert r["family"] == "frame" or r["den"] > 0
        elif r["family"] in ("occupancy", "freespace", "segmentation"):
            assert r["value"] == pytest.approx(1.0), r
            assert r["den"] > 0


@pytest.mark.parametrize("k", [1, 2, 4])
def test_shifting_a_gt_object_by_k_voxels(k):
    gt = _scene_with(_aligned_box(0, 0, 33))           # 4×4×4 voxels at z ≈ 1 m
    gtc = prepare_ground_truth(frame_of(gt), gt)
    assert np.count_nonzero(gtc.occupied) == 64
    pred = Prediction.from_scene(_scene_with(_aligned_box(k, 0, 33)), "shifted", layout=False)
    occ = score_counts(pred, gtc)["occupancy"]
    # overlap (4 − k)·16 voxels of 64 predicted / 64 GT
    assert occ["precision"].value == pytest.approx((4 - k) / 4)
    assert occ["recall"].value == pytest.approx((4 - k) / 4)
    # ε = 0.05·z with z ∈ [0.99, 1.11] m: 0.0495..0.0555 m — one voxel (0.03) is within, two (0.06) are not.
    # Non-overlapping pred slabs lie 1..k voxels from the GT box: only the first one is accepted.
    expected = (4 - k + min(k, 1)) / 4
    assert occ["precision_eps"].value == pytest.approx(expected)
    assert occ["recall_eps"].value == pytest.approx(expected)


def test_eps_accepts_one_voxel_and_rejects_four_at_one_metre():
    plate = dict(n=(1, 4, 4))  # one voxel thick along the shift
    gt = _scene_with(_aligned_box(0, 0, 33, **plate))
    gtc = prepare_ground_truth(frame_of(gt), gt)
    for k, ok in ((1, 1.0), (4, 0.0)):
        pred = Prediction.from_scene(_scene_with(_aligned_box(k, 0, 33, **plate)), "p", layout=False)
        occ = score_counts(pred, gtc)["occupancy"]
        assert occ["precision"].value == 0.0
        assert occ["precision_eps"].value == ok and occ["recall_eps"].value == ok


def test_voxels_behind_the_wall_or_outside_the_frustum_are_not_counted():
    # front wall at z = 3.0 = 100 voxels: a box z ∈ [98, 102]·S straddles it, half behind
    straddle = _aligned_box(0, 0, 98, id=0)
    gt = _scene_with(straddle)
    gtc = prepare_ground_truth(frame_of(gt), gt)
    assert np.count_nonzero(gtc.occupied) == 32      # only the 2 layers in front of the wall
    behind_camera = _aligned_box(-2, 0, -10, id=1)     # inside the room (back wall at −0.6) but z < 0
    outside_view = _aligned_box(-40, 0, 15, id=2)     # x ≈ −1.2 m at z ≈ 0.5 m: left of the frustum
    beyond_wall = _aligned_box(0, 0, 105, id=3)        # entirely behind the front wall
    for extra in (behind_camera, outside_view, beyond_wall):
        pred = Prediction.from_scene(_scene_with(straddle, extra), "p", layout=False)
        occ = score_counts(pred, gtc)["occupancy"]
        assert (occ["precision"].num, occ["precision"].den) == (32, 32)
        # the GT counterpart is not counted either
        gt2 = _scene_with(straddle, extra)
        assert np.count_nonzero(prepare_ground_truth(frame_of(gt2), gt2).occupied) == 32


def test_scope_is_in_front_of_closed_walls_and_inside_the_view():
    hole = rect([-0.3, -0.3, 3.0], [0.6, 0, 0], [0, 0.6, 0])  # a window in the front wall
    gt = box_room(holes=[hole])
    sc = prepare_ground_truth(frame_of(gt), gt).scope

    def in_scope(p_cam):
        q = R_LEVEL @ np.asarray(p_cam, float)
        idx = np.floor((q - np.array(sc.grid.origin)) / sc.grid.size).astype(int)
        if (idx < 0).any() or (idx >= sc.grid.shape).any():
            return False  # outside the grid, which covers the closed layout only
        return bool(sc.mask[tuple(idx)])

    assert in_scope([0.0, 0.0, 2.9])          # in front of the wall
    assert not in_scope([0.0, 0.0, 3.1])      # behind the wall, even through the window
    assert not in_scope([1.0, 0.0, 2.99 + 0.06])  # behind the solid part of the wall
    assert not in_scope([0.0, 0.0, -0.3])     # behind the camera
    assert not in_scope([-1.4, 0.0, 0.5])     # inside the room, outside the frustum
    # every scope voxel projects into the image and is nearer than the GT wall
    z = sc.depth[sc.mask]
    assert z.min() > 0 and z.max() < 3.0


def test_voxel_scope_without_layout_is_empty():
    sc = voxel_scope(np.zeros(CAM.shape, np.float32), CAM, R_LEVEL)
    assert sc.n_voxels == 0


def test_layout_errors_occluded_and_visible_by_render_counts():
    obj = box_object([-0.3, -0.3, 1.5], [0.3, 0.3, 1.8], id=0)
    gt = _scene_with(obj)
    gtc = prepare_ground_truth(frame_of(gt), gt)
    # a prediction with the front wall mislabelled as the left wall
    wrong = box_room()
    wrong.layouts[4].label = 3
    c = score_counts(Prediction.from_scene(wrong, "p"), gtc)["layout_label"]
    lay = render(gt, what="layout").layout
    occ = render(gt).instance >= 0
    front = lay == 5
    assert c["err_overall"].num == np.count_nonzero(front) and c["err_overall"].den == lay.size
    assert c["err_occluded"].num == np.count_nonzero(front & occ) and c["err_occluded"].den == np.count_nonzero(occ)
    assert c["err_visible"].num == np.count_nonzero(front & ~occ)


def test_sensor_layout_depth_error_is_the_occlusion_gap():
    obj = box_object([-0.3, -0.3, 1.5], [0.3, 0.3, 1.8], id=0)
    gt = _scene_with(obj)
    rows, _ = evaluate_image(frame_of(gt), gt, ["sensor"])
    full, lay = render(gt), render(gt, what="layout")
    occ = full.instance >= 0
    gap = float(np.mean(lay.depth[occ] - full.depth[occ]))  # wall depth − box front depth
    assert _value(rows, "sensor", "layout_depth", "err_occluded") == pytest.approx(gap, rel=1e-5)
    assert _value(rows, "sensor", "layout_depth", "err_visible") == pytest.approx(0.0, abs=1e-6)
    # free space from the observed depth: none is wrong, the space hidden behind the box is missed
    assert _value(rows, "sensor", "freespace", "precision") > 0.999
    assert _value(rows, "sensor", "freespace", "recall") < 0.999


def test_registered_method_is_scored_without_editing_the_loop_and_sees_no_answer():
    seen = {}

    @register_method("_test_layout_only", replace=True)
    def _m(inputs):
        seen["gt"], seen["instances"] = inputs.gt, inputs.frame.instances
        return Prediction.from_scene(box_room(), "_test_layout_only")   # the GT layout, no objects

    @register_method("_test_broken", replace=True)
    def _b(inputs):
        raise RuntimeError("boom")

    try:
        gt = _scene_with(_aligned_box(0, 0, 40))
        rows, errors = evaluate_image(frame_of(gt), gt, ["_test_broken", "_test_layout_only"])
        assert seen == {"gt": None, "instances": None}
        assert _value(rows, "_test_layout_only", "layout_label", "err_overall") == 0.0
        assert not any(r["family"] == "occupancy" and r["method"] == "_test_layout_only" for r in rows)
        assert _value(rows, "_test_broken", "status", "ok") == 0.0
        assert _value(rows, "_test_layout_only", "status", "ok") == 1.0
        assert errors == [{"image_id": "img0", "stage": "evaluate:predict:_test_broken",
                           "message": "RuntimeError: boom"}]
    finally:
        _REGISTRY.pop("_test_layout_only", None)
        _REGISTRY.pop("_test_broken", None)


def test_full_model_without_objects_predicts_empty_space():
    gt = _scene_with(_aligned_box(0, 0, 40))
    pred = Prediction.from_scene(SceneModel(CAM, R_LEVEL, box_room().layouts, []), "ours", objects=True)
    c = score_counts(pred, prepare_ground_truth(frame_of(gt), gt))
    assert math.isnan(c["occupancy"]["precision"].value) and c["occupancy"]["recall"].value == 0.0
    assert c["segmentation"]["mean_cov_weighted"].value == 0.0


def test_unknown_method_and_bad_prediction_are_clear_errors():
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        from scenelib.evaluation import get_method
        get_method("nope")
    with pytest.raises(ValueError, match="need a scene"):
        Prediction("x", families=frozenset({"occupancy"}))
