"""Fitting: stretching the aligned pose to the region's visible extent."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from scenelib.fitting import FitConfig, fit_models, pose_to_camera
from scenelib.render import render
from scenelib.retrieval import Exemplar
from scenelib.scene import SceneModel, SceneObject

from ._objects_scene import CAM, layouts, room_from_camera

FLOOR = -1.3


def _wide_cabinet():
    """A 0.95 m wide, 0.8 m tall cabinet on the floor, seen whole; the exemplar is a 0.7 m wide one."""
    R = room_from_camera()
    obj = trimesh.creation.box([0.95, 0.8, 0.5])
    scene = SceneModel(CAM, R, layouts(R, FLOOR),
                       [SceneObject(obj.vertices, obj.faces, pose_to_camera(R, 1.0, 0.0, [0.1, FLOOR + 0.4, -3.0]),
                                    "cabinet", id=2)])
    ex_mesh = trimesh.creation.box([0.7, 0.8, 0.5])
    ex = Exemplar("lib/narrow", "cabinet", np.asarray(ex_mesh.vertices), np.asarray(ex_mesh.faces),
                  np.array([0.7, 0.8, 0.5]), np.zeros(1))
    return scene, render(scene), ex


def _room_box(fit, v, R):
    q = (v @ fit.object_to_camera[:3, :3].T + fit.object_to_camera[:3, 3]) @ R.T
    return q.min(0), q.max(0)


def _covered(fit, ex, mask):
    obj = SceneObject(ex.vertices, ex.faces, fit.object_to_camera, "cabinet", id=0)
    hit = render(SceneModel(CAM, np.eye(3), [], [obj])).depth > 0
    return np.count_nonzero(hit & mask) / np.count_nonzero(mask)


def test_stretch_covers_an_object_wider_than_its_exemplar():
    scene, r, ex = _wide_cabinet()
    mask = r.instance == 2
    R = scene.room_from_camera
    off = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1, stretch="off", init_scale_range=(0.6, 1.2)),
                     room_from_camera=R)[0]
    on = fit_models(r.depth, CAM, mask, [ex], FitConfig(keep=1, stretch="cost", init_scale_range=(0.6, 1.2)),
                    room_from_camera=R)[0]
    assert on.cost < off.cost                                   # FittingCost prefers the stretched pose
    assert _covered(on, ex, mask) > _covered(off, ex, mask) + 0.1
    lo, hi = _room_box(on, ex.vertices, R)
    assert hi[0] - lo[0] == pytest.approx(0.95, abs=0.06)         # as wide as the object
    lo_off, hi_off = _room_box(off, ex.vertices, R)
    # the height is only stretched to what is seen: never more than the uniform fit's
    assert hi[1] - lo[1] <= max(hi_off[1] - lo_off[1], 0.8) + 0.05


def test_stretch_leaves_a_model_that_already_covers_the_region():
    scene, r, ex = _wide_cabinet()
    mask = r.instance == 2
    big = trimesh.creation.box([0.95, 0.8, 0.5])
    ex_same = Exemplar("lib/same", "cabinet", np.asarray(big.vertices), np.asarray(big.faces),
                       np.array([0.95, 0.8, 0.5]), np.zeros(1))
    a = fit_models(r.depth, CAM, mask, [ex_same], FitConfig(keep=1, stretch="off"),
                   room_from_camera=scene.room_from_camera)[0]
    b = fit_models(r.depth, CAM, mask, [ex_same], FitConfig(keep=1, stretch="cost"),
                   room_from_camera=scene.room_from_camera)[0]
    assert b.cost <= a.cost + 1e-9
    la, ha = _room_box(a, ex_same.vertices, scene.room_from_camera)
    lb, hb = _room_box(b, ex_same.vertices, scene.room_from_camera)
    np.testing.assert_allclose(hb - lb, ha - la, atol=0.06)


def test_stretch_is_capped():
    scene, r, ex = _wide_cabinet()
    mask = r.instance == 2
    cfg = FitConfig(keep=1, stretch="always", stretch_max=1.2, init_scale_range=(0.6, 1.0), scales=(1.0,),
                    rotations_deg=(0.0,))
    fit = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=scene.room_from_camera)[0]
    lo, hi = _room_box(fit, ex.vertices, scene.room_from_camera)
    assert hi[0] - lo[0] <= 0.7 * fit.scale * 1.2 + 1e-6


def test_flat_models_are_not_stretched():
    scene, r, _ = _wide_cabinet()
    mask = r.instance == 2
    flat = trimesh.creation.box([0.7, 0.8, 0.05])            # a board / picture-like exemplar
    ex = Exemplar("lib/flat", "picture", np.asarray(flat.vertices), np.asarray(flat.faces),
                  np.array([0.7, 0.8, 0.05]), np.zeros(1))
    cfg = FitConfig(keep=1, stretch="always", scales=(1.0,), rotations_deg=(0.0,), init_scale_range=(0.6, 1.0))
    fit = fit_models(r.depth, CAM, mask, [ex], cfg, room_from_camera=scene.room_from_camera)[0]
    lo, hi = _room_box(fit, ex.vertices, scene.room_from_camera)
    np.testing.assert_allclose(hi - lo, np.array([0.7, 0.8, 0.05]) * fit.scale, atol=1e-6)
    # the same board with the guard off is stretched over the cabinet's front
    loose = fit_models(r.depth, CAM, mask, [ex], replace(cfg, stretch_min_thickness=0.0),
                       room_from_camera=scene.room_from_camera)[0]
    lo2, hi2 = _room_box(loose, ex.vertices, scene.room_from_camera)
    assert hi2[0] - lo2[0] > (hi[0] - lo[0]) + 0.1


@pytest.mark.parametrize("bad", [{"stretch": "sometimes"}, {"stretch_max": 0.9}, {"stretch_min_thickness": 1.0}])
def test_bad_stretch_settings_are_rejected_when_the_config_is_made(bad):
    with pytest.raises(ValueError, match=f"FitConfig.{next(iter(bad))}"):
        FitConfig(**bad)
