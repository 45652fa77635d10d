"""Baselines: computed from their inputs (never the answer), recovering planted structure."""

import dataclasses

import numpy as np
import pytest

from scenelib.baselines import estimate_room_frame, fit_box_layout, segment_boxes
from scenelib.camera import Camera, backproject
from scenelib.evaluation import evaluate_image, frame_error_deg, predict
from scenelib.scene import LayoutSurface, SceneModel

from ._evaluation_scenes import CAM, axis_rotation, box_object, box_room, frame_of


def _rot_xyz(ax, ay, az):
    return axis_rotation(2, az) @ axis_rotation(1, ay) @ axis_rotation(0, ax)


def _transformed(scene: SceneModel, M: np.ndarray) -> SceneModel:
    """The same room seen by a camera rotated by M (p_new = M p_old)."""
    lays = [LayoutSurface(s.label, np.r_[M @ s.plane[:3], s.plane[3]], s.polygon @ M.T, id=s.id)
            for s in scene.layouts]
    objs = []
    for o in scene.objects:
        T = np.eye(4)
        T[:3, :3] = M
        objs.append(dataclasses.replace(o, object_to_camera=T @ o.object_to_camera))
    return SceneModel(scene.camera, scene.room_from_camera @ M.T, lays, objs)


FURNISHED = [box_object([-0.6, 0.6, 1.5], [0.0, 1.2, 2.1], id=0), box_object([0.5, 0.0, 2.0], [1.0, 1.2, 2.6], id=1)]


@pytest.mark.parametrize("angles", [(0, 0, 0), (12, 25, 4), (-15, -40, 6)])
def test_room_frame_is_recovered_from_depth(angles):
    s = box_room()
    s.objects = list(FURNISHED)
    gt = _transformed(s, _rot_xyz(*angles))
    f = frame_of(gt)
    est = estimate_room_frame(f.depth, CAM)
    assert est.found
    assert frame_error_deg(est.room_from_camera, gt.room_from_camera, symmetries="vertical") < 1.0
    R = est.room_from_camera
    assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R @ R.T, np.eye(3), atol=1e-9)


def test_box_layout_fits_the_room_and_reads_no_ground_truth():
    s = box_room()
    s.objects = list(FURNISHED)
    gt = _transformed(s, _rot_xyz(10, 20, 3))
    f = frame_of(gt)
    rows, errors = evaluate_image(f, gt, ["box_layout"])
    assert errors == []
    v = {(r["family"], r["metric"]): r["value"] for r in rows}
    assert v[("layout_label", "err_overall")] < 0.05
    assert v[("layout_depth", "err_visible")] < 0.05
    assert v[("frame", "err_deg")] < 1.0
    # the fitted planes: floor 1.2 m below, front wall 3.0 m ahead, the side wall in view 1.5 m away
    scene = fit_box_layout(f.depth, CAM)
    p = {l.label: l.plane for l in scene.layouts}
    assert set(p) == {1, 2, 3, 4, 5}
    assert abs(p[1][3] - 1.2) < 0.03 and abs(p[5][3] - 3.0) < 0.03
    assert min(abs(p[3][3] - 1.5), abs(p[4][3] - 1.5)) < 0.03
    # a garbage GT frame / GT layout does not change the prediction: it is never read
    wrong = SceneModel(gt.camera, np.eye(3), gt.layouts[:1], [])
    other = predict("box_layout", f, gt=wrong)
    assert np.allclose(other.scene.room_from_camera, scene.room_from_camera)


def test_box_layout_on_empty_depth_is_nothing_found():
    cam = Camera(80, 60, 60.0, 60.0, 39.5, 29.5)
    scene = fit_box_layout(np.zeros(cam.shape, np.float32), cam)
    assert scene.layouts == []


def test_segment_boxes_reject_ten_percent_outliers():
    cam = Camera(40, 30, 30.0, 30.0, 19.5, 14.5)
    depth = np.zeros(cam.shape, np.float32)
    inst = np.zeros(cam.shape, np.int32)
    depth[10:20, 10:20] = 2.0            # a 10×10 fronto-parallel patch at 2 m
    inst[10:20, 10:20] = 3
    depth[12:14, 12:17] = 6.0            # 10 of its 100 points are far outliers (interior pixels)
    (box,) = segment_boxes(depth, inst, cam, np.eye(3), outlier_fraction=0.10)
    assert box.id == 2 and box.source_region == 3
    v = box.camera_vertices()
    pts = backproject(depth, cam)
    # x, y extents of the whole patch (its border pixels are inliers); z collapses to the plane
    assert v[:, 0].min() == pytest.approx(pts[10, 10, 0]) and v[:, 0].max() == pytest.approx(pts[10, 19, 0])
    assert v[:, 1].min() == pytest.approx(pts[10, 10, 1]) and v[:, 1].max() == pytest.approx(pts[19, 10, 1])
    assert v[:, 2].min() == pytest.approx(2.0) and v[:, 2].max() == pytest.approx(2.0)
    (kept,) = segment_boxes(depth, inst, cam, np.eye(3), outlier_fraction=0.0)
    assert kept.camera_vertices()[:, 2].max() == pytest.approx(6.0)


def test_bbox_needs_gt_segments_and_scores_occupancy_only():
    s = box_room()
    s.objects = list(FURNISHED)
    f = frame_of(s)
    rows, errors = evaluate_image(f, s, ["bbox"])
    assert errors == []
    fams = {r["family"] for r in rows} - {"timing", "status"}
    assert fams == {"occupancy"}
    v = {r["metric"]: r["value"] for r in rows if r["family"] == "occupancy"}
    # boxes around visible points: mostly inside the objects, missing their hidden backs
    assert v["precision"] > 0.8 and 0.2 < v["recall"] < 0.9
    assert v["precision_eps"] >= v["precision"] and v["recall_eps"] >= v["recall"]
    with pytest.raises(ValueError, match="needs the GT instance map"):
        predict("bbox", dataclasses.replace(f, instances=None))


def test_sensor_uses_only_the_observed_depth():
    s = box_room()
    s.objects = list(FURNISHED)
    f = frame_of(s)
    p = predict("sensor", f)
    assert p.families == {"layout_depth", "freespace"}
    assert p.layout_depth is f.depth and p.scene is None
