"""Fitting with support: hidden bottoms, floor hypotheses, exemplars' source support."""

import numpy as np
import pytest
import trimesh

from scenelib.fitting import FitConfig, bottom_hidden, fit_models, pose_to_camera, source_on_floor
from scenelib.render import render
from scenelib.retrieval import Exemplar, feature_groups
from scenelib.scene import SceneModel, SceneObject

from ._objects_scene import CAM, layouts, room_from_camera

FLOOR = -1.3


def test_bottom_hidden_occluder_truncation_and_visible_contact():
    d = np.full((30, 20), 3.3)
    m = np.zeros((30, 20), bool)
    m[5:15, 4:12] = True
    d[m] = 3.0
    assert bottom_hidden(d, m) == 0.0                    # farther surface below: bottom seen
    d2 = d.copy()
    d2[15:18, 4:8] = 2.0                                  # an occluder under half of the columns
    assert bottom_hidden(d2, m) == pytest.approx(0.5)
    m3 = np.zeros_like(m)
    m3[20:, 2:6] = True                                   # runs off the image bottom
    assert bottom_hidden(d, m3) == 1.0
    assert bottom_hidden(d, np.zeros_like(m)) == 0.0


def _bbox_features(lo_above_floor, hi_above_floor):
    g = feature_groups(0)["bbox"]
    f = np.zeros(g.stop)
    f[g.start + 11], f[g.start + 12] = lo_above_floor, hi_above_floor
    return f


def test_source_on_floor_from_the_source_regions_heights():
    ext = np.array([0.8, 1.2, 0.5])
    ex = lambda f: Exemplar("e", "cabinet", np.zeros((1, 3)), np.zeros((0, 3), np.int64), ext, f)  # noqa: E731
    assert source_on_floor(ex(_bbox_features(0.02, 1.19)))       # whole object seen on the floor
    assert source_on_floor(ex(_bbox_features(0.6, 1.2)))         # bottom hidden, top at floor + h
    assert source_on_floor(ex(_bbox_features(0.03, 0.7)))        # top hidden, bottom at the floor
    assert not source_on_floor(ex(_bbox_features(0.9, 2.1)))     # wall-mounted: top far above floor + h
    assert not source_on_floor(ex(_bbox_features(0.5, 0.8)))     # both ends away from the floor
    assert source_on_floor(ex(np.zeros(1)))                      # no features: unknown -> allowed


def _occluded_cabinet_scene():
    R = room_from_camera()
    cab = trimesh.creation.box([0.8, 1.2, 0.5])
    occ = trimesh.creation.box([1.3, 0.7, 0.3])
    objs = [SceneObject(cab.vertices, cab.faces, pose_to_camera(R, 1.0, 0.0, [0.0, FLOOR + 0.6, -3.2]),
                        "cabinet", id=3),
            SceneObject(occ.vertices, occ.faces, pose_to_camera(R, 1.0, 0.0, [0.0, FLOOR + 0.35, -2.2]),
                        "desk", id=4)]
    scene = SceneModel(CAM, R, layouts(R, FLOOR), objs)
    return scene, render(scene), cab


def _bottom_top(fit, v, R):
    q = (v @ fit.object_to_camera[:3, :3].T + fit.object_to_camera[:3, 3]) @ R.T
    return q[:, 1].min(), q[:, 1].max()


def test_occluded_cabinet_rests_on_the_floor_only_with_support():
    scene, r, cab = _occluded_cabinet_scene()
    mask = r.instance == 3
    R = scene.room_from_camera
    v, f = np.asarray(cab.vertices), np.asarray(cab.faces)
    ex = Exemplar("lib/cab", "cabinet", v, f, np.array([0.8, 1.2, 0.5]), _bbox_features(0.0, 1.2))
    cfg = FitConfig(keep=1)
    assert bottom_hidden(r.depth, mask) > 0.9
    sup = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=R, floor_y=FLOOR)[0]
    lo, hi = _bottom_top(sup, v, R)
    assert lo == pytest.approx(FLOOR, abs=0.05)           # stands on the floor behind the desk
    assert hi == pytest.approx(FLOOR + 1.2, abs=0.08)     # and reaches the visible top
    free = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=R)[0]     # no floor known
    lo_f, _ = _bottom_top(free, v, R)
    assert lo_f > FLOOR + 0.3                              # the visible part only: floating
    # the supported fit explains the region at least as well
    assert sup.cost <= free.cost + 1e-9
    # an exemplar whose source hung on a wall gets no floor hypothesis
    wall = Exemplar("lib/w", "cabinet", v, f, np.array([0.8, 1.2, 0.5]), _bbox_features(1.0, 2.2))
    w = fit_models(r.depth, CAM, mask, [wall], cfg, room_from_camera=R, floor_y=FLOOR)[0]
    assert _bottom_top(w, v, R)[0] > FLOOR + 0.3


def test_visible_object_on_the_floor_gets_no_floor_hypotheses():
    # the desk of the scene is fully visible down to the floor: fitting is unchanged by floor_y
    scene, r, _ = _occluded_cabinet_scene()
    mask = r.instance == 4
    occ = trimesh.creation.box([1.3, 0.7, 0.3])
    ex = Exemplar("lib/d", "desk", occ.vertices, occ.faces, np.array([1.3, 0.7, 0.3]), _bbox_features(0.0, 0.7))
    a = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1), room_from_camera=scene.room_from_camera,
                   floor_y=FLOOR)[0]
    b = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1), room_from_camera=scene.room_from_camera)[0]
    np.testing.assert_allclose(a.object_to_camera, b.object_to_camera)
