"""The per-cause fit breakdown on a tiny scene: exact, floating and dropped fits."""

import numpy as np
import pytest
import trimesh

from scenelib.evaluation import voxel_scope
from scenelib.evaluation.diagnostics import ORACLES, diagnose_fits, format_breakdown, summarize_diagnoses
from scenelib.fitting import pose_to_camera
from scenelib.render import render
from scenelib.scene import SceneModel, SceneObject

from ._objects_scene import CAM, layouts, room_from_camera

FLOOR = -1.3


def _scene():
    R = room_from_camera()
    box = trimesh.creation.box([0.6, 0.9, 0.5])
    gt_obj = SceneObject(box.vertices, box.faces, pose_to_camera(R, 1.0, 0.0, [0.0, FLOOR + 0.45, -3.0]),
                         "cabinet", id=0)
    scene = SceneModel(CAM, R, layouts(R, FLOOR, wall_z=-3.5), [gt_obj])
    r = render(scene)
    inst = np.where(r.instance >= 0, r.instance.astype(np.int64) + 1, 0)
    scope = voxel_scope(render(SceneModel(CAM, R, scene.layouts, []), what="layout").depth, CAM, R)
    return scene, inst, scope, box, R


def _fit(box, R, lift=0.0, cat="cabinet"):
    return SceneObject(box.vertices, box.faces, pose_to_camera(R, 1.0, 0.0, [0.0, FLOOR + 0.45 + lift, -3.0]),
                       cat, exemplar="lib/x", source_region=0, score=-1.0)


def test_exact_fit_recalls_everything_and_floating_fit_is_blamed_on_the_bottom():
    scene, inst, scope, box, R = _scene()
    exact = diagnose_fits("a", scene, inst, scope, np.array([1]), [_fit(box, R)], {0})
    assert len(exact) == 1
    d = exact[0]
    assert d.n_gt > 100 and not d.dropped and d.category_ok
    for k in ORACLES:
        assert d.recall(k) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(d.extent_ratio, 1.0, atol=1e-6)
    assert abs(d.err_bottom) < 1e-6 and abs(d.err_along) < 1e-6

    floating = diagnose_fits("a", scene, inst, scope, np.array([1]), [_fit(box, R, lift=0.3)], {0})[0]
    assert floating.err_bottom == pytest.approx(0.3, abs=1e-6)
    assert floating.recall("fit") < 0.8
    assert floating.recall("oracle_bottom") == pytest.approx(1.0, abs=1e-9)
    s = summarize_diagnoses([d, floating])
    assert s["objects"] == 2 and s["recall"]["fit"] < s["recall"]["oracle_bottom"]
    assert "oracle_bottom" in format_breakdown(s)


def test_unselected_fit_counts_as_dropped_and_best_of_k_sees_the_other_candidate():
    scene, inst, scope, box, R = _scene()
    fits = [_fit(box, R, lift=0.3, cat="box"), _fit(box, R)]
    fits[1].score = -2.0                      # the exact one has the higher cost
    d = diagnose_fits("a", scene, inst, scope, np.array([1]), fits, set())[0]
    assert d.dropped and d.fitted
    assert d.fit_category == "box" and not d.category_ok     # analysed: the lowest-cost candidate
    assert d.recall("best_of_k") == pytest.approx(1.0, abs=1e-9)
    assert d.recall("lowest_cost") == pytest.approx(d.recall("fit"))
    s = summarize_diagnoses([d])
    assert s["dropped_voxels"] == pytest.approx(1.0)


def test_yaw_error_shares_count_a_half_turn_as_right():
    from dataclasses import replace

    scene, inst, scope, box, R = _scene()
    d = diagnose_fits("a", scene, inst, scope, np.array([1]), [_fit(box, R)], {0})[0]
    rows = [replace(d, yaw_error=e, n_gt=n) for e, n in ((178.0, 100), (90.0, 300), (10.0, 100))]
    s = summarize_diagnoses(rows)
    assert s["yaw_error_gt_30"] == pytest.approx(2 / 3)
    assert s["yaw_error_mod180_gt_30"] == pytest.approx(1 / 3)
    assert s["yaw_error_mod180_gt_30_voxels"] == pytest.approx(300 / 500)
